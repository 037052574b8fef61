"""The lean step (lean.py) against the general path it folds: the same commands, plans, statuses and
costs over a recorded closed loop, for every offset_free mode; its parts (the deep encoder as one
chain, the buffer mirrored in arrays) against the model's encoder and the StateBuffer."""
import numpy as np
import pytest

from dkmpc_controller.control_loop import ControlLoop
from dkmpc_controller.lean import DeepChain, StepBuffer
from dkmpc_controller.mpc import KoopmanMPC, MPCConfig
from dkmpc_controller.reference_track import ReferenceTrack
from dkmpc_controller.solvers import QPResult
from dkmpc_controller.testing.fake_model import FakeKoopmanModel
from dkmpc_model.models.koopman_model import KoopmanModel
from dkmpc_model.models.state import StateBuffer, StateSpec

TOL = 1e-9        # relative, on the commands (kPa), the plans (normalised) and the costs


def deep_model(seed=0, n_z=10, hidden=(24, 32), activation='relu'):
    """A deep model of the default state (the tip, 2 earlier tips, the 2 previous inputs) with random
    weights, a readout and training residuals: untrained (what is tested is the arithmetic), over the
    simulator's workspace and 0-40 kPa."""
    rng = np.random.default_rng(seed)
    n_x, n_u = 3 * 3 + 2 * 9, 9
    widths = [n_x, *hidden, n_z]

    def mlp(ws):
        return [(rng.normal(scale=1 / np.sqrt(a), size=(b, a)), rng.normal(scale=0.1, size=b))
                for a, b in zip(ws[:-1], ws[1:])]
    A = rng.normal(size=(n_z, n_z))
    arrays = {'A': 0.95 * A / max(abs(np.linalg.eigvals(A))), 'B': 0.2 * rng.normal(size=(n_z, n_u)),
              'x_lo': np.r_[[-0.12, -0.12, 0.30] * 3, np.zeros(18)],
              'x_hi': np.r_[[0.12, 0.12, 0.47] * 3, np.full(18, 40.0)],
              'u_lo': np.zeros(n_u), 'u_hi': np.full(n_u, 40.0),
              'readout': rng.normal(size=(3, n_z + 1))}
    M = rng.normal(size=(n_z, n_z))
    arrays['residual_cov'] = 1e-4 * (M @ M.T / n_z + np.eye(n_z))
    for prefix, layers in (('enc', mlp(widths)), ('dec', mlp(widths[::-1]))):
        for i, (W, b) in enumerate(layers):
            arrays[f'{prefix}_W{i}'], arrays[f'{prefix}_b{i}'] = W, b
    return KoopmanModel('deep', arrays, {'activation': activation, 'history': 2, 'n_tip': 3,
                                         'input_history': 2, 'dt': 0.05})


MODES = {
    'kalman': dict(offset_free='kalman'),                    # with the terminal tail (its default)
    'kalman-no-tail': dict(offset_free='kalman', terminal_tail_steps=0),
    'kalman-input': dict(offset_free='kalman', observer_disturbance='input'),
    'integral': dict(offset_free='integral'),
    'none': dict(offset_free='none'),
    'none-fixed': dict(offset_free='none', delay_source='fixed', delay_steps=0),
    'latent': dict(offset_free='latent'),
}


def config(mode):
    return MPCConfig(horizon=6, time_limit_s=0.0, **MODES[mode])


def record(model, cfg, seconds=8.0, seed=3):
    """A closed loop on the simulator (the general path driving it), as the calls into the MPC:
    ('step', kwargs) and ('notify', u).  A reference that leaves the reachable set (clipped targets,
    plans at the bounds), every 9th tracker frame dropped (a stale pose planned on again), a second
    without poses (hold, then planning again), and 0.6 s of poses delivered two ticks late (a starved
    tracker: ticks without a pose, then poses one period apart with the latency of three)."""
    from chordata_sim.simulator import Simulator
    sim = Simulator(seed=seed)
    dt = sim.tracker_period
    mpc = KoopmanMPC(model, cfg)
    mpc.lean = None
    events = []
    step, notify = mpc.step, mpc.notify_applied

    def spy_step(*args, **kw):
        events.append(('step', dict(x_tip=np.array(args[0]), ref_points=np.array(args[1]), **kw)))
        return step(*args, **kw)

    def spy_notify(u):
        events.append(('notify', np.array(u)))
        return notify(u)
    mpc.step, mpc.notify_applied = spy_step, spy_notify
    loop = ControlLoop(mpc, dt, delay_source=cfg.delay_source, delay_steps=cfg.delay_steps)
    t = np.linspace(0.0, seconds, 81)
    path = np.c_[0.06 * np.cos(t), 0.06 * np.sin(t), 0.44 - 0.02 * np.sin(0.5 * t)]
    path[40:50] = [0.3, 0.0, 0.45]                  # beyond the workspace for a while
    loop.on_reference(ReferenceTrack(t, path))
    frame, late = 0, []
    for _ in range(int(seconds / dt)):
        now = sim.t
        while late and late[0][0] <= now + 1e-9:
            _, s = late.pop(0)
            loop.on_pose(s.stamp, s.position, now)
        u, _ = loop.tick(now)
        if u is not None:
            sim.command(u)
        for s in sim.advance(dt):
            frame += 1
            if frame % 9 == 0 or 5.0 <= s.stamp < 6.0:
                continue
            if 3.0 <= s.stamp < 3.6:
                late.append((s.available + 2 * dt, s))
                continue
            loop.on_pose(s.stamp, s.position, s.available)
    return events


