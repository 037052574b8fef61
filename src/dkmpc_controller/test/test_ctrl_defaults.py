"""The controller's documented safety and timing defaults, pinned by behaviour (README "Safety": the table).

The mpc node runs in this process as `ros2 run dkmpc_controller mpc --ros-args --params-file
install/.../config/mpc.yaml -p model:=M` starts it, with use_sim_time: the test owns /clock and steps it
10 ms at a time, so the control rate, the pose timeout and the hold / vent times are read off the
node's own commands and status (sim time: no wall-clock timing in any assert).  Tips come from a
best-effort writer, commands and status are read by reliable readers (the recorder's QoS).  The pose
plausibility and the pressure bounds are checked on ControlLoop with the settings loaded from the
shipped mpc.yaml; the reference node's box with the shipped reference.yaml.  A default changed
consistently in the dataclass and the yaml makes one of these fail (`./dkmpc bench mutants default`).
"""
import types
from pathlib import Path

import numpy as np
import pytest
from ament_index_python.packages import get_package_share_directory
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

from dkmpc_common import topics
from dkmpc_common.params_files import from_params_files
from dkmpc_controller.control_loop import ControlLoop
from dkmpc_controller.mpc import KoopmanMPC
from dkmpc_controller.reference_track import ReferenceTrack
from dkmpc_controller.settings import MPCNodeSettings

TRAIN_LO, TRAIN_HI = np.array([-0.05, -0.05, 0.38]), np.array([0.05, 0.05, 0.45])   # the model's tip range, m
RELIABLE = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
BEST_EFFORT = QoSProfile(depth=5, reliability=ReliabilityPolicy.BEST_EFFORT)
MS = 1_000_000                     # ns


def shipped(name):
    """The parameter file as a user gets it: install/dkmpc_controller/share/dkmpc_controller/config/NAME."""
    return str(Path(get_package_share_directory('dkmpc_controller')) / 'config' / name)


def write_model(path, lo=TRAIN_LO, hi=TRAIN_HI, seed=0):
    """A real model artifact (RBF, tip-only state, 9 inputs trained on 0-40 kPa) written as train writes it."""
    from dkmpc_model.models.koopman_model import KoopmanModel
    rng = np.random.default_rng(seed)
    n_c = 5
    nz = 3 + n_c
    A = rng.standard_normal((nz, nz))
    A = 0.9 * A / max(abs(np.linalg.eigvals(A)))
    B = 0.2 * rng.standard_normal((nz, 9))
    C = np.hstack([np.eye(3), np.zeros((3, n_c))])
    KoopmanModel.rbf(rng.uniform(-1, 1, (n_c, 3)), 0.5, A, B, C, (np.asarray(lo, float), np.asarray(hi, float)),
                     (np.zeros(9), np.full(9, 40.0))).save(str(path))
    return path


def shipped_settings(**overrides):
    """MPCNodeSettings: the dataclass, then the shipped mpc.yaml, then overrides (as the node layers them)."""
    return from_params_files(MPCNodeSettings, [shipped('mpc.yaml')], 'mpc', {'model': 'm.npz', **overrides})


def control_loop(model_path, s):
    """The node's loop: the model as the node loads it, the settings passed on as the node passes them."""
    from dkmpc_model.models.koopman_model import load_model
    mpc = KoopmanMPC(load_model(str(model_path)), s.mpc_config())
    return ControlLoop(mpc, 1.0 / s.control_rate_hz, s.pose_timeout_s, s.on_pose_timeout, s.reference_lead_s,
                       s.hold_timeout_s, s.delay_source, s.delay_steps)


# --- the node on sim time -------------------------------------------------------------------------

T0, LAST_TIP, END, STEP = 1000 * MS, 2000 * MS, 5000 * MS, 10 * MS
POSE, SET_POINT = np.array([0.0, 0.0, 0.42]), np.array([0.01, 0.0, 0.42])


def stamp_ns(msg):
    return msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec


def spin(ex, predicate, timeout=10.0, what='', again=None):
    """Spin until predicate(); `again` (re-send) every 0.5 s while waiting.  Real time only bounds the wait."""
    import time
    deadline, nudge = time.monotonic() + timeout, time.monotonic() + 0.5
    while not predicate():
        if time.monotonic() > deadline:
            raise AssertionError(f'timed out waiting for {what}')
        if again is not None and time.monotonic() > nudge:
            again()
            nudge = time.monotonic() + 0.5
        ex.spin_once(timeout_sec=0.01)


