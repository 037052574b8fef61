"""ros2 topic list | echo | hz | info, with ros2cli's options and output."""
import argparse
import math
import sys
import time

from . import graph
from .msg_yaml import FieldError, message_to_yaml, set_message_fields


def _topic(name):
    return name if name.startswith('/') else '/' + name


def cmd_list(argv):
    graph.list_verb(argv, 'ros2 topic list', 'Output a list of available topics', 'topic',
                    lambda node, spin_time: graph.wait_discovery(node, spin_time,
                                                                 lambda: sorted(node.get_topic_names_and_types())),
                    show_types=True)


# Nothing at all from a topic that has publishers for this long (then twice as long, and so on): the
# echo starts over from a new participant.  A latched sample comes within a second of subscribing and a
# stream within its period; in one CI run (2026-12-25, a loaded 2-core machine, the graph tests' processes
# starting and dying around it) two echoes' new readers got nothing for 45 s within two minutes.
RESUBSCRIBE_S = 5.0


def cmd_echo(argv):
    ap = argparse.ArgumentParser(prog='ros2 topic echo', description='Output messages from a topic')
    ap.add_argument('topic_name', help="Name of the ROS topic to listen to (e.g. '/chatter')")
    ap.add_argument('message_type', nargs='?', help="Type of the ROS message (e.g. 'std_msgs/msg/String')")
    ap.add_argument('--once', action='store_true', help='Print the first message received and then exit')
    ap.add_argument('--times', type=int, default=None, help='Print N messages and then exit')
    ap.add_argument('--qos-reliability', choices=('reliable', 'best_effort'), help='Quality of service reliability')
    ap.add_argument('--qos-durability', choices=('volatile', 'transient_local'), help='Quality of service durability')
    ap.add_argument('--qos-depth', type=int, default=10, help='Queue size setting')
    ap.add_argument('--no-arr', action='store_true', help="Don't print array fields of messages")
    ap.add_argument('--no-str', action='store_true', help="Don't print string fields of messages")
    ap.add_argument('-l', '--truncate-length', type=int, default=128,
                    help='The length to truncate arrays, bytes, and string to (default: 128)')
    ap.add_argument('--flow-style', action='store_true', help='Print collections in the block style')
    graph.add_spin_time(ap)
    args = ap.parse_args(argv)
    topic = _topic(args.topic_name)
    limit = 1 if args.once else args.times
    count = [0]

    def cb(msg):
        if limit is not None and count[0] >= limit:
            return
        print(message_to_yaml(msg, args.truncate_length, args.no_arr, args.no_str, args.flow_style), end='')
        print('---', flush=True)
        count[0] += 1

    quiet_s = RESUBSCRIBE_S
    while True:
        silent = _echo_from_one_participant(args, topic, cb, lambda: limit is not None and count[0] >= limit,
                                            lambda: count[0] == 0, quiet_s)
        if silent is None:
            return
        print(f'nothing from the {silent[0]} publisher(s) of {topic} ({silent[1]} matched) in {quiet_s:g} s: '
              'subscribing again from a new participant', file=sys.stderr, flush=True)
        quiet_s *= 2


def _echo_from_one_participant(args, topic, cb, finished, nothing_yet, quiet_s):
    """Subscribe from a new participant and spin until finished(); (publishers, matched) instead when
    nothing_yet() still holds quiet_s s after subscribing while the topic has publishers."""
    with graph.graph_node() as node:
        # the publishers first, then the QoS from them (a latched topic read volatile printed nothing)
        types = graph.topic_type(node, topic, args.spin_time)
        cls = graph.interface_class(args.message_type or types[0])
        qos = graph.adapted_qos(node, topic, args.qos_reliability, args.qos_durability, args.qos_depth)
        sub = node.create_subscription(cls, topic, cb, qos)
        since, stuck = time.monotonic(), [False]

        def done():
            stuck[0] = nothing_yet() and time.monotonic() - since > quiet_s and node.count_publishers(topic) > 0
            return stuck[0] or finished()
        graph.spin_until_interrupted(node, done)
        return (node.count_publishers(topic), sub.get_publisher_count()) if stuck[0] else None


