"""Offset-free MPC by an observer: the Kalman estimator, the target calculation, the input reference."""
import numpy as np
import pytest

from dkmpc_controller.condense import CondensedQP, MPCProblem
from dkmpc_controller.estimator import KalmanEstimator, ObserverTuning, rollout
from dkmpc_controller.mpc import KoopmanMPC, MPCConfig
from dkmpc_controller.solvers import BACKENDS, SolverSettings, make_solver
from dkmpc_controller.targets import TargetCalculator
from dkmpc_controller.testing.fake_model import FakeKoopmanModel

TIP = dict(cost='tip', horizon=10, q=[100.0], r=[1e-4], r_rate=[0.0], time_limit_s=0.0)


def set_point_run(mpc, m, target, gain_error=0.6, bias=0.02, offset_m=0.0, steps=200, noise=0.0, seed=0):
    """Plant: the model with B scaled and a constant latent push (a model mismatch); the measured tip is
    the decoded latent plus a constant offset (a calibration error) and noise.  -> the measured tips."""
    rng = np.random.default_rng(seed)
    z = np.zeros(m.n_z)
    seen = []
    for _ in range(steps):
        x = m.decode(z) + offset_m + noise * rng.standard_normal(3)
        u, info = mpc.step(x, target)
        seen.append(x)
        z = m.A @ z + gain_error * m.B @ m.normalize_u(u) + bias
    return np.array(seen), info


@pytest.mark.parametrize('case', ['model mismatch', 'calibration offset'])
def test_kalman_removes_the_offset_that_the_plain_controller_keeps(case):
    m = FakeKoopmanModel(n_z=3, seed=6, rho=0.8)          # z = x_n: the readout is exact
    target = m.denormalize_x(np.array([0.3, -0.2, 0.1]))
    plant = dict(bias=0.02) if case == 'model mismatch' else dict(bias=0.0, gain_error=1.0, offset_m=0.004)
    plain, _ = set_point_run(KoopmanMPC(m, MPCConfig(**TIP, offset_free='none')), m, target, **plant)
    kal, info = set_point_run(KoopmanMPC(m, MPCConfig(**TIP, offset_free='kalman')), m, target, **plant)
    e_plain = np.linalg.norm(plain[-1] - target)
    e_kal = np.linalg.norm(kal[-20:].mean(axis=0) - target)
    assert e_plain > 1e-3, e_plain
    assert e_kal < 1e-4, (e_plain, e_kal)
    assert info.target_reachable and info.status.word == 'solved'


def test_the_filter_smooths_the_trackers_noise():
    """At rest on a noisy measurement, the estimate moves less than the measurement (a model trusted
    more than the encoder: W small against V)."""
    m = FakeKoopmanModel(n_z=4, seed=3)
    est = KalmanEstimator(m.A, m.B, 3, 1e-8 * np.eye(4), 1e-4 * np.eye(4),
                          ObserverTuning('output', tip_noise=1e-2, output_rate=1e-5))
    rng = np.random.default_rng(1)
    zs, ms = [], []
    u0 = [np.zeros(9)]
    for _ in range(300):
        z_m = 1e-2 * rng.standard_normal(4)
        e = est.update(z_m, z_m[:3] + 1e-2 * rng.standard_normal(3), u0, [], True)
        zs.append(e.z)
        ms.append(z_m)
    assert np.std(np.array(zs)[50:]) < 0.5 * np.std(np.array(ms)[50:])


def test_the_kalman_gain_is_a_stable_observer_and_detectability_is_checked():
    m = FakeKoopmanModel(n_z=12, seed=2)
    A, B = m.A, m.B
    W, V = 1e-4 * np.eye(12), 1e-5 * np.eye(12)
    for dist in ('output', 'input', 'both', 'latent'):
        est = KalmanEstimator(A, B, 3, W, V, ObserverTuning(dist))
        closed = est.Aa - est.L @ est.Ca @ est.Aa            # the error dynamics of predict-then-correct
        assert max(abs(np.linalg.eigvals(closed))) < 1.0, dist
    with pytest.raises(ValueError, match='not detectable'):
        KalmanEstimator(A, np.hstack([B[:, :1], B[:, :1]]), 3, W, V, ObserverTuning('input'))
    with pytest.raises(ValueError, match='observer_disturbance'):
        KalmanEstimator(A, B, 3, W, V, ObserverTuning('everything'))


