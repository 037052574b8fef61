"""ros2 service list | type | call, with ros2cli's options and output."""
import argparse
import time

from . import graph
from .msg_yaml import FieldError, set_message_fields
from .topic import parse_values


def services(node, spin_time):
    own = node.get_fully_qualified_name() + '/'
    return [(n, t) for n, t in graph.wait_discovery(node, spin_time, lambda: sorted(node.get_service_names_and_types()))
            if not n.startswith(own)]


def cmd_list(argv):
    graph.list_verb(argv, 'ros2 service list', 'Output a list of available services', 'service', services,
                    show_types=True)


def cmd_type(argv):
    ap = argparse.ArgumentParser(prog='ros2 service type', description='Output a service\'s type')
    ap.add_argument('service_name', help="Name of the ROS service to get type (e.g. '/add_two_ints')")
    graph.add_spin_time(ap)
    args = ap.parse_args(argv)
    name = graph.absolute(args.service_name)
    with graph.graph_node() as node:
        types = graph.wait_discovery(node, args.spin_time,
                                     lambda: dict(node.get_service_names_and_types()).get(name),
                                     ready=lambda t: bool(t), found=lambda t: bool(t))
    if not types:
        graph.fail(f"Unknown service '{name}'")
    for t in types:
        print(t)


RETRY_AFTER_S = 2.0       # an unanswered request is sent again after this long (graph.ask says why)


def cmd_call(argv):
    ap = argparse.ArgumentParser(prog='ros2 service call', description='Call a service')
    ap.add_argument('service_name', help="Name of the ROS service to call to (e.g. '/add_two_ints')")
    ap.add_argument('service_type', nargs='?', help="Type of the ROS service (e.g. 'std_srvs/srv/Empty'; "
                    'default: the type the graph shows)')
    ap.add_argument('values', nargs='?', default='{}', help="Values to fill the service request with in YAML "
                    "format (e.g. '{a: 1, b: 2}')")
    ap.add_argument('-r', '--rate', type=float, help='Repeat the call at a specific rate in Hz')
    ap.add_argument('--timeout', type=float, default=10.0, help='seconds to wait for the response (default 10)')
    ap.add_argument('--retry-after', type=float, default=RETRY_AFTER_S,
                    help='seconds without an answer before the request is sent again, within --timeout '
                         f'(default {RETRY_AFTER_S}; 0: never, as ros2cli)')
    graph.add_spin_time(ap)
    args = ap.parse_args(argv)
    name = graph.absolute(args.service_name)
    if args.service_type and '/' not in args.service_type and args.values == '{}':
        args.values, args.service_type = args.service_type, None          # call NAME 'YAML'
    values = parse_values(args.values, 'request')
    with graph.graph_node() as node:
        type_name = args.service_type
        if type_name is None:
            types = graph.wait_discovery(node, args.spin_time,
                                         lambda: dict(node.get_service_names_and_types()).get(name),
                                         ready=lambda t: bool(t), found=lambda t: bool(t))
            if not types:
                graph.fail(f"Unknown service '{name}' (give its type to wait for it)")
            type_name = types[0]
        cls = graph.interface_class(type_name, 'srv', code=2)
        try:
            request = set_message_fields(cls.Request(), values, node.get_clock().now().nanoseconds)
        except FieldError as e:
            graph.fail(f'Failed to populate field: {e}', 2)
        client = node.create_client(cls, name)
        if not graph.service_ready(client, 1.0):
            print('waiting for service to become available...', flush=True)
            while not graph.service_ready(client, 1.0):
                pass
        while True:
            print(f'requester: making request: {request!r}\n', flush=True)
            response = graph.ask(node, client, request, args.timeout, args.retry_after)
            if response is None:
                graph.fail(f'no response from {name} within {args.timeout} s')
            print('response:')
            print(f'{response!r}\n', flush=True)
            if not args.rate:
                return
            time.sleep(1.0 / args.rate)


VERBS = {'list': cmd_list, 'type': cmd_type, 'call': cmd_call}     # tools/bin/ros2 dispatches them
