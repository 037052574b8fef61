"""ros2 node list | info, with ros2cli's options and output."""
import argparse

from . import graph


def cmd_list(argv):
    graph.list_verb(argv, 'ros2 node list', 'Output a list of available nodes', 'node',
                    lambda node, spin_time: graph.wait_discovery(node, spin_time, lambda: graph.other_nodes(node)))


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


VERBS = {'list': cmd_list, 'info': cmd_info}      # tools/bin/ros2 dispatches `ros2 node VERB ...`
