"""The graph split over two "computers": the robot host (sim, valve driver) and the control host
(encoder, mpc, reference, recorder), two network namespaces on this machine (tools/testing/two_hosts.py),
joined by a veth or by a userspace lossy link (tools/testing/lossy_link.py).  Each side runs with
the environment `./dkmpc env --peers OTHER` prints.  A recorder on each host is the witness: the
robot host's (over its own loopback) says what was published, the control host's what crossed.
The tests skip, saying why, where namespaces cannot be made (not root).
"""
import time

import graph_bags
import numpy as np
import pytest
import two_hosts

from dkmpc_common import topics

# one worker runs the whole module (./dkmpc test: --dist loadgroup), so its module fixtures start their
# processes once
pytestmark = [pytest.mark.graph, pytest.mark.xdist_group('two_hosts')]

VALVE_STATE = '/valves/pressure_state'
DURATION_S = 12.0          # "O" (40 mm) in 12 s instead of 25 s: the suite's time budget
START_DELAY_S = 2.0
CUT_AT_S, CUT_S = 5.0, 1.0  # into the path
LOSS, DELAY_S = 0.02, 0.005
WATCHDOG_S = 0.25
ROBOT_TOPICS = (topics.resolved(topics.TIP), topics.resolved(topics.PRESSURE_STATE), VALVE_STATE, topics.resolved(topics.PRESSURE_CMD))
CONTROL_TOPICS = ROBOT_TOPICS + (topics.resolved(topics.STATUS), topics.resolved(topics.REFERENCE))
S = 1e-9


@pytest.fixture(scope='module')
def namespaces():
    reason = two_hosts.skip_reason()
    if reason:
        pytest.skip(reason)


def wait_output(proc, words, timeout):
    deadline = time.monotonic() + timeout
    while not all(w in proc.output() for w in words):
        if not proc.alive() or time.monotonic() > deadline:
            return False
        time.sleep(0.05)
    return True


class Run:
    """One run of "O" through the whole graph; the bags and times of what happened."""

    def __init__(self, robot, control, model, out, pair=None, cut=False):
        self.out = out
        rec_r = robot.start('dkmpc_model', 'record', '-o', str(out / 'robot_bag'), *ROBOT_TOPICS)
        sim = robot.start('chordata_sim', 'sim', '--ros-args', '-p', 'seed:=5')
        valves = robot.start('chordata_driver', 'valves', '--ros-args', '-p', 'backend:=null', '-p',
                             'autostart:=true', '-p', f'state_topic:={VALVE_STATE}', '-p',
                             f'watchdog_timeout_s:={WATCHDOG_S}')
        rec_c = control.start('dkmpc_model', 'record', '-o', str(out / 'control_bag'), *CONTROL_TOPICS)
        control.start('dkmpc_model', 'encoder', '--ros-args', '-p', f'model:={model}')
        mpc = control.start('dkmpc_controller', 'mpc', '--ros-args', '-p', f'model:={model}')
        # both hosts see each other: the control recorder hears the robot's streams and the robot's the mpc
        ready = (wait_output(rec_c, ['recording /chordata/tip', 'recording /dkmpc/status', f'recording {VALVE_STATE}'],
                             90)
                 and wait_output(rec_r, ['recording /chordata/pressure_cmd'], 30))
        logs = '\n'.join(p.output()[-1500:] for p in (rec_c, rec_r, sim, valves, mpc))
        assert ready, logs
        self.t_ready = time.time_ns()
        ref = control.start('dkmpc_controller', 'reference', '--ros-args', '-p', 'trajectory:=O', '-p',
                            f'duration_s:={DURATION_S}', '-p', f'start_delay_s:={START_DELAY_S}')
        # the path starts START_DELAY_S after the reference publishes it, which a loaded host's Python start
        # can put seconds after this launch: the cut and the end are timed from the publication (timed from
        # the launch, the graph was stopped before the path ended, and its teardown read as vents)
        assert wait_output(ref, ["trajectory 'O' lap 0"], 60), ref.output()
        t_path = time.monotonic() + START_DELAY_S
        self.t_cut = self.t_restore = None
        if cut:
            time.sleep(max(0.0, t_path + CUT_AT_S - time.monotonic()))
            pair.cut()
            self.t_cut = time.time_ns()
            time.sleep(CUT_S)
            pair.restore()
            self.t_restore = time.time_ns()
        time.sleep(max(0.0, t_path + DURATION_S + 1.5 - time.monotonic()))
        self.t_stop = time.time_ns()
        control.stop_all()
        robot.stop_all()
        if pair is not None:
            pair.close()
            self.link = pair.link_counts() if pair.link == 'tap' else None
        self.robot_bag = graph_bags.read_bag(out / 'robot_bag')
        self.control_bag = graph_bags.read_bag(out / 'control_bag')
        path = self.control_bag[topics.resolved(topics.REFERENCE)][-1].msg
        stamps = [p.header.stamp.sec * 10**9 + p.header.stamp.nanosec for p in path.poses]
        self.t0, self.t1 = stamps[0], min(stamps[-1], self.t_stop)     # while the whole graph ran

    def status(self, lo=None, hi=None):
        lo, hi = lo or self.t0, hi or self.t1
        return [h.msg for h in self.control_bag.get(topics.resolved(topics.STATUS), []) if lo <= h.stamp_ns <= hi]

    def mean_error_mm(self, lo=None, hi=None, stat=np.mean):
        e = [m.tracking_error_m for m in self.status(lo, hi) if m.qp_status.startswith('solved')]
        return 1e3 * float(stat(e)) if e else float('nan')

    def valve_states(self, lo, hi):
        """The valve driver's states the robot host's recorder heard between log times lo and hi."""
        return [h.msg for h in self.robot_bag.get(VALVE_STATE, []) if lo <= h.log_ns <= hi]

    def latencies(self):
        tip = graph_bags.latency_ms(self.robot_bag[topics.resolved(topics.TIP)], self.control_bag[topics.resolved(topics.TIP)])
        cmd = graph_bags.latency_ms(self.control_bag[topics.resolved(topics.PRESSURE_CMD)],
                                    self.robot_bag[topics.resolved(topics.PRESSURE_CMD)])
        return graph_bags.percentiles(tip), graph_bags.percentiles(cmd)


