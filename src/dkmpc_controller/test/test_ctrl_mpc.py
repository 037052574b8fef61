"""KoopmanMPC over an object with the artifact API: bounds, warm start, fallback, offset-free."""
import types

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dkmpc_controller.mpc import KoopmanMPC, MPCConfig
from dkmpc_controller.solvers import BACKENDS
from dkmpc_controller.testing.fake_model import MECHANICS, FakeKoopmanModel

LATENT = dict(cost='latent', q=[1.0], r_rate=[3.0])     # the paper's cost, as these cases were set for


def ref_line(model, H, seed=0):
    rng = np.random.default_rng(seed)
    return model.denormalize_x(rng.uniform(-1, 1, (H, model.n_x)))


@pytest.mark.parametrize('backend', BACKENDS)
def test_step_returns_bounded_kpa_and_status(backend):
    m = FakeKoopmanModel(seed=1)
    mpc = KoopmanMPC(m, MPCConfig(**MECHANICS, horizon=10, solver=backend, r=1e-4, time_limit_s=0.0))   # no timing here
    u, info = mpc.step(m.denormalize_x(np.zeros(3)), ref_line(m, 10))
    assert u.shape == (9,)
    assert np.all(u >= 0.0) and np.all(u <= 40.0)
    assert info.status.text() == 'solved' and not info.fallback
    assert info.iterations > 0 and info.step_time_s >= info.solve_time_s > 0
    assert np.isfinite(info.cost)
    assert mpc.plan_kpa().shape == (10, 9)


class RawPlans:
    """Wraps a solver: keeps the QP's own plans (before the controller's clip), from the general path's
    solve and the lean step's solve_f alike."""

    def __init__(self, solver):
        self.solver, self.plans = solver, []

    def solve(self, *args, **kw):
        res = self.solver.solve(*args, **kw)
        self.plans.append(res.U)
        return res

    def solve_f(self, *args, **kw):
        res = self.solver.solve_f(*args, **kw)
        self.plans.append(res.U)
        return res

    def __getattr__(self, name):
        return getattr(self.solver, name)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 10_000), scale=st.floats(0.1, 50.0), backend=st.sampled_from(BACKENDS))
def test_bounds_are_never_violated(seed, scale, backend):
    """Even for references far outside anything reachable (saturating every input): the QP itself
    keeps its plan in the bounds (to its tolerance; the clip only absorbs that), the command is in
    them exactly, and what the controller remembers as applied is what it sent."""
    m = FakeKoopmanModel(seed=seed % 7)
    mpc = KoopmanMPC(m, MPCConfig(**MECHANICS, horizon=5, solver=backend, r=1e-6, u_min_kpa=2.0, u_max_kpa=35.0,
                                  time_limit_s=0.0))
    mpc.solver = raw = RawPlans(mpc.solver)
    rng = np.random.default_rng(seed)
    x = m.denormalize_x(rng.uniform(-1, 1, 3))
    tol = 1e-6 if backend == 'daqp' else 5e-3          # normalised units; OSQP's eps 1e-4
    for _ in range(3):
        u, info = mpc.step(x, m.denormalize_x(scale * rng.standard_normal((5, 3))))
        assert info.status.word == 'solved', info.status
        assert np.all(raw.plans[-1] >= mpc.lo - tol) and np.all(raw.plans[-1] <= mpc.hi + tol)
        assert np.all(u >= 2.0) and np.all(u <= 35.0), (u, info.status)
        assert np.all(mpc.plan_kpa() >= 2.0) and np.all(mpc.plan_kpa() <= 35.0)
        np.testing.assert_allclose(mpc.buffer.inputs[-1], u, atol=1e-9)


