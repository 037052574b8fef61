"""`ros2 run dkmpc_model record -o BAG [TOPIC...] [--storage mcap|sqlite3]`: record topics to a rosbag2 bag.

What `ros2 bag record` does, for installs without rosbag2 (pip): subscribe to the topics (raw
CDR bytes, QoS matched to the publishers), and write every message with its receive time as
the log time through a rosbags Writer.  Topic types come from the graph; a topic that is not
published yet is picked up when it appears.  SIGINT or SIGTERM closes the bag cleanly (the
metadata.yaml that `ros2 bag info` reads is written on close).
"""
import argparse
import importlib
import signal
import sys
import time
from datetime import datetime

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from rclpy.utilities import remove_ros_args

from dkmpc_common import topics
from dkmpc_model.data import bag_io

DEFAULT_TOPICS = (topics.TIP, topics.PRESSURE_CMD, topics.PRESSURE_STATE)


def parse_args(argv):
    ap = argparse.ArgumentParser(
        prog='record', description='Record ROS 2 topics to a rosbag2 bag (mcap or sqlite3) with rosbags. '
        'Stop with Ctrl-C (SIGINT) or SIGTERM: the bag is closed cleanly.')
    ap.add_argument('topics', nargs='*', help='topics to record (default: ' + ' '.join(DEFAULT_TOPICS) + ')')
    ap.add_argument('-o', '--output', help='output bag folder (must not exist; default rosbag2_<date>-<time>)')
    ap.add_argument('-s', '--storage', default='mcap', choices=bag_io.STORAGES, help='storage format (default mcap)')
    ap.add_argument('-a', '--all', action='store_true', help='record every topic that appears')
    ap.add_argument('--depth', type=int, default=1000, help='subscription queue depth (default 1000)')
    ap.add_argument('--quiet', action='store_true', help='no per-topic log lines')
    args = ap.parse_args(argv)
    if args.all and args.topics:
        ap.error('give topics or --all, not both')
    if not args.all and not args.topics:
        args.topics = list(DEFAULT_TOPICS)
    if args.output is None:
        args.output = datetime.now().strftime('rosbag2_%Y_%m_%d-%H_%M_%S')
    return args


def message_class(msgtype):
    pkg, _, name = bag_io.normalize_type_name(msgtype).split('/')
    return getattr(importlib.import_module(f'{pkg}.msg'), name)


def _duration(d):
    from rosbags.interfaces import QosTime
    ns = int(d.nanoseconds)
    return QosTime(ns // 1_000_000_000, ns % 1_000_000_000)


def offered_qos(endpoints):
    """The publishers' QoS profiles as rosbags Qos (what rosbag2 stores as offered_qos_profiles)."""
    from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability
    out = []
    for e in endpoints:
        q = e.qos_profile
        out.append(Qos(QosHistory(int(q.history)), int(q.depth), QosReliability(int(q.reliability)),
                       QosDurability(int(q.durability)), _duration(q.deadline), _duration(q.lifespan),
                       QosLiveliness(int(q.liveliness)), _duration(q.liveliness_lease_duration),
                       bool(q.avoid_ros_namespace_conventions)))
    return out


def subscription_qos(endpoints, depth):
    """Reliable unless a publisher is best effort; transient local when every publisher is."""
    best_effort = any(e.qos_profile.reliability == ReliabilityPolicy.BEST_EFFORT for e in endpoints)
    latched = bool(endpoints) and all(e.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL
                                      for e in endpoints)
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                      reliability=ReliabilityPolicy.BEST_EFFORT if best_effort else ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)


class Recorder:
    def __init__(self, node, args):
        self.node, self.args = node, args
        self.log = node.get_logger()
        self.ts = bag_io.typestore()
        self.writer = bag_io.BagWriter(args.output, args.storage, ts=self.ts)
        self.subs = {}
        self.skipped = set()
        self.timer = node.create_timer(0.1, self.discover)
        self.discover()

    def _known_type(self, msgtype):
        if msgtype in self.ts.types:
            return True
        try:
            bag_io.register_package(self.ts, msgtype.split('/')[0])
        except Exception:   # noqa: BLE001 - any failure means: no definition to write
            return False
        return msgtype in self.ts.types

    def discover(self):
        for topic, types in self.node.get_topic_names_and_types():
            if topic in self.subs or topic in self.skipped:
                continue
            if not self.args.all and topic not in self.args.topics:
                continue
            if self.args.all and topic in ('/rosout', '/parameter_events'):
                continue
            msgtype = bag_io.normalize_type_name(types[0])
            endpoints = self.node.get_publishers_info_by_topic(topic)
            if not endpoints:
                continue
            try:
                cls = message_class(msgtype)
            except (ImportError, AttributeError) as err:
                self.log.error(f'cannot record {topic}: type {msgtype} not importable ({err})')
                self.skipped.add(topic)
                continue
            if not self._known_type(msgtype):
                self.log.error(f'cannot record {topic}: no message definition for {msgtype}')
                self.skipped.add(topic)
                continue
            self.writer.qos[topic] = offered_qos(endpoints)
            self.writer.connection(topic, msgtype)
            self.subs[topic] = self.node.create_subscription(
                cls, topic, self._callback(topic, msgtype), subscription_qos(endpoints, self.args.depth),
                raw=True)
            if not self.args.quiet:
                self.log.info(f'recording {topic} ({msgtype})')

    def _callback(self, topic, msgtype):
        write = self.writer.write_raw

        def cb(data):
            write(topic, msgtype, data, time.time_ns())
        return cb

    def close(self):
        self.timer.cancel()
        for sub in self.subs.values():
            self.node.destroy_subscription(sub)
        self.subs = {}
        self.writer.close()


def main(argv=None):
    argv = sys.argv if argv is None else argv
    args = parse_args(remove_ros_args(argv)[1:])
    stop = []
    rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda signum, frame: stop.append(signum))
    node = rclpy.create_node('dkmpc_record')
    # relative names resolve in the recorder's namespace (-r __ns:=/arm2 records /arm2/chordata/tip)
    args.topics = [node.resolve_topic_name(t) for t in args.topics]
    recorder = None
    try:
        try:
            recorder = Recorder(node, args)
        except bag_io.BagIOError as err:
            print(f'record: {err}', file=sys.stderr)
            return 2
        missing = [] if args.all else [t for t in args.topics]
        node.get_logger().info(f"writing {args.output} ({args.storage}); waiting for "
                               f"{'all topics' if args.all else ', '.join(missing)}")
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        while not stop and rclpy.ok():
            executor.spin_once(timeout_sec=0.05)
        # what has arrived but not been handled yet still goes in the bag
        for _ in range(200):
            executor.spin_once(timeout_sec=0.0)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if recorder is not None:
            recorder.close()
            counts = ', '.join(f'{t}: {n}' for t, n in recorder.writer.counts.items()) or 'no topics'
            print(f'record: closed {args.output} ({counts})', file=sys.stderr, flush=True)
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
