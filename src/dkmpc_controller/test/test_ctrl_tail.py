"""The terminal tail (condense.tail_cost): a horizon H with an N-step tail plans as a horizon of H + N
would, with the inputs unconstrained after H; every backend solves the same QP."""
import numpy as np
import pytest

from dkmpc_controller.condense import CondensedQP, MPCProblem, tail_cost
from dkmpc_controller.solvers import BACKENDS, SolverSettings, make_solver


def system(seed, nz=4, nu=2):
    rng = np.random.default_rng(seed)
    A = rng.standard_normal((nz, nz))
    A = 0.9 * A / max(abs(np.linalg.eigvals(A)))
    B = rng.standard_normal((nz, nu))
    q, r, s = rng.uniform(0.5, 2, nz), rng.uniform(1e-2, 1e-1, nu), rng.uniform(0.1, 1.0, nu)
    u_s = rng.uniform(-0.5, 0.5, nu)
    z_s = np.linalg.solve(np.eye(nz) - A, B @ u_s)         # the steady state of u_s
    return A, B, q, r, s, u_s, z_s, rng


def problem(A, B, q, r, s, H, tail, box=1e3, tw=1.0):
    nu = B.shape[1]
    return MPCProblem(A, B, q=q, r=r, s=s, horizon=H, lo=-box * np.ones(nu), hi=box * np.ones(nu),
                      terminal_weight=tw, tail_steps=tail)


def unconstrained(c, z0, Zr, u_prev, u_ref, d=None):
    return np.linalg.solve(c.Hc, -c.linear_term(z0, Zr, u_prev, d, u_ref)).reshape(-1, c.p.n_u)


def test_no_tail_is_the_plain_terminal_weight():
    A, B, q, r, s, *_ = system(0)
    P = tail_cost(A, B, q, r, s, 0)
    np.testing.assert_array_equal(P, np.diag(np.r_[q, np.zeros(B.shape[1])]))
    p = problem(A, B, q, r, s, 5, 0, tw=3.0)
    assert p.terminal() is None and CondensedQP(p).F_us is None
    np.testing.assert_array_equal(p.q_blocks()[-1], 3.0 * q)


@pytest.mark.parametrize('seed', range(3))
@pytest.mark.parametrize('H, N', [(1, 4), (3, 7), (5, 20)])
def test_the_tail_plans_as_the_longer_horizon(seed, H, N):
    """Unconstrained, with the references and input targets at the steady state after H, the first H
    inputs of horizon H with an N-step tail equal those of horizon H + N without one."""
    A, B, q, r, s, u_s, z_s, rng = system(seed)
    z0, u_prev = rng.standard_normal(A.shape[0]), rng.uniform(-1, 1, B.shape[1])
    Zr_short = np.vstack([rng.standard_normal((H - 1, A.shape[0])), z_s])   # any path, ending at z_s
    Us_short = np.vstack([rng.uniform(-0.5, 0.5, (H - 1, B.shape[1])), u_s])
    short = unconstrained(CondensedQP(problem(A, B, q, r, s, H, N)), z0, Zr_short, u_prev, Us_short)
    Zr_long = np.vstack([Zr_short, np.tile(z_s, (N, 1))])
    Us_long = np.vstack([Us_short, np.tile(u_s, (N, 1))])
    long = unconstrained(CondensedQP(problem(A, B, q, r, s, H + N, 0)), z0, Zr_long, u_prev, Us_long)
    np.testing.assert_allclose(short, long[:H], atol=1e-9)


def test_the_tail_takes_the_latent_disturbance_and_the_weight():
    """With a latent disturbance d (z+ = A z + B u + d) and its steady state, the same equivalence; the
    terminal weight scales the tail's cost."""
    A, B, q, r, s, u_s, _, rng = system(4)
    nz, H, N = A.shape[0], 3, 10
    d = 0.1 * rng.standard_normal(nz)
    z_s = np.linalg.solve(np.eye(nz) - A, B @ u_s + d)
    z0, u_prev = rng.standard_normal(nz), np.zeros(B.shape[1])
    short = unconstrained(CondensedQP(problem(A, B, q, r, s, H, N)), z0, np.tile(z_s, (H, 1)), u_prev,
                          np.tile(u_s, (H, 1)), d)
    long = unconstrained(CondensedQP(problem(A, B, q, r, s, H + N, 0)), z0, np.tile(z_s, (H + N, 1)), u_prev,
                         np.tile(u_s, (H + N, 1)), d)
    np.testing.assert_allclose(short, long[:H], atol=1e-9)
    np.testing.assert_allclose(problem(A, B, q, r, s, H, N, tw=2.5).terminal(),
                               2.5 * tail_cost(A, B, q, r, s, N), rtol=1e-12)


def test_the_cost_counts_the_tail():
    """CondensedQP.cost is J with the tail's quadratic: 0.5 U'HU + f'U differs from it by a constant, and
    the tail's term is x' P x of the terminal state's error."""
    A, B, q, r, s, u_s, z_s, rng = system(2)
    H, N = 4, 6
    c = CondensedQP(problem(A, B, q, r, s, H, N))
    z0, u_prev = rng.standard_normal(A.shape[0]), rng.uniform(-1, 1, B.shape[1])
    Zr, Us = np.vstack([rng.standard_normal((H - 1, A.shape[0])), z_s]), np.tile(u_s, (H, 1))
    f = c.linear_term(z0, Zr, u_prev, None, Us)
    quad = lambda U: 0.5 * U.reshape(-1) @ c.Hc @ U.reshape(-1) + f @ U.reshape(-1)
    U1, U2 = rng.uniform(-1, 1, (H, B.shape[1])), rng.uniform(-1, 1, (H, B.shape[1]))
    J = lambda U: c.cost(U, z0, Zr, u_prev, None, Us)
    assert quad(U1) - quad(U2) == pytest.approx(J(U1) - J(U2), rel=1e-9)
    x = np.r_[c.predict(U1, z0)[-1] - z_s, U1[-1] - u_s]
    plain = CondensedQP(problem(A, B, q, r, s, H, 0, tw=0.0)).cost(U1, z0, Zr, u_prev, None, Us)
    assert J(U1) == pytest.approx(plain + x @ tail_cost(A, B, q, r, s, N) @ x, rel=1e-10)


@pytest.mark.parametrize('backend', BACKENDS)
def test_every_backend_solves_the_tail(backend):
    """Bounds active: each backend's plan equals DAQP's on the condensed QP with the tail."""
    A, B, q, r, s, u_s, z_s, rng = system(5)
    H, N = 4, 15
    p = problem(A, B, q, r, s, H, N, box=0.3)
    c = CondensedQP(p)
    z0, u_prev = 3 * rng.standard_normal(A.shape[0]), np.zeros(B.shape[1])
    Zr, Us = np.tile(z_s, (H, 1)), np.tile(u_s, (H, 1))
    tight = SolverSettings(eps_abs=1e-8, eps_rel=1e-8, max_iter=200000)
    ref = make_solver('daqp', p, tight, c).solve(z0, Zr, u_prev, u_ref=Us)
    res = make_solver(backend, p, tight, c).solve(z0, Zr, u_prev, u_ref=Us)
    assert ref.ok and res.ok, (ref.status, res.status)
    assert np.any(np.isclose(np.abs(ref.U), 0.3))           # a bound is active
    np.testing.assert_allclose(res.U, ref.U, atol=1e-6 if backend == 'daqp' else 2e-3)