@pytest.mark.parametrize('backend', BACKENDS)
def test_far_references_saturate_the_inputs_at_the_bounds(backend):
    m = FakeKoopmanModel(seed=1)
    mpc = KoopmanMPC(m, MPCConfig(**MECHANICS, horizon=5, solver=backend, r=1e-6, u_min_kpa=2.0, u_max_kpa=35.0,
                                  time_limit_s=0.0))
    u, _ = mpc.step(m.denormalize_x(np.zeros(3)), m.denormalize_x(np.tile([30.0, -30.0, 30.0], (5, 1))))
    assert np.isclose(u, 2.0, atol=0.05).any() and np.isclose(u, 35.0, atol=0.05).any(), u


def test_set_point_broadcast_and_bad_inputs_are_named():
    m = FakeKoopmanModel()
    mpc = KoopmanMPC(m, MPCConfig(**MECHANICS, horizon=4))
    u1, _ = mpc.step(np.array([0, 0, 0.4]), np.array([0.02, 0, 0.4]))
    mpc.reset()
    u2, _ = mpc.step(np.array([0, 0, 0.4]), np.tile([0.02, 0, 0.4], (4, 1)))
    np.testing.assert_allclose(u1, u2)
    with pytest.raises(ValueError, match=r'ref_points: expected \(4, 3\)'):
        mpc.step(np.zeros(3), np.zeros((3, 3)))
    with pytest.raises(ValueError, match='x_tip'):
        mpc.step(np.zeros(2), np.zeros(3))
    with pytest.raises(ValueError, match='MPCConfig.solver'):
        MPCConfig(**MECHANICS, solver='nope')                       # the config checks itself when made
    changed = MPCConfig(**MECHANICS)
    changed.solver = 'nope'
    with pytest.raises(ValueError, match='MPCConfig.solver'):       # ... and when the MPC is built from it
        KoopmanMPC(m, changed)
    with pytest.raises(ValueError, match='kalman needs cost: tip'):
        MPCConfig(cost='latent')                                    # the default observer needs the readout
    with pytest.raises(ValueError, match=r"unknown parameter 'hoirzon' \(did you mean horizon\?\)"):
        MPCConfig.from_dict({'horizon': 3, 'hoirzon': 4})


def receding(mpc, m, steps=25, seed=0):
    """A moving reference, the plant = the model's own latent dynamics read out as x."""
    iters = []
    rng = np.random.default_rng(seed)
    x = m.denormalize_x(np.zeros(3))
    t = np.arange(steps + mpc.horizon)
    path = m.denormalize_x(np.stack([0.8 * np.cos(0.15 * t), 0.8 * np.sin(0.15 * t), 0 * t], 1))
    for k in range(steps):
        u, info = mpc.step(x, path[k + 1:k + 1 + mpc.horizon])
        iters.append(info.iterations)
        z = m.A @ m.encode(x) + m.B @ m.normalize_u(u)
        x = m.decode(z) + 1e-4 * rng.standard_normal(3)
    return np.array(iters)


@pytest.mark.parametrize('backend', ['daqp', 'osqp'])
def test_shifted_warm_start_saves_iterations(backend):
    m = FakeKoopmanModel(seed=2)
    warm = receding(KoopmanMPC(m, MPCConfig(**MECHANICS, horizon=15, solver=backend, warm_start=True, r=1e-4, time_limit_s=0.0, **LATENT)), m)
    cold = receding(KoopmanMPC(m, MPCConfig(**MECHANICS, horizon=15, solver=backend, warm_start=False, r=1e-4, time_limit_s=0.0, **LATENT)), m)
    assert warm[5:].sum() < cold[5:].sum(), (warm, cold)


def test_a_late_solve_falls_back_to_the_shifted_plan():
    m = FakeKoopmanModel(seed=3)
    mpc = KoopmanMPC(m, MPCConfig(**MECHANICS, horizon=6, solver='osqp', r=1e-4, time_limit_s=0.0))
    x = m.denormalize_x(np.zeros(3))
    refs = ref_line(m, 6)
    mpc.step(x, refs)
    plan = mpc.plan_kpa()
    mpc.solver.settings.time_limit_s = 1e-9       # every solve is now late
    u, info = mpc.step(x, refs)
    assert info.fallback and info.status.text().startswith('fallback:')
    np.testing.assert_allclose(u, plan[1])
    np.testing.assert_allclose(mpc.plan_kpa(), np.vstack([plan[1:], plan[-1:]]))
    assert mpc.state.fallbacks == 1


