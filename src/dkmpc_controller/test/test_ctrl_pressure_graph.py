"""The mpc node with a model whose state holds the measured pressures, against the sim over DDS.

The model is real: the session's `collect_sim` bag (conftest `small_bag`, with
/chordata/pressure_state) trained by the installed `train` executable as an RBF model on the tip,
one past tip, the nine measured pressures and one past input.  The sim and the mpc run as
processes; the test node publishes the set-point and watches the topics.
"""
import time

import numpy as np
import pytest
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy, qos_profile_sensor_data

import dkmpc_testing
from dkmpc_common import topics

pytestmark = pytest.mark.graph

PT = topics.resolved(topics.PRESSURE_STATE)
RELAY = '/relay/pressure_state'          # the mpc's pressure state in the loss test: the test relays it
SETPOINT = np.array([0.03, 0.0, 0.447])  # 30 mm beside the rest pose, on the workspace's bowl
RELIABLE = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE)
ANY = QoSProfile(depth=50, reliability=ReliabilityPolicy.BEST_EFFORT)
LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)


def planned(text):
    """A status of a tick that solved its QP; notes after ';' (a target clipped to the bounds) do not change that."""
    return text.split(';')[0] == 'solved'


@pytest.fixture(scope='module')
def pressure_model(small_bag, tmp_path_factory):
    """An RBF model whose state has the measured pressures, by the installed `train` (about 3 s)."""
    import subprocess
    out = tmp_path_factory.mktemp('pressure_model') / 'rbf_p.npz'
    cmd = [str(dkmpc_testing.executable_path('dkmpc_model', 'train')), str(small_bag), '--kind', 'rbf',
           '--history', '1', '--input-history', '1', '--pressure-topic', PT, '--out', str(out), '--no-progress']
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, f'{cmd} failed:\n{r.stdout}\n{r.stderr}'
    return out


class Watch:
    """What the test node hears: commands and status keyed by their stamps, tips, with arrival times."""

    def __init__(self, node):
        from geometry_msgs.msg import PointStamped

        from dkmpc_common import conversions as cv
        from dkmpc_msgs.msg import ControllerStatus, PressureCommand
        self.node = node
        self.cmds, self.status, self.tips = {}, [], []   # cmds: stamp ns -> kPa; status: (t, stamp ns, msg)
        stamp = lambda m: cv.time_to_ns(m.header.stamp)
        node.create_subscription(PressureCommand, topics.resolved(topics.PRESSURE_CMD),
                                 lambda m: self.cmds.__setitem__(stamp(m), np.array(m.pressures_kpa)), RELIABLE)
        node.create_subscription(ControllerStatus, topics.resolved(topics.STATUS),
                                 lambda m: self.status.append((time.monotonic(), stamp(m), m)), RELIABLE)
        node.create_subscription(PointStamped, topics.resolved(topics.TIP), lambda m: self.tips.append(
            (time.monotonic(), np.array([m.point.x, m.point.y, m.point.z]))), qos_profile_sensor_data)

    def spin_until(self, pred, timeout):
        return dkmpc_testing.spin_until(self.node, pred, timeout)

    def texts(self, since=0.0):
        return [m.qp_status for t, _, m in self.status if t >= since]

    def first(self, pred, since=0.0):
        """Arrival time of the first status since `since` with pred(qp_status), or None."""
        return next((t for t, _, m in self.status if t >= since and pred(m.qp_status)), None)

    def cmd_of(self, stamp_ns):
        """The command published in the tick of a status (the mpc stamps both with the tick's time)."""
        return self.cmds.get(stamp_ns)


def start_sim(launch, w, seed):
    sim = launch('chordata_sim', 'sim', '--ros-args', '-p', f'seed:={seed}')
    assert w.spin_until(lambda: len(w.tips) >= 20, 60), sim.output()        # the arm at rest, tips flowing
    return sim


def start_mpc(launch, model, *extra):
    return launch('dkmpc_controller', 'mpc', '--ros-args', '-p', f'model:={model}',
                  '-p', 'encoder_check_timeout_s:=0.0', *extra)


def publish_setpoint(node, xyz):
    from nav_msgs.msg import Path

    from dkmpc_common import conversions as cv
    pub = node.create_publisher(Path, topics.resolved(topics.REFERENCE), LATCHED)
    t_ns = node.get_clock().now().nanoseconds
    pub.publish(cv.path([t_ns * 1e-9], [list(map(float, xyz))], t_ns, 'chordata_base'))
    return pub


def valid_command(u):
    return u.shape == (9,) and bool(np.all(np.isfinite(u)) and np.all((u >= 0.0) & (u <= 40.0)))