@pytest.fixture(scope='class')
def sim_time_run(tmp_path_factory):
    """The mpc node from the shipped mpc.yaml on sim time: a set-point, a tip every 50 ms from 1.00 s to
    2.00 s, then silence until 5.00 s.  -> what it did: tick times, commands and status as received."""
    import rclpy
    from builtin_interfaces.msg import Time
    from geometry_msgs.msg import PointStamped
    from nav_msgs.msg import Path as PathMsg
    from rclpy.executors import SingleThreadedExecutor
    from rosgraph_msgs.msg import Clock

    from dkmpc_common import conversions as cv
    from dkmpc_controller.mpc_node import MPCNode
    from dkmpc_msgs.msg import ControllerStatus, PressureCommand
    from dkmpc_ros import qos

    class Watched(MPCNode):
        """The node as shipped; the test only notes when its callbacks ran (sim time, ns)."""
        def __init__(self):
            self.ticks, self.tips, self.paths = [], 0, 0
            super().__init__()

        def on_tip(self, msg):
            super().on_tip(msg)
            self.tips += 1

        def on_path(self, msg):
            super().on_path(msg)
            self.paths += 1

        def on_timer(self, t_ns=None):
            t = self.now_ns() if t_ns is None else t_ns
            super().on_timer(t_ns)
            if t:
                self.ticks.append(t)

    model = write_model(tmp_path_factory.mktemp('mpc_defaults') / 'm.npz')
    rclpy.init(args=['--ros-args', '--params-file', shipped('mpc.yaml'), '-p', f'model:={model}',
                     '-p', 'use_sim_time:=true'])
    node = tester = None
    try:
        node = Watched()
        tester = rclpy.create_node('defaults_tester', use_global_arguments=False)
        ex = SingleThreadedExecutor()
        ex.add_node(node)
        ex.add_node(tester)
        cmds, status = [], []
        tester.create_subscription(PressureCommand, topics.resolved(topics.PRESSURE_CMD),
                                   lambda m: cmds.append((stamp_ns(m), np.array(m.pressures_kpa))),
                                   RELIABLE)
        tester.create_subscription(ControllerStatus, topics.resolved(topics.STATUS),
                                   lambda m: status.append((stamp_ns(m), m.qp_status, m.pose_fresh)),
                                   RELIABLE)
        clock_pub = tester.create_publisher(Clock, '/clock', 10)
        tip_pub = tester.create_publisher(PointStamped, topics.resolved(topics.TIP), BEST_EFFORT)      # as a lossy tracker
        path_pub = tester.create_publisher(PathMsg, topics.resolved(topics.REFERENCE), qos.LATCHED)
        spin(ex, lambda: clock_pub.get_subscription_count() >= 1, what='the node on /clock')
        spin(ex, lambda: tip_pub.get_subscription_count() >= 1, what='the node reading a best-effort tip stream')
        spin(ex, lambda: node.cmd_pub.get_subscription_count() >= 1, what='a reliable reader of the commands')

        def set_clock(t_ns):
            def send():
                clock_pub.publish(Clock(clock=Time(sec=t_ns // 10**9, nanosec=t_ns % 10**9)))
            send()
            spin(ex, lambda: node.get_clock().now().nanoseconds == t_ns, what=f'clock {t_ns} ns', again=send)
            spin(ex, lambda: not any(t.is_ready() for t in node.timers), what='the timers due')

        set_clock(T0)
        path_pub.publish(cv.path(np.array([0.0, 120.0]), np.array([SET_POINT, SET_POINT]), T0, 'chordata_base'))
        spin(ex, lambda: node.paths == 1, what='the reference')
        t = T0
        while t <= END:
            set_clock(t)
            if t <= LAST_TIP and (t - T0) % (50 * MS) == 0:
                n, msg = node.tips, cv.point_stamped(POSE, t, 'chordata_base')
                tip_pub.publish(msg)
                spin(ex, lambda n=n: node.tips > n, what=f'the tip at {t} ns', again=lambda msg=msg: tip_pub.publish(msg))
            t += STEP
        spin(ex, lambda: len(cmds) >= len(node.ticks) and len(status) >= len(node.ticks),
             what=f'{len(node.ticks)} commands and status (got {len(cmds)}, {len(status)})')
        writers = tester.get_publishers_info_by_topic(topics.resolved(topics.PRESSURE_CMD))
        readers = tester.get_subscriptions_info_by_topic(topics.resolved(topics.TIP))
        endpoints = {'cmd_writer': {i.node_name: i.qos_profile for i in writers},
                     'tip_reader': {i.node_name: i.qos_profile for i in readers}}
        yield types.SimpleNamespace(ticks=list(node.ticks), tips=node.tips, cmds=cmds, status=status,
                                    endpoints=endpoints, cmd_depth=node.cmd_pub.qos_profile.depth)
    finally:
        for n in (tester, node):
            if n is not None:
                n.destroy_node()
        rclpy.shutdown()


def between(rows, lo_ms, hi_ms):
    return [r for r in rows if lo_ms * MS <= r[0] <= hi_ms * MS]


class TestTheNodeOnSimTime:
    """One run of the node (sim_time_run, once for the class: it holds rclpy's default context)."""

    def test_the_mpc_commands_at_the_documented_control_rate(self, sim_time_run):
        """control_rate_hz 20: one command every 50 ms of (sim) time, 20 in a second."""
        ticks = [t for t in sim_time_run.ticks if 2000 * MS <= t < 3000 * MS]
        assert len(ticks) == 20, [t / 1e9 for t in ticks]
        assert set(np.diff(ticks)) == {50 * MS}
        assert [c[0] for c in sim_time_run.cmds] == sim_time_run.ticks          # each tick sent one command

    def test_the_mpc_stops_planning_after_the_documented_pose_timeout(self, sim_time_run):
        """pose_timeout_s 0.5 s: the last tip came at 2.00 s; the node plans on it up to 2.45 s and holds
        from 2.55 s (`hold: no pose for 0.55 s`)."""
        fresh = between(sim_time_run.status, 1050, 2450)
        lost = between(sim_time_run.status, 2550, 5000)
        assert fresh and all(f for _, _, f in fresh), [(t / 1e9, s) for t, s, f in fresh if not f]
        assert lost and not any(f for _, _, f in lost)
        assert lost[0][1] == 'hold: no pose for 0.55 s'

    def test_the_mpc_holds_the_last_command_then_vents_after_the_documented_hold_timeout(self, sim_time_run):
        """on_pose_timeout hold, hold_timeout_s 2.0 s: from 2.55 s to 4.45 s the command is the last one
        planned (status `hold`); from 4.55 s it is 0 kPa on every channel (`vent: ... hold_timeout_s`)."""
        cmds = sim_time_run.cmds
        last_fresh = max(t for t, _, fresh in sim_time_run.status if fresh)    # 2.50 s (0.5 s is not > 0.5 s)
        last_planned = dict(cmds)[last_fresh]
        assert last_planned.any(), 'the set-point should need some pressure'
        held, vented = between(cmds, 2550, 4450), between(cmds, 4550, 5000)
        assert held and all(np.array_equal(u, last_planned) for _, u in held)
        assert vented and all(not u.any() for _, u in vented)
        words = {s.split(':')[0] for _, s, _ in between(sim_time_run.status, 2550, 4450)}
        assert words == {'hold'}
        vent = between(sim_time_run.status, 4550, 5000)
        assert vent and all(s.startswith('vent: no pose for') and 'hold_timeout_s' in s for _, s, _ in vent)
        assert vent[0][1] == 'vent: no pose for 2.55 s (held 2 s, hold_timeout_s)'

    def test_the_command_stream_qos(self, sim_time_run):
        """dkmpc_ros/qos.py: the mpc writes /chordata/pressure_cmd reliable, keep-last 20 (a reliable reader,
        the recorder, got every command) and reads /chordata/tip best effort (a best-effort tracker stream
        reaches it: every tip was planned on)."""
        run = sim_time_run
        assert len(run.cmds) == len(run.ticks) and run.tips == 21
        writer, reader = run.endpoints['cmd_writer']['mpc'], run.endpoints['tip_reader']['mpc']
        assert (writer.reliability, writer.durability) == (ReliabilityPolicy.RELIABLE, DurabilityPolicy.VOLATILE)
        assert run.cmd_depth == 20
        assert reader.reliability == ReliabilityPolicy.BEST_EFFORT


# --- the loop with the shipped settings -----------------------------------------------------------

def test_poses_further_than_the_documented_margin_outside_the_training_range_are_no_pose(tmp_path):
    """pose_margin_m 0.1 m: 9 cm outside the model's tip range on any axis is used, 11 cm is no pose."""
    loop = control_loop(write_model(tmp_path / 'm.npz'), shipped_settings())
    for axis in range(3):
        for side, edge in ((1, TRAIN_HI), (-1, TRAIN_LO)):
            x = (TRAIN_LO + TRAIN_HI) / 2
            x[axis] = edge[axis] + side * 0.09
            assert loop.on_pose(0.0, x, 0.0), x
            x[axis] = edge[axis] + side * 0.11
            assert not loop.on_pose(0.0, x, 0.0), x
    assert 'more than 0.1 m outside the training range' in loop.last_implausible
    _, rep = loop.tick(0.01)
    assert rep.status.text().endswith(f'implausible_poses={2 * 3}')


def test_poses_further_than_the_documented_distance_from_the_base_are_no_pose(tmp_path):
    """pose_limit_m 2.0 m: with a model trained over +-3 m, a pose 1.95 m from the base is used and one
    2.05 m away is no pose (millimetres read as metres)."""
    loop = control_loop(write_model(tmp_path / 'm.npz', lo=[-3.0] * 3, hi=[3.0] * 3), shipped_settings())
    assert loop.on_pose(0.0, [0.0, 0.0, 1.95], 0.0)
    assert not loop.on_pose(0.0, [0.0, 0.0, 2.05], 0.0)
    assert 'pose_limit_m = 2 m' in loop.last_implausible
    assert 'millimetres' not in loop.last_implausible            # 2.05 m is no tip in mm: 2 mm high
    assert not loop.on_pose(0.0, [10.0, 5.0, 450.0], 0.0)          # the tip in mm read as metres
    assert 'millimetres read as metres?' in loop.last_implausible   # arm_geometry's rule says so


def test_commands_stay_within_the_documented_pressure_bounds(tmp_path):
    """u_min_kpa 0, u_max_kpa 40: with a reference the arm cannot reach the commands saturate at
    exactly 0 and 40 kPa and never leave them.  (time_limit_s 0: no wall-clock fallback here.)"""
    loop = control_loop(write_model(tmp_path / 'm.npz'), shipped_settings(time_limit_s=0.0))
    far = TRAIN_HI + [0.2, 0.2, 0.0]
    loop.on_reference(ReferenceTrack([0.0], [far]))
    out = []
    for k in range(30):
        loop.on_pose(0.05 * k, (TRAIN_LO + TRAIN_HI) / 2, 0.05 * k)
        u, rep = loop.tick(0.05 * k + 0.01)
        out.append(u)
    out = np.array(out)
    assert out.min() == pytest.approx(0.0, abs=1e-9) and out.max() == pytest.approx(40.0, abs=1e-9)


# --- the reference node ---------------------------------------------------------------------------

@pytest.mark.parametrize('corner, ok', [((0.59, -0.59, 0.79), True), ((-0.59, 0.59, -0.29), True),
                                        ((0.0, 0.0, 0.81), False), ((0.0, 0.0, -0.31), False),
                                        ((0.61, 0.0, 0.4), False), ((0.0, -0.61, 0.4), False)])
def test_the_reference_node_refuses_a_path_outside_the_documented_box(tmp_path, corner, ok):
    """plausible.min_m / plausible.max_m (-0.6, -0.6, -0.3) .. (0.6, 0.6, 0.8) m: a CSV path that
    reaches 1 cm outside the box stops the node at start; 1 cm inside it runs."""
    import rclpy

    from dkmpc_controller.reference_node import ReferenceNode
    csv = tmp_path / 'path.csv'
    csv.write_text(f't,x,y,z\n0,0.0,0.0,0.45\n5,{corner[0]},{corner[1]},{corner[2]}\n')
    rclpy.init(args=['--ros-args', '--params-file', shipped('reference.yaml'), '-p', f'trajectory:={csv}'])
    try:
        if ok:
            ReferenceNode().destroy_node()
        else:
            with pytest.raises(ValueError, match='outside the plausible'):
                ReferenceNode()
    finally:
        rclpy.shutdown()
