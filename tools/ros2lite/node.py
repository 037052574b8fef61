"""ros2 node list, with ros2cli's options and output."""
import argparse
import sys

from . import graph


def cmd_list(argv):
    ap = argparse.ArgumentParser(prog='ros2 node list', description='Output a list of available nodes')
    ap.add_argument('-a', '--all', action='store_true', help='Display all nodes even hidden ones')
    ap.add_argument('-c', '--count-nodes', action='store_true', help='Only display the number of nodes discovered')
    ap.add_argument('--spin-time', type=float, default=graph.DEFAULT_SPIN_TIME,
                    help=f'seconds to wait for discovery (default {graph.DEFAULT_SPIN_TIME})')
    args = ap.parse_args(argv)
    with graph.graph_node() as node:
        own = node.get_fully_qualified_name()

        def query():
            return sorted({(ns.rstrip('/') + '/' + name) for name, ns in node.get_node_names_and_namespaces()})
        names = [n for n in graph.wait_discovery(node, args.spin_time, query) if n != own]
    names = [n for n in names if args.all or not graph.hidden(n)]
    if args.count_nodes:
        print(len(names))
        return
    for n in names:
        print(n)


def main(argv):
    if argv[:1] != ['list']:
        print('usage: ros2 node list [-a] [-c]', file=sys.stderr)
        sys.exit(0 if argv[:1] in (['-h'], ['--help']) else 2)
    cmd_list(argv[1:])
