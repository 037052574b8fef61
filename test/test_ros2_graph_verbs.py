"""The workspace's ros2 topic / node / bag verbs against running nodes (the sim, and this test's node)."""
import contextlib
import fcntl
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
import yaml

import dkmpc_testing
from dkmpc_common import topics

pytestmark = pytest.mark.graph
ROOT = Path(__file__).resolve().parents[1]
ROS2 = ROOT / 'tools' / 'bin' / 'ros2'


# discovery on a busy shared 2-core machine can take 3 s (a missed announcement waits for the next)
SPIN = ('--spin-time', '4')


def ros2(*args, timeout=60):
    return subprocess.run([sys.executable, str(ROS2), *args], capture_output=True, text=True, timeout=timeout)


def ros2_popen(*args):
    return subprocess.Popen([sys.executable, str(ROS2), *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, start_new_session=True)


@contextlib.contextmanager
def serving(node, release):
    """node spun on 4 threads for the block, so that a service callback may hold its answer back until
    the Event release is set (at the block's end: the held answers are sent before the spin stops)."""
    from rclpy.executors import MultiThreadedExecutor
    executor = MultiThreadedExecutor(num_threads=4, context=node.context)
    executor.add_node(node)
    threading.Thread(target=executor.spin, daemon=True).start()
    try:
        yield
    finally:
        release.set()
        time.sleep(0.5)                                          # the held answers sent
        executor.shutdown(timeout_sec=10)


@pytest.fixture(scope='module')
def sim(tmp_path_factory):
    p = dkmpc_testing.Process.start_executable('chordata_sim', 'sim', ['--ros-args', '-p', 'publish_markers:=true'],
                                               log_dir=tmp_path_factory.mktemp('sim'))
    # the first calls may race the sim's start: wait until ros2 itself sees it
    deadline = time.monotonic() + 30
    while topics.resolved(topics.TIP) not in ros2('topic', 'list').stdout.split() and time.monotonic() < deadline:
        time.sleep(0.5)
    yield p
    p.stop()


def test_fast_dds_errors_stay_off_a_verbs_stdout():
    # Fast DDS prints its errors on stdout; a verb's stdout is its answer only (YAML, names).  The fault: the
    # shared-memory port of every participant id the verb may take is locked, as a port lock left by a
    # participant that timed out while many started at once (eProsima/Fast-DDS#6117)
    d = int(os.environ['ROS_DOMAIN_ID'])
    held = []
    for participant in range(8):
        f = open(f'/dev/shm/fastrtps_port{7400 + 250 * d + 11 + 2 * participant}_el', 'a')
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
            held.append(f)
        except OSError:        # a live participant's (the module's sim, if it runs)
            f.close()
    try:
        r = ros2('topic', 'list')
    finally:
        for f in held:
            f.close()
    assert 'open_and_lock_file failed' in r.stderr, r.stderr          # the fault happened
    assert r.returncode == 0 and '/rosout' in r.stdout.split(), r.stdout + r.stderr
    assert 'Error' not in r.stdout and '\x1b' not in r.stdout, r.stdout
    assert dkmpc_testing.without_dds_log(r.stderr).strip() == '', r.stderr


def test_topic_list_shows_the_sims_topics_and_types(sim):
    r = ros2('topic', 'list', '-t', *SPIN)
    assert r.returncode == 0, r.stderr
    lines = r.stdout.splitlines()
    for line in ('/chordata/tip [geometry_msgs/msg/PointStamped]', '/chordata/backbone [visualization_msgs/msg/MarkerArray]',
                 '/chordata/pressure_state [dkmpc_msgs/msg/PressureState]', '/rosout [rcl_interfaces/msg/Log]'):
        assert line in lines, r.stdout
    assert lines == sorted(lines)
    plain = ros2('topic', 'list', *SPIN).stdout.splitlines()
    assert plain == [ln.split(' [')[0] for ln in lines]


def test_node_list_shows_the_sim_and_not_itself(sim, ros_node):
    r = ros2('node', 'list', *SPIN)
    assert r.returncode == 0, r.stderr
    names = r.stdout.splitlines()
    assert '/chordata_sim' in names and f'/{ros_node.get_name()}' in names, names
    assert not any('_ros2cli' in n for n in names)
    assert ros2('node', 'list', '-c', *SPIN).stdout.strip() == str(len(names))


def test_topic_echo_once_prints_a_message_as_yaml(sim):
    r = ros2('topic', 'echo', topics.resolved(topics.TIP), '--once')
    assert r.returncode == 0, r.stderr
    assert r.stdout.endswith('---\n')
    msg = yaml.safe_load(r.stdout.split('---')[0])
    assert list(msg) == ['header', 'point']                           # field order as declared
    assert msg['header']['frame_id'] == 'chordata_base' and set(msg['header']['stamp']) == {'sec', 'nanosec'}
    assert 0.3 < msg['point']['z'] < 0.5
    assert r.stdout.startswith('header:\n  stamp:\n    sec: ')            # block style, two-space indents


def test_topic_echo_any_installed_type_with_arrays_truncated_as_ros2cli(ros_node):
    from dkmpc_msgs.msg import ControllerStatus, PressureCommand
    from dkmpc_ros import qos
    cmd = ros_node.create_publisher(PressureCommand, '/verbs/cmd', qos.STREAM_OUT)
    status = ros_node.create_publisher(ControllerStatus, '/verbs/status', qos.LATCHED)
    st = ControllerStatus(controller='dkmpc', qp_status='solved', qp_iterations=7, tracking_error_m=0.00125)
    status.publish(st)                                     # latched: echo gets it however late it joins
    r = ros2('topic', 'echo', '/verbs/status', '--once')
    assert r.returncode == 0, r.stderr
    got = yaml.safe_load(r.stdout.split('---')[0])
    assert got['controller'] == 'dkmpc' and got['qp_iterations'] == 7 and got['tracking_error_m'] == 0.00125
    echo = ros2_popen('topic', 'echo', '/verbs/cmd', '--once')
    msg = PressureCommand(pressures_kpa=[float(k) for k in range(130)])
    deadline = time.monotonic() + 30
    while echo.poll() is None and time.monotonic() < deadline:
        cmd.publish(msg)
        dkmpc_testing.spin_for(ros_node, 0.1)
    out, err = echo.communicate(timeout=10)
    assert echo.returncode == 0, err
    got = yaml.safe_load(out.split('---')[0])
    assert got['pressures_kpa'] == [float(k) for k in range(128)] + ['...']     # --truncate-length 128


def test_topic_echo_starts_over_from_a_new_participant_when_its_reader_gets_nothing(ros_node):
    """A publisher that sends nothing while only its first reader ever has matched, as a link that
    never delivers to one participant (a reader got nothing for 45 s once in CI): echo --once says so
    on stderr, subscribes again from a new participant after RESUBSCRIBE_S and prints the message."""
    from geometry_msgs.msg import PointStamped
    from rclpy.event_handler import PublisherEventCallbacks

    from dkmpc_ros import qos
    matched = []
    pub = ros_node.create_publisher(PointStamped, '/verbs/deaf', qos.STREAM_OUT, event_callbacks=PublisherEventCallbacks(
        matched=lambda info: matched.append(info.total_count)))
    msg = PointStamped()
    msg.point.z = 0.425
    echo = ros2_popen('topic', 'echo', '/verbs/deaf', '--once')
    deadline = time.monotonic() + 40
    while echo.poll() is None and time.monotonic() < deadline:
        if matched and max(matched) >= 2:                  # a second reader: the echo started over
            pub.publish(msg)
        dkmpc_testing.spin_for(ros_node, 0.05)
    out, err = echo.communicate(timeout=10)
    assert echo.returncode == 0, err
    assert 'nothing from the 1 publisher(s) of /verbs/deaf (1 matched) in 5 s: subscribing again' in err
    assert yaml.safe_load(out.split('---')[0])['point']['z'] == 0.425


def test_service_call_sends_a_request_again_that_got_no_answer(ros_node):
    """A server whose first answer comes too late (as one lost on a loaded machine): the call sends the
    request again after --retry-after and prints the second answer; with --retry-after 0 it fails."""
    from rclpy.callback_groups import ReentrantCallbackGroup
    from std_srvs.srv import Trigger
    calls, release = [], threading.Event()

    def answer(request, response):
        calls.append(time.monotonic())
        response.success, response.message = True, f'answer {len(calls)}'
        if len(calls) % 2:                                   # every other request: too late for its caller
            release.wait(5.0)
        return response
    ros_node.create_service(Trigger, '/verbs/slow', answer, callback_group=ReentrantCallbackGroup())
    with serving(ros_node, release):
        r = ros2('service', 'call', '/verbs/slow', 'std_srvs/srv/Trigger', '--timeout', '4', '--retry-after', '1')
        assert r.returncode == 0, r.stderr
        assert 'response:\nstd_srvs.srv.Trigger_Response(success=True, message=\'answer 2\')' in r.stdout
        assert '/verbs/slow: no response after 1 s, sending the request again' in r.stderr and len(calls) == 2
        r = ros2('service', 'call', '/verbs/slow', 'std_srvs/srv/Trigger', '--timeout', '4', '--retry-after', '0')
        assert r.returncode == 1 and 'no response from /verbs/slow within 4.0 s' in r.stderr and len(calls) == 3


def test_lifecycle_set_reads_the_nodes_state_when_the_transitions_answer_does_not_come(ros_node):
    """A lifecycle node that makes the transition but whose answer does not come (held back here, lost
    on a loaded machine): `lifecycle set` does not send the transition again; it asks the node's state,
    finds the transition's goal and reports success, long before its 15 s wait for the answer ends."""
    import rclpy
    from lifecycle_msgs.msg import State, Transition, TransitionDescription
    from lifecycle_msgs.srv import ChangeState, GetAvailableTransitions, GetState
    from rclpy.callback_groups import ReentrantCallbackGroup
    lc = rclpy.create_node('verbs_lc', context=ros_node.context)
    current, changes, release = [State(id=1, label='unconfigured')], [], threading.Event()
    configure = TransitionDescription(transition=Transition(id=1, label='configure'), start_state=current[0],
                                      goal_state=State(id=2, label='inactive'))

    def change(request, response):
        changes.append(request.transition.id)
        current[0] = configure.goal_state
        release.wait(30.0)                                     # the answer held back
        response.success = True
        return response

    def available(request, response):
        response.available_transitions = [configure] if current[0].id == 1 else []
        return response

    def state(request, response):
        response.current_state = current[0]
        return response
    group = ReentrantCallbackGroup()
    lc.create_service(ChangeState, '~/change_state', change, callback_group=group)
    lc.create_service(GetAvailableTransitions, '~/get_available_transitions', available, callback_group=group)
    lc.create_service(GetState, '~/get_state', state, callback_group=group)
    with serving(lc, release):
        t0 = time.monotonic()
        r = ros2('lifecycle', 'set', '/verbs_lc', 'configure', *SPIN)
        took = time.monotonic() - t0
        assert r.returncode == 0 and r.stdout == 'Transitioning successful\n', r.stderr
        assert changes == [1] and took < 14.0, took                 # sent once; not the 15 s wait
    lc.destroy_node()


def test_param_set_sends_a_request_again_that_got_no_answer(ros_node):
    """A node whose first set_parameters answer is held back past the verb's 10 s: `param set` asks
    again after 5 s (setting a value twice leaves it set once) and reports the second answer."""
    import rclpy
    from rcl_interfaces.msg import SetParametersResult
    from rcl_interfaces.srv import SetParameters
    from rclpy.callback_groups import ReentrantCallbackGroup
    node = rclpy.create_node('verbs_param', context=ros_node.context, start_parameter_services=False)
    calls, release = [], threading.Event()

    def set_parameters(request, response):
        calls.append([(p.name, p.value.double_value) for p in request.parameters])
        if len(calls) == 1:
            release.wait(30.0)                                 # the first answer held back
        response.results = [SetParametersResult(successful=True)]
        return response
    node.create_service(SetParameters, '~/set_parameters', set_parameters, callback_group=ReentrantCallbackGroup())
    with serving(node, release):
        r = ros2('param', 'set', '/verbs_param', 'q', '300.0', *SPIN)
        assert r.returncode == 0 and r.stdout == 'Set parameter successful\n', r.stderr
        assert calls == [[('q', 300.0)]] * 2 and 'sending the request again' in r.stderr
    node.destroy_node()


def test_topic_hz_reports_the_tracker_rate(sim):
    hz = ros2_popen('topic', 'hz', topics.resolved(topics.TIP))
    time.sleep(5.0)
    os.killpg(hz.pid, signal.SIGINT)
    out, err = hz.communicate(timeout=30)            # a guard: a starved machine shuts DDS down slowly
    assert hz.returncode == 0, err
    rates = [float(ln.split(':')[1]) for ln in out.splitlines() if ln.startswith('average rate:')]
    assert rates and all(15.0 < r < 25.0 for r in rates), out            # the sim's tracker: 20 Hz
    assert '\tmin: ' in out and ' std dev: ' in out and ' window: ' in out


def test_topic_info_counts_endpoints_and_shows_qos(sim, ros_node):
    from geometry_msgs.msg import PointStamped

    from dkmpc_ros import qos
    ros_node.create_subscription(PointStamped, topics.resolved(topics.TIP), lambda m: None, qos.STREAM_IN)
    deadline = time.monotonic() + 30
    while True:
        r = ros2('topic', 'info', topics.resolved(topics.TIP), *SPIN)
        if 'Subscription count: 1' in r.stdout or time.monotonic() > deadline:
            break
    assert r.returncode == 0 and r.stdout.splitlines() == [
        'Type: geometry_msgs/msg/PointStamped', 'Publisher count: 1', 'Subscription count: 1'], r.stdout + r.stderr
    v = ros2('topic', 'info', topics.resolved(topics.TIP), '--verbose', *SPIN).stdout
    assert v.startswith('Type: geometry_msgs/msg/PointStamped\n\nPublisher count: 1\n\nNode name: chordata_sim\n')
    pub, sub = v.split('Subscription count: 1')
    assert 'Endpoint type: PUBLISHER' in pub and 'Reliability: RELIABLE' in pub         # a stream writer (qos.STREAM_OUT)
    assert f'Node name: {ros_node.get_name()}' in sub and 'Endpoint type: SUBSCRIPTION' in sub
    r = ros2('topic', 'info', '/no/such/topic')
    assert r.returncode == 1 and r.stderr.strip() == "Unknown topic '/no/such/topic'"


def test_bag_info_prints_what_ros2_bag_info_prints(tmp_path):
    bag = tmp_path / 'b'
    exe = str(dkmpc_testing.executable_path('dkmpc_model', 'collect_sim'))
    subprocess.run([exe, '--tuples', '20', '--out', str(bag), '--no-progress'], check=True, timeout=120)
    r = ros2('bag', 'info', str(bag))
    assert r.returncode == 0, r.stderr
    lines = r.stdout.splitlines()
    assert lines[0] == '' and lines[1] == 'Files:             b.mcap'
    assert [ln[:19] for ln in lines[2:10]] == ['Bag size:          ', 'Storage id:        ', 'ROS Distro:        ',
                                               'Duration:          ', 'Start:             ', 'End:               ',
                                               'Messages:          ', 'Topic information: ']
    assert lines[3] == 'Storage id:        mcap' and lines[4] == 'ROS Distro:        jazzy'
    assert lines[5] == 'Duration:          1.050000000s'
    meta = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert lines[8] == f'Messages:          {meta["message_count"]}'
    listed = [lines[9][19:]] + [ln[19:] for ln in lines[10:12]]
    assert 'Topic: /chordata/tip | Type: geometry_msgs/msg/PointStamped | Count: 21 | Serialization Format: cdr' \
        in listed
    assert lines[12:] == ['Service:           0', 'Service information: ']
    r = ros2('bag', 'info', str(tmp_path / 'nope'))
    assert r.returncode == 1 and len(r.stderr.strip().splitlines()) == 1 and 'No storage' in r.stderr
