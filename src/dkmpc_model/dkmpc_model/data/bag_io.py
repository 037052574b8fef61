"""rosbag2 bags with `rosbags`: a typestore that knows the workspace's messages, writers, (de)serialisation.

No rclpy here.  The typestore is ROS 2 Jazzy's standard set plus every ``.msg`` of the packages
named in ``INTERFACE_PACKAGES``, read from their installed ``share/<pkg>/msg`` folders (found
through the ament index), so the definitions and RIHS01 type hashes a bag records are the
ones rosidl generated for the running graph.
"""
from __future__ import annotations

import functools
import os
import re
from pathlib import Path
from typing import Final

from rosbags.interfaces import Connection
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

INTERFACE_PACKAGES = ('dkmpc_msgs',)
STORAGES = ('mcap', 'sqlite3')
BAG_VERSION: Final = 9   # rosbag2 metadata version written by Jazzy's rosbag2
ROS_DISTRO = 'jazzy'     # what ros2 bag record writes; rosbags writes its own name


class BagIOError(RuntimeError):
    """A bag could not be created or written, or a message type is unknown."""


def interface_msg_dir(package: str) -> Path:
    """The installed ``share/<package>/msg`` folder (ament index)."""
    from ament_index_python.packages import PackageNotFoundError, get_package_share_directory
    try:
        share = Path(get_package_share_directory(package))
    except (PackageNotFoundError, ValueError) as err:
        raise BagIOError(f"interface package '{package}' is not installed in the ament index "
                         f'(AMENT_PREFIX_PATH={os.environ.get("AMENT_PREFIX_PATH", "")!r}); '
                         'build the workspace and source it (eval "$(./dkmpc env)")') from err
    return share / 'msg'


def register_package(typestore, package: str, msg_dir: Path | None = None) -> list[str]:
    """Register every ``<msg_dir>/*.msg`` as ``<package>/msg/<Name>``; returns the type names."""
    msg_dir = Path(msg_dir) if msg_dir is not None else interface_msg_dir(package)
    types = {}
    for path in sorted(msg_dir.glob('*.msg')):
        types.update(get_types_from_msg(path.read_text(), f'{package}/msg/{path.stem}'))
    if not types:
        raise BagIOError(f'no .msg files in {msg_dir} for {package}')
    typestore.register(types)
    return sorted(types)


@functools.lru_cache(maxsize=1)
def typestore():
    """Jazzy's standard types plus the workspace's interface packages (cached)."""
    ts = get_typestore(Stores.ROS2_JAZZY)
    for pkg in INTERFACE_PACKAGES:
        register_package(ts, pkg)
    return ts


def storage_plugin(storage: str) -> StoragePlugin:
    if storage not in STORAGES:
        raise BagIOError(f"unknown storage '{storage}': choose one of {', '.join(STORAGES)}")
    return StoragePlugin.MCAP if storage == 'mcap' else StoragePlugin.SQLITE3


def open_writer(path, storage: str = 'mcap') -> Writer:
    """An opened rosbags Writer for a new bag folder ``path`` (which must not exist)."""
    path = Path(path)
    if path.exists():
        raise BagIOError(f'{path} exists already: choose a new output folder')
    writer = Writer(path, version=BAG_VERSION, storage_plugin=storage_plugin(storage))
    writer.open()
    return writer


def set_ros_distro(bag, distro: str = ROS_DISTRO):
    """Rewrite ``ros_distro`` in a closed bag's metadata.yaml (rosbags writes 'rosbags', no option)."""
    meta = Path(bag) / 'metadata.yaml'
    text = meta.read_text()
    new = re.sub(r'^(\s*ros_distro:).*$', rf'\1 {distro}', text, count=1, flags=re.M)
    if new == text and f'ros_distro: {distro}' not in text:
        raise BagIOError(f'{meta} has no ros_distro field to set')
    meta.write_text(new)


