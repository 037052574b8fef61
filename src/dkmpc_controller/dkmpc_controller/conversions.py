"""The one place for message <-> numpy conversions of this package."""
import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Path

from dkmpc_msgs.msg import ControllerStatus, PressureCommand

from .reference_track import ReferenceTrack


def time_to_s(stamp) -> float:
    return stamp.sec + stamp.nanosec * 1e-9


def s_to_time(t: float) -> Time:
    sec = int(np.floor(t))
    return Time(sec=sec, nanosec=min(int(round((t - sec) * 1e9)), 999_999_999))


def point_to_array(point) -> np.ndarray:
    return np.array([point.x, point.y, point.z], dtype=float)


def path_to_track(msg: Path):
    """nav_msgs/Path -> ReferenceTrack (times = pose stamps in s), or None for an empty path."""
    if not msg.poses:
        return None
    t = np.array([time_to_s(p.header.stamp) for p in msg.poses])
    xyz = np.array([point_to_array(p.pose.position) for p in msg.poses])
    return ReferenceTrack(t, xyz)


def track_to_path(t_abs, xyz, frame_id, stamp_s) -> Path:
    """Absolute times (s) and points (N, 3) m -> nav_msgs/Path with one stamped pose per point."""
    msg = Path()
    msg.header.frame_id = frame_id
    msg.header.stamp = s_to_time(stamp_s)
    for t, p in zip(t_abs, xyz):
        ps = PoseStamped()
        ps.header.frame_id = frame_id
        ps.header.stamp = s_to_time(float(t))
        ps.pose.position.x, ps.pose.position.y, ps.pose.position.z = (float(v) for v in p)
        ps.pose.orientation.w = 1.0
        msg.poses.append(ps)
    return msg


def pressure_command(u_kpa, stamp: Time) -> PressureCommand:
    msg = PressureCommand()
    msg.header.stamp = stamp
    msg.pressures_kpa = [float(v) for v in u_kpa]
    return msg


def controller_status(stamp: Time, controller: str, report: dict) -> ControllerStatus:
    """A ControlLoop report dict -> ControllerStatus (NaN where a field does not apply)."""
    msg = ControllerStatus()
    msg.header.stamp = stamp
    msg.controller = controller
    msg.solve_time_s = float(report.get('solve_time_s', 0.0))
    msg.step_time_s = float(report.get('step_time_s', 0.0))
    msg.qp_iterations = int(report.get('iterations', 0))
    msg.qp_status = str(report.get('status', ''))
    msg.tracking_error_m = float(report.get('tracking_error_m', float('nan')))
    msg.cost = float(report.get('cost', float('nan')))
    msg.pose_fresh = bool(report.get('pose_fresh', False))
    msg.reference_fresh = bool(report.get('reference_fresh', False))
    return msg