class _Rate:
    """ros2 topic hz's statistics over the last `window` arrival times."""

    def __init__(self, window):
        self.window, self.times = window, []

    def add(self, t):
        self.times.append(t)
        if len(self.times) > self.window + 1:
            del self.times[0]

    def line(self):
        if len(self.times) < 2:
            return None
        deltas = [b - a for a, b in zip(self.times, self.times[1:])]
        n = len(deltas)
        mean = sum(deltas) / n
        std = math.sqrt(sum((d - mean) ** 2 for d in deltas) / n)
        return (f'average rate: {1.0 / mean:.3f}\n\tmin: {min(deltas):.3f}s max: {max(deltas):.3f}s '
                f'std dev: {std:.5f}s window: {n + 1}')


def cmd_hz(argv):
    ap = argparse.ArgumentParser(prog='ros2 topic hz', description='Print the average publishing rate to screen')
    ap.add_argument('topic_name', help="Name of the ROS topic to listen to (e.g. '/chatter')")
    ap.add_argument('-w', '--window', type=int, default=10000, help='window size, in # of messages, for '
                    'calculating rate (default: 10000)')
    graph.add_spin_time(ap)
    args = ap.parse_args(argv)
    topic = _topic(args.topic_name)
    rate = _Rate(args.window)
    with graph.graph_node() as node:
        cls = graph.interface_class(graph.topic_type(node, topic, args.spin_time)[0])
        node.create_subscription(cls, topic, lambda _raw: rate.add(time.monotonic()),
                                 graph.adapted_qos(node, topic, depth=100), raw=True)
        last = [time.monotonic()]

        def report():
            if time.monotonic() - last[0] >= 1.0:
                last[0] = time.monotonic()
                line = rate.line()
                if line:
                    print(line, flush=True)
            return False
        graph.spin_until_interrupted(node, report)


def cmd_info(argv):
    ap = argparse.ArgumentParser(prog='ros2 topic info', description='Print information about a topic')
    ap.add_argument('topic_name', help="Name of the ROS topic to get info (e.g. '/chatter')")
    ap.add_argument('-v', '--verbose', action='store_true', help='Prints detailed information like the node '
                    'name, node namespace, topic type, GUID and QoS Profile of the publishers and subscribers')
    graph.add_spin_time(ap)
    args = ap.parse_args(argv)
    topic = _topic(args.topic_name)
    end = '\n\n' if args.verbose else '\n'
    with graph.graph_node() as node:
        def query():
            types = dict(node.get_topic_names_and_types()).get(topic)
            return types, node.count_publishers(topic), node.count_subscribers(topic)
        types, _, _ = graph.wait_discovery(node, args.spin_time, query)
        if not types:
            graph.fail(f"Unknown topic '{topic}'")
        own = node.get_name()
        pubs = node.get_publishers_info_by_topic(topic)
        subs = [s for s in node.get_subscriptions_info_by_topic(topic) if s.node_name != own]
        print(f'Type: {"; ".join(types)}', end=end)
        print(f'Publisher count: {len(pubs)}', end=end)
        if args.verbose:
            for info in pubs:
                print(info, end=end)
        print(f'Subscription count: {len(subs)}', end=end)
        if args.verbose:
            for info in subs:
                print(info, end=end)


def parse_values(text, what='message'):
    """The YAML text of a message or request ('{data: 1}', 'x: 1.0'), as a dict; exit 2 when it is not."""
    import yaml
    try:
        values = yaml.safe_load(text) if text.strip() else {}
    except yaml.YAMLError as e:
        graph.fail(f'The passed value needs to be a dictionary in YAML format ({str(e).splitlines()[0]})', 2)
    if values is None:
        values = {}
    if not isinstance(values, dict):
        graph.fail(f'The passed value needs to be a dictionary in YAML format, not {text!r} ({what})', 2)
    return values


def pub_qos(node, topic, args):
    """The subscribers' needs unless given: transient local if any subscriber asks for it (a latched
    reader does not match a volatile writer), reliable unless --qos-reliability best_effort."""
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    subs = node.get_subscriptions_info_by_topic(topic)
    dur = DurabilityPolicy.TRANSIENT_LOCAL if any(
        s.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for s in subs) else DurabilityPolicy.VOLATILE
    rel = ReliabilityPolicy.RELIABLE
    if args.qos_reliability:
        rel = ReliabilityPolicy[args.qos_reliability.upper()]
    if args.qos_durability:
        dur = DurabilityPolicy[args.qos_durability.upper()]
    return QoSProfile(depth=args.qos_depth, reliability=rel, durability=dur)


