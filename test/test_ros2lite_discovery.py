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


def test_the_answer_waits_for_the_graph_to_settle():
    node = ScriptedGraph(['/mpc'])
    calls = []

    def query():
        calls.append(1)
        if len(calls) == 5:
            node.names.append('/sim')
        return graph.other_nodes(node)

    assert graph.wait_discovery(node, 0.0, query, ready=lambda _a: True) == ['/mpc', '/sim']


def test_never_ready_returns_the_latest_answer_after_the_cap(monkeypatch):
    monkeypatch.setattr(graph, 'MAX_EXTRA_S', 0.3)
    node = ScriptedGraph(['/mpc'])
    assert graph.wait_discovery(node, 0.0, lambda: graph.other_nodes(node), ready=lambda _a: False) == ['/mpc']
