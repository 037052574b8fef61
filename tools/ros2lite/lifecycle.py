"""ros2 lifecycle nodes | get | set, with ros2cli's output, through the lifecycle services of a node."""
import argparse

from . import graph


def lifecycle_nodes(node, spin_time, found=None):
    def query():
        return sorted(n.rsplit('/', 1)[0] for n, t in node.get_service_names_and_types()
                      if n.endswith('/get_state') and 'lifecycle_msgs/srv/GetState' in t)
    return graph.wait_discovery(node, spin_time, query, found=found)


def cmd_nodes(argv):
    graph.list_verb(argv, 'ros2 lifecycle nodes', 'Output a list of nodes with lifecycle', 'node', lifecycle_nodes)


def _lifecycle_node(node, name, spin_time):
    fqn = graph.find_node(node, name, spin_time)
    # its get_state service seen: at once; a node without one: once the graph has settled
    if fqn not in lifecycle_nodes(node, 0.0, found=lambda names: fqn in names):
        graph.fail(f'Node not found (no lifecycle node {fqn}: ros2 lifecycle nodes lists them)')
    return fqn


def cmd_get(argv):
    ap = argparse.ArgumentParser(prog='ros2 lifecycle get', description='Get lifecycle state for one or more nodes')
    ap.add_argument('node_name', help='Name of the ROS node')
    graph.add_spin_time(ap)
    args = ap.parse_args(argv)
    from lifecycle_msgs.srv import GetState
    with graph.graph_node() as node:
        fqn = _lifecycle_node(node, args.node_name, args.spin_time)
        r = graph.call_service(node, GetState, f'{fqn}/get_state', GetState.Request(), retries=1)
    if r is None:
        graph.fail(f'{fqn}/get_state does not answer')
    print(f'{r.current_state.label} [{r.current_state.id}]')


def cmd_set(argv):
    ap = argparse.ArgumentParser(prog='ros2 lifecycle set', description='Trigger lifecycle state transition')
    ap.add_argument('node_name', help='Name of the ROS node')
    ap.add_argument('transition', help='The lifecycle transition (configure, activate, deactivate, cleanup, '
                    'shutdown; or its id)')
    graph.add_spin_time(ap)
    args = ap.parse_args(argv)
    from lifecycle_msgs.msg import Transition
    from lifecycle_msgs.srv import ChangeState, GetAvailableTransitions, GetState
    with graph.graph_node() as node:
        fqn = _lifecycle_node(node, args.node_name, args.spin_time)
        r = graph.call_service(node, GetAvailableTransitions, f'{fqn}/get_available_transitions',
                               GetAvailableTransitions.Request(), retries=1)
        if r is None:
            graph.fail(f'{fqn}/get_available_transitions does not answer')
        available = [t.transition for t in r.available_transitions]
        match = [t for t in available if args.transition in (t.label, str(t.id))]
        if not match:
            lines = '\n'.join(f'- {t.label} [{t.id}]' for t in available)
            graph.fail(f'Unknown transition requested, available ones are:\n{lines}', 2)
        req = ChangeState.Request(transition=Transition(id=match[0].id, label=match[0].label))
        goal = next(t.goal_state.id for t in r.available_transitions if t.transition.id == match[0].id)

        def arrived():
            """A transition is not sent twice: while its answer is awaited, the node's state says whether
            it happened (an answer lost on a loaded machine, graph.ask)."""
            state = graph.call_service(node, GetState, f'{fqn}/get_state', GetState.Request(), timeout=1.0, wait=1.0)
            return ChangeState.Response(success=True) if state and state.current_state.id == goal else None
        res = graph.call_service(node, ChangeState, f'{fqn}/change_state', req, timeout=15.0, still_waiting=arrived)
    if res is None:
        graph.fail(f'{fqn}/change_state does not answer')
    if not res.success:
        graph.fail('Transitioning failed')
    print('Transitioning successful')


VERBS = {'nodes': cmd_nodes, 'get': cmd_get, 'set': cmd_set}     # tools/bin/ros2 dispatches them