@pytest.fixture(scope='module')
def one_host_run(namespaces, small_models, tmp_path_factory):
    out = tmp_path_factory.mktemp('one_host')
    local = two_hosts.local_host(out)
    try:
        return Run(local, local, small_models['deep'], out)
    finally:
        local.stop_all()                 # also when the run failed half-way


@pytest.fixture(scope='module')
def lossy_run(namespaces, small_models, tmp_path_factory):
    out = tmp_path_factory.mktemp('lossy')
    pair = two_hosts.HostPair.create('l', out, link='tap', loss=LOSS, delay_s=DELAY_S)
    try:
        return Run(pair.robot, pair.control, small_models['deep'], out, pair=pair)
    finally:
        pair.close()


@pytest.fixture(scope='module')
def cut_run(namespaces, small_models, tmp_path_factory):
    out = tmp_path_factory.mktemp('cut')
    pair = two_hosts.HostPair.create('c', out, link='tap', loss=LOSS, delay_s=DELAY_S, seed=1)
    try:
        return Run(pair.robot, pair.control, small_models['deep'], out, pair=pair, cut=True)
    finally:
        pair.close()


def report(name, run):
    tip, cmd = run.latencies()
    print(f'\ntwo-hosts {name}: mean error {run.mean_error_mm():.2f} mm; tip robot->control p50/p99 '
          f'{tip[50]:.1f}/{tip[99]:.1f} ms; command control->robot p50/p99 {cmd[50]:.1f}/{cmd[99]:.1f} ms; '
          f'link {getattr(run, "link", None)}')
    return tip, cmd


def test_shared_memory_cannot_bypass_the_link(namespaces, tmp_path):
    """Over a veth, the link cut: nothing crosses while it is down (SHM through the shared /dev/shm
    would go on delivering), and the stream resumes after."""
    pair = two_hosts.HostPair.create('p', tmp_path, link='veth')
    try:
        pair.robot.start('chordata_sim', 'sim')
        rec = pair.control.start('dkmpc_model', 'record', '-o', str(tmp_path / 'bag'), topics.resolved(topics.TIP))
        assert wait_output(rec, ['recording /chordata/tip'], 60), rec.output()
        time.sleep(2.0)
        pair.cut()
        t_cut = time.time_ns()
        time.sleep(1.5)
        t_restore = time.time_ns()
        pair.restore()
        time.sleep(3.0)
    finally:
        pair.close()
    heard = graph_bags.read_bag(tmp_path / 'bag')[topics.resolved(topics.TIP)]
    before = [h for h in heard if h.log_ns < t_cut]
    during = [h for h in heard if t_cut + 0.2 / S < h.log_ns < t_restore]
    sent_during = [h for h in heard if t_cut + 0.05 / S < h.stamp_ns < t_restore - 0.05 / S
                   and h.log_ns < t_restore]
    after = [h for h in heard if h.log_ns > t_restore + 0.5 / S]
    assert len(before) > 20 and len(after) > 20, (len(before), len(after))
    assert during == [] and sent_during == [], [(h.log_ns - t_cut) * S for h in during + sent_during]


