"""Faults the whole graph survives: real processes (sim, mpc, reference, valves, record) over DDS.

Each test starts the installed executables as `ros2 run` would, on loopback with this session's
ROS_DOMAIN_ID, and watches the topics from a test node.  The controller uses the small deep
model of the `small_models` fixture (conftest.py).
"""
import math
import signal
import time

import numpy as np
import pytest
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy, qos_profile_sensor_data

import dkmpc_testing
from dkmpc_common import topics

pytestmark = pytest.mark.graph

RELIABLE = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE)
LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
ANY = QoSProfile(depth=50, reliability=ReliabilityPolicy.BEST_EFFORT)
VALVE_STATE = '/valves/pressure_state'
LIMITS = (0.0, 40.0)


class Watch:
    """Everything the test node hears, with arrival times (monotonic s)."""

    def __init__(self, node):
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import PointStamped

        from dkmpc_msgs.msg import ControllerStatus, PressureCommand, PressureState
        self.node = node
        self.cmds, self.status, self.sim_state, self.valve_state, self.tips, self.diag = [], [], [], [], [], []
        sub = node.create_subscription
        sub(PressureCommand, topics.resolved(topics.PRESSURE_CMD), lambda m: self.cmds.append((time.monotonic(), m)), RELIABLE)
        sub(ControllerStatus, topics.resolved(topics.STATUS), lambda m: self.status.append((time.monotonic(), m)), RELIABLE)
        # Best-effort subscriptions match both best-effort and reliable publishers.
        sub(PressureState, topics.resolved(topics.PRESSURE_STATE), lambda m: self.sim_state.append((time.monotonic(), m)), ANY)
        sub(PressureState, VALVE_STATE, lambda m: self.valve_state.append((time.monotonic(), m)), ANY)
        sub(PointStamped, topics.resolved(topics.TIP), lambda m: self.tips.append((time.monotonic(), m)), qos_profile_sensor_data)
        sub(DiagnosticArray, '/diagnostics', lambda m: self.diag.append(m), ANY)

    def spin_until(self, pred, timeout):
        return dkmpc_testing.spin_until(self.node, pred, timeout)

    def spin_for(self, seconds):
        dkmpc_testing.spin_for(self.node, seconds)

    def diag_values(self, name_part):
        """Key/values of the newest diagnostic status whose name contains name_part."""
        for arr in reversed(self.diag):
            for st in arr.status:
                if name_part in st.name:
                    return {kv.key: kv.value for kv in st.values}
        return {}

    def status_since(self, t0):
        return [m for t, m in self.status if t >= t0]


def start_controller(launch, model, *extra):
    return launch('dkmpc_controller', 'mpc', '--ros-args', '-p', f'model:={model}', '-p', 'pose_timeout_s:=0.5',
                  '-p', 'encoder_check_timeout_s:=0.0', *extra)


def start_valves(launch):
    return launch('chordata_driver', 'valves', '--ros-args', '-p', 'backend:=null', '-p', 'autostart:=true',
                  '-p', f'state_topic:={VALVE_STATE}', '-p', 'watchdog_timeout_s:=0.25')


def publish_setpoint_path(node, xyz):
    """A one-pose nav_msgs/Path (a set-point), latched, as a user would publish it."""
    from geometry_msgs.msg import PoseStamped
    from nav_msgs.msg import Path
    pub = node.create_publisher(Path, topics.resolved(topics.REFERENCE), LATCHED)
    path = Path()
    path.header.frame_id = 'chordata_base'
    path.header.stamp = node.get_clock().now().to_msg()
    pose = PoseStamped()
    pose.header = path.header
    pose.pose.position.x, pose.pose.position.y, pose.pose.position.z = map(float, xyz)
    pose.pose.orientation.w = 1.0
    path.poses = [pose]
    pub.publish(path)
    return pub


