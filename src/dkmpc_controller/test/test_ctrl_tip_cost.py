"""cost: tip: the QP weighs the tip through the model's linear readout, not the whole latent."""
import numpy as np
import pytest

from dkmpc_controller.mpc import KoopmanMPC, MPCConfig
from dkmpc_controller.testing.fake_model import MECHANICS, FakeKoopmanModel, pressure_model
from dkmpc_model.models.koopman_model import KoopmanModel

TIP_COST = dict(cost='tip', horizon=6, q=[2.0], r=[0.05], r_rate=[0.5], terminal_weight=3.0,
                offset_free='none', time_limit_s=0.0)


class Rebased:
    """The same model in another latent basis z'' = M z (its readout W M^-1): the same arm."""

    def __init__(self, m, M):
        self._m, self.M, Mi = m, M, np.linalg.inv(M)
        self.A, self.B = M @ m.A @ Mi, M @ m.B
        W, b = m.tip_readout()
        self._ro = (W @ Mi, b)

    def __getattr__(self, name):
        return getattr(self._m, name)

    def encode(self, x):
        return np.asarray(self._m.encode(x)) @ self.M.T

    def tip_readout(self):
        return self._ro


def tip_cost_by_hand(m, mpc, x, R, U):
    """The tip cost of plan U (normalised) from the model's own rollout and the readout."""
    W, b = m.tip_readout()
    half = (m.x_hi - m.x_lo) / 2
    s, cfg = half.max(), mpc.cfg
    z, u_prev, J = np.asarray(m.encode(x), float), mpc.u_init_n, 0.0
    for k, u in enumerate(U):
        z = m.A @ z + m.B @ u
        tip = m.denormalize_x(W @ z + b)
        w = cfg.q[0] * (cfg.terminal_weight if k == len(U) - 1 else 1.0)
        J += w * np.sum(((tip - R[k]) / s) ** 2) + cfg.r[0] * u @ u + cfg.r_rate[0] * np.sum((u - u_prev) ** 2)
        u_prev = u
    return J


def test_the_qp_cost_is_the_tip_cost_computed_from_the_models_rollout():
    m = FakeKoopmanModel(seed=3)
    mpc = KoopmanMPC(m, MPCConfig(**TIP_COST))
    x = m.denormalize_x(np.array([0.1, -0.2, 0.3]))
    R = m.denormalize_x(np.random.default_rng(0).uniform(-0.5, 0.5, (6, 3)))
    _, info = mpc.step(x, R)
    assert info.status.word == 'solved'
    assert info.cost == pytest.approx(tip_cost_by_hand(m, mpc, x, R, mpc.state.plan), rel=1e-9)
    # and the plan is the optimum: a nudge in any direction within the bounds costs more
    rng = np.random.default_rng(1)
    for _ in range(5):
        U = np.clip(mpc.state.plan + 0.02 * rng.standard_normal(mpc.state.plan.shape), mpc.lo, mpc.hi)
        assert tip_cost_by_hand(m, mpc, x, R, U) > info.cost - 1e-12


def test_the_plan_does_not_depend_on_the_latent_basis_with_cost_tip_and_does_with_latent():
    m = FakeKoopmanModel(seed=4)
    M = np.random.default_rng(2).standard_normal((m.n_z, m.n_z)) + 3 * np.eye(m.n_z)
    x = m.denormalize_x(np.array([-0.3, 0.2, 0.0]))
    R = m.denormalize_x(np.array([0.4, -0.1, 0.2]))
    plans = {}
    for cost in ('tip', 'latent'):
        cfg = dict(TIP_COST, cost=cost, q_scaling='none')
        plans[cost] = [KoopmanMPC(model, MPCConfig(**cfg)).step(x, R)[0] for model in (m, Rebased(m, M))]
    np.testing.assert_allclose(plans['tip'][0], plans['tip'][1], atol=1e-6)
    assert np.max(np.abs(plans['latent'][0] - plans['latent'][1])) > 1e-2


def test_cost_tip_tracks_a_set_point_with_a_state_of_pressures_and_inputs():
    m = pressure_model()
    mpc = KoopmanMPC(m, MPCConfig(**dict(TIP_COST, offset_free='integral', q=[50.0])))
    target = np.array([0.02, -0.01, 0.43])
    z = m.encode(m.state_of([[0.0, 0.0, 0.445]], np.zeros(9), np.zeros((1, 9))))
    for _ in range(80):
        x = m.decode(z)
        u_new, info = mpc.step(x[:3], target, pressure=x[3:12])
        z = m.A @ z + m.B @ m.normalize_u(u_new)
    assert info.status.word == 'solved'
    assert np.linalg.norm(m.decode(z)[:3] - target) < 1e-3


def test_a_deep_model_without_a_readout_is_refused_by_name():
    rng = np.random.default_rng(0)
    mlp = lambda a, b: [(rng.normal(size=(8, a)), np.zeros(8)), (rng.normal(size=(b, 8)), np.zeros(b))]
    m = KoopmanModel.deep(mlp(3, 6), mlp(6, 3), 0.9 * np.eye(6), 0.1 * rng.normal(size=(6, 9)),
                          (np.array([-0.1, -0.1, 0.3]), np.array([0.1, 0.1, 0.45])), (np.zeros(9), np.full(9, 40.0)))
    with pytest.raises(ValueError, match=f'model {m.model_id} has no tip readout.*cost: latent'):
        KoopmanMPC(m, MPCConfig(cost='tip'))
    KoopmanMPC(m, MPCConfig(cost='latent', **MECHANICS))          # the paper's cost needs none


def test_a_model_of_the_papers_state_with_the_tip_cost_is_warned_about():
    m = FakeKoopmanModel(seed=1)                    # the tip alone
    assert "the paper's state" in KoopmanMPC(m, MPCConfig(cost='tip')).warnings[0]
    assert KoopmanMPC(m, MPCConfig(cost='latent', **MECHANICS)).warnings == []
    assert KoopmanMPC(pressure_model(), MPCConfig(cost='tip', **MECHANICS)).warnings == []


def test_q_has_one_value_or_one_per_tip_axis_with_cost_tip():
    m = FakeKoopmanModel(seed=1)
    KoopmanMPC(m, MPCConfig(cost='tip', q=[1.0, 2.0, 3.0]))
    with pytest.raises(ValueError, match='n_tip values'):
        KoopmanMPC(m, MPCConfig(cost='tip', q=[1.0] * m.n_z))
