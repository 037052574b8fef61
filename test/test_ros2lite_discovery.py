"""The workspace's ros2 waits for discovery to settle (tools/ros2lite/graph.wait_discovery), against a
scripted graph: the answer it returns is one the graph gave after it was complete, never a stale one."""
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / 'tools'))
from ros2lite import graph  # noqa: E402


class ScriptedGraph:
    """A node whose view of the graph is a list of names the test changes."""

    def __init__(self, names):
        self.names = list(names)

    def get_fully_qualified_name(self):
        return '/_ros2cli_lite_1'

    def get_node_names_and_namespaces(self):
        return [(n.lstrip('/'), '/') for n in self.names] + [('_ros2cli_lite_1', '/')]


def test_a_node_that_arrives_while_readiness_is_checked_is_in_the_answer():
    # the encoder's writer and name arrive together just as ready() looks: ready() sees it, and an
    # answer queried before that must not be returned
    node = ScriptedGraph(['/mpc', '/sim'])

    def ready(_answer):
        if '/encoder' not in node.names:
            node.names.append('/encoder')
        return True

    answer = graph.wait_discovery(node, 0.0, lambda: graph.other_nodes(node), ready=ready)
    assert answer == ['/encoder', '/mpc', '/sim']


def arriving(node, name, at_call):
    """node list's query, on a graph where `name` arrives at the at_call-th look."""
    calls = []

    def query():
        calls.append(1)
        if len(calls) == at_call:
            node.names.append(name)
        return graph.other_nodes(node)
    return query


def test_the_answer_waits_for_the_graph_to_settle():
    node = ScriptedGraph(['/mpc'])
    assert graph.wait_discovery(node, 0.0, arriving(node, '/sim', 5), ready=lambda _a: True) == ['/mpc', '/sim']


def test_never_ready_returns_the_latest_answer_after_the_cap(monkeypatch):
    monkeypatch.setattr(graph, 'MAX_EXTRA_S', 0.3)
    node = ScriptedGraph(['/mpc'])
    assert graph.wait_discovery(node, 0.0, lambda: graph.other_nodes(node), ready=lambda _a: False) == ['/mpc']


class Writer:
    def __init__(self, name, participant):
        self.node_name, self.node_namespace = name, '/'
        self.endpoint_gid = bytes([participant] * 12) + bytes(4)


class RosoutGraph(ScriptedGraph):
    """/rosout writers in the middleware's order: this command's own need not come first."""

    def __init__(self, writers):
        super().__init__([w.node_name for w in writers if not w.node_name.startswith(graph.LITE_NODE_PREFIX)])
        self.writers = writers

    def get_publishers_info_by_topic(self, topic):
        assert topic == '/rosout'
        return self.writers


def test_the_graph_is_complete_whatever_order_the_writers_come_in():
    own = Writer('_ros2cli_lite_1', 1)
    for writers in ([own, Writer('valves', 2)], [Writer('valves', 2), own]):
        assert graph.graph_complete(RosoutGraph(writers), expected=2)


def test_the_graph_is_not_complete_while_a_participant_is_unseen():
    node = RosoutGraph([Writer('valves', 2), Writer('_ros2cli_lite_1', 1)])
    assert not graph.graph_complete(node, expected=3)        # a third participant's port is bound
    node.names.remove('valves')                              # its writer seen, its name not yet
    assert not graph.graph_complete(node, expected=2)


def test_an_answer_found_is_returned_at_once_without_waiting_for_the_rest_of_the_graph():
    # find_node: the node seen is the answer; the graph that keeps arriving does not hold it back
    node = ScriptedGraph(['/mpc'])
    assert graph.wait_discovery(node, 0.0, arriving(node, '/sim', 3), ready=lambda _a: True,
                                found=lambda a: '/mpc' in a) == ['/mpc']
    # not found yet: the wait goes on as without it (the answer settles, then is checked again)
    node = ScriptedGraph([])
    assert graph.wait_discovery(node, 0.0, arriving(node, '/sim', 3), ready=lambda _a: True,
                                found=lambda a: '/mpc' in a) == ['/sim']


class Client:
    def __init__(self, ready_after):
        self.looks, self.ready_after = 0, ready_after

    def service_is_ready(self):
        self.looks += 1
        return self.looks > self.ready_after


def test_a_service_is_asked_for_until_it_is_there_or_the_time_is_up():
    c = Client(ready_after=3)
    assert graph.service_ready(c, 5.0) and c.looks == 4
    assert not graph.service_ready(Client(ready_after=10 ** 9), 0.05)