def test_non_finite_tip_falls_back_and_first_step_holds_the_initial_input():
    m = FakeKoopmanModel(seed=4)
    mpc = KoopmanMPC(m, MPCConfig(**MECHANICS, horizon=5, u_init_kpa=12.0))
    u, info = mpc.step(np.array([np.nan, 0, 0.4]), ref_line(m, 5))
    assert info.status.text() == 'fallback: non-finite tip'
    np.testing.assert_allclose(u, 12.0)


def test_unreachable_reference_is_reported_and_commands_stay_bounded():
    m = FakeKoopmanModel(seed=5)
    mpc = KoopmanMPC(m, MPCConfig(horizon=5, offset_free='integral'))
    far = np.array([5.0, 5.0, 5.0])
    u, info = mpc.step(m.denormalize_x(np.zeros(3)), far)
    assert info.reference_reachable is False
    assert np.all((u >= 0) & (u <= 40))
    assert np.all(mpc.estimator.integral == 0)        # no wind-up towards it
    _, info = mpc.step(m.denormalize_x(np.zeros(3)), m.denormalize_x(np.zeros(3)))
    assert info.reference_reachable is True


def set_point_run(mpc, m, gain_error=0.6, steps=150):
    """Plant: the model with B scaled (a model mismatch); x read from the linear latent."""
    z = np.zeros(m.n_z)
    target = m.denormalize_x(np.array([0.3, -0.2, 0.1]))
    for _ in range(steps):
        x = m.decode(z)
        u, _ = mpc.step(x, target)
        z = m.A @ z + gain_error * m.B @ m.normalize_u(u) + 0.02
    return float(np.linalg.norm(m.decode(z) - target))


def test_offset_free_modes_remove_a_steady_state_offset():
    m = FakeKoopmanModel(n_z=3, seed=6, rho=0.8)     # z = x_n: the encoding is exact
    base = dict(horizon=10, r=1e-4, r_rate=0.0, q_scaling='none')
    plain = set_point_run(KoopmanMPC(m, MPCConfig(**base, offset_free='none')), m)
    integ = set_point_run(KoopmanMPC(m, MPCConfig(**base, offset_free='integral', integral_gain=0.2, integral_limit_m=0.1)), m)
    latent = set_point_run(KoopmanMPC(m, MPCConfig(**base, offset_free='latent', disturbance_gain=0.3)), m)
    assert plain > 1e-3
    assert integ < 0.1 * plain and latent < 0.1 * plain, (plain, integ, latent)


def test_delay_compensation_predicts_over_the_sent_inputs():
    m = FakeKoopmanModel(n_z=3, seed=7)
    mpc = KoopmanMPC(m, MPCConfig(**MECHANICS, horizon=4, delay_steps=2))
    x = m.denormalize_x(np.zeros(3))
    for _ in range(3):
        mpc.step(x, x)
    hist = list(mpc.buffer.inputs)
    assert len(hist) == 3        # delay_steps + 1 inputs remembered
    mpc.notify_applied(np.zeros(9))
    assert mpc.state.plan is None
    np.testing.assert_allclose(mpc.buffer.inputs[-1], np.zeros(9))


class ScaledLatent:
    """The same model with its latent multiplied by k: z' = k z (A the same, B times k)."""

    def __init__(self, m, k):
        self.m, self.k = m, k
        self.kind, self.model_id, self.n_x, self.n_u, self.n_z = m.kind, m.model_id + 'x', m.n_x, m.n_u, m.n_z
        self.A, self.B = m.A, k * m.B

    def encode(self, x):
        return self.k * self.m.encode(x)

    def __getattr__(self, name):
        return getattr(self.m, name)


