"""A short-lived hidden node for one command, and the graph queries around it."""
import argparse
import contextlib
import importlib
import os
import sys
import time

DEFAULT_SPIN_TIME = 0.5      # at least this long, as ros2cli without its daemon
SETTLE_S = 0.25              # ... and until the graph has not changed for this long
LITE_NODE_PREFIX = '_ros2cli_lite_'   # this tool's own hidden node, one per command
MAX_EXTRA_S = 5.5            # ... but at most this much longer: a loaded 2-core machine took 3 s to see 4 nodes
_dds_log_swapped = False     # dds_log_to_stderr ran in this process


def add_spin_time(ap):
    """The --spin-time option every graph query takes (ros2cli's)."""
    ap.add_argument('--spin-time', type=float, default=DEFAULT_SPIN_TIME,
                    help=f'seconds to wait for discovery at least (default {DEFAULT_SPIN_TIME})')


def list_verb(argv, prog, description, noun, query, show_types=False):
    """A list verb (node list, lifecycle nodes, topic list, service list) with ros2cli's options for its noun
    ('node', 'topic', 'service'): query(node, spin_time) -> names, or (name, types) pairs, once discovery
    settled; hidden ones left out unless asked (-a / --include-hidden-NOUNs); one a line ('name [type, ...]'
    with -t), or their count (-c)."""
    ap = argparse.ArgumentParser(prog=prog, description=description)
    if noun == 'node':
        ap.add_argument('-a', '--all', dest='hidden', action='store_true', help='Display all nodes even hidden ones')
    if show_types:
        ap.add_argument('-t', '--show-types', action='store_true', help=f'Additionally show the {noun} type')
    ap.add_argument('-c', f'--count-{noun}s', dest='count', action='store_true',
                    help=f'Only display the number of {noun}s discovered')
    if noun != 'node':
        ap.add_argument(f'--include-hidden-{noun}s', dest='hidden', action='store_true',
                        help=f'Consider hidden {noun}s as well')
    add_spin_time(ap)
    args = ap.parse_args(argv)
    with graph_node() as node:
        found = query(node, args.spin_time)
    found = [item if isinstance(item, tuple) else (item, ()) for item in found]
    found = [(name, types) for name, types in found if args.hidden or not hidden(name)]
    if args.count:
        print(len(found))
        return
    for name, types in found:
        print(f'{name} [{", ".join(types)}]' if show_types and args.show_types else name)


def fail(msg, code=1):
    print(msg, file=sys.stderr)
    sys.exit(code)


def dds_log_to_stderr():
    """Point the C-level stdout at stderr and keep Python's stdout on the real one: Fast DDS prints its
    errors on stdout (its XML <log> adds a consumer but keeps that one), and one transient shared-memory
    error (a port lock that timed out while many participants started at once, eProsima/Fast-DDS#6117)
    made `ros2 topic echo --once` print text no YAML reader takes.  Only for verbs that start no process,
    which would inherit the swapped descriptor.  Once per process: a second swap would send Python's
    stdout to stderr too."""
    global _dds_log_swapped
    if _dds_log_swapped:
        return
    sys.stdout.flush()
    out = os.dup(1)
    os.dup2(2, 1)
    sys.stdout = open(out, 'w', buffering=1, encoding=sys.stdout.encoding, errors=sys.stdout.errors)
    _dds_log_swapped = True


