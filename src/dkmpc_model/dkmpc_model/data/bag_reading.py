"""The messages of a bag's topics as arrays: stamps (integer ns) and float fields (rosbags; no rclpy).

Every float field of a message is data (message_fields.py) unless the fields are named; a topic whose
type is not the one expected is refused then, since its every float field would silently become data.
Stamps are the header stamps (dkmpc_common.conversions.stamp_ns), the log time for a message without one.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from dkmpc_common import conversions as cv

from . import message_fields as mf
from .dataset import DatasetError


def read_topics(path: Path, topics: dict, fields: dict, expect_types: dict | None = None):
    """Read the messages of ``topics`` {key: topic name} from one bag.

    expect_types {key: msgtype}: a topic of another type is refused unless its fields are named.
    Returns {key: (stamps_ns (n,), values (n, d), names, from_log_time)}.
    """
    from rosbags.highlevel import AnyReader

    from .bag_io import typestore

    if not path.exists():
        raise DatasetError(f'bag {path} does not exist')
    if path.is_file() and path.suffix in ('.mcap', '.db3'):
        path = path.parent
    try:
        default_ts = typestore()
    except Exception:     # noqa: BLE001 - without dkmpc_msgs installed the bag's own definitions do
        default_ts = None
    try:
        reader = AnyReader([path], default_typestore=default_ts)
        reader.open()
    except Exception as err:
        raise DatasetError(f'cannot read bag {path}: {err}') from err
    try:
        have = {c.topic: c.msgtype for c in reader.connections}
        for key, topic in topics.items():
            if topic not in have:
                listing = ', '.join(f'{t} ({ty})' for t, ty in sorted(have.items())) or 'none'
                raise DatasetError(f"bag {path} has no topic '{topic}' (the {key} topic); "
                                   f'its topics: {listing}')
        out = {}
        for key, topic in topics.items():
            conns = [c for c in reader.connections if c.topic == topic]
            stamps, rows, paths, from_log = [], [], None, False
            try:
                for conn, log_ns, raw in reader.messages(connections=conns):
                    msg = reader.deserialize(raw, conn.msgtype)
                    if paths is None:
                        if fields.get(key) is None:
                            _check_type(msg, (expect_types or {}).get(key), key, path, topic, conn.msgtype)
                        paths = _field_paths(msg, fields.get(key), path, topic, conn.msgtype)
                    st = cv.stamp_ns(msg)
                    if st is None:
                        st, from_log = int(log_ns), True
                    try:
                        rows.append(mf.extract(msg, paths))
                    except ValueError as err:
                        raise DatasetError(f"bag {path}, topic '{topic}', message {len(rows)}: {err}") from err
                    stamps.append(st)
            except DatasetError:
                raise
            except Exception as err:
                raise DatasetError(f"cannot read topic '{topic}' of bag {path}: {err}") from err
            d = sum(1 if n is None else n for _, n in paths) if paths else 0
            vals = np.array(rows, dtype=np.float64).reshape(len(rows), d)
            out[key] = (np.array(stamps, dtype=np.int64), vals,
                        mf.feature_names(paths) if paths else [], from_log)
        return out
    finally:
        reader.close()


def _check_type(msg, expected, key, bag, topic, msgtype):
    """Refuse a topic whose type is not the expected one when its fields were not named.

    Every float field of another type would silently become data (a PressureState as the
    command gives n_u = 18: measured pressures and setpoints)."""
    if expected is None or msgtype == expected:
        return
    found = mf.float_field_paths(msg)
    shown = ', '.join(p if n is None else f'{p}[{n}]' for p, n in found)
    raise DatasetError(f"bag {bag}: the {key} topic '{topic}' is {msgtype}, not {expected}; all its "
                       f'float fields ({shown}: {len(mf.feature_names(found))} values) would be used: '
                       f'give the {key} topic of type {expected}, or name the fields to use with '
                       f'--{key}-fields FIELD[,FIELD...]')


def _field_paths(msg, wanted, bag, topic, msgtype):
    available = mf.float_field_paths(msg)
    if wanted is None:
        if not available:
            raise DatasetError(f"bag {bag}, topic '{topic}' ({msgtype}) has no float fields to use")
        return available
    by_path = dict(available)
    paths = []
    for w in wanted:
        if w not in by_path:
            raise DatasetError(f"bag {bag}, topic '{topic}' ({msgtype}) has no float field '{w}'; "
                               f"it has: {', '.join(p for p, _ in available)}")
        paths.append((w, by_path[w]))
    return paths
