"""Each verb of the workspace's ros2 against one live graph, many times in a row: the right answer every time.

The verbs of the issue's goal (node list, topic list, topic echo --once latched and streaming, param get,
service call) run DKMPC_VERB_REPEATS (20) times each; every other verb DKMPC_VERB_REPEATS_OTHER (5) times,
which kept the test near 8 minutes on a 2-core machine (20 of each took 17; since fastdds.xml's 0.5 s
announcements about 3).  The time of each call is printed (-s); the goal is 3 s each on this machine."""
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

import dkmpc_testing
from dkmpc_common import topics

# one worker runs the whole module (./dkmpc test: --dist loadgroup), so its module fixture starts the graph
# once (split in two halves on two workers, the calls slowed each other: 256 s of verb calls against 208)
pytestmark = [pytest.mark.graph, pytest.mark.xdist_group('ros2_verbs')]
ROOT = Path(__file__).resolve().parents[1]
ROS2 = ROOT / 'tools' / 'bin' / 'ros2'
REPEATS = int(os.environ.get('DKMPC_VERB_REPEATS', '20'))
OTHER = int(os.environ.get('DKMPC_VERB_REPEATS_OTHER', '5'))
TIMES = {}


def ros2(*args, timeout=60):
    t0 = time.monotonic()
    # a call that hangs says where: its threads' stacks on stderr, 15 s before this timeout (tools/bin/ros2)
    env = {**os.environ, 'DKMPC_ROS2_TRACEBACK_AFTER_S': str(timeout - 15)}
    r = subprocess.run([sys.executable, str(ROS2), *args], capture_output=True, text=True, timeout=timeout, env=env)
    return r, time.monotonic() - t0


@pytest.fixture(scope='module')
def graph(tmp_path_factory, small_models):
    d = tmp_path_factory.mktemp('verbs')
    model = str(small_models['deep'])
    procs = [dkmpc_testing.Process.start_executable(pkg, exe, args, log_dir=d) for pkg, exe, args in [
        ('chordata_sim', 'sim', []),
        ('dkmpc_model', 'encoder', ['--ros-args', '-p', f'model:={model}']),
        ('dkmpc_controller', 'mpc', ['--ros-args', '-p', f'model:={model}']),
        ('dkmpc_controller', 'reference', ['--ros-args', '-p', 'trajectory:=O']),
        ('chordata_driver', 'valves', ['--ros-args', '-p', 'backend:=null'])]]
    want = ['/chordata_sim', '/encoder', '/mpc', '/reference', '/valves']
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        if all(n in ros2('node', 'list', '--spin-time', '2')[0].stdout.split() for n in want):
            break
    yield {'procs': procs, 'nodes': want}
    for p in reversed(procs):
        p.stop()
    if TIMES:
        print('\nros2 verb timings (s): ' + json.dumps({k: {'n': len(v), 'median': round(statistics.median(v), 2),
                                                           'max': round(max(v), 2)} for k, v in TIMES.items()}))


def every_time(name, check, *args, repeats=OTHER):
    for i in range(repeats):
        r, dt = ros2(*args)
        TIMES.setdefault(name, []).append(dt)
        assert check(r), f'{name}: try {i + 1} of {repeats} (rc {r.returncode}, {dt:.2f} s):\n{r.stdout}\n{r.stderr}'


def ok(r, *texts):
    return r.returncode == 0 and all(t in r.stdout for t in texts)


def test_node_list(graph):
    every_time('node list', lambda r: ok(r) and set(graph['nodes']) <= set(r.stdout.split()), 'node', 'list',
               repeats=REPEATS)


def test_topic_list(graph):
    want = {topics.resolved(topics.TIP), topics.resolved(topics.PRESSURE_CMD), topics.resolved(topics.PRESSURE_STATE), topics.resolved(topics.REFERENCE),
            topics.resolved(topics.STATUS), topics.resolved(topics.MODEL_INFO), '/diagnostics'}
    every_time('topic list', lambda r: ok(r) and want <= set(r.stdout.split()), 'topic', 'list', repeats=REPEATS)


def test_topic_echo_once_latched(graph):
    def check(r):
        return ok(r) and 'WARNING' not in r.stderr and \
            yaml.safe_load(r.stdout.split('---')[0])['header']['frame_id'] == 'chordata_base'
    every_time('topic echo --once (latched)', check, 'topic', 'echo', topics.resolved(topics.REFERENCE), '--once', '--no-arr',
               repeats=REPEATS)


def test_topic_echo_once_streaming(graph):
    def check(r):
        return ok(r) and 'WARNING' not in r.stderr and 0.3 < yaml.safe_load(r.stdout.split('---')[0])['point']['z'] < 0.5
    every_time('topic echo --once (20 Hz)', check, 'topic', 'echo', topics.resolved(topics.TIP), '--once', repeats=REPEATS)


def test_topic_info(graph):
    every_time('topic info', lambda r: ok(r, 'Type: geometry_msgs/msg/PointStamped', 'Publisher count: 1'),
               'topic', 'info', topics.resolved(topics.TIP))


