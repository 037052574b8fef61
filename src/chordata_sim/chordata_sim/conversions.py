"""The one place for message <-> numpy conversions of chordata_sim."""
import math

import numpy as np
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Point, PointStamped
from visualization_msgs.msg import Marker, MarkerArray

from dkmpc_msgs.msg import PressureCommand, PressureState


def s_to_time(t: float) -> Time:
    sec = int(math.floor(t))
    return Time(sec=sec, nanosec=min(int(round((t - sec) * 1e9)), 999_999_999))


def time_to_s(stamp) -> float:
    return stamp.sec + stamp.nanosec * 1e-9


def point_stamped(position_m, stamp_s: float, frame_id: str) -> PointStamped:
    msg = PointStamped()
    msg.header.stamp = s_to_time(stamp_s)
    msg.header.frame_id = frame_id
    msg.point.x, msg.point.y, msg.point.z = (float(v) for v in position_m)
    return msg


def point_to_array(msg: PointStamped) -> np.ndarray:
    return np.array([msg.point.x, msg.point.y, msg.point.z])


def command_to_array(msg: PressureCommand) -> np.ndarray:
    """PressureCommand -> (n,) kPa exactly as sent (the simulator validates length and values)."""
    return np.array(msg.pressures_kpa, dtype=float)


def pressure_command(pressures_kpa, stamp_s: float = 0.0) -> PressureCommand:
    msg = PressureCommand()
    msg.header.stamp = s_to_time(stamp_s)
    msg.pressures_kpa = [float(v) for v in pressures_kpa]
    return msg


def pressure_state(stamp_s, measured_kpa, setpoints_kpa, vented: bool, status: str) -> PressureState:
    msg = PressureState()
    msg.header.stamp = s_to_time(stamp_s)
    msg.pressures_kpa = [float(v) for v in measured_kpa]
    msg.setpoints_kpa = [float(v) for v in setpoints_kpa]
    msg.vented = bool(vented)
    msg.status = status
    return msg


def diagnostic_array(stamp_s, name: str, hardware_id: str, level: int, message: str, values: dict):
    """One DiagnosticStatus (level: DiagnosticStatus.OK/WARN/ERROR or 0/1/2) with key/values as text."""
    st = DiagnosticStatus(level=level if isinstance(level, bytes) else bytes([level]), name=name, message=message, hardware_id=hardware_id)
    st.values = [KeyValue(key=str(k), value=str(v)) for k, v in values.items()]
    msg = DiagnosticArray()
    msg.header.stamp = s_to_time(stamp_s)
    msg.status = [st]
    return msg


def diagnostic_values(msg: DiagnosticArray, name: str) -> dict:
    """The key/values of the status called `name` (empty dict if absent)."""
    for st in msg.status:
        if st.name == name:
            return {kv.key: kv.value for kv in st.values}
    return {}


def backbone_markers(points_m, stamp_s: float, frame_id: str, ns: str = 'chordata_sim') -> MarkerArray:
    """A LINE_STRIP along the backbone (N, 3) and a sphere at the tip."""
    line = Marker()
    line.header.stamp = s_to_time(stamp_s)
    line.header.frame_id = frame_id
    line.ns, line.id, line.type, line.action = ns, 0, Marker.LINE_STRIP, Marker.ADD
    line.pose.orientation.w = 1.0
    line.scale.x = 0.01
    line.color.r, line.color.g, line.color.b, line.color.a = 0.2, 0.6, 1.0, 1.0
    line.points = [Point(x=float(p[0]), y=float(p[1]), z=float(p[2])) for p in points_m]
    tip = Marker()
    tip.header = line.header
    tip.ns, tip.id, tip.type, tip.action = ns, 1, Marker.SPHERE, Marker.ADD
    tip.pose.position = line.points[-1]
    tip.pose.orientation.w = 1.0
    tip.scale.x = tip.scale.y = tip.scale.z = 0.015
    tip.color.r, tip.color.g, tip.color.b, tip.color.a = 1.0, 0.3, 0.2, 1.0
    return MarkerArray(markers=[line, tip])