def test_dkmpc_tracks_O_over_a_lossy_link_without_venting(one_host_run, lossy_run):
    """2 % loss and 5 ms each way: the valves never vent during the run (the commands are read best
    effort: a lost one is replaced by the next), the error is within 1.5x of the one-host run, and the
    recorder's reliable copy of the tip is repaired quickly (the 50 ms heartbeat of config/fastdds.xml)."""
    report('one host', one_host_run)
    tip, _ = report('lossy link', lossy_run)
    lost = lossy_run.link['a_to_b']['lost'] + lossy_run.link['b_to_a']['lost']
    assert lost > 10, lossy_run.link                                     # the loss really happened
    lo, hi = lossy_run.t0, lossy_run.t1
    states = lossy_run.valve_states(lo, hi)
    assert len(states) > DURATION_S * 10, len(states)
    vents = [m.status for m in states if m.vented]
    assert vents == [], vents
    solved = [m for m in lossy_run.status() if m.qp_status.startswith('solved')]
    assert len(solved) > 0.9 * DURATION_S * 20, len(solved)
    # After the first 2 s of the path (the pull-in from rest depends on when the path starts against
    # the arm's settling: process timing, not the link), the median (a few late ticks on a loaded
    # 2-core host are not the link either), and 0.5 mm of slack: with the small test model, runs of
    # the same graph on one host scatter by up to 2x (measured: 0.9-3.0 mm means), more than the
    # link changes them.
    base, lossy = (r.mean_error_mm(r.t0 + int(2.0 / S), r.t1, stat=np.median) for r in (one_host_run, lossy_run))
    assert np.isfinite(base) and lossy <= 1.5 * base + 0.5, (base, lossy)
    assert tip[99] < 500.0, tip                                           # a 3 s heartbeat would show here


def test_link_cut_vents_the_valves_reports_the_lost_pose_and_tracking_resumes(cut_run):
    r = cut_run
    report('cut', r)
    assert not [m for m in r.valve_states(r.t0, r.t_cut) if m.vented]    # nothing vented before the cut
    vented_at = [h.log_ns for h in r.robot_bag[VALVE_STATE] if h.log_ns > r.t_cut and h.msg.vented]
    assert vented_at, 'the valves never vented during the cut'
    assert (vented_at[0] - r.t_cut) * S < WATCHDOG_S + 0.3, (vented_at[0] - r.t_cut) * S
    assert any('watchdog' in m.status for m in r.valve_states(r.t_cut, r.t_restore))
    lost_pose = r.status(r.t_cut + int(0.6 / S), r.t_restore)
    assert lost_pose and any(m.qp_status.startswith('hold: no pose for') for m in lost_pose), \
        [m.qp_status for m in lost_pose]
    assert not any(m.pose_fresh for m in lost_pose[1:])
    after = r.status(r.t_restore + int(1.0 / S), r.t1)
    assert after and all(m.qp_status.startswith('solved') and m.pose_fresh for m in after), \
        [m.qp_status for m in after]
    states_after = r.valve_states(r.t_restore + int(1.0 / S), r.t1)
    assert states_after and not [m.status for m in states_after if m.vented]
    before, resumed = r.mean_error_mm(r.t0, r.t_cut), r.mean_error_mm(r.t_restore + int(2.0 / S), r.t1)
    assert resumed < 2.0 * before + 2.0, (before, resumed)


def test_the_control_recorder_loses_nothing_published_while_the_link_was_up(cut_run):
    """Over the same 2 % lossy link: every tip and pressure state the robot host published outside the
    cut is in the control host's bag (reliable writers, repaired on the heartbeat)."""
    r = cut_run
    margin = int(0.3 / S)

    def up(h):
        return (r.t_ready + int(1.0 / S) < h.log_ns < r.t_stop - int(1.0 / S)
                and not r.t_cut - margin < h.log_ns < r.t_restore + margin)
    for topic in (topics.resolved(topics.TIP), topics.resolved(topics.PRESSURE_STATE), VALVE_STATE):
        published = {h.stamp_ns for h in r.robot_bag[topic] if up(h)}
        heard = {h.stamp_ns for h in r.control_bag[topic]}
        assert len(published) > 100, (topic, len(published))   # enough to judge (about 220 on an idle host)
        assert published - heard == set(), (topic, len(published - heard), len(published))