def test_latent_q_scaling_makes_the_plan_independent_of_the_latent_scale():
    from dkmpc_controller.mpc import latent_variance
    m = FakeKoopmanModel(seed=1)
    big = ScaledLatent(m, 30.0)
    x, refs = m.denormalize_x(np.zeros(3)), ref_line(m, 6)
    cfg = dict(horizon=6, q=2.0, r=0.01, r_rate=0.5, time_limit_s=0.0, cost='latent')
    a, _ = KoopmanMPC(m, MPCConfig(**MECHANICS, **cfg)).step(x, refs)
    b, _ = KoopmanMPC(big, MPCConfig(**MECHANICS, **cfg)).step(x, refs)
    np.testing.assert_allclose(a, b, atol=1e-6)
    np.testing.assert_allclose(KoopmanMPC(m, MPCConfig(**MECHANICS, **cfg)).problem.q, 2.0 / latent_variance(m))
    c, _ = KoopmanMPC(big, MPCConfig(**MECHANICS, **cfg, q_scaling='none')).step(x, refs)
    assert np.max(np.abs(a - c)) > 1e-3          # without scaling the latent's size matters


def test_a_model_with_tip_history_gets_stacked_states():
    m = FakeKoopmanModel(n_x=6, n_z=10, x_lo=(-0.1, -0.1, 0.3) * 2, x_hi=(0.1, 0.1, 0.45) * 2)
    m.history, m.n_tip = 1, 3
    seen = []
    enc = m.encode
    m.encode = lambda X: (seen.append(np.array(X)), enc(X))[1]
    mpc = KoopmanMPC(m, MPCConfig(horizon=3, offset_free='none', cost='latent'))
    a, b = np.array([0.01, 0, 0.4]), np.array([0.02, 0, 0.4])
    refs = np.array([[0, 0, 0.41], [0, 0, 0.42], [0, 0, 0.43]])
    mpc.step(a, refs, ref_now=np.array([0, 0, 0.40]))
    np.testing.assert_allclose(seen[-2], np.r_[a, a])          # no earlier tip yet: padded
    mpc.step(b, refs, ref_now=np.array([0, 0, 0.40]))
    np.testing.assert_allclose(seen[-2], np.r_[b, a])          # newest first
    np.testing.assert_allclose(seen[-1][:, 2], [0.41, 0.42, 0.43])
    np.testing.assert_allclose(seen[-1][:, 5], [0.40, 0.41, 0.42])   # each reference with its past point
    with pytest.raises(ValueError, match=r'x_tip: expected \(3,\)'):
        mpc.step(np.zeros(6), refs)


def test_bounds_outside_the_models_training_inputs_are_refused():
    m = FakeKoopmanModel(seed=1)                                   # trained on 0-40 kPa
    with pytest.raises(ValueError, match=r"u_min_kpa / u_max_kpa = 0 / 1000 kPa are outside model .* training "
                                         r"input range \[0, 40\] kPa"):
        KoopmanMPC(m, MPCConfig(**MECHANICS, u_max_kpa=1000.0))
    KoopmanMPC(m, MPCConfig(**MECHANICS, u_max_kpa=41.0))                      # the data's extremes: within 5 %


def test_daqp_failures_say_what_they_mean():
    m = FakeKoopmanModel(seed=3)
    x = m.denormalize_x(np.zeros(3))
    mpc = KoopmanMPC(m, MPCConfig(**MECHANICS, horizon=6, r=1e-4, time_limit_s=1e-9))
    u, info = mpc.step(x, ref_line(m, 6))
    assert info.status.text() == 'fallback: daqp exitflag -7 (time limit)'      # DAQP's own limit
    np.testing.assert_allclose(u, 0.0)               # no plan yet: the input assumed applied (u_init_kpa)
    mpc = KoopmanMPC(m, MPCConfig(**MECHANICS, horizon=6, r=1e-4, max_iter=1, time_limit_s=0.0))
    _, info = mpc.step(x, ref_line(m, 6))
    assert info.status.text() == 'fallback: daqp exitflag -4 (iteration limit)', info.status


