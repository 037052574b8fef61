"""The one place for message <-> numpy conversions of chordata_driver."""
import math

import numpy as np
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PointStamped, PoseStamped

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


def pose_stamped(position_m, orientation_xyzw, stamp_s: float, frame_id: str) -> PoseStamped:
    msg = PoseStamped()
    msg.header.stamp = s_to_time(stamp_s)
    msg.header.frame_id = frame_id
    p, q = msg.pose.position, msg.pose.orientation
    p.x, p.y, p.z = (float(v) for v in position_m)
    q.x, q.y, q.z, q.w = (float(v) for v in orientation_xyzw)
    return msg


def command_to_array(msg: PressureCommand) -> np.ndarray:
    """PressureCommand -> (n,) kPa exactly as sent (the safety core validates it)."""
    return np.array(msg.pressures_kpa, dtype=float)


def pressure_command(pressures_kpa, stamp_s: float) -> PressureCommand:
    msg = PressureCommand()
    msg.header.stamp = s_to_time(stamp_s)
    msg.pressures_kpa = [float(v) for v in pressures_kpa]
    return msg


def pressure_state(stamp_s, measured_kpa, setpoints_kpa, vented: bool, status: str) -> PressureState:
    """measured None (no answer / no sensors): NaN per channel."""
    msg = PressureState()
    msg.header.stamp = s_to_time(stamp_s)
    sp = [float(v) for v in setpoints_kpa]
    msg.setpoints_kpa = sp
    msg.pressures_kpa = [math.nan] * len(sp) if measured_kpa is None else [float(v) for v in measured_kpa]
    msg.vented = bool(vented)
    msg.status = status
    return msg


def diagnostic_array(stamp_s, name: str, hardware_id: str, level: int, message: str, values: dict):
    """One DiagnosticStatus (level: DiagnosticStatus.OK/WARN/ERROR) with key/values as text."""
    st = DiagnosticStatus(level=bytes([level]), name=name, message=message, hardware_id=hardware_id)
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


OK, WARN, ERROR = (int.from_bytes(b, 'little') for b in (DiagnosticStatus.OK, DiagnosticStatus.WARN,
                                                          DiagnosticStatus.ERROR))