def test_the_gain_after_a_gap_keeps_the_observer_stable_where_the_steady_state_gain_does_not(small_models):
    """A correction n predictions after the previous one (dropped frames, a pose delivered late) takes
    the gain of the steady state's covariance predicted over n steps.  On a trained model the steady-state
    gain alone grows the estimate's error after a gap of several steps (on the demo's model the spectral
    radius of (I - L C) A^n was 1.03, 2.1 and 2.4 for n = 2, 3, 4); with gain(n) every n is stable but for
    the disturbance's integrator (1 to rounding)."""
    from dkmpc_model.models.koopman_model import load_model
    est = KoopmanMPC(load_model(small_models['deep']), MPCConfig()).estimator
    assert est.gain(1) is est.L
    Aa, Ca, eye = est.Aa, est.Ca, np.eye(len(est.Aa))
    for n in range(1, 9):
        error = (eye - est.gain(n) @ Ca) @ np.linalg.matrix_power(Aa, n)
        assert max(abs(np.linalg.eigvals(error))) < 1.0 + 1e-6, n
    assert est.gain(3) is est.gain(3)                  # made once


def test_the_latency_rollout_starts_the_plan_after_the_inputs_sent_since():
    m = FakeKoopmanModel(n_z=4, seed=3)
    est = KalmanEstimator(m.A, m.B, 3, 1e-4 * np.eye(4), 1e-5 * np.eye(4), ObserverTuning('output'))
    z = np.arange(4.0) / 10
    after = [np.full(9, 0.1), np.full(9, -0.2)]
    e = est.update(z, z[:3], [], after, True)
    np.testing.assert_allclose(e.z, z)
    np.testing.assert_allclose(e.z0, rollout(m.A, m.B, z, after))
    np.testing.assert_allclose(e.z0, m.A @ (m.A @ z + m.B @ after[0]) + m.B @ after[1])


def test_targets_reach_a_reachable_tip_and_say_when_one_is_not():
    m = FakeKoopmanModel(n_z=5, seed=4, rho=0.7)
    lo, hi = -np.ones(9), np.ones(9)
    tc = TargetCalculator(m.A, m.B, 3, lo, hi)
    G = np.eye(3, 5) @ np.linalg.solve(np.eye(5) - m.A, m.B)
    u_nom = np.full(9, 0.1)
    y = G @ np.full(9, 0.3)                                   # a tip some input in the bounds holds
    U, ok = tc.inputs(np.vstack([y, y]), None, np.zeros(5), u_nom)
    assert ok and np.all(U >= lo - 1e-9) and np.all(U <= hi + 1e-9)
    np.testing.assert_allclose(G @ U[-1], y, atol=1e-8)
    U, ok = tc.inputs(np.vstack([50 * y]), None, np.zeros(5), u_nom)   # beyond every input in the bounds
    assert not ok and np.all(U >= lo - 1e-9) and np.all(U <= hi + 1e-9)
    mpc = KoopmanMPC(m, MPCConfig(**TIP, offset_free='kalman', observer_disturbance='output'))
    _, info = mpc.step(m.denormalize_x(np.zeros(3)), m.denormalize_x(np.full(3, 40.0)))
    assert info.target_reachable is False and 'target unreachable' in info.status.text()