class Failing:
    """A solver whose solve fails (both paths ask it: solve, solve_f)."""

    def solve(self, *args, **kw):
        return QPResult(None, False, 'injected failure', 0, 0.0)

    solve_f = solve


def replay(model, cfg, events, lean=True, fail_at=(), corrupt=None):
    """The recorded calls through a fresh MPC (lean or the general path) -> per step (u, plan, report),
    and how many steps the lean path served."""
    mpc = KoopmanMPC(model, cfg)
    if not lean:
        mpc.lean = None
    served = [0]
    if mpc.lean is not None:
        real_step = mpc.lean.step

        def counted(*args, **kw):
            served[0] += 1
            return real_step(*args, **kw)
        mpc.lean.step = counted
        if corrupt is not None:
            corrupt(mpc)
    outs, solver = [], mpc.solver
    for i, (kind, arg) in enumerate(events):
        if kind == 'notify':
            mpc.notify_applied(arg)
            continue
        mpc.solver = Failing() if i in fail_at else solver
        u, rep = mpc.step(**arg)
        outs.append((u, mpc.state.plan.copy(), rep))
    return outs, served[0]


def worst(a, b):
    """The largest relative differences (commands, plans, costs) and the ticks whose reports differ."""
    du = max(float(np.max(np.abs(x[0] - y[0]))) / max(1.0, float(np.max(np.abs(y[0])))) for x, y in zip(a, b))
    dp = max(float(np.max(np.abs(x[1] - y[1]))) / max(1.0, float(np.max(np.abs(y[1])))) for x, y in zip(a, b))
    dc = max(0.0 if np.isnan(x[2].cost) and np.isnan(y[2].cost) else abs(x[2].cost - y[2].cost) / max(1.0, abs(y[2].cost))
             for x, y in zip(a, b))
    reports = [k for k, (x, y) in enumerate(zip(a, b))
               if (x[2].status, x[2].target_reachable, x[2].reference_reachable, x[2].fallback, x[2].iterations)
               != (y[2].status, y[2].target_reachable, y[2].reference_reachable, y[2].fallback, y[2].iterations)]
    return du, dp, dc, reports


@pytest.fixture(scope='module')
def model():
    return deep_model()


@pytest.fixture(scope='module')
def recordings(model):
    return {}


def recorded(model, recordings, mode):
    if mode not in recordings:
        events = record(model, config(mode))
        events.append(('step', dict(events[-1][1], x_tip=np.array([np.nan, 0.0, 0.4]))))   # a non-finite tip
        recordings[mode] = events
    return recordings[mode]


@pytest.mark.parametrize('mode', list(MODES))
def test_the_lean_step_is_the_general_step_over_a_recorded_closed_loop(model, recordings, mode):
    """The recorded loop replayed through both paths: commands and plans within 1e-9 (relative), the
    same statuses, target and reference flags and iteration counts, the same costs; with the states the
    loop really has (dropped frames, a hold, latencies from stamps, targets and plans at the bounds,
    solver failures, a non-finite tip), and the lean path serving nearly every one of them."""
    cfg = config(mode)
    events = recorded(model, recordings, mode)
    steps = [i for i, (kind, _) in enumerate(events) if kind == 'step']
    fail_at = set(steps[60:63]) | {steps[-3]}
    general, _ = replay(model, cfg, events, lean=False, fail_at=fail_at)
    lean, served = replay(model, cfg, events, fail_at=fail_at)
    du, dp, dc, reports = worst(lean, general)
    assert du < TOL and dp < TOL and dc < TOL and not reports, (mode, du, dp, dc, reports[:5])
    # what the loop covered
    kw = [arg for kind, arg in events if kind == 'step']
    reps = [r for _, _, r in general]
    assert any(not k['fresh'] for k in kw) and any(kind == 'notify' for kind, _ in events)
    assert {k['delay'] for k in kw} >= ({0} if cfg.delay_source == 'fixed' else {1, 2, 3})
    if cfg.delay_source == 'stamps':        # late poses: one period after the previous, three commands since
        assert any(k['fresh'] and k['since_previous'] == 1 and k['delay'] == 3 for k in kw)
    assert sum(r.fallback for r in reps) == len(fail_at) + 1           # the injected failures, the NaN tip
    lo, hi = KoopmanMPC(model, cfg).lo, KoopmanMPC(model, cfg).hi
    at_bounds = sum(bool(np.any((p <= lo) | (p >= hi))) for _, p, _ in general)
    assert at_bounds > 10 and sum(not r.reference_reachable for r in reps) > 5
    if cfg.offset_free == 'kalman':
        assert sum(r.target_reachable is False for r in reps) > 5       # clipped targets that miss the tip
    # not served: ticks whose state reaches past the inputs kept (the first ones; with delay_source fixed,
    # a pose planned on again more than once: the buffer keeps delay_steps + 1 inputs beyond the state's)
    planned = len(kw) - 1                                               # the NaN tip is no plan
    assert served >= 0.85 * planned, (mode, served, planned)