def test_mpc_with_a_pressure_state_model_tracks_a_set_point_on_the_sim(ros_node, launch, pressure_model):
    """The model's state holds the nine measured pressures; the mpc pairs the sim's pressure state
    with each pose, solves, and pulls the tip from rest to a set-point 30 mm away."""
    from dkmpc_model.models.koopman_model import load_model
    model = load_model(str(pressure_model))
    assert (model.kind, model.n_pressure, model.history, model.input_history, model.n_u) == ('rbf', 9, 1, 1, 9)
    assert model.n_x == 2 * 3 + 9 + 9 and model.metadata['pressure_topic'] == PT

    w = Watch(ros_node)
    sim = start_sim(launch, w, seed=7)
    rest = np.mean([p for _, p in w.tips[-10:]], axis=0)
    d_rest = np.linalg.norm(rest - SETPOINT)
    assert d_rest > 0.02, rest                                     # the set-point is a real move away
    ref_pub = publish_setpoint(ros_node, SETPOINT)                 # noqa: F841 - kept alive (latched)
    mpc = start_mpc(launch, pressure_model)
    assert w.spin_until(lambda: w.first(planned) is not None, 90), \
        (w.texts()[-5:], mpc.output(), sim.output())
    t_solved = w.first(planned)
    # the tip a little after planning started, then after 6 s of control
    assert w.spin_until(lambda: w.tips[-1][0] > t_solved + 6.0, 30), mpc.output()
    dist = lambda t0, t1: [np.linalg.norm(p - SETPOINT) for t, p in w.tips if t0 <= t < t1]
    d_start = np.median(dist(t_solved - 0.5, t_solved + 0.25))
    d_end = np.median(dist(t_solved + 4.0, t_solved + 6.0))

    planning = [s for t, _, s in w.status if t_solved <= t < t_solved + 6.0]
    words = [s.qp_status.split(':')[0].split(';')[0] for s in planning]
    solved = [s for s in planning if planned(s.qp_status)]
    print(f'\npressure-state model {model.model_id}: tip {d_rest * 1e3:.1f} mm from the set-point at rest, '
          f'{d_start * 1e3:.1f} mm when planning started, {d_end * 1e3:.1f} mm (median) 4-6 s later; '
          f'statuses in those 6 s: ' + ', '.join(f'{k} {words.count(k)}' for k in sorted(set(words))))
    # the mpc plans with the pressures: solved (pose, reference and pressure state fresh), never a
    # vent or a refusal; a tick may hold if the loaded machine delays a pressure state
    assert len(solved) >= 0.8 * len(planning) and len(solved) >= 40, [s.qp_status for s in planning]
    assert all(s.pose_fresh and s.reference_fresh and s.controller.endswith(model.model_id) for s in solved)
    assert not [s for s in words if s in ('vent', 'refused')], [s.qp_status for s in planning]
    cmds = list(w.cmds.values())
    assert len(cmds) >= 40 and all(valid_command(u) for u in cmds), [u for u in cmds if not valid_command(u)][:3]
    assert max(float(np.max(u)) for u in cmds) > 1.0              # the arm is really driven
    # the tip moves to the set-point: 30 mm -> 3.5-3.8 mm measured (5 runs, load average 3 on 2 cores;
    # 2 mm after 2 s, then it drifts); the band is twice that.  A target 15 mm off gave 9.4 mm.
    assert d_start > 0.02 and d_end < 0.008, (d_rest, d_start, d_end)
    assert sim.alive() and mpc.alive()


