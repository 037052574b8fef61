"""The pieces every verb of the workspace's ros2 shares (tools/ros2lite/graph.py), without a graph: the
list verbs' options and output, the interface classes, and the dispatch of `ros2 GROUP VERB` to the
group module's VERBS (tools/bin/ros2)."""
import contextlib
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / 'tools'))
from ros2lite import graph, lifecycle, node, service, topic  # noqa: E402


@pytest.fixture
def no_graph(monkeypatch):
    """graph_node() without rclpy: the queries get this object, and record the spin time asked for."""
    class Seen(dict):
        def get_fully_qualified_name(self):
            return '/_ros2cli_lite_1'
    seen = Seen()

    @contextlib.contextmanager
    def fake():
        yield seen
    monkeypatch.setattr(graph, 'graph_node', fake)
    return seen


def run_list(argv, noun, found, show_types=False):
    def query(n, spin_time):
        n['spin_time'] = spin_time
        return found
    graph.list_verb(argv, f'ros2 {noun} list', 'a list', noun, query, show_types)


def test_a_list_leaves_hidden_names_out_unless_asked_and_counts_or_shows_types(no_graph, capsys):
    found = [('/chordata/tip', ['geometry_msgs/msg/PointStamped']), ('/_hidden/x', ['std_msgs/msg/String'])]
    run_list([], 'topic', found, show_types=True)
    assert capsys.readouterr().out == '/chordata/tip\n'
    assert no_graph['spin_time'] == graph.DEFAULT_SPIN_TIME
    run_list(['-t', '--include-hidden-topics', '--spin-time', '2'], 'topic', found, show_types=True)
    assert capsys.readouterr().out == '/chordata/tip [geometry_msgs/msg/PointStamped]\n/_hidden/x [std_msgs/msg/String]\n'
    assert no_graph['spin_time'] == 2.0
    run_list(['--count-services', '--include-hidden-services'], 'service', found, show_types=True)
    assert capsys.readouterr().out == '2\n'


def test_a_node_list_takes_all_and_count_nodes(no_graph, capsys):
    run_list(['-a'], 'node', ['/mpc', '/_ros2cli_lite_7'])
    assert capsys.readouterr().out == '/mpc\n/_ros2cli_lite_7\n'
    run_list(['-c'], 'node', ['/mpc', '/_ros2cli_lite_7'])
    assert capsys.readouterr().out == '1\n'
    with pytest.raises(SystemExit):                       # ros2cli's node list has no -t, nor --include-hidden-nodes
        run_list(['-t'], 'node', ['/mpc'])
    with pytest.raises(SystemExit):
        run_list(['--include-hidden-nodes'], 'node', ['/mpc'])


def test_the_list_verbs_have_ros2clis_options(no_graph, capsys, monkeypatch):
    monkeypatch.setattr(graph, 'wait_discovery', lambda n, s, query, ready=None, found=None: [])
    for verbs, argv in [(topic.VERBS, ['list', '-t', '-c', '--include-hidden-topics']),
                        (service.VERBS, ['list', '-t', '-c', '--include-hidden-services']),
                        (node.VERBS, ['list', '-a', '-c']), (lifecycle.VERBS, ['nodes', '-a', '-c'])]:
        verbs[argv[0]](argv[1:] + ['--spin-time', '0'])
        assert capsys.readouterr().out == '0\n'


def test_interface_classes_and_a_type_that_is_not_installed():
    from rcl_interfaces.msg import Parameter
    from rcl_interfaces.srv import GetParameters
    assert graph.interface_class('rcl_interfaces/msg/Parameter') is Parameter
    assert graph.interface_class('rcl_interfaces/Parameter') is Parameter
    assert graph.interface_class('rcl_interfaces/GetParameters', 'srv') is GetParameters
    with pytest.raises(SystemExit) as e:
        graph.interface_class('no_such_pkg/msg/X')
    assert e.value.code == 1
    with pytest.raises(SystemExit) as e:
        graph.interface_class('/srv/', 'srv', code=2)
    assert e.value.code == 2


def ros2(*args):
    return subprocess.run([sys.executable, str(ROOT / 'tools' / 'bin' / 'ros2'), *args], capture_output=True,
                          text=True, timeout=30)


def test_a_group_lists_the_verbs_of_its_module_and_refuses_others():
    r = ros2('lifecycle', '-h')
    assert r.returncode == 0 and r.stdout.strip() == 'usage: ros2 lifecycle {nodes,get,set} ...'
    r = ros2('interface')
    assert r.returncode == 2 and r.stderr.strip() == 'usage: ros2 interface {show} ...'
    r = ros2('node', 'kill', '/mpc')
    assert r.returncode == 1 and '"ros2 node kill /mpc" is not in this workspace\'s ros2 command' in r.stderr
