"""Message <-> numpy for dkmpc_model (no rclpy): stamps, field extraction, rosbags message builders.

The builders make `rosbags` message objects (what the bag writers serialise); the field
extraction works on any deserialised message, rosbags or rclpy, by attribute access.
"""
from __future__ import annotations

import numpy as np

HEADER_TYPE = 'std_msgs/msg/Header'
TIP_TYPE = 'geometry_msgs/msg/PointStamped'
COMMAND_TYPE = 'dkmpc_msgs/msg/PressureCommand'
STATE_TYPE = 'dkmpc_msgs/msg/PressureState'


# --- stamps -----------------------------------------------------------------------------------
def ns_to_sec_nsec(t_ns: int) -> tuple[int, int]:
    t_ns = int(t_ns)
    return t_ns // 1_000_000_000, t_ns % 1_000_000_000


def sec_to_ns(t_s: float) -> int:
    return int(round(float(t_s) * 1e9))


def stamp_ns(msg) -> int | None:
    """The header stamp of ``msg`` in ns, or None when it has no header."""
    header = getattr(msg, 'header', None)
    if header is None:
        return None
    return int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec)


# --- generic float fields ---------------------------------------------------------------------
def _fields(msg):
    slots = getattr(msg, '__dataclass_fields__', None)
    if slots is not None:
        return list(slots)
    return [f.lstrip('_') for f in getattr(msg, '__slots__', ())]     # rclpy messages


def _is_header(value) -> bool:
    t = getattr(value, '__msgtype__', None) or type(value).__module__ + type(value).__name__
    return t == HEADER_TYPE or t.endswith('std_msgs.msg._headerHeader')


def float_field_paths(msg, prefix: str = '') -> list[tuple[str, int | None]]:
    """The float fields of ``msg`` (recursively, header excluded) as (dotted path, array length or None).

    PointStamped -> [('point.x', None), ('point.y', None), ('point.z', None)];
    PressureCommand -> [('pressures_kpa', 9)].  Integer, bool and string fields are skipped.
    """
    out = []
    for name in _fields(msg):
        value = getattr(msg, name)
        path = prefix + name
        if isinstance(value, float):
            out.append((path, None))
        elif isinstance(value, np.ndarray):
            if np.issubdtype(value.dtype, np.floating):
                out.append((path, int(value.size)))
        elif isinstance(value, (list, tuple)) and value and isinstance(value[0], float):
            out.append((path, len(value)))
        elif isinstance(value, (bool, int, str, bytes, list, tuple)) or value is None:
            continue
        elif name == 'header' or _is_header(value):
            continue
        elif _fields(value):
            out.extend(float_field_paths(value, path + '.'))
    return out


def get_path(msg, path: str):
    value = msg
    for part in path.split('.'):
        value = getattr(value, part)
    return value


def feature_names(paths: list[tuple[str, int | None]]) -> list[str]:
    names = []
    for path, n in paths:
        names.extend([path] if n is None else [f'{path}[{i}]' for i in range(n)])
    return names


def extract(msg, paths: list[tuple[str, int | None]]) -> np.ndarray:
    """The values of ``paths`` in ``msg`` as one float64 vector; ValueError if an array's length changed."""
    parts = []
    for path, n in paths:
        value = get_path(msg, path)
        if n is None:
            parts.append(np.array([float(value)]))
        else:
            arr = np.asarray(value, dtype=np.float64).ravel()
            if arr.size != n:
                raise ValueError(f"field '{path}' has {arr.size} values, earlier messages had {n}")
            parts.append(arr)
    return np.concatenate(parts) if parts else np.zeros(0)


# --- points (rclpy or rosbags geometry_msgs/Point) --------------------------------------------
def points_to_array(points) -> np.ndarray:
    """A sequence of Point-like messages (x, y, z) -> (N, 3) float64 array in m."""
    return np.array([[p.x, p.y, p.z] for p in points], dtype=np.float64).reshape(-1, 3)


def array_to_points(xyz, point_cls) -> list:
    """(N, 3) or (3,) m -> [point_cls(x=, y=, z=)]; ValueError on another shape or non-finite values."""
    a = np.asarray(xyz, dtype=np.float64)
    a = a.reshape(1, 3) if a.shape == (3,) else a
    if a.ndim != 2 or a.shape[1] != 3:
        raise ValueError(f'points must be (N, 3), got shape {np.shape(xyz)}')
    if not np.isfinite(a).all():
        raise ValueError(f'points hold {int((~np.isfinite(a)).sum())} non-finite values')
    return [point_cls(x=float(x), y=float(y), z=float(z)) for x, y, z in a]


# --- rosbags message builders -----------------------------------------------------------------
def _types(ts):
    if ts is None:
        from dkmpc_model.bag_io import typestore
        ts = typestore()
    return ts.types


def header(t_ns: int, frame_id: str = '', ts=None):
    types = _types(ts)
    sec, nsec = ns_to_sec_nsec(t_ns)
    return types[HEADER_TYPE](stamp=types['builtin_interfaces/msg/Time'](sec=sec, nanosec=nsec),
                              frame_id=frame_id)


def point_stamped(t_ns: int, xyz, frame_id: str = 'chordata_base', ts=None):
    types = _types(ts)
    x, y, z = (float(v) for v in xyz)
    return types[TIP_TYPE](header=header(t_ns, frame_id, ts),
                           point=types['geometry_msgs/msg/Point'](x=x, y=y, z=z))


def pressure_command(t_ns: int, pressures_kpa, ts=None):
    return _types(ts)[COMMAND_TYPE](header=header(t_ns, '', ts),
                                    pressures_kpa=np.asarray(pressures_kpa, dtype=np.float64).copy())


def pressure_state(t_ns: int, pressures_kpa, setpoints_kpa, vented: bool = False, status: str = 'ok',
                   ts=None):
    return _types(ts)[STATE_TYPE](header=header(t_ns, '', ts),
                                  pressures_kpa=np.asarray(pressures_kpa, dtype=np.float64).copy(),
                                  setpoints_kpa=np.asarray(setpoints_kpa, dtype=np.float64).copy(),
                                  vented=bool(vented), status=str(status))
