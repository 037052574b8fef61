"""Message <-> numpy for every dkmpc package, with one stamp convention (as sensor_msgs_py does it).

Stamps: every builder takes the stamp as integer nanoseconds since the epoch (what
``node.get_clock().now().nanoseconds`` gives, exact in a bag), after the data it stamps and before
the frame: ``point_stamped(xyz, t_ns, frame_id)``; readers give ``stamp_ns(msg)`` or
``stamp_s(msg)`` (float seconds, for arithmetic).  Units are the topics' own: metres, kPa.

Builders make rclpy messages by default, or ``rosbags`` messages with ``types=typestore.types``
(the bag writers), from the same code.  No rclpy import: message modules are loaded on first use.
"""
from __future__ import annotations

import array
import functools
import importlib
import math

import numpy as np

OK, WARN, ERROR = 0, 1, 2          # diagnostic_msgs/DiagnosticStatus levels


@functools.lru_cache(maxsize=None)
def _rclpy_class(name):
    pkg, sub, cls = name.split('/')
    return getattr(importlib.import_module(f'{pkg}.{sub}'), cls)


def msg_class(name, types=None):
    """'geometry_msgs/msg/Point' -> the rclpy class, or the rosbags class from ``types``."""
    return _rclpy_class(name) if types is None else types[name]


def _floats(values, types):
    a = np.asarray(values, dtype=np.float64).ravel()
    return a.copy() if types is not None else array.array('d', a)


# --- stamps -------------------------------------------------------------------------------------
def to_ns(t_s: float) -> int:
    return int(round(float(t_s) * 1e9))


def time_msg(t_ns: int, types=None):
    t_ns = int(t_ns)
    return msg_class('builtin_interfaces/msg/Time', types)(sec=t_ns // 1_000_000_000,
                                                          nanosec=t_ns % 1_000_000_000)


def time_to_ns(stamp) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def stamp_ns(msg):
    """The header stamp of ``msg`` in ns, or None when it has no header."""
    header = getattr(msg, 'header', None)
    return None if header is None else time_to_ns(header.stamp)


def stamp_s(msg) -> float:
    return time_to_ns(msg.header.stamp) * 1e-9


def header(t_ns: int, frame_id: str = '', types=None):
    return msg_class('std_msgs/msg/Header', types)(stamp=time_msg(t_ns, types), frame_id=frame_id)


# --- points and poses ---------------------------------------------------------------------------
def point_to_array(point) -> np.ndarray:
    """A Point-like message (x, y, z) -> (3,) m."""
    return np.array([point.x, point.y, point.z], dtype=np.float64)


def points_to_array(points) -> np.ndarray:
    """A sequence of Point-like messages -> (N, 3) m."""
    return np.array([[p.x, p.y, p.z] for p in points], dtype=np.float64).reshape(-1, 3)


def array_to_points(xyz, types=None) -> list:
    """(N, 3) or (3,) m -> [Point]; ValueError on another shape or non-finite values."""
    a = np.asarray(xyz, dtype=np.float64)
    a = a.reshape(1, 3) if a.shape == (3,) else a
    if a.ndim != 2 or a.shape[1] != 3:
        raise ValueError(f'points must be (N, 3), got shape {np.shape(xyz)}')
    if not np.isfinite(a).all():
        raise ValueError(f'points hold {int((~np.isfinite(a)).sum())} non-finite values')
    point = msg_class('geometry_msgs/msg/Point', types)
    return [point(x=float(x), y=float(y), z=float(z)) for x, y, z in a]


def point(xyz, types=None):
    """(3,) m -> Point, as it is (a tracker's NaN stays NaN: the receiver decides)."""
    x, y, z = (float(v) for v in xyz)
    return msg_class('geometry_msgs/msg/Point', types)(x=x, y=y, z=z)


def point_stamped(xyz, t_ns: int, frame_id: str, types=None):
    return msg_class('geometry_msgs/msg/PointStamped', types)(header=header(t_ns, frame_id, types),
                                                             point=point(xyz, types))