def test_a_clipped_target_is_unreachable_only_when_its_steady_state_misses_the_tip():
    m = FakeKoopmanModel(n_z=5, seed=4, rho=0.7)
    lo, hi = -np.ones(9), np.ones(9)
    G = np.eye(3, 5) @ np.linalg.solve(np.eye(5) - m.A, m.B)
    u = np.full(9, 0.3)
    tight, loose = (TargetCalculator(m.A, m.B, 3, lo, hi, tolerance=tol) for tol in (1e-6, 1e6))
    assert tight.residual(u, G @ u, None) < 1e-9                      # u holds its own tip
    off = G @ u + np.array([0.01, 0.0, 0.0])
    assert tight.residual(u, off, None) > 1e-3                          # ... and misses another
    # a tip beyond every input in the bounds: the clipped target misses it, and says so unless
    # the tolerance is wider than the miss
    y = np.vstack([50 * G @ u])
    assert not tight.inputs(y, None, np.zeros(5), u)[1]
    assert loose.inputs(y, None, np.zeros(5), u)[1]

def test_the_targets_latent_is_the_steady_state_of_its_input_nearest_the_current_latent():
    """TargetCalculator.latent (the tail's end): z_s = A z_s + B u + Bd d with the tip y - Cd d where u
    holds y; along a latent that no input moves (an eigenvalue 1) z_s stays where z is."""
    m = FakeKoopmanModel(n_z=5, seed=4, rho=0.7)
    A = m.A.copy()
    A[4, :], A[:, 4] = 0.0, 0.0
    A[4, 4] = 1.0                                  # latent 4: constant, unmoved by inputs, unseen by the tip
    B = m.B.copy()
    B[4] = 0.0
    Bd, Cd = np.vstack([np.eye(3), np.zeros((2, 3))]), 0.5 * np.eye(3)
    tc = TargetCalculator(A, B, 3, -np.ones(9), np.ones(9), Bd, Cd)
    d, u = np.array([0.02, -0.01, 0.03]), np.full(9, 0.3)
    z = np.array([0.1, 0.2, -0.1, 0.4, 0.7])
    zs0 = np.linalg.lstsq(np.eye(4) - A[:4, :4], B[:4] @ u + Bd[:4] @ d, rcond=None)[0]
    y = zs0[:3] + Cd @ d                           # the tip that u holds under the disturbance
    zs = tc.latent(u, y, d, z)
    np.testing.assert_allclose(zs, A @ zs + B @ u + Bd @ d, atol=1e-10)
    np.testing.assert_allclose(zs[:3] + Cd @ d, y, atol=1e-10)
    assert zs[4] == pytest.approx(z[4], abs=1e-12)


@pytest.mark.parametrize('backend', BACKENDS)
def test_the_qp_weighs_inputs_against_their_targets(backend):
    """With u_ref the input term is (u - u_ref)' R (u - u_ref): the cost matches it by hand, and a plan
    with nothing else to do follows the targets."""
    m = FakeKoopmanModel(n_z=4, seed=5)
    p = MPCProblem(m.A, m.B, np.zeros(4), np.full(9, 1.0), np.zeros(9), 3, -np.ones(9), np.ones(9))
    c = CondensedQP(p)
    u_ref = np.tile(np.linspace(-0.5, 0.5, 9), (3, 1))
    res = make_solver(backend, p, SolverSettings(eps_abs=1e-7, eps_rel=1e-7), c).solve(
        np.zeros(4), np.zeros((3, 4)), np.zeros(9), None, None, u_ref)
    np.testing.assert_allclose(res.U, u_ref, atol=1e-3)
    U = np.full((3, 9), 0.2)
    assert np.isclose(c.cost(U, np.zeros(4), np.zeros((3, 4)), np.zeros(9), None, u_ref),
                      float(np.sum((U - u_ref) ** 2)))


def test_kalman_needs_the_tip_cost_and_a_model_without_residuals_is_warned_about():
    m = FakeKoopmanModel(n_z=5, seed=1)
    with pytest.raises(ValueError, match='kalman needs cost: tip'):
        KoopmanMPC(m, MPCConfig(cost='latent', offset_free='kalman'))
    mpc = KoopmanMPC(m, MPCConfig(**TIP, offset_free='kalman'))
    assert any('residual_cov' in w for w in mpc.warnings)