def test_mpc_with_a_pressure_state_model_holds_then_vents_without_the_pressure_state(ros_node, launch,
                                                                                      pressure_model):
    """Poses and a reference, but no pressure state: the mpc never plans, its status names the
    pressure state, and it vents once hold_timeout_s has passed (counted from its first tick, so a
    slow start may skip the hold).  With the state (relayed by the test) it plans; when the state
    stops mid-run it holds the last command for hold_timeout_s, then vents; it resumes when the
    state returns."""
    from dkmpc_msgs.msg import PressureState
    from dkmpc_ros import qos
    w = Watch(ros_node)
    relay = {'on': False, 'n': 0}
    relay_pub = ros_node.create_publisher(PressureState, RELAY, qos.STREAM_OUT)

    def forward(msg):
        if relay['on']:
            relay_pub.publish(msg)
            relay['n'] += 1
    ros_node.create_subscription(PressureState, PT, forward, ANY)
    sim = start_sim(launch, w, seed=8)
    ref_pub = publish_setpoint(ros_node, SETPOINT)                 # noqa: F841 - kept alive (latched)
    mpc = start_mpc(launch, pressure_model, '-p', f'pressure_state_topic:={RELAY}', '-p', 'hold_timeout_s:=1.0')
    is_vent = lambda s: s.startswith('vent: no pressure state') and '(held 1 s, hold_timeout_s)' in s

    # 1. no pressure state at all: never a plan; hold or vent naming the pressure state, then vent
    assert w.spin_until(lambda: w.first(is_vent) is not None, 60), (w.texts()[-5:], mpc.output())
    dkmpc_testing.spin_for(ros_node, 0.5)                          # a few ticks of venting
    texts = w.texts()
    about_pressure = [s for s in texts if 'pressure state' in s]
    assert not [s for s in texts if s.startswith(('solved', 'fallback', 'refused'))], texts
    # before the pose and the latched reference arrive, it says so (the hold time counts from the first tick)
    assert all(s.startswith(('hold: no pose yet', 'vent: no pose yet', 'hold: no reference')) or s in about_pressure
               for s in texts), texts
    assert all(s.startswith(('hold: no pressure state yet', 'vent: no pressure state yet')) for s in about_pressure)
    first_vent = about_pressure.index(next(s for s in about_pressure if s.startswith('vent')))
    assert all(s.startswith('vent') for s in about_pressure[first_vent:]), about_pressure
    print(f'\nwithout a pressure state: {sum(s.startswith("hold") for s in about_pressure)} ticks of hold, then '
          f'{len(about_pressure) - first_vent} of vent: {about_pressure[first_vent]!r}')
    # vent: 0 kPa; hold: the initial command, u_init_kpa 0 (it comes back from the model's input
    # scaling as 1e-15 kPa, not exactly 0)
    sent = [(m.qp_status, w.cmd_of(st)) for _, st, m in w.status if w.cmd_of(st) is not None]
    assert sent and all(np.all(u == 0.0) if s.startswith('vent') else np.allclose(u, 0.0, atol=1e-9)
                        for s, u in sent), [(s, u) for s, u in sent if np.any(u != 0.0)][:3]
    assert not w.status[-1][2].pose_fresh

    # 2. the pressure state arrives: the mpc plans and pressurises the arm
    relay['on'] = True
    t_on = time.monotonic()
    assert w.spin_until(lambda: sum(planned(s) for s in w.texts(t_on)) >= 40, 30), (w.texts(t_on)[-5:], relay)
    solved = [(st, m) for t, st, m in w.status if t >= t_on and planned(m.qp_status)]
    assert all(m.pose_fresh and m.reference_fresh for _, m in solved)
    assert max(float(np.max(w.cmd_of(st))) for st, _ in solved if w.cmd_of(st) is not None) > 1.0

    # 3. the pressure state stops mid-run (poses go on): hold the last command, then vent
    relay['on'] = False
    t_off = time.monotonic()
    assert w.spin_until(lambda: w.first(is_vent, t_off) is not None, 15), (w.texts(t_off)[-5:], mpc.output())
    dkmpc_testing.spin_for(ros_node, 0.5)
    after = [(st, m.qp_status) for t, st, m in w.status if t >= t_off]
    n_solved = next(i for i, (_, s) in enumerate(after) if not planned(s))   # a pose pairs with the last state
    last_plan = w.cmd_of(after[n_solved - 1][0] if n_solved else solved[-1][0])
    stopped = after[n_solved:]
    assert not any(planned(s) for _, s in stopped), stopped
    k_vent = next(i for i, (_, s) in enumerate(stopped) if s.startswith('vent'))
    held, vented = stopped[:k_vent], stopped[k_vent:]
    print(f'pressure state stopped mid-run: {n_solved} solved ticks (a pose pairs with the last '
          f'state), {len(held)} of hold ({held[0][1] if held else None!r} ... {held[-1][1] if held else None!r}), '
          f'then {vented[0][1]!r}')
    assert len(held) >= 5, stopped[:10]                          # about 1 s at 20 Hz; the last plan held
    assert all(s.startswith('hold: no pressure state') for _, s in held), held
    assert all(s.startswith('vent: no pressure state') for _, s in vented), vented
    cmds_held = [w.cmd_of(st) for st, _ in held if w.cmd_of(st) is not None]
    assert cmds_held and all(np.array_equal(u, last_plan) for u in cmds_held) and np.max(last_plan) > 1.0
    cmds_vented = [w.cmd_of(st) for st, _ in vented if w.cmd_of(st) is not None]
    assert cmds_vented and all(np.all(u == 0.0) for u in cmds_vented)

    # 4. the pressure state returns: planning resumes
    relay['on'] = True
    t_back = time.monotonic()
    assert w.spin_until(lambda: any(planned(s) for s in w.texts(t_back)), 20), w.texts(t_back)[-5:]
    assert sim.alive() and mpc.alive()
