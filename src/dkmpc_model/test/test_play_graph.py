"""`play` as a process over DDS: a recorded sim run comes back message for message, on time."""
import signal
import subprocess
import time

import numpy as np
import pytest
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosbags.rosbag2 import Reader

import dkmpc_testing
from dkmpc_common import conversions as cv
from dkmpc_common import topics
from dkmpc_model.data import bag_io
from dkmpc_ros import qos

# one worker runs the whole module (./dkmpc test: --dist loadgroup), so its module fixtures start their
# processes once
pytestmark = [pytest.mark.graph, pytest.mark.xdist_group('play')]
# best effort as the nodes subscribe, but deep: a test process slowed by a busy CPU drops nothing
DEEP_SENSOR = QoSProfile(depth=200, reliability=ReliabilityPolicy.BEST_EFFORT)
DELAY = ('--delay', '5')         # seconds play waits for discovery (see spin_while_playing)
TIP, CMD, STATE = topics.resolved(topics.TIP), topics.resolved(topics.PRESSURE_CMD), topics.resolved(topics.PRESSURE_STATE)


def bag_messages(bag):
    out = {}
    with Reader(bag) as r:
        for conn, log, raw in r.messages():
            out.setdefault(conn.topic, []).append((log, bytes(raw)))
    return out


@pytest.fixture(scope='module')
def sim_bag(tmp_path_factory):
    """About 3 s of `record` on a running `sim`, with commands from this test (a reliable topic)."""
    import rclpy

    from dkmpc_msgs.msg import PressureCommand
    d = tmp_path_factory.mktemp('play')
    bag = d / 'simrun'
    sim = dkmpc_testing.Process.start_executable('chordata_sim', 'sim', [], log_dir=d)
    rec = dkmpc_testing.Process.start_executable('dkmpc_model', 'record', ['-o', str(bag)], log_dir=d)
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node('play_fixture', context=ctx)
    try:
        pub = node.create_publisher(PressureCommand, CMD, qos.STREAM_OUT)
        assert dkmpc_testing.wait_for_subscribers(node, pub, 2, timeout=30.0), rec.output()   # sim + record
        assert dkmpc_testing.spin_until(node, lambda: rec.output().count('recording /') == 3, 30.0), rec.output()
        for k in range(30):
            pub.publish(cv.pressure_command([float(k % 10)] * 9, node.get_clock().now().nanoseconds))
            dkmpc_testing.spin_for(node, 0.1)
        rec.signal(signal.SIGINT)
        assert rec.wait(20) == 0, rec.output()
    finally:
        node.destroy_node()
        rclpy.shutdown(context=ctx)
        rec.stop()
        sim.stop()                     # nothing else may publish on the topics during playback
    return bag


TYPES = {TIP: 'geometry_msgs/msg/PointStamped', CMD: 'dkmpc_msgs/msg/PressureCommand',
         STATE: 'dkmpc_msgs/msg/PressureState'}


def canonical(raw, topic):
    """The CDR bytes without DDS's trailing alignment padding (rosbags writes none; DDS adds it)."""
    return bag_io.serialize(bag_io.deserialize(raw, TYPES[topic]), TYPES[topic])


def assert_replayed(got, want, topic):
    """The same messages in the same order; on a best-effort topic one lost sample in a hundred is DDS's
    right (the bytes of those that arrive still match, in order), on a reliable one none."""
    got, want = [canonical(raw, topic) for _, raw in got], [canonical(raw, topic) for _, raw in want]
    if topic == CMD:
        assert got == want, topic
        return
    it = iter(want)
    idx = [want.index(g) if g in want else None for g in got]
    assert all(any(g == w for w in it) for g in got), f'{topic}: messages changed or reordered: {idx}'
    assert len(want) - len(got) <= len(want) // 100, f'{topic}: {len(want) - len(got)} of {len(want)} lost'


def spin_while_playing(node, play, done, topics=(TIP, CMD, STATE)):
    """Take messages as they come (their arrival times are measured) until all came or play ended.

    play waits DELAY after its start before its first message: discovery on a busy 2-core machine
    can take 3 s, and a message sent before it is lost to the test, not by play."""
    assert dkmpc_testing.spin_until(node, lambda: all(node.count_publishers(t) for t in topics), 20.0), \
        play.output()
    dkmpc_testing.spin_until(node, lambda: done() or not play.alive(), 30.0)
    dkmpc_testing.spin_until(node, done, 1.0)
    assert play.wait(10) == 0, play.output()


class Sink:
    """Raw subscriptions to the three topics with the QoS the nodes use; with each message the time play
    wrote it (its DDS source timestamp, s): what play's timing is, without this process's own latency
    in taking it (a loaded machine delayed the first ones here by 25-55 ms)."""

    def __init__(self, node, topics=(TIP, CMD, STATE)):
        from geometry_msgs.msg import PointStamped

        from dkmpc_msgs.msg import PressureCommand, PressureState
        types = {TIP: PointStamped, CMD: PressureCommand, STATE: PressureState}
        self.got = {t: [] for t in topics}
        self.subs = [node.create_subscription(types[t], t, self.cb(t), qos.STATUS if t == CMD else DEEP_SENSOR,
                                              raw=True) for t in topics]

    def cb(self, topic):
        return lambda raw, info: self.got[topic].append((info['source_timestamp'] * 1e-9, bytes(raw)))

    def count(self):
        return sum(len(v) for v in self.got.values())