def in_limits(values):
    v = np.asarray(values, dtype=float)
    return bool(np.all(np.isfinite(v)) and np.all(v >= LIMITS[0]) and np.all(v <= LIMITS[1]))


def test_tracker_dropouts_keep_tracking_then_hold_and_resume(ros_node, launch, small_models):
    """30 % of tracker frames lost: the controller keeps tracking.  Tracker silent for 1.5 s
    (sim paused): past pose_timeout_s it holds the last command and says so; it resumes after."""
    w = Watch(ros_node)
    sim = launch('chordata_sim', 'sim', '--ros-args', '-p', 'tracker.dropout_rate:=0.3', '-p', 'seed:=5')
    start_controller(launch, small_models['deep'], '-p', 'on_pose_timeout:=hold')
    publish_setpoint_path(ros_node, (0.012, -0.008, 0.4485))
    assert w.spin_until(lambda: sum(m.qp_status.startswith('solved') for _, m in w.status) > 20, 90), sim.output()
    t0 = time.monotonic()
    w.spin_for(6.0)
    solved = [m for m in w.status_since(t0) if m.qp_status.startswith('solved')]
    errors_mm = np.array([m.tracking_error_m for m in solved]) * 1e3
    assert len(solved) > 60                                  # planning goes on through the dropouts
    # 1.66 mm measured with the default state's small model (0.5 mm with the paper's state and its
    # faster integral, gain 0.1 vs 0.03); the error still falls over the window
    assert np.median(errors_mm[len(errors_mm) // 2:]) < 2.5, errors_mm
    assert int(w.diag_values('sim').get('dropouts', 0)) > 10  # the dropouts really happened

    sim.signal(signal.SIGSTOP)                               # the tracker goes silent
    t_stop = time.monotonic()
    assert w.spin_until(lambda: any(m.qp_status.startswith('hold: no pose for')
                                    for m in w.status_since(t_stop)), 10)
    w.spin_for(1.0)
    held = [m for t, m in w.cmds if t > t_stop + 0.8]
    assert held and all(np.array_equal(m.pressures_kpa, held[0].pressures_kpa) for m in held)
    assert not w.status[-1][1].pose_fresh
    sim.signal(signal.SIGCONT)
    t_cont = time.monotonic()
    assert w.spin_until(lambda: any(m.qp_status.startswith('solved') and m.pose_fresh
                                    for m in w.status_since(t_cont)), 20)
    assert sim.alive()


def test_tracker_dies_the_controller_holds_then_vents_and_the_valves_follow(ros_node, launch, small_models):
    """The tracker (the sim, paused) dies: the mpc holds the last command for hold_timeout_s, then
    commands 0 kPa ('vent: ...'), so the valves drop to 0 kPa although the controller still runs;
    planning resumes when poses return."""
    w = Watch(ros_node)
    sim = launch('chordata_sim', 'sim', '--ros-args', '-p', 'seed:=6')
    start_valves(launch)
    # 2 s: the hold must show in the statuses although the mpc, starved on a loaded machine (3 test workers
    # on 2 cores), once went 2.3 s between two ticks just after its first solve
    start_controller(launch, small_models['deep'], '-p', 'hold_timeout_s:=2.0')
    publish_setpoint_path(ros_node, (0.03, 0.0, 0.447))
    # running steadily (1 s of solves), not just started, when the tracker dies
    assert w.spin_until(lambda: w.valve_state and max(w.valve_state[-1][1].setpoints_kpa) > 1.0
                        and sum(m.qp_status.startswith('solved') for _, m in w.status) > 20
                        and w.status[-1][1].qp_status.startswith('solved'), 90), sim.output()
    sim.signal(signal.SIGSTOP)                               # the tracker goes silent
    t_stop = time.monotonic()
    assert w.spin_until(lambda: any(m.qp_status.startswith('vent: no pose for') and 'hold_timeout_s' in m.qp_status
                                    for m in w.status_since(t_stop)), 10)
    t_vent = next(t for t, m in w.status if t > t_stop and m.qp_status.startswith('vent'))
    holds = [m for m in w.status_since(t_stop) if m.qp_status.startswith('hold')]
    assert holds, 'it held before venting'
    assert w.spin_until(lambda: w.valve_state[-1][0] > t_vent and max(w.valve_state[-1][1].setpoints_kpa) == 0.0, 5)
    assert not w.valve_state[-1][1].vented                   # not the watchdog: the controller sent 0 kPa
    sim.signal(signal.SIGCONT)
    t_cont = time.monotonic()
    assert w.spin_until(lambda: any(m.qp_status.startswith('solved') for m in w.status_since(t_cont)), 20)


def test_controller_killed_valves_vent_then_restarted_controller_resumes(ros_node, launch, small_models):
    w = Watch(ros_node)
    launch('chordata_sim', 'sim')
    valves = start_valves(launch)
    mpc = start_controller(launch, small_models['deep'])
    publish_setpoint_path(ros_node, (-0.015, 0.01, 0.4485))
    assert w.spin_until(lambda: sum(m.qp_status.startswith('solved') for _, m in w.status) > 10, 90), mpc.output()
    assert w.spin_until(lambda: w.valve_state and not w.valve_state[-1][1].vented, 10)
    assert max(w.valve_state[-1][1].setpoints_kpa) > 0.0

    mpc.signal(signal.SIGKILL)                               # no goodbye: the watchdog must act
    mpc.wait(10)
    t_last_cmd = w.cmds[-1][0]
    assert w.spin_until(lambda: w.valve_state[-1][1].vented, 5)
    assert any(t > t_last_cmd and m.vented for t, m in w.valve_state)
    assert 'watchdog' in w.valve_state[-1][1].status
    assert all(v == 0.0 for v in w.valve_state[-1][1].setpoints_kpa)
    # and the valves' console says so, a WARN line (not only /diagnostics)
    assert dkmpc_testing.spin_until(ros_node, lambda: 'vented: watchdog: no valid command for' in valves.output(), 5)
    line = next(ln for ln in valves.output().splitlines() if 'vented: watchdog' in ln)
    assert line.startswith('[WARN]') and 'watchdog_timeout_s 0.25 s' in line, line

    t_restart = time.monotonic()
    start_controller(launch, small_models['deep'])
    assert w.spin_until(lambda: any(not m.vented and max(m.setpoints_kpa) > 0.0
                                    for t, m in w.valve_state if t > t_restart), 90)
    assert w.spin_until(lambda: any(m.qp_status.startswith('solved') for m in w.status_since(t_restart)), 10)


def test_malformed_command_burst_never_leaves_the_limits(ros_node, launch):
    from dkmpc_msgs.msg import PressureCommand
    w = Watch(ros_node)
    sim = launch('chordata_sim', 'sim')
    valves = start_valves(launch)
    pub = ros_node.create_publisher(PressureCommand, topics.resolved(topics.PRESSURE_CMD), QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE))
    # sim, valves, and this node's own Watch
    assert dkmpc_testing.wait_for_subscribers(ros_node, pub, count=3, timeout=60), (sim.output(), valves.output())

    def send(values):
        pub.publish(PressureCommand(pressures_kpa=[float(v) for v in values]))

    def both_follow():                                   # resend until both have it (discovery races)
        send([10.0] * 9)
        w.spin_for(0.1)
        return (w.valve_state and not w.valve_state[-1][1].vented and w.sim_state
                and not w.sim_state[-1][1].vented)
    assert w.spin_until(both_follow, 30), (sim.output(), valves.output())
    nan, inf = math.nan, math.inf
    malformed = [[nan] * 9, [10.0] * 8 + [nan], [inf] * 9, [-inf] + [5.0] * 8, [10.0] * 8, [10.0] * 10, [],
                 [1e6] * 9, [-50.0] * 9, [41.0, -1.0, 1e9, 20.0, 0.0, 40.0, 39.9, -1e-3, 1e300]]
    bad_shape_or_value = 7                                   # the first 7 are rejected, the rest clamped
    t_burst = time.monotonic()
    for _ in range(10):
        for m in malformed:
            send(m)
            w.spin_for(0.01)     # paced so that the receivers' small command queues do not overflow
    w.spin_for(2.0)

    assert sim.alive() and valves.alive()
    for state in (w.sim_state, w.valve_state):
        recent = [m for t, m in state if t > t_burst]
        assert len(recent) > 5, (len(w.sim_state), len(w.valve_state), len(w.tips), len(w.diag), sim.output()[-2000:])  # both kept publishing
        assert all(in_limits(m.setpoints_kpa) for _, m in state)
    # The rejections are counted in /diagnostics (a loaded machine may drop a few from a queue).
    n_bad = 10 * bad_shape_or_value
    assert w.spin_until(lambda: int(w.diag_values('sim').get('rejected', 0)) >= 0.8 * n_bad, 5), w.diag_values('sim')
    assert int(w.diag_values('sim').get('clamped', 0)) >= 0.8 * 10 * (len(malformed) - bad_shape_or_value)
    assert w.spin_until(lambda: int(w.diag_values('valves').get('rejected', 0)) >= 0.8 * n_bad, 5), \
        w.diag_values('valves')
    v = w.diag_values('valves')
    assert int(v['accepted']) + int(v['rejected']) == int(v['received'])


def test_recorder_sigterm_leaves_a_bag_with_every_message(ros_node, launch, tmp_path):
    from geometry_msgs.msg import PointStamped
    from rosbags.highlevel import AnyReader
    bag = tmp_path / 'bag'
    rec = launch('dkmpc_model', 'record', '-o', str(bag), '/fault/tip')
    pub = ros_node.create_publisher(PointStamped, '/fault/tip', RELIABLE)
    assert dkmpc_testing.wait_for_subscribers(ros_node, pub, timeout=60), rec.output()
    # 300 messages at about 100 Hz, SIGTERM after the 200th: counted, not timed (a 3 s window ended
    # before the 200th on a loaded machine, no SIGTERM was sent, and the recorder looked hung)
    sent = 0
    while sent < 300:
        msg = PointStamped()
        msg.header.stamp = ros_node.get_clock().now().to_msg()
        msg.point.x = float(sent)
        pub.publish(msg)
        sent += 1
        if sent == 200:
            dkmpc_testing.spin_for(ros_node, 0.3)            # what was sent so far has been delivered
            before_stop = sent
            rec.signal(signal.SIGTERM)
        dkmpc_testing.spin_for(ros_node, 0.01)
    assert rec.wait(20) == 0, rec.output()
    with AnyReader([bag]) as reader:
        xs = [reader.deserialize(raw, c.msgtype).point.x for c, _, raw in reader.messages()]
    assert xs[:before_stop] == [float(i) for i in range(before_stop)]   # every message up to the stop
    assert xs == [float(i) for i in range(len(xs))]                      # in order, no gaps


def test_reference_outside_the_workspace_keeps_commands_in_bounds(ros_node, launch, small_models):
    w = Watch(ros_node)
    launch('chordata_sim', 'sim')
    mpc = start_controller(launch, small_models['deep'])
    publish_setpoint_path(ros_node, (0.30, -0.25, 0.30))    # 390 mm off the axis: far outside
    assert w.spin_until(lambda: sum('unreachable' in m.qp_status for _, m in w.status) > 20, 90), mpc.output()
    assert mpc.alive()
    assert w.cmds and all(len(m.pressures_kpa) == 9 and in_limits(m.pressures_kpa) for _, m in w.cmds)
    planned = [m for _, m in w.status if 'unreachable' in m.qp_status]
    assert all(m.qp_status.startswith('solved') and math.isfinite(m.cost) for m in planned), \
        {m.qp_status: m.cost for m in planned}
