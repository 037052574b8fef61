"""A short-lived hidden node for one command, and the graph queries around it."""
import contextlib
import importlib
import os
import sys
import time

DEFAULT_SPIN_TIME = 2.0      # ros2cli waits 0.5 s without its daemon; a busy 2-core machine needs more


def fail(msg, code=1):
    print(msg, file=sys.stderr)
    sys.exit(code)


@contextlib.contextmanager
def graph_node():
    """A hidden node ('_' name: ros2 node list leaves it out, as ros2cli's own) in a fresh context."""
    import rclpy
    rclpy.init(args=[])
    node = rclpy.create_node(f'_ros2cli_lite_{os.getpid()}', start_parameter_services=False)
    try:
        yield node
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


def wait_discovery(node, spin_time, query):
    """query() after at least spin_time s, and until its answer stopped changing for 0.5 s (at most
    spin_time + 3 s): discovery runs in the background (no spinning needed), a participant at a time."""
    start = time.monotonic()
    last, last_change = query(), start
    while True:
        now = time.monotonic()
        if now - start >= spin_time and (now - last_change >= 0.5 or now - start >= spin_time + 3.0):
            return last
        time.sleep(0.05)
        cur = query()
        if cur != last:
            last, last_change = cur, time.monotonic()


def hidden(name):
    return any(part.startswith('_') for part in name.split('/') if part)


def message_class(type_name):
    """'pkg/msg/Name' (or 'pkg/Name') -> the rclpy message class."""
    parts = type_name.split('/')
    if len(parts) == 2:
        parts = [parts[0], 'msg', parts[1]]
    try:
        return getattr(importlib.import_module(f'{parts[0]}.{parts[1]}'), parts[2])
    except (ImportError, AttributeError, IndexError):
        fail(f"The passed message type '{type_name}' is invalid (not installed, or the workspace is not "
             'sourced: eval "$(./dkmpc env)")')


def topic_type(node, topic, spin_time, wait=True):
    """The topic's type once a publisher or subscriber shows it; waits (saying so) as ros2 topic echo does."""
    def query():
        return dict(node.get_topic_names_and_types()).get(topic)
    deadline = time.monotonic() + spin_time
    types = query()
    while not types and time.monotonic() < deadline:       # discovery still going on: no warning yet
        time.sleep(0.05)
        types = query()
    warned = False
    while not types and wait:
        if not warned:
            print(f'WARNING: topic [{topic}] does not appear to be published yet', file=sys.stderr, flush=True)
            warned = True
        time.sleep(0.1)
        types = query()
    return types


def adapted_qos(node, topic, reliability=None, durability=None, depth=10):
    """ros2cli's choice for echo and hz: best effort if any publisher is, transient local if all are;
    an explicit --qos-reliability / --qos-durability wins."""
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    pubs = node.get_publishers_info_by_topic(topic)
    rel = ReliabilityPolicy.BEST_EFFORT if any(p.qos_profile.reliability == ReliabilityPolicy.BEST_EFFORT
                                               for p in pubs) else ReliabilityPolicy.RELIABLE
    dur = DurabilityPolicy.TRANSIENT_LOCAL if pubs and all(
        p.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for p in pubs) else DurabilityPolicy.VOLATILE
    if reliability:
        rel = ReliabilityPolicy[reliability.upper()]
    if durability:
        dur = DurabilityPolicy[durability.upper()]
    return QoSProfile(depth=depth, reliability=rel, durability=dur)


def spin_until_interrupted(node, done=lambda: False):
    """Spin until done() or Ctrl-C (which ends the command with exit 0, quietly, as ros2cli)."""
    import rclpy
    try:
        while rclpy.ok() and not done():
            rclpy.spin_once(node, timeout_sec=0.1)
    except KeyboardInterrupt:
        pass
    except Exception as err:  # noqa: BLE001 - rclpy raises its own when the context ends on Ctrl-C
        if type(err).__name__ != 'ExternalShutdownException':
            raise