def test_topic_pub_once(graph, ros_node):
    from std_msgs.msg import String
    got = []
    ros_node.create_subscription(String, '/verbs/pub', lambda m: got.append(m.data), 10)
    for i in range(OTHER):
        t0 = time.monotonic()
        p = subprocess.Popen([sys.executable, str(ROS2), 'topic', 'pub', '--once', '/verbs/pub', 'std_msgs/msg/String',
                              f'{{data: "hello {i}"}}'], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        dkmpc_testing.spin_until(ros_node, lambda p=p, i=i: p.poll() is not None and f'hello {i}' in got, 30)
        out, err = p.communicate(timeout=10)
        TIMES.setdefault('topic pub --once', []).append(time.monotonic() - t0)
        assert p.returncode == 0 and f'hello {i}' in got, f'try {i + 1}: {out}\n{err}'
        assert "publishing #1: std_msgs.msg.String(data='hello " in out


def test_param_list_get_dump(graph):
    every_time('param list', lambda r: ok(r) and '  trajectory' in r.stdout.splitlines(), 'param', 'list', '/reference')
    every_time('param get', lambda r: ok(r) and r.stdout.strip() == 'String value is: O',
               'param', 'get', '/reference', 'trajectory', repeats=REPEATS)
    every_time('param dump', lambda r: ok(r) and yaml.safe_load(r.stdout)['/reference']['ros__parameters']
               ['trajectory'] == 'O', 'param', 'dump', '/reference')


def test_param_set_succeeds_on_a_writable_parameter_and_refuses_a_read_only_one(graph, ros_node):
    ros_node.declare_parameter('gain', 1.0)                 # writable: this test's node, spun while ros2 runs
    fqn = ros_node.get_fully_qualified_name()
    for i in range(OTHER):
        t0 = time.monotonic()
        p = subprocess.Popen([sys.executable, str(ROS2), 'param', 'set', fqn, 'gain', str(2.0 + i)],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        dkmpc_testing.spin_until(ros_node, lambda p=p: p.poll() is not None, 30)
        out, err = p.communicate(timeout=10)
        TIMES.setdefault('param set', []).append(time.monotonic() - t0)
        assert p.returncode == 0 and out.strip() == 'Set parameter successful', f'try {i + 1}: {out}{err}'
        assert ros_node.get_parameter('gain').value == 2.0 + i
    every_time('param set (refused)', lambda r: r.returncode == 1 and r.stderr.startswith('Setting parameter failed')
               and 'horizon' in r.stderr, 'param', 'set', '/mpc', 'horizon', '5')
    r, _ = ros2('param', 'get', '/nobody', 'x')
    assert r.returncode == 1 and r.stderr.strip() == 'Node not found'


def test_service_list_type_call(graph):
    every_time('service list', lambda r: ok(r) and {topics.resolved(topics.ENCODE), topics.resolved(topics.DECODE)} <= set(r.stdout.split()),
               'service', 'list')
    every_time('service type', lambda r: ok(r) and r.stdout.strip() == 'dkmpc_msgs/srv/Encode',
               'service', 'type', topics.resolved(topics.ENCODE))
    state = [0.0, 0.0, 0.449] * 3 + [0.0] * 18                             # the small model's 27-value state
    every_time('service call', lambda r: ok(r, 'requester: making request: dkmpc_msgs.srv.Encode_Request(',
                                            'response:\ndkmpc_msgs.srv.Encode_Response(success=True'),
               'service', 'call', topics.resolved(topics.ENCODE), 'dkmpc_msgs/srv/Encode', f'{{states: {state}}}', repeats=REPEATS)


def test_node_info(graph):
    every_time('node info', lambda r: ok(r) and r.stdout.startswith('/mpc\n  Subscribers:\n')
               and '    /chordata/tip: geometry_msgs/msg/PointStamped' in r.stdout
               and '    /chordata/pressure_cmd: dkmpc_msgs/msg/PressureCommand' in r.stdout.split('Publishers:')[1]
               and '    /mpc/get_parameters: rcl_interfaces/srv/GetParameters' in r.stdout, 'node', 'info', '/mpc')


def test_interface_show(graph):
    every_time('interface show', lambda r: ok(r, 'float64[] pressures_kpa', 'std_msgs/Header header\n\tbuiltin_interfaces/Time stamp\n\t\tint32 sec'),
               'interface', 'show', 'dkmpc_msgs/msg/PressureCommand')


def test_lifecycle_nodes_get_set(graph):
    every_time('lifecycle nodes', lambda r: ok(r) and '/valves' in r.stdout.split(), 'lifecycle', 'nodes')
    r, _ = ros2('lifecycle', 'get', '/valves')
    assert r.stdout.strip() == 'unconfigured [1]', r.stdout + r.stderr
    for i in range(OTHER):
        transition, state = ('configure', 'inactive [2]') if i % 2 == 0 else ('cleanup', 'unconfigured [1]')
        r, dt = ros2('lifecycle', 'set', '/valves', transition)
        TIMES.setdefault('lifecycle set', []).append(dt)
        assert ok(r) and r.stdout.strip() == 'Transitioning successful', f'try {i + 1}: {r.stdout}{r.stderr}'
        r, dt = ros2('lifecycle', 'get', '/valves')
        TIMES.setdefault('lifecycle get', []).append(dt)
        assert ok(r) and r.stdout.strip() == state, f'try {i + 1}: {r.stdout}{r.stderr}'
    r, _ = ros2('lifecycle', 'set', '/valves', 'explode')
    assert r.returncode == 2 and 'Unknown transition requested, available ones are:' in r.stderr