def cmd_pub(argv):
    ap = argparse.ArgumentParser(prog='ros2 topic pub', description='Publish a message to a topic')
    ap.add_argument('topic_name', help="Name of the ROS topic to publish to (e.g. '/chatter')")
    ap.add_argument('message_type', help="Type of the ROS message (e.g. 'std_msgs/msg/String')")
    ap.add_argument('values', nargs='?', default='{}', help='Values to fill the message with in YAML format '
                    "(e.g. 'data: Hello World'); 'now' for a Time field and 'auto' for a Header stamp them")
    ap.add_argument('-r', '--rate', type=float, default=1.0, help='Publishing rate in Hz (default: 1)')
    ap.add_argument('-p', '--print', type=int, default=1, help='Only print every N-th published message (0: none)')
    ap.add_argument('-1', '--once', action='store_true', help='Publish one message and exit')
    ap.add_argument('-t', '--times', type=int, default=0, help='Publish this number of times and then exit')
    ap.add_argument('-w', '--wait-matching-subscriptions', type=int, default=None,
                    help='Wait until this many matching subscriptions (default: 1 with --once/--times, else 0)')
    ap.add_argument('--keep-alive', type=float, default=0.1,
                    help='Keep publishing node alive for N seconds after the last msg (default: 0.1)')
    ap.add_argument('--qos-depth', type=int, default=1, help='Queue size setting')
    ap.add_argument('--qos-reliability', choices=('reliable', 'best_effort'), help='Quality of service reliability')
    ap.add_argument('--qos-durability', choices=('volatile', 'transient_local'),
                    help='Quality of service durability (default: transient_local if a subscriber asks for it)')
    graph.add_spin_time(ap)
    args = ap.parse_args(argv)
    if args.rate <= 0:
        graph.fail(f'ros2 topic pub: -r/--rate must be > 0, not {args.rate}', 2)
    times = 1 if args.once else args.times
    wait_subs = args.wait_matching_subscriptions
    if wait_subs is None:
        wait_subs = 1 if times else 0
    topic = _topic(args.topic_name)
    cls = graph.interface_class(args.message_type)
    values = parse_values(args.values)
    with graph.graph_node() as node:
        try:
            set_message_fields(cls(), values, node.get_clock().now().nanoseconds)     # bad fields: before waiting
        except FieldError as e:
            graph.fail(f'Failed to populate field: {e}', 2)
        graph.wait_discovery(node, args.spin_time, lambda: len(node.get_subscriptions_info_by_topic(topic)),
                             ready=lambda n: n >= wait_subs)
        pub = node.create_publisher(cls, topic, pub_qos(node, topic, args))
        if wait_subs:
            print('Waiting for at least ' + str(wait_subs) + ' matching subscription(s)...', flush=True)
            while pub.get_subscription_count() < wait_subs:
                time.sleep(0.02)
        print('publisher: beginning loop', flush=True)
        count = 0
        next_t = time.monotonic()
        while not times or count < times:
            msg = set_message_fields(cls(), values, node.get_clock().now().nanoseconds)
            pub.publish(msg)
            count += 1
            if args.print and count % args.print == 0:
                print(f'publishing #{count}: {msg!r}\n', flush=True)
            if times and count >= times:
                break
            next_t += 1.0 / args.rate
            time.sleep(max(0.0, next_t - time.monotonic()))
        time.sleep(args.keep_alive)          # the last message's delivery (a reliable writer's repair)
        if pub.qos_profile.reliability.name == 'RELIABLE':
            pub.wait_for_all_acked(timeout=__import__('rclpy').duration.Duration(seconds=2.0))


VERBS = {'list': cmd_list, 'echo': cmd_echo, 'hz': cmd_hz, 'info': cmd_info, 'pub': cmd_pub}   # tools/bin/ros2 dispatches them
