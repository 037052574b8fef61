"""The float fields of any message as one vector: what the dataset reads from a bag (no rclpy).

Works on any deserialised message, rosbags or rclpy, by attribute access.  Messages are built
and stamps read with dkmpc_common.conversions (``types=bag_io.typestore().types`` for a bag).
"""
from __future__ import annotations

import numpy as np

HEADER_TYPE = 'std_msgs/msg/Header'
TIP_TYPE = 'geometry_msgs/msg/PointStamped'
COMMAND_TYPE = 'dkmpc_msgs/msg/PressureCommand'
STATE_TYPE = 'dkmpc_msgs/msg/PressureState'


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
    out: list[tuple[str, int | None]] = []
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
