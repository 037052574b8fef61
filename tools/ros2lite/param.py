"""ros2 param list | get | set | dump, with ros2cli's output, through the node's parameter services."""
import argparse
import sys

from . import graph

LABELS = {  # rcl_interfaces/msg/ParameterType -> ros2 param get's words
    1: 'Boolean value is:', 2: 'Integer value is:', 3: 'Double value is:', 4: 'String value is:',
    5: 'Byte values are:', 6: 'Boolean values are:', 7: 'Integer values are:', 8: 'Double values are:',
    9: 'String values are:'}



def _node_arg(ap):
    ap.add_argument('node_name', help='Name of the ROS node')
    graph.add_spin_time(ap)


def list_names(node, fqn):
    from rcl_interfaces.srv import ListParameters
    r = graph.call_service(node, ListParameters, f'{fqn}/list_parameters', ListParameters.Request(), retries=1)
    if r is None:
        graph.fail(f'Exception while calling service of node \'{fqn}\': the parameter services do not answer')
    return sorted(r.result.names)


def get_values(node, fqn, names):
    from rcl_interfaces.srv import GetParameters
    r = graph.call_service(node, GetParameters, f'{fqn}/get_parameters', GetParameters.Request(names=names),
                           retries=1)
    if r is None:
        graph.fail(f'Exception while calling service of node \'{fqn}\': the parameter services do not answer')
    return r.values


def value_text(v):
    from rclpy.parameter import parameter_value_to_python
    py = parameter_value_to_python(v)
    return str(list(py)) if isinstance(py, (list, tuple)) or hasattr(py, 'tolist') else str(py)


def cmd_list(argv):
    ap = argparse.ArgumentParser(prog='ros2 param list', description='Output a list of available parameters')
    ap.add_argument('node_name', nargs='?', help='Name of the ROS node (default: every node)')
    ap.add_argument('--filter', help='Only the parameters whose names contain this text')
    graph.add_spin_time(ap)
    args = ap.parse_args(argv)
    with graph.graph_node() as node:
        if args.node_name:
            fqns = [graph.find_node(node, args.node_name, args.spin_time)]
        else:
            fqns = [n for n in graph.wait_discovery(node, args.spin_time, lambda: graph.other_nodes(node))
                    if not graph.hidden(n)]
        for fqn in fqns:
            names = [n for n in list_names(node, fqn) if not args.filter or args.filter in n]
            if not args.node_name:
                print(f'{fqn}:')
            for n in names:
                print(f'  {n}')


def cmd_get(argv):
    ap = argparse.ArgumentParser(prog='ros2 param get', description='Get parameter')
    _node_arg(ap)
    ap.add_argument('parameter_name', help='Name of the parameter')
    ap.add_argument('--hide-type', action='store_true', help='Hide the type information')
    args = ap.parse_args(argv)
    with graph.graph_node() as node:
        fqn = graph.find_node(node, args.node_name, args.spin_time)
        (v,) = get_values(node, fqn, [args.parameter_name])
    if v.type == 0:
        print('Parameter not set.')
        return 1
    print(value_text(v) if args.hide_type else f'{LABELS[v.type]} {value_text(v)}')


def cmd_set(argv):
    ap = argparse.ArgumentParser(prog='ros2 param set', description='Set parameter')
    _node_arg(ap)
    ap.add_argument('parameter_name', help='Name of the parameter')
    ap.add_argument('value', help='Value of the parameter (YAML: 300.0, "[300.0]", true, text)')
    args = ap.parse_args(argv)
    from rcl_interfaces.msg import Parameter as ParameterMsg
    from rcl_interfaces.srv import SetParameters
    from rclpy.parameter import get_parameter_value
    value = get_parameter_value(args.value)
    with graph.graph_node() as node:
        fqn = graph.find_node(node, args.node_name, args.spin_time)
        req = SetParameters.Request(parameters=[ParameterMsg(name=args.parameter_name, value=value)])
        # sent again after 5 s without an answer (graph.ask): setting a value twice leaves it set once
        r = graph.call_service(node, SetParameters, f'{fqn}/set_parameters', req, timeout=5.0, retries=1)
    if r is None:
        graph.fail(f"Exception while calling service of node '{fqn}': the parameter services do not answer")
    (res,) = r.results
    if res.successful:
        print('Set parameter successful' + (f': {res.reason}' if res.reason else ''))
        return 0
    print('Setting parameter failed' + (f': {res.reason}' if res.reason else ''), file=sys.stderr)
    return 1


def cmd_dump(argv):
    ap = argparse.ArgumentParser(prog='ros2 param dump', description='Show all of the parameters of a node in a YAML '
                                 'file format')
    _node_arg(ap)
    args = ap.parse_args(argv)
    import yaml
    from rclpy.parameter import parameter_value_to_python
    with graph.graph_node() as node:
        fqn = graph.find_node(node, args.node_name, args.spin_time)
        names = list_names(node, fqn)
        values = get_values(node, fqn, names)
    params = {}
    for name, v in zip(names, values):
        py = parameter_value_to_python(v)
        py = list(py) if hasattr(py, 'tolist') or isinstance(py, tuple) else py
        d = params
        *groups, leaf = name.split('.')
        for g in groups:                      # dotted names nested, as ros2 param dump writes them
            d = d.setdefault(g, {})
        d[leaf] = py
    print(yaml.safe_dump({fqn: {'ros__parameters': params}}, default_flow_style=False, sort_keys=True), end='')


VERBS = {'list': cmd_list, 'get': cmd_get, 'set': cmd_set, 'dump': cmd_dump}     # tools/bin/ros2 dispatches them
