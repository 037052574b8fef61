"""The QP of Eq. 11: every backend against an exact active-set enumeration on small problems."""
import itertools

import numpy as np
import pytest

from dkmpc_controller.condense import CondensedQP, MPCProblem, as_diag
from dkmpc_controller.solvers import BACKENDS, SolverSettings, make_solver


def small_problem(seed, nz=3, nu=2, H=3, s=0.0, box=1.0, tw=1.0):
    rng = np.random.default_rng(seed)
    A = rng.standard_normal((nz, nz))
    A = 0.95 * A / max(abs(np.linalg.eigvals(A)))
    B = rng.standard_normal((nz, nu))
    p = MPCProblem(A, B, q=rng.uniform(0.5, 2, nz), r=rng.uniform(1e-3, 1e-1, nu), s=np.full(nu, s),
                   horizon=H, lo=-box * np.ones(nu), hi=box * np.ones(nu), terminal_weight=tw)
    z0 = rng.standard_normal(nz)
    Zr = 3 * rng.standard_normal((H, nz))        # far references: several bounds active
    u_prev = rng.uniform(-1, 1, nu)
    return p, z0, Zr, u_prev


def enumerate_optimum(c: CondensedQP, f):
    """Exact box-QP optimum: try every (free / at lower / at upper) pattern, keep the best feasible."""
    n = c.Hc.shape[0]
    best, best_x = np.inf, None
    for pattern in itertools.product((0, 1, 2), repeat=n):
        pat = np.array(pattern)
        x = np.where(pat == 1, c.lb, np.where(pat == 2, c.ub, 0.0))
        free = pat == 0
        if free.any():
            Hff = c.Hc[np.ix_(free, free)]
            rhs = -(f[free] + c.Hc[np.ix_(free, ~free)] @ x[~free])
            x[free] = np.linalg.solve(Hff, rhs)
        if np.all(x >= c.lb - 1e-9) and np.all(x <= c.ub + 1e-9):
            val = 0.5 * x @ c.Hc @ x + f @ x
            if val < best:
                best, best_x = val, x
    return best_x


def rollout_cost(p, U, z0, Zr, u_prev):
    z, J, up = z0, 0.0, u_prev
    qb = p.q_blocks()
    for k in range(p.horizon):
        z = p.A @ z + p.B @ U[k]
        e = z - Zr[k]
        du = U[k] - up
        J += e @ (qb[k] * e) + U[k] @ (p.r * U[k]) + du @ (p.s * du)
        up = U[k]
    return J


@pytest.mark.parametrize('seed', range(4))
def test_condensed_cost_matches_the_rollout(seed):
    p, z0, Zr, u_prev = small_problem(seed, s=0.3, tw=2.0)
    c = CondensedQP(p)
    U = np.random.default_rng(seed + 10).uniform(-1, 1, (p.horizon, p.n_u))
    assert c.cost(U, z0, Zr, u_prev) == pytest.approx(rollout_cost(p, U, z0, Zr, u_prev), rel=1e-10)
    # and 0.5 U'HU + f'U differs from J by a constant (the same for any U)
    f = c.linear_term(z0, Zr, u_prev)
    u1, u2 = U.reshape(-1), np.zeros(U.size)
    quad = lambda u: 0.5 * u @ c.Hc @ u + f @ u
    assert quad(u1) - quad(u2) == pytest.approx(c.cost(U, z0, Zr, u_prev) - c.cost(u2, z0, Zr, u_prev), rel=1e-9)


@pytest.mark.parametrize('backend', BACKENDS)
@pytest.mark.parametrize('seed', range(5))
def test_backends_match_the_enumerated_optimum(backend, seed):
    p, z0, Zr, u_prev = small_problem(seed, s=0.05 * seed)
    c = CondensedQP(p)
    exact = enumerate_optimum(c, c.linear_term(z0, Zr, u_prev))
    n_active = int(np.sum(np.isclose(exact, c.lb) | np.isclose(exact, c.ub)))
    solver = make_solver(backend, p, SolverSettings(eps_abs=1e-7, eps_rel=1e-7, max_iter=100000), c)
    res = solver.solve(z0, Zr, u_prev)
    assert res.ok, res.status
    tol = 1e-6 if backend == 'daqp' else 2e-3
    np.testing.assert_allclose(res.U.reshape(-1), exact, atol=tol)
    assert seed > 0 or n_active > 0          # the cases do exercise active bounds


@pytest.mark.parametrize('backend', BACKENDS)
def test_unconstrained_closed_form_when_no_bound_is_active(backend):
    p, z0, Zr, u_prev = small_problem(7, H=6, s=0.1, box=1e3)
    Zr = 0.1 * Zr
    c = CondensedQP(p)
    f = c.linear_term(z0, Zr, u_prev)
    closed = np.linalg.solve(c.Hc, -f)
    assert np.all(np.abs(closed) < 1e3)
    res = make_solver(backend, p, SolverSettings(eps_abs=1e-8, eps_rel=1e-8, max_iter=100000), c).solve(z0, Zr, u_prev)
    assert res.ok
    np.testing.assert_allclose(res.U.reshape(-1), closed, atol=1e-5 if backend == 'daqp' else 1e-3)


@pytest.mark.parametrize('backend', BACKENDS)
def test_latent_disturbance_enters_the_prediction(backend):
    p, z0, Zr, u_prev = small_problem(3, box=1e3)
    c = CondensedQP(p)
    d = np.array([0.2, -0.1, 0.05])
    U = np.random.default_rng(0).uniform(-1, 1, (p.horizon, p.n_u))
    z, Zs = z0, []
    for k in range(p.horizon):
        z = p.A @ z + p.B @ U[k] + d
        Zs.append(z)
    np.testing.assert_allclose(c.predict(U, z0, d), np.array(Zs), atol=1e-12)
    s = SolverSettings(eps_abs=1e-8, eps_rel=1e-8, max_iter=100000)
    res_d = make_solver(backend, p, s, c).solve(z0, Zr, u_prev, d=d)
    closed = np.linalg.solve(c.Hc, -c.linear_term(z0, Zr, u_prev, d))
    np.testing.assert_allclose(res_d.U.reshape(-1), closed, atol=1e-5 if backend == 'daqp' else 1e-3)


def test_bad_weights_and_shapes_are_named():
    with pytest.raises(ValueError, match='q: expected a scalar or 3'):
        as_diag([1, 2], 3, 'q')
    with pytest.raises(ValueError, match='r: weights must be finite'):
        as_diag(-1.0, 2, 'r')
    with pytest.raises(ValueError, match='unknown QP solver'):
        p, *_ = small_problem(0)
        make_solver('cvx', p)