def add_topic(writer: Writer, topic: str, msgtype: str, ts=None, qos=()) -> Connection:
    """Add a connection for ``topic`` of ``msgtype`` (``pkg/msg/Name``) with its definition and hash."""
    ts = ts or typestore()
    if msgtype not in ts.types:
        raise BagIOError(f"message type '{msgtype}' of topic '{topic}' is unknown to the typestore "
                         '(not a Jazzy standard type nor in ' + ', '.join(INTERFACE_PACKAGES) + ')')
    return writer.add_connection(topic, msgtype, typestore=ts, offered_qos_profiles=list(qos))


def qos_profile(reliable: bool, transient_local: bool = False, depth: int = 0):
    """A rosbags Qos as rosbag2 records a discovered publisher (history unknown, depth 0, no deadline)."""
    from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime
    inf = QosTime(9223372036, 854775807)
    return Qos(QosHistory.UNKNOWN, 0, QosReliability.RELIABLE if reliable else QosReliability.BEST_EFFORT,
               QosDurability.TRANSIENT_LOCAL if transient_local else QosDurability.VOLATILE,
               inf, inf, QosLiveliness.AUTOMATIC, inf, False)


def msg_class(msgtype: str, ts=None):
    """The rosbags dataclass for ``pkg/msg/Name``."""
    ts = ts or typestore()
    try:
        return ts.types[msgtype]
    except KeyError:
        raise BagIOError(f"message type '{msgtype}' is unknown to the typestore") from None


def serialize(msg, msgtype: str, ts=None) -> bytes:
    ts = ts or typestore()
    return bytes(ts.serialize_cdr(msg, msgtype))


def deserialize(data, msgtype: str, ts=None):
    ts = ts or typestore()
    return ts.deserialize_cdr(data, msgtype)


def normalize_type_name(name: str) -> str:
    """``pkg/Name`` or ``pkg/msg/Name`` -> ``pkg/msg/Name``."""
    parts = name.split('/')
    if len(parts) == 2:
        return f'{parts[0]}/msg/{parts[1]}'
    return name


class BagWriter:
    """A bag being written: topics are added on first use; ``with BagWriter(path) as w: w.write(...)``.

    ``write(topic, msgtype, msg, log_ns)`` serialises a rosbags message;
    ``write_raw(topic, msgtype, data, log_ns)`` stores CDR bytes as received.
    """

    def __init__(self, path, storage: str = 'mcap', ts=None, qos=None):
        self.path = Path(path)
        self.ts = ts or typestore()
        self.qos = qos or {}
        self._writer = open_writer(self.path, storage)
        self._conns: dict[str, Connection] = {}
        self.counts: dict[str, int] = {}

    def connection(self, topic: str, msgtype: str):
        conn = self._conns.get(topic)
        if conn is None:
            msgtype = normalize_type_name(msgtype)
            conn = self._conns[topic] = add_topic(self._writer, topic, msgtype, self.ts,
                                                  self.qos.get(topic, ()))
            self.counts[topic] = 0
        elif conn.msgtype != normalize_type_name(msgtype):
            raise BagIOError(f"topic '{topic}' is {conn.msgtype} in this bag, not {msgtype}")
        return conn

    def write_raw(self, topic: str, msgtype: str, data, log_ns: int):
        self._writer.write(self.connection(topic, msgtype), int(log_ns), data)
        self.counts[topic] += 1

    def write(self, topic: str, msgtype: str, msg, log_ns: int):
        self.write_raw(topic, msgtype, serialize(msg, normalize_type_name(msgtype), self.ts), log_ns)

    def set_custom_data(self, key: str, value: str):
        """A key/value pair in metadata.yaml's custom_data (rosbag2 keeps it; ros2 bag info shows it)."""
        self._writer.set_custom_data(key, value)

    def close(self):
        if self._writer is not None:
            self._writer.close()
            self._writer = None
            set_ros_distro(self.path)       # the metadata ros2 bag record writes

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
