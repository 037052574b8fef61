"""ros2 node list | info, with ros2cli's options and output."""
import argparse
import sys

from . import graph


def cmd_list(argv):
    ap = argparse.ArgumentParser(prog='ros2 node list', description='Output a list of available nodes')
    ap.add_argument('-a', '--all', action='store_true', help='Display all nodes even hidden ones')
    ap.add_argument('-c', '--count-nodes', action='store_true', help='Only display the number of nodes discovered')
    graph.add_spin_time(ap)
    args = ap.parse_args(argv)
    with graph.graph_node() as node:
        names = graph.wait_discovery(node, args.spin_time, lambda: graph.other_nodes(node))
    names = [n for n in names if args.all or not graph.hidden(n)]
    graph.print_names(names, args.count_nodes)


def cmd_info(argv):
    ap = argparse.ArgumentParser(prog='ros2 node info', description='Output information about a node')
    ap.add_argument('node_name', help='Node name to request information')
    ap.add_argument('--include-hidden', action='store_true', help='Display hidden topics, services, and actions as well')
    graph.add_spin_time(ap)
    args = ap.parse_args(argv)
    with graph.graph_node() as node:
        fqn = graph.find_node(node, args.node_name, args.spin_time)
        name, ns = graph.split_node_name(fqn)

        def query():
            return (node.get_subscriber_names_and_types_by_node(name, ns),
                    node.get_publisher_names_and_types_by_node(name, ns),
                    node.get_service_names_and_types_by_node(name, ns),
                    node.get_client_names_and_types_by_node(name, ns))
        # the node is seen; its endpoints come in batches after it: wait for its /rosout writer and its
        # services (every rclpy and rclcpp node has some) and until they stop changing
        subs, pubs, servers, clients = graph.wait_discovery(
            node, 0.0, query, ready=lambda q: any(t == '/rosout' for t, _ in q[1]) and bool(q[2]))
    keep = (lambda n: True) if args.include_hidden else (lambda n: not graph.hidden(n))

    def section(title, items, actions=False):
        print(f'  {title}:')
        for topic, types in sorted(items):
            if keep(topic) and ('/_action/' in topic) == actions:
                print(f'    {topic}: {", ".join(types)}')
    print(fqn)
    section('Subscribers', subs)
    section('Publishers', pubs)
    section('Service Servers', servers)
    section('Service Clients', clients)
    print('  Action Servers:')
    print('  Action Clients:')


VERBS = {'list': cmd_list, 'info': cmd_info}


def main(argv):
    if not argv or argv[0] not in VERBS:
        print(f'usage: ros2 node {{{",".join(VERBS)}}} ...', file=sys.stderr)
        sys.exit(0 if argv[:1] in (['-h'], ['--help']) else 2)
    return VERBS[argv[0]](argv[1:])