@contextlib.contextmanager
def graph_node():
    """A hidden node ('_' name: ros2 node list leaves it out, as ros2cli's own) in a fresh context.

    rclpy's own SIGINT handler is off: Ctrl-C is a KeyboardInterrupt, which tools/bin/ros2 turns into
    a quiet exit 0 (with the handler on, a wait ended in "RCLError: context is invalid")."""
    import rclpy
    from rclpy.signals import SignalHandlerOptions
    dds_log_to_stderr()
    rclpy.init(args=[], signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node(f'{LITE_NODE_PREFIX}{os.getpid()}', start_parameter_services=False)
    try:
        yield node
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


def other_nodes(node):
    own = node.get_fully_qualified_name()
    return sorted(n for n in ((ns.rstrip('/') + '/' + name) for name, ns in node.get_node_names_and_namespaces())
                  if n != own)


def local_participants():
    """How many DDS participants of this ROS_DOMAIN_ID run on this computer: each binds its own unicast
    discovery port (RTPS: 7400 + 250 * domain + 10 + 2 * participant id) for as long as it lives."""
    import socket
    domain = int(os.environ.get('ROS_DOMAIN_ID') or 0)
    count = 0
    for pid in range(120):
        port = 7400 + 250 * domain + 10 + 2 * pid
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            try:
                s.bind(('0.0.0.0', port))
            except OSError:
                count += 1
    return count


def graph_complete(node, expected):
    """Every local participant seen, and every node of theirs: each node has one /rosout publisher, the
    first 12 bytes of an endpoint's gid are its participant's, and a node's name arrives a moment after
    its endpoints (ros_discovery_info): the graph is whole when the names caught up with the publishers."""
    # This command's own writer is left out by its name (it was once taken as the list's first, which
    # is whichever node the middleware listed first: a live node then counted as this one, and the
    # wait ran to its cap, 5.5 s, in one call of three).  Other ros2 commands' nodes are left out too:
    # one that has just exited can linger in the graph after its discovery port is free, and counted
    # as a participant it stood in for a node not yet seen (the sim missing from `node list` once in
    # 10-40 calls in a row).  A live one makes this wait its longest.
    rosout = [p for p in node.get_publishers_info_by_topic('/rosout')
              if not p.node_name.startswith(LITE_NODE_PREFIX)]
    participants = {bytes(p.endpoint_gid[:12]) for p in rosout}
    # each /rosout writer names its node once ros_discovery_info has come (until then its name is
    # unknown): the graph is whole when every such node is among the names; a count alone passed when
    # one node's name and another node's writer had arrived, and listed one node short (1 in 20-40)
    names = set(other_nodes(node))
    named = all((p.node_namespace.rstrip('/') + '/' + p.node_name) in names for p in rosout)
    return len(participants) >= expected - 1 and named


def wait_discovery(node, spin_time, query, ready=None, found=None):
    """query()'s answer once discovery has settled: after at least spin_time s, when neither the answer
    nor the set of nodes changed for SETTLE_S, and ready(answer) holds (default: graph_complete, every
    participant of this computer and each of their nodes seen); at most spin_time + MAX_EXTRA_S.
    found(answer): an answer discovery can only confirm (a node or a service seen, its type), returned
    as soon as it holds, without the floor or the quiet time.
    Discovery runs in the middleware's threads (no spinning needed); a new participant learns of the
    others over 0.1-0.8 s (with fastdds.xml's 0.5 s announcements; Fast DDS's 3 s: up to 3 s, in bursts),
    so a fixed spin or a quiet time alone answered half a graph."""
    if ready is None:
        expected = local_participants()
        ready = lambda _answer: graph_complete(node, expected)
    start = time.monotonic()
    last = (other_nodes(node), query())
    last_change = start
    while True:
        if found is not None and found(last[1]):
            return last[1]
        now = time.monotonic()
        if now - start >= spin_time + MAX_EXTRA_S:
            return last[1]
        # ready() reads the graph as it is now, which may be ahead of `last`: a node whose writer and
        # name arrived together in the last 20 ms made it true while `last` lacked that node (the
        # encoder missing from `node list` once in CI).  So the answer returned is one queried after
        # ready() held, and only if it is still `last`.
        complete = now - start >= spin_time and now - last_change >= SETTLE_S and ready(last[1])
        if not complete:
            time.sleep(0.02)
        cur = (other_nodes(node), query())
        if cur != last:
            last, last_change = cur, time.monotonic()
        elif complete:
            return cur[1]


def absolute(name):
    return name if name.startswith('/') else '/' + name


def split_node_name(fqn):
    """'/ns/name' -> ('name', '/ns'); 'name' -> ('name', '/')."""
    fqn = absolute(fqn)
    ns, _, name = fqn.rpartition('/')
    return name, ns or '/'


def find_node(node, name, spin_time):
    """The node's fully qualified name once discovery sees it, or exit 1 with ros2cli's 'Node not found'."""
    fqn = absolute(name)
    seen = wait_discovery(node, spin_time, lambda: fqn in other_nodes(node), ready=lambda s: s, found=lambda s: s)
    if not seen:
        fail('Node not found')
    return fqn


def call_service(node, srv_type, name, request, timeout=5.0, wait=5.0, retries=0, still_waiting=None):
    """request on service `name`; the response, or None when the service is not there or does not answer
    within timeout s (sent again after each timeout s, `retries` times: only for queries, such as list,
    get, describe, which are harmless twice).  still_waiting: as ask's."""
    client = node.create_client(srv_type, name)
    try:
        if not service_ready(client, wait):
            return None
        return ask(node, client, request, timeout * (retries + 1), timeout if retries else 0, still_waiting)
    finally:
        node.destroy_client(client)


def ask(node, client, request, timeout, retry_after=0, still_waiting=None):
    """The response to request within timeout s, or None; sent again after each retry_after s without
    one (0: never).  On a loaded machine a server can answer before its response writer has matched this
    command's new reader (rmw_fastrtps waits 100 ms for that, then drops the answer): the request
    arrived and its answer did not.  still_waiting(), when given, is asked each second of the wait and
    may end it with an answer of its own (not None)."""
    import rclpy
    deadline = time.monotonic() + timeout
    while True:
        future = client.call_async(request)
        retry_at = time.monotonic() + retry_after if retry_after > 0 else deadline
        while not future.done() and time.monotonic() < min(deadline, retry_at):
            left = min(deadline, retry_at) - time.monotonic()
            rclpy.spin_until_future_complete(node, future, timeout_sec=min(left, 1.0) if still_waiting else left)
            if not future.done() and still_waiting is not None:
                verdict = still_waiting()
                if verdict is not None:
                    client.remove_pending_request(future)
                    return verdict
        if future.done():
            return future.result()
        client.remove_pending_request(future)
        if time.monotonic() >= deadline:
            return None
        print(f'{client.srv_name}: no response after {retry_after:g} s, sending the request again',
              file=sys.stderr, flush=True)


def service_ready(client, timeout):
    """Whether the client's service is there within timeout s, asked every 10 ms (rclpy's wait_for_service
    sleeps 0.25 s between looks: up to 0.25 s late on every call)."""
    deadline = time.monotonic() + timeout
    while not client.service_is_ready():
        if time.monotonic() >= deadline:
            return False
        time.sleep(0.01)
    return True


def hidden(name):
    return any(part.startswith('_') for part in name.split('/') if part)


def interface_class(type_name, kind='msg', code=1):
    """'pkg/msg/Name' (or 'pkg/Name'; kind 'srv': 'pkg/srv/Name') -> the rclpy class; exit `code` when it is not
    installed."""
    parts = type_name.split('/')
    if len(parts) == 2:
        parts = [parts[0], kind, parts[1]]
    try:
        return getattr(importlib.import_module(f'{parts[0]}.{parts[1]}'), parts[2])
    except (ImportError, AttributeError, IndexError, ValueError, TypeError):     # TypeError: '/x/y', a relative import
        fail(f"The passed {'service' if kind == 'srv' else 'message'} type '{type_name}' is invalid (not installed, "
             'or the workspace is not sourced: eval "$(./dkmpc env)")', code)


def topic_type(node, topic, spin_time, wait=True):
    """The topic's types once discovery settled with its publishers seen.  A topic nobody publishes
    (after discovery settled) gets ros2cli's warning, once, and the wait goes on (Ctrl-C ends it); its
    types from a subscriber are returned when wait is False."""
    def query():
        return tuple(sorted(p.topic_type for p in node.get_publishers_info_by_topic(topic)))
    pubs = wait_discovery(node, spin_time, query, ready=lambda types: bool(types))
    if pubs or not wait:
        return list(dict.fromkeys(pubs)) or dict(node.get_topic_names_and_types()).get(topic)
    print(f'WARNING: topic [{topic}] does not appear to be published yet', file=sys.stderr, flush=True)
    while not pubs:
        time.sleep(0.05)
        pubs = query()
    time.sleep(SETTLE_S)                # the other publishers of a graph that just started
    return list(dict.fromkeys(query()))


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
    """Spin until done() (checked after every callback) or Ctrl-C (KeyboardInterrupt: tools/bin/ros2
    ends the command with exit 0, quietly, as ros2cli)."""
    from rclpy.executors import SingleThreadedExecutor
    executor = SingleThreadedExecutor(context=node.context)
    executor.add_node(node)
    try:
        while not done():
            executor.spin_once(timeout_sec=0.05)
    finally:
        executor.remove_node(node)
