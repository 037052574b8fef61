"""The recorder and the excitation node as real processes over DDS (loopback)."""
import signal
import time

import numpy as np
import pytest
import yaml
from rclpy.duration import Duration
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from rosbags.highlevel import AnyReader

import dkmpc_testing
from dkmpc_common import conversions as cv
from dkmpc_common import topics
from dkmpc_model.data.excitation import Excitation, ExcitationConfig

pytestmark = pytest.mark.graph
RELIABLE = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE)


def read_bag(bag):
    out = {}
    with AnyReader([bag]) as r:
        for conn, log, raw in r.messages():
            out.setdefault(conn.topic, []).append((log, r.deserialize(raw, conn.msgtype)))
    return out


def wait_closed(proc, bag, timeout=20.0):
    """The recorder exits by itself after a signal, with the bag's metadata written."""
    proc.wait(timeout)
    assert proc.popen.returncode == 0, proc.output()
    assert (bag / 'metadata.yaml').exists(), proc.output()
    return yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']


def publishers(node, prefix):
    from geometry_msgs.msg import PointStamped

    from dkmpc_msgs.msg import PressureCommand, PressureState
    return {f'{prefix}/tip': node.create_publisher(PointStamped, f'{prefix}/tip', qos_profile_sensor_data),
            f'{prefix}/cmd': node.create_publisher(PressureCommand, f'{prefix}/cmd', RELIABLE),
            f'{prefix}/state': node.create_publisher(PressureState, f'{prefix}/state', qos_profile_sensor_data)}


def make_msg(topic, k, node):
    from geometry_msgs.msg import PointStamped

    from dkmpc_msgs.msg import PressureCommand, PressureState
    stamp = node.get_clock().now().to_msg()
    if topic.endswith('tip'):
        m = PointStamped()
        m.header.frame_id = 'chordata_base'
        m.point.x, m.point.z = float(k), 0.45
    elif topic.endswith('cmd'):
        m = PressureCommand()
        m.pressures_kpa = [float(k)] * 9
    else:
        m = PressureState()
        m.pressures_kpa = [float(k)] * 9
        m.setpoints_kpa = [0.0] * 9
        m.status = 'ok'
    m.header.stamp = stamp
    return m


def test_recorder_loses_no_message_at_100_hz_per_topic(ros_node, launch, tmp_path):
    bag = tmp_path / 'rec'
    rec = launch('dkmpc_model', 'record', '-o', str(bag), '/t1/tip', '/t1/cmd', '/t1/state', '--storage', 'sqlite3')
    pubs = publishers(ros_node, '/t1')          # topics appear after the recorder started
    for topic, pub in pubs.items():
        assert dkmpc_testing.wait_for_subscribers(ros_node, pub, 1, timeout=30.0), (topic, rec.output())
    n = 300
    t_next = time.monotonic()
    for k in range(n):                           # 100 Hz on each of the three topics
        for topic, pub in pubs.items():
            pub.publish(make_msg(topic, k, ros_node))
        t_next += 0.01
        time.sleep(max(0.0, t_next - time.monotonic()))
    # delivered: the reliable topic acknowledged by the recorder (the best-effort ones went out before)
    assert pubs['/t1/cmd'].wait_for_all_acked(Duration(seconds=10.0))
    rec.signal(signal.SIGINT)
    meta = wait_closed(rec, bag)
    counts = {t['topic_metadata']['name']: t['message_count'] for t in meta['topics_with_message_count']}
    assert counts == {topic: n for topic in pubs}, rec.output()
    msgs = read_bag(bag)
    assert [m.point.x for _, m in msgs['/t1/tip']] == [float(k) for k in range(n)]
    assert [m.pressures_kpa[0] for _, m in msgs['/t1/cmd']] == [float(k) for k in range(n)]
    logs = np.array([log for log, _ in msgs['/t1/cmd']])
    stamps = np.array([cv.stamp_ns(m) for _, m in msgs['/t1/cmd']])
    assert np.all(logs >= stamps) and np.median(logs - stamps) < 0.1e9     # log time = receive time
    md = {t['topic_metadata']['name']: t['topic_metadata'] for t in meta['topics_with_message_count']}
    assert md['/t1/tip']['offered_qos_profiles'][0]['reliability'] == 'best_effort'
    assert md['/t1/cmd']['offered_qos_profiles'][0]['reliability'] == 'reliable'
    assert md['/t1/cmd']['type'] == 'dkmpc_msgs/msg/PressureCommand'


