"""`ros2 run dkmpc_model play BAG [--rate R] [--start S] [--topics T ...] [--loop] [--clock]`.

What `ros2 bag play` does, for installs without rosbag2 (pip): every message of the bag is
published as recorded (raw CDR bytes) at its recorded time, scaled by --rate, with the QoS its
publishers offered when it was recorded (playback.playback_qos), optionally with /clock carrying
the bag's time (run the other nodes with use_sim_time:=true).  Ctrl-C or SIGTERM stops it
(exit 0).  A missing or unreadable bag, a topic it does not hold, or a type that is not
installed is one line and exit 2.  The timing is dkmpc_model.data.playback; this is the ROS glue.
"""
import argparse
import signal
import sys
import time

from dkmpc_common import topics
from dkmpc_model.data import playback

CLOCK_HZ = 40.0     # ros2 bag play's default --clock rate


def parse_args(argv):
    ap = argparse.ArgumentParser(prog='play', description='Play a rosbag2 bag (mcap or sqlite3) back onto '
                                 'its topics with its recorded timing and QoS. Stop with Ctrl-C.')
    ap.add_argument('bag', help='bag folder (or its .mcap / .db3 file)')
    ap.add_argument('-r', '--rate', type=float, default=1.0, help='playback speed factor (default 1.0)')
    ap.add_argument('--start', '--start-offset', dest='start', type=float, default=0.0,
                    help='start this many seconds into the bag (default 0)')
    ap.add_argument('--topics', nargs='+', default=None, help='play only these topics (default: all)')
    ap.add_argument('-l', '--loop', action='store_true', help='start over at the end, until stopped')
    ap.add_argument('--clock', nargs='?', type=float, const=CLOCK_HZ, default=None, metavar='HZ',
                    help=f'publish /clock with the bag time (default {CLOCK_HZ:g} Hz)')
    ap.add_argument('-d', '--delay', type=float, default=0.0,
                    help='seconds to wait after creating the publishers (discovery), before the first message')
    ap.add_argument('--quiet', action='store_true', help='no summary lines')
    return ap.parse_args(argv)


def qos_profile(q: playback.TopicQos):
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=q.depth,
                      reliability=ReliabilityPolicy.RELIABLE if q.reliable else ReliabilityPolicy.BEST_EFFORT,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL if q.transient_local else DurabilityPolicy.VOLATILE)


def message_class(msgtype):
    import importlib
    pkg, kind, name = msgtype.split('/')
    try:
        return getattr(importlib.import_module(f'{pkg}.{kind}'), name)
    except (ImportError, AttributeError):
        raise playback.PlaybackError(f"message type {msgtype} is not installed (is the workspace built and "
                                     'sourced: eval "$(./dkmpc env)"?)') from None


def prepare(args):
    """Everything that can fail before rclpy starts: the reader, the topics, the classes, the timeline."""
    reader = playback.open_bag(args.bag)
    try:
        chosen = playback.select(playback.topics(reader), args.topics)
        classes = {t.name: message_class(t.msgtype) for t in chosen}
        timeline = playback.Timeline(reader.start_time, reader.end_time, args.rate, args.start)
    except Exception:
        reader.close()
        raise
    return reader, chosen, classes, timeline


def play(node, reader, chosen, classes, timeline, args, stop):
    pubs = {t.name: node.create_publisher(classes[t.name], t.name, qos_profile(t.qos)) for t in chosen}
    clock_pub, clock_period = None, None
    if args.clock:
        from rosgraph_msgs.msg import Clock
        clock_pub, clock_period = node.create_publisher(Clock, topics.CLOCK, 10), 1.0 / args.clock
    deadline = time.monotonic() + max(args.delay, 0.0)
    while not stop and time.monotonic() < deadline:
        time.sleep(0.01)
    wall0 = time.monotonic()
    next_clock = 0.0
    lap_now = 0
    sent = 0

    def publish_clock(offset):
        from builtin_interfaces.msg import Time
        from rosgraph_msgs.msg import Clock
        ns = timeline.bag_time_ns(offset, lap_now)
        clock_pub.publish(Clock(clock=Time(sec=ns // playback.NS, nanosec=ns % playback.NS)))

    for offset, topic, _log_ns, raw, lap in playback.schedule(reader, chosen, timeline, args.loop):
        lap_now = lap
        while not stop:
            now = time.monotonic() - wall0
            if clock_pub is not None and now >= next_clock:
                publish_clock(now)
                next_clock = now + clock_period
            if now >= offset:
                break
            wait = offset - now
            if clock_pub is not None:
                wait = min(wait, next_clock - now)
            time.sleep(min(max(wait, 0.0), 0.05))     # short naps: Ctrl-C is seen at once
        if stop:
            break
        pubs[topic].publish(raw)
        sent += 1
    return sent


def main(argv=None):
    argv = sys.argv if argv is None else argv
    from rclpy.utilities import remove_ros_args
    args = parse_args(remove_ros_args(argv)[1:])
    try:
        reader, chosen, classes, timeline = prepare(args)
    except playback.PlaybackError as err:
        print(f'play: {err}', file=sys.stderr)
        return 2
    import rclpy
    from rclpy.signals import SignalHandlerOptions
    stop = []
    rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda signum, frame: stop.append(signum))
    node = rclpy.create_node('dkmpc_play')
    sent = 0
    try:
        if not args.quiet:
            print(f"play: {args.bag}: {', '.join(f'{t.name} ({t.count})' for t in chosen)}; "
                  f'{timeline.duration_ns / playback.NS:.2f} s at rate {args.rate:g}'
                  f"{' from ' + format(args.start, 'g') + ' s' if args.start else ''}"
                  f"{', looping' if args.loop else ''}{', /clock' if args.clock else ''}",
                  file=sys.stderr, flush=True)
        sent = play(node, reader, chosen, classes, timeline, args, stop)
        if not stop:
            time.sleep(0.2)        # let the last reliable messages reach their subscribers
    finally:
        reader.close()
        node.destroy_node()
        rclpy.try_shutdown()
    if not args.quiet:
        print(f"play: {'stopped' if stop else 'done'}: {sent} messages", file=sys.stderr, flush=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