def pose_stamped(xyz, orientation_xyzw, t_ns: int, frame_id: str, types=None):
    qx, qy, qz, qw = (float(v) for v in orientation_xyzw)
    pose = msg_class('geometry_msgs/msg/Pose', types)(
        position=point(xyz, types),
        orientation=msg_class('geometry_msgs/msg/Quaternion', types)(x=qx, y=qy, z=qz, w=qw))
    return msg_class('geometry_msgs/msg/PoseStamped', types)(header=header(t_ns, frame_id, types), pose=pose)


# --- pressures ----------------------------------------------------------------------------------
def pressure_command(pressures_kpa, t_ns: int, types=None):
    return msg_class('dkmpc_msgs/msg/PressureCommand', types)(
        header=header(t_ns, '', types), pressures_kpa=_floats(pressures_kpa, types))


def command_to_array(msg) -> np.ndarray:
    """PressureCommand -> (n,) kPa exactly as sent (the receiver validates length and values)."""
    return np.array(msg.pressures_kpa, dtype=np.float64)


def pressure_state(measured_kpa, setpoints_kpa, t_ns: int, vented: bool = False, status: str = 'ok', types=None):
    """measured None (no answer, no sensors): NaN per channel."""
    sp = np.asarray(setpoints_kpa, dtype=np.float64).ravel()
    measured = np.full(sp.size, math.nan) if measured_kpa is None else measured_kpa
    return msg_class('dkmpc_msgs/msg/PressureState', types)(
        header=header(t_ns, '', types), pressures_kpa=_floats(measured, types),
        setpoints_kpa=_floats(sp, types), vented=bool(vented), status=str(status))


# --- reference paths ----------------------------------------------------------------------------
def path_to_arrays(msg):
    """nav_msgs/Path -> (times s (N,), points m (N, 3)) from the pose stamps."""
    t = np.array([time_to_ns(p.header.stamp) * 1e-9 for p in msg.poses], dtype=np.float64)
    return t, points_to_array([p.pose.position for p in msg.poses])


_CDR_LE = b'\x00\x01\x00\x00'      # the encapsulation header of little-endian plain CDR (what Fast DDS writes)
_POSE_DOUBLES = 7                   # geometry_msgs/Pose: position x, y, z, orientation x, y, z, w


def path_cdr_to_arrays(raw: bytes):
    """A serialized nav_msgs/Path (a raw subscription's bytes) -> path_to_arrays' (times, points), read in
    place with numpy; None where the layout is not the plain one (not little-endian CDR, frame ids of
    different lengths): deserialize it and use path_to_arrays then.

    rclpy builds a Python object per pose: a 3000-pose lap took it 50-100 ms, which the mpc's executor
    spent instead of ticking (a lost control tick at real time, ten at a real-time factor of 10)."""
    if raw[:4] != _CDR_LE or len(raw) < 20:
        return None

    def u32(offset):
        return int.from_bytes(raw[offset:offset + 4], 'little')

    def align(offset, size):            # CDR aligns a primitive to its size, counted from the payload (4)
        return offset + (4 - offset) % size

    def element(start):                 # a PoseStamped: its start, its pose's doubles, its end
        start = align(start, 4)         # stamp (sec, nanosec), frame_id (length with its NUL, bytes)
        doubles = align(start + 12 + u32(start + 8), 8)
        return start, doubles, doubles + 8 * _POSE_DOUBLES
    offset = 4 + 8                      # the path's own header: stamp, frame_id
    offset = align(offset + 4 + u32(offset), 4)
    n = u32(offset)
    if n == 0:
        return np.zeros(0), np.zeros((0, 3))
    try:
        start, doubles, end = element(offset + 4)
        stamps = [np.ndarray((1, 2), '<u4', raw, start)]
        points = [np.ndarray((1, 3), '<f8', raw, doubles)]
        if n > 1:                       # the second on start 8-aligned: equal frame ids, one stride
            start, doubles, end = element(end)
            stride = end - start
            end = start + stride * (n - 1)
            if np.any(np.ndarray((n - 1,), '<u4', raw, start + 8, (stride,)) != u32(start + 8)):
                return None
            stamps.append(np.ndarray((n - 1, 2), '<u4', raw, start, (stride, 4)))
            points.append(np.ndarray((n - 1, 3), '<f8', raw, doubles, (stride, 8)))
    except (TypeError, ValueError):     # numpy: the buffer is too small (a truncated message)
        return None
    if end > len(raw):                  # the orientation of the last pose is cut off
        return None
    sec_nsec = np.vstack(stamps).astype(np.int64)
    sec = sec_nsec[:, 0].astype(np.uint32).view(np.int32).astype(np.int64)    # Time.sec is signed
    return (sec * 1_000_000_000 + sec_nsec[:, 1]) * 1e-9, np.vstack(points).astype(np.float64)