def test_sigterm_closes_the_bag_cleanly(ros_node, launch, tmp_path):
    bag = tmp_path / 'rec'
    rec = launch('dkmpc_model', 'record', '-o', str(bag), '/t2/cmd')
    pub = publishers(ros_node, '/t2')['/t2/cmd']
    assert dkmpc_testing.wait_for_subscribers(ros_node, pub, 1, timeout=30.0), rec.output()
    for k in range(40):
        pub.publish(make_msg('/t2/cmd', k, ros_node))
    assert pub.wait_for_all_acked(Duration(seconds=10.0))
    rec.signal(signal.SIGTERM)
    meta = wait_closed(rec, bag)
    assert meta['message_count'] == 40 and meta['storage_identifier'] == 'mcap'
    assert meta['ros_distro'] == 'jazzy'
    assert len(read_bag(bag)['/t2/cmd']) == 40
    assert 'closed' in rec.output()


def test_subscription_qos_matches_the_publishers():
    from types import SimpleNamespace as NS

    from rclpy.qos import DurabilityPolicy as D

    from dkmpc_model.record_cli import subscription_qos
    pub = lambda r, d: NS(qos_profile=NS(reliability=r, durability=d))
    rel, be = ReliabilityPolicy.RELIABLE, ReliabilityPolicy.BEST_EFFORT
    q = subscription_qos([pub(rel, D.TRANSIENT_LOCAL), pub(rel, D.TRANSIENT_LOCAL)], 7)
    assert (q.reliability, q.durability, q.depth) == (rel, D.TRANSIENT_LOCAL, 7)      # every publisher latched
    q = subscription_qos([pub(rel, D.TRANSIENT_LOCAL), pub(rel, D.VOLATILE)], 7)
    assert (q.reliability, q.durability) == (rel, D.VOLATILE)                           # not every one
    q = subscription_qos([pub(rel, D.VOLATILE), pub(be, D.VOLATILE)], 7)
    assert q.reliability == be                                                          # one best effort
    assert subscription_qos([], 7).durability == D.VOLATILE


def test_all_records_a_latched_message_published_before_it_started(ros_node, launch, tmp_path):
    from rclpy.qos import DurabilityPolicy
    from std_msgs.msg import String
    latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    pub = ros_node.create_publisher(String, '/t5/latched', latched)
    pub.publish(String(data='before the recorder'))
    bag = tmp_path / 'all'
    rec = launch('dkmpc_model', 'record', '-o', str(bag), '--all')
    assert dkmpc_testing.wait_for_subscribers(ros_node, pub, 1, timeout=30.0), rec.output()
    assert pub.wait_for_all_acked(Duration(seconds=10.0))       # the recorder has it
    rec.signal(signal.SIGINT)
    meta = wait_closed(rec, bag)
    assert [m.data for _, m in read_bag(bag)['/t5/latched']] == ['before the recorder'], rec.output()
    md = {t['topic_metadata']['name']: t['topic_metadata'] for t in meta['topics_with_message_count']}
    assert md['/t5/latched']['offered_qos_profiles'][0]['durability'] == 'transient_local'


def test_recorder_refuses_an_existing_output(launch, tmp_path):
    (tmp_path / 'exists').mkdir()
    rec = launch('dkmpc_model', 'record', '-o', str(tmp_path / 'exists'))
    assert rec.wait(30) == 2
    assert 'exists already' in rec.output()


def test_excite_publishes_its_schedule_then_the_final_pressure(launch, tmp_path):
    bag = tmp_path / 'exc'
    rec = launch('dkmpc_model', 'record', '-o', str(bag), '/t3/cmd')
    exc = launch('dkmpc_model', 'excite', '--ros-args', '-p', 'command_topic:=/t3/cmd', '-p', 'seed:=4',
                 '-p', 'count:=30', '-p', 'rate_hz:=50.0', '-p', 'final_kpa:=[2.5]', '-p', 'final_repeats:=3',
                 '-p', 'n_channels:=3', '-p', 'upper_kpa:=[20.0, 30.0, 40.0]', '-p', 'wait_for_subscriber_s:=30.0')
    assert exc.wait(60) == 0, exc.output()                # stops by itself, its commands acknowledged
    rec.signal(signal.SIGINT)
    wait_closed(rec, bag)
    cmds = read_bag(bag)['/t3/cmd']
    assert len(cmds) == 33, (exc.output(), rec.output())
    sched = Excitation(ExcitationConfig(n_channels=3, upper_kpa=[20.0, 30.0, 40.0], seed=4, rate_hz=50.0))
    for k, (_, m) in enumerate(cmds[:30]):
        np.testing.assert_allclose(m.pressures_kpa, sched.command(k))
    for _, m in cmds[30:]:
        np.testing.assert_allclose(m.pressures_kpa, [2.5] * 3)
    st = np.array([cv.stamp_ns(m) for _, m in cmds])
    assert np.all(np.diff(st) > 0)                         # stamped in order (the rate: a timing, not tested)