def test_a_daqp_failure_after_a_solved_step_sends_the_shifted_plan():
    m = FakeKoopmanModel(seed=3)
    x, refs = m.denormalize_x(np.zeros(3)), ref_line(m, 6)
    ok = KoopmanMPC(m, MPCConfig(**MECHANICS, horizon=6, r=1e-4, time_limit_s=0.0))
    ok.step(x, refs)
    plan = ok.plan_kpa()
    failing = KoopmanMPC(m, MPCConfig(**MECHANICS, horizon=6, r=1e-4, max_iter=1))
    failing.state = ok.state                          # the same controller state, a solver that fails
    u, info = failing.step(x, refs)
    assert info.fallback and info.status.text() == 'fallback: daqp exitflag -4 (iteration limit)'
    np.testing.assert_allclose(u, plan[1])
    np.testing.assert_allclose(failing.plan_kpa(), np.vstack([plan[1:], plan[-1:]]))


def test_the_nodes_default_20_ms_limit_turns_a_late_solve_into_a_fallback(monkeypatch):
    """A solve DAQP finishes but that took longer than the node's time_limit_s (20 ms by default)."""
    from dkmpc_controller import solvers
    from dkmpc_controller.settings import MPCNodeSettings
    cfg = MPCNodeSettings(model='m.npz', **MECHANICS).mpc_config()
    assert cfg.time_limit_s == 0.02
    m = FakeKoopmanModel(seed=3)
    x, refs = m.denormalize_x(np.zeros(3)), ref_line(m, cfg.horizon)
    mpc = KoopmanMPC(m, cfg)
    clock = [iter(np.arange(0.0, 100.0, 0.019))]      # each solve "takes" 19 ms: in time
    monkeypatch.setattr(solvers, 'time', types.SimpleNamespace(perf_counter=lambda: next(clock[0])))
    _, info = mpc.step(x, refs)
    assert info.status.text() == 'solved'
    plan = mpc.plan_kpa()
    clock[0] = iter(np.arange(0.0, 100.0, 0.021))     # 21 ms: late
    u, info = mpc.step(x, refs)
    assert info.status.text() == 'fallback: timeout 21.00 ms'
    np.testing.assert_allclose(u, plan[1])


def test_step_is_the_estimator_the_target_and_the_solve_composed():
    """The parts called by hand give the step's command and plan; solve() itself leaves the controller
    as it was (the step stores the plan and the input applied), so it can be asked again."""
    from dkmpc_controller.mpc import Plan
    m = FakeKoopmanModel(seed=7)
    cfg = MPCConfig(**MECHANICS, horizon=6, r=1e-4, time_limit_s=0.0, **LATENT)
    by_step, by_parts = KoopmanMPC(m, cfg), KoopmanMPC(m, cfg)
    x, refs = m.denormalize_x(np.full(3, 0.1)), ref_line(m, 6, seed=3)
    for _ in range(3):
        u, info = by_step.step(x, refs)
        mpc = by_parts
        R, u_prev, warm = mpc._refs(refs), mpc.last_input_n, mpc._shifted_plan()
        z_m, y_m = mpc.measure(x, None, 0, True)
        est = mpc.estimate(z_m, y_m, 0, True, True, R[0] - x)
        targets = mpc.lifted_targets(R, R[0], est, warm, 0, None, u_prev)
        plan = mpc.solve(est.z0, targets, est.d_latent, u_prev, warm)
        again = mpc.solve(est.z0, targets, est.d_latent, u_prev, warm)
        assert isinstance(plan, Plan) and plan.status.text() == 'solved' and not plan.fallback
        np.testing.assert_allclose(again.U, plan.U, atol=1e-9)
        np.testing.assert_array_equal(plan.u_kpa, u)
        assert plan.cost == pytest.approx(info.cost) and plan.iterations > 0
        mpc.keep_plan(plan.U, plan.u_kpa)             # what step() does after the solve
        np.testing.assert_allclose(mpc.plan_kpa(), by_step.plan_kpa())
    assert by_parts.state.steps == 0 and by_step.state.steps == 3