def _perturb(name):
    def corrupt(mpc):
        lean = mpc.lean
        for sh in lean.shapes.values():
            if name == 'G1' and sh.G1 is not None:
                sh.G1[0, :] *= 1 + 1e-6
            elif name == 'G2':
                sh.G2[-1, :] *= 1 + 1e-6            # a row of the clipped target's residual (P rhs)
                sh.G2[0, :] *= 1 + 1e-6             # and one of the QP's linear term
        if name == 'chain':
            lean.chain.layers[1][3, 5] *= 1 + 1e-6
    return corrupt


@pytest.mark.parametrize('name, mode', [('G1', 'kalman'), ('G2', 'kalman'), ('G2', 'none'), ('chain', 'none')])
def test_the_comparison_catches_a_folded_matrix_that_is_wrong(model, recordings, name, mode):
    """A row (an entry, for the encoder) of a folded matrix wrong by one part in a million: the replay
    above sees it.  (The encoder in the plain mode: the default observer trusts the encoded state a
    millionth as much as the tip, observer_encoder_noise_scale.)"""
    cfg = config(mode)
    events = recorded(model, recordings, mode)
    general, _ = replay(model, cfg, events, lean=False)
    lean, _ = replay(model, cfg, events, corrupt=_perturb(name))
    du, dp, dc, reports = worst(lean, general)
    assert max(du, dp, dc) > TOL or reports, (name, du, dp, dc)


def test_the_deep_chain_is_the_models_encoder_in_the_mpcs_coordinates(model):
    """The scaler, T and the biases folded into the layers: T phi(x) within 1e-12 of the model's own
    encode; a model it does not know (another activation, not a deep model) gets no chain."""
    mpc = KoopmanMPC(model, MPCConfig(horizon=4))
    chain = mpc._chain
    assert chain is not None
    X = np.asarray(model.denormalize_x(np.random.default_rng(5).uniform(-1.2, 1.2, (50, model.n_x))))
    z = np.empty(model.n_z)
    for x in X:
        chain.x[:] = x
        chain.encode(z)
        ref = mpc.T @ model.encode(x)
        np.testing.assert_allclose(z, ref, rtol=1e-12, atol=1e-12 * np.max(np.abs(ref)))
    assert DeepChain.of(deep_model(activation='tanh'), mpc.T) is None
    assert DeepChain.of(FakeKoopmanModel(), np.eye(8)) is None


def test_the_step_buffer_mirrors_the_state_buffer():
    """Random pushes (fresh and repeated tips, inputs past the deque's length): the arrays give what the
    StateBuffer's methods give, for every delay and count the lean step may ask for."""
    rng = np.random.default_rng(2)
    spec = StateSpec(3, 2, 0, 2, 4)
    ref, buf = StateBuffer(spec, np.full(4, 7.0), keep_inputs=3), StepBuffer(spec, np.full(4, 7.0), keep_inputs=3)
    for _ in range(40):
        if rng.random() < 0.7:
            tip, fresh = rng.normal(size=3), bool(rng.random() < 0.8)
            ref.push_tip(tip, fresh)
            buf.push_tip(tip, fresh)
        else:
            u = rng.normal(size=4)
            ref.push_input(u)
            buf.push_input(u)
        n_in, L = len(ref.inputs), buf.maxlen
        assert [list(a) for a in buf.inputs] == [list(a) for a in ref.inputs]
        if ref.tips:
            np.testing.assert_array_equal(buf.tip_rows.reshape(-1), ref.state(0)[:9])
        for d in range(n_in):
            np.testing.assert_array_equal(buf.input_rows[L - d:], np.array(ref.inputs_after(d)).reshape(-1, 4))
            for n in range(1, n_in - d + 1):
                np.testing.assert_array_equal(buf.input_rows[L - d - n:L - d][::-1], ref.inputs_before(d, n))