def test_excite_rejects_bad_parameters(launch):
    exc = launch('dkmpc_model', 'excite', '--ros-args', '-p', 'hold_min_s:=3.0', '-p', 'hold_max_s:=1.0')
    assert exc.wait(30) != 0
    assert 'hold_min_s <= hold_max_s' in exc.output()


def test_live_sim_excite_record_gives_the_expected_tuples(ros_node, launch, tmp_path):
    from dkmpc_model.data.loading import load_bags
    bag = tmp_path / 'live'
    sim = launch('chordata_sim', 'sim', '--ros-args', '-p', 'seed:=3')
    rec = launch('dkmpc_model', 'record', '-o', str(bag))           # the default three topics
    # the recorder subscribes to a topic once it has a publisher: a silent one here makes it subscribe
    # to the commands before excite starts (excite starts when the sim or the recorder subscribed)
    from dkmpc_msgs.msg import PressureCommand
    ros_node.create_publisher(PressureCommand, topics.resolved(topics.PRESSURE_CMD), RELIABLE)
    assert dkmpc_testing.spin_until(ros_node, lambda: ros_node.count_subscribers(topics.resolved(topics.TIP)) >= 1
                                    and ros_node.count_subscribers(topics.resolved(topics.PRESSURE_CMD)) >= 2, 30), rec.output()
    exc = launch('dkmpc_model', 'excite', '--ros-args', '-p', 'duration_s:=6.0', '-p', 'seed:=1',
                 '-p', 'wait_for_subscriber_s:=30.0')
    assert exc.wait(60) == 0, exc.output()
    rec.signal(signal.SIGINT)
    wait_closed(rec, bag)
    assert sim.alive(), sim.output()
    msgs = read_bag(bag)
    assert set(msgs) == {topics.resolved(topics.TIP), topics.resolved(topics.PRESSURE_CMD), topics.resolved(topics.PRESSURE_STATE)}, rec.output()
    tips = sorted(cv.stamp_ns(m) for _, m in msgs[topics.resolved(topics.TIP)])
    first_cmd = min(cv.stamp_ns(m) for _, m in msgs[topics.resolved(topics.PRESSURE_CMD)])
    # expected: consecutive samples one tracker period apart, the later one after the first command
    expected = sum(1 for a, b in zip(tips, tips[1:]) if abs((b - a) - 50_000_000) < 1_000_000 and b > first_cmd)
    tr = load_bags(bag)
    assert tr.n_tuples == expected, tr.summary()
    # excite starts once one subscriber (the sim) matched; the recorder may match it up to a few
    # seconds later on a loaded host: at least half of the 6 s of excitation
    assert expected >= 0.5 * 6.0 * 20, tr.summary()
    assert (tr.n_x, tr.n_u) == (3, 9) and tr.dt == pytest.approx(0.05, abs=1e-3)
    U = tr.tuples()[1]
    assert U.std(axis=0).min() > 1.0                          # the excitation is in the inputs


def test_excite_stopped_by_a_signal_leaves_the_final_pressure(ros_node, launch, tmp_path):
    from dkmpc_msgs.msg import PressureCommand
    bag = tmp_path / 'exc'
    rec = launch('dkmpc_model', 'record', '-o', str(bag), '/t4/cmd')
    seen = []
    ros_node.create_subscription(PressureCommand, '/t4/cmd', seen.append, RELIABLE)
    exc = launch('dkmpc_model', 'excite', '--ros-args', '-p', 'command_topic:=/t4/cmd', '-p', 'duration_s:=0.0',
                 '-p', 'final_kpa:=1.5', '-p', 'wait_for_subscriber_s:=30.0')
    # the recorder subscribes once the publisher exists; then commands until the levels changed
    assert dkmpc_testing.spin_until(ros_node, lambda: ros_node.count_subscribers('/t4/cmd') >= 2, 30), rec.output()
    n0 = len(seen)

    def excited():
        got = np.array([m.pressures_kpa for m in seen[n0 + 5:]])
        return len(got) > 5 and np.ptp(got, axis=0).max() > 1.0
    assert dkmpc_testing.spin_until(ros_node, excited, 30), exc.output()
    exc.signal(signal.SIGTERM)
    assert exc.wait(20) == 0, exc.output()                # its commands acknowledged
    rec.signal(signal.SIGINT)
    wait_closed(rec, bag)
    cmds = [m.pressures_kpa for _, m in read_bag(bag)['/t4/cmd']]
    assert len(cmds) > 5, exc.output()
    np.testing.assert_allclose(cmds[-1], [1.5] * 9)
    assert np.ptp(np.array(cmds[:-2]), axis=0).max() > 1.0          # it was exciting before