def path(times_s, xyz, t_ns: int, frame_id: str, types=None):
    """Absolute times (s) and points (N, 3) m -> nav_msgs/Path, one pose stamped per point."""
    pose_cls = msg_class('geometry_msgs/msg/PoseStamped', types)
    msg = msg_class('nav_msgs/msg/Path', types)(header=header(t_ns, frame_id, types), poses=[])
    for t, p in zip(times_s, array_to_points(xyz, types) if len(xyz) else []):
        pose = msg_class('geometry_msgs/msg/Pose', types)(
            position=p, orientation=msg_class('geometry_msgs/msg/Quaternion', types)(x=0.0, y=0.0, z=0.0, w=1.0))
        msg.poses.append(pose_cls(header=header(to_ns(t), frame_id, types), pose=pose))
    return msg


# --- diagnostics --------------------------------------------------------------------------------
def diagnostic_array(name: str, hardware_id: str, level: int, message: str, values: dict, t_ns: int):
    """One DiagnosticStatus (level OK / WARN / ERROR) with its key/values as text."""
    status = msg_class('diagnostic_msgs/msg/DiagnosticStatus')(
        level=bytes([int(level)]), name=name, message=message, hardware_id=hardware_id)
    kv = msg_class('diagnostic_msgs/msg/KeyValue')
    status.values = [kv(key=str(k), value=str(v)) for k, v in values.items()]
    return msg_class('diagnostic_msgs/msg/DiagnosticArray')(header=header(t_ns), status=[status])


def diagnostic_status(msg, name: str):
    """The DiagnosticStatus called ``name`` in a DiagnosticArray, or None."""
    return next((st for st in msg.status if st.name == name), None)


def diagnostic_level(status) -> int:
    lv = status.level
    return int.from_bytes(lv, 'little') if isinstance(lv, bytes) else int(lv)


def diagnostic_values(msg, name: str) -> dict:
    """The key/values of the status called ``name`` (empty if absent)."""
    st = diagnostic_status(msg, name)
    return {} if st is None else {kv.key: kv.value for kv in st.values}


# --- the rest -----------------------------------------------------------------------------------
def clock(t_ns: int):
    return msg_class('rosgraph_msgs/msg/Clock')(clock=time_msg(t_ns))


def backbone_markers(points_m, t_ns: int, frame_id: str, ns: str = 'chordata_sim'):
    """A LINE_STRIP along the backbone (N, 3) m and a sphere at the tip."""
    marker_cls = msg_class('visualization_msgs/msg/Marker')
    color = msg_class('std_msgs/msg/ColorRGBA')
    pts = array_to_points(points_m)
    line = marker_cls(header=header(t_ns, frame_id), ns=ns, id=0, type=marker_cls.LINE_STRIP,
                      action=marker_cls.ADD, points=pts, color=color(r=0.2, g=0.6, b=1.0, a=1.0))
    line.pose.orientation.w = 1.0
    line.scale.x = 0.01
    tip = marker_cls(header=header(t_ns, frame_id), ns=ns, id=1, type=marker_cls.SPHERE,
                     action=marker_cls.ADD, color=color(r=1.0, g=0.3, b=0.2, a=1.0))
    tip.pose.position = pts[-1]
    tip.pose.orientation.w = 1.0
    tip.scale.x = tip.scale.y = tip.scale.z = 0.015
    return msg_class('visualization_msgs/msg/MarkerArray')(markers=[line, tip])