def test_play_replays_a_recorded_sim_run_message_for_message_with_its_timing(sim_bag, ros_node, launch):
    want = bag_messages(sim_bag)
    assert set(want) == {TIP, CMD, STATE} and len(want[CMD]) == 30 and len(want[TIP]) > 40
    sink = Sink(ros_node)
    play = launch('dkmpc_model', 'play', str(sim_bag), *DELAY)
    total = sum(len(v) for v in want.values())
    spin_while_playing(ros_node, play, lambda: sink.count() >= total)
    # the recorded QoS: the tip best effort (as the sim offers it), the commands reliable
    for topic, reliability in ((TIP, ReliabilityPolicy.BEST_EFFORT), (CMD, ReliabilityPolicy.RELIABLE)):
        infos = ros_node.get_publishers_info_by_topic(topic)
        assert [i.qos_profile.reliability for i in infos] in ([], [reliability])
    for topic in want:
        assert_replayed(sink.got[topic], want[topic], topic)
    # timing: every message at its recorded offset from the first one
    log_of = {(topic, canonical(raw, topic)): t for topic, v in want.items() for t, raw in v}
    pairs = sorted((log_of[topic, canonical(raw, topic)], t) for topic, v in sink.got.items() for t, raw in v)
    log, arrived = np.array([p[0] for p in pairs], dtype=np.int64), np.array([p[1] for p in pairs])
    err = (arrived - arrived[0]) - (log - log[0]) / 1e9
    dev = np.abs(err - np.median(err))
    # 95 % within 20 ms; a stall of the shared 2-core machine may delay one burst, never by a lap
    assert np.percentile(dev, 95) < 0.02 and dev.max() < 0.25, np.round(dev, 3)
    assert (arrived[-1] - arrived[0]) == pytest.approx((log[-1] - log[0]) / 1e9, abs=0.05)


def test_play_rate_start_topics_and_clock(sim_bag, ros_node, launch):
    from rosgraph_msgs.msg import Clock
    allmsgs = bag_messages(sim_bag)
    want = allmsgs[TIP]
    t0 = min(t for v in allmsgs.values() for t, _ in v)          # --start counts from the bag's start
    rest = [(t, raw) for t, raw in want if t >= t0 + 1_000_000_000]
    sink = Sink(ros_node, (TIP,))
    clocks = []
    ros_node.create_subscription(Clock, '/clock', lambda m: clocks.append(m.clock.sec * 10**9 + m.clock.nanosec),
                                 QoSProfile(depth=100))
    play = launch('dkmpc_model', 'play', str(sim_bag), '--rate', '2', '--start', '1', '--topics', TIP,
                  '--clock', *DELAY)
    spin_while_playing(ros_node, play, lambda: len(sink.got[TIP]) >= len(rest), (TIP, '/clock'))
    assert_replayed(sink.got[TIP], rest, TIP)
    log_of = {canonical(raw, TIP): t for t, raw in rest}
    (l0, w0), (l1, w1) = [(log_of[canonical(raw, TIP)], t) for t, raw in (sink.got[TIP][0], sink.got[TIP][-1])]
    assert w1 - w0 == pytest.approx((l1 - l0) / 2e9, abs=0.05)        # twice as fast
    assert clocks and t0 + 0.9e9 <= clocks[0] and clocks[-1] <= want[-1][0] + 0.1e9 and clocks == sorted(clocks)


def test_play_is_stopped_by_ctrl_c(sim_bag, launch):
    play = launch('dkmpc_model', 'play', str(sim_bag), '--loop')
    time.sleep(2.0)
    assert play.alive()
    play.signal(signal.SIGINT)
    assert play.wait(10) == 0, play.output()
    assert 'stopped' in play.output()


def test_sqlite3_bags_play_too(ros_node, launch, tmp_path):
    bag = tmp_path / 'sq'
    exe = str(dkmpc_testing.executable_path('dkmpc_model', 'collect_sim'))
    subprocess.run([exe, '--tuples', '20', '--out', str(bag), '-s', 'sqlite3', '--no-progress'], check=True,
                   timeout=120)
    want = bag_messages(bag)
    sink = Sink(ros_node)
    play = launch('dkmpc_model', 'play', str(bag), '--rate', '4', *DELAY)
    total = sum(len(v) for v in want.values())
    spin_while_playing(ros_node, play, lambda: sink.count() >= total)
    for topic in want:
        assert_replayed(sink.got[topic], want[topic], topic)


@pytest.mark.parametrize('case', ['missing', 'broken', 'topic'])
def test_a_bag_that_cannot_be_played_is_one_line_and_exit_2(case, sim_bag, tmp_path):
    args = {'missing': [str(tmp_path / 'nope')], 'topic': [str(sim_bag), '--topics', '/chordata/nope']}
    if case == 'broken':
        (tmp_path / 'broken').mkdir()
        (tmp_path / 'broken' / 'metadata.yaml').write_text('rosbag2_bagfile_information: {version: 9}\n')
        args['broken'] = [str(tmp_path / 'broken')]
    exe = str(dkmpc_testing.executable_path('dkmpc_model', 'play'))
    r = subprocess.run([exe, *args[case]], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith('play: '), r.stderr
    assert {'missing': 'no bag at', 'broken': 'cannot read the bag', 'topic': 'no topic /chordata/nope'}[case] in lines[0]