def test_a_failed_solve_is_a_fallback_plan_of_the_shifted_plan_clipped():
    m = FakeKoopmanModel(seed=3)
    mpc = KoopmanMPC(m, MPCConfig(**MECHANICS, horizon=4, r=1e-4, max_iter=1))   # DAQP stops at its first iteration
    warm = np.full((4, 9), 5.0)                                      # far outside the bounds (normalised)
    targets = mpc.lifted_targets(mpc._refs(ref_line(m, 4)), ref_line(m, 1)[0], mpc.estimate(
        *mpc.measure(m.denormalize_x(np.zeros(3)), None, 0, True), 0, True, True, np.zeros(3)),
        warm, 0, None, mpc.last_input_n)
    plan = mpc.solve(np.zeros(m.n_z), targets, None, mpc.last_input_n, warm)
    assert plan.fallback and plan.status.text() == 'fallback: daqp exitflag -4 (iteration limit)'
    np.testing.assert_array_equal(plan.U, np.clip(warm, mpc.lo, mpc.hi))
    np.testing.assert_allclose(plan.u_kpa, 40.0)
    assert np.isnan(plan.cost) and mpc.state.plan is None     # solve() stores nothing


def test_the_kalman_target_says_when_its_inputs_are_clipped():
    m = FakeKoopmanModel(seed=5)
    mpc = KoopmanMPC(m, MPCConfig(horizon=5, offset_free='kalman'))
    x = m.denormalize_x(np.zeros(3))
    est = mpc.estimate(*mpc.measure(x, None, 0, True), 0, True, True, np.zeros(3))
    warm, u_prev = mpc._shifted_plan(), mpc.last_input_n
    near = mpc.lifted_targets(mpc._refs(x), x, est, warm, 0, None, u_prev)
    far = mpc.lifted_targets(mpc._refs(x + 5.0), x + 5.0, est, warm, 0, None, u_prev)
    assert near.reachable is True and far.reachable is False
    assert np.all((far.u_ref >= mpc.lo) & (far.u_ref <= mpc.hi)) and far.Zr.shape == (5, m.n_z)
    _, info = mpc.step(x, x + 5.0)
    assert info.target_reachable is False and 'target unreachable' in info.status.text()


def test_a_plan_the_solver_leaves_outside_the_bounds_is_clipped_before_it_is_kept():
    """Within its tolerance a solver may end just outside a bound: the plan kept (the next warm start,
    plan_kpa) and the command are clipped to the bounds exactly."""
    from dataclasses import replace
    m = FakeKoopmanModel(seed=2)
    mpc = KoopmanMPC(m, MPCConfig(**MECHANICS, horizon=4, r=1e-4, time_limit_s=0.0))
    solver = mpc.solver

    class Outside:
        def solve(self, *args):
            res = solver.solve(*args)
            return replace(res, U=np.where(odd, mpc.hi + 1e-3, mpc.lo - 1e-3) * np.ones_like(res.U))

    odd = np.arange(m.n_u) % 2 == 1
    mpc.solver = Outside()
    u, info = mpc.step(m.denormalize_x(np.zeros(3)), ref_line(m, 4))
    assert info.status.text() == 'solved'
    np.testing.assert_array_equal(mpc.state.plan, np.broadcast_to(np.where(odd, mpc.hi, mpc.lo), (4, m.n_u)))
    np.testing.assert_array_equal(u, np.where(odd, 40.0, 0.0))
