"""QP backends for the MPC, behind one small interface.

Each backend is built once from an `MPCProblem` (matrices factorised or set up once) and per
step receives only vectors: the initial latent z0, the latent reference (H, n_z), the last
applied input, an optional latent disturbance d and a warm start (the shifted previous plan).

    solver = make_solver('daqp', problem, SolverSettings())
    res = solver.solve(z0, Zr, u_prev, d=None, warm_U=None, u_ref=None)   # QPResult
    res = solver.solve_f(f, warm_U=None)     # the condensed backends: the linear term itself (lean.py)

Backends:
- 'daqp'            condensed QP, box bounds, DAQP dual active-set (exact); warm start = the
                    active set of the shifted previous plan.
- 'osqp'            sparse QP over (z, u) with the dynamics as equalities (OSQP's MPC example);
                    update(q, l, u) + shifted primal warm start.
- 'osqp_condensed'  the condensed QP in OSQP (kept for comparison; slower, less accurate).
"""
import math
import time
from dataclasses import dataclass

import numpy as np

from .condense import CondensedQP, MPCProblem

BACKENDS = ('daqp', 'osqp', 'osqp_condensed')


@dataclass
class SolverSettings:
    eps_abs: float = 1e-4          # OSQP absolute / relative tolerances
    eps_rel: float = 1e-4
    max_iter: int = 4000           # OSQP iterations / DAQP active-set iterations
    check_termination: int = 5     # OSQP: check every k iterations (default 25 overshoots)
    primal_tol: float = 1e-6       # DAQP primal feasibility tolerance
    time_limit_s: float = 0.0      # per solve; 0 = none.  Over it -> the step falls back.


@dataclass
class QPResult:
    U: np.ndarray                  # (H, n_u) plan, normalised units (NOT yet clipped)
    ok: bool
    status: str
    iterations: int
    solve_time_s: float


class QPSolver:
    """Base: holds the condensed matrices every backend needs for warm starts and costs."""

    name = 'base'

    def __init__(self, problem: MPCProblem, settings: SolverSettings, condensed: CondensedQP | None = None):
        self.p = problem
        self.settings = settings
        self.c = condensed if condensed is not None else CondensedQP(problem)

    def solve(self, z0, Zr, u_prev, d=None, warm_U=None, u_ref=None) -> QPResult:
        raise NotImplementedError

    def _timed_out(self, elapsed):
        return self.settings.time_limit_s > 0 and elapsed > self.settings.time_limit_s


class DAQPSolver(QPSolver):
    name = 'daqp'
    # DAQP constraint-sense bits (daqp/include/constants.h): ACTIVE = 1, LOWER = 2.
    _ACTIVE, _LOWER = 1, 2
    # DAQP's exit flags (daqp constants.h; -7 measured with a 1 ns time_limit on daqp 0.11)
    EXIT_FLAGS = {2: 'soft optimal', 1: 'optimal', -1: 'infeasible', -2: 'cycling', -3: 'unbounded',
                  -4: 'iteration limit', -5: 'nonconvex', -6: 'overdetermined initial active set',
                  -7: 'time limit'}

    def __init__(self, problem, settings, condensed=None):
        super().__init__(problem, settings, condensed)
        import daqp
        self._daqp = daqp
        n = self.c.Hc.shape[0]
        self.model = daqp.Model()
        self._A = np.zeros((0, n))
        f0 = np.zeros(n)
        flag, _ = self.model.setup(self.c.Hc, f0, self._A, self.c.ub.copy(), self.c.lb.copy(),
                                   np.zeros(n, dtype=np.intc))
        if flag < 0:
            raise RuntimeError(f'DAQP setup failed (exitflag {flag}): the Hessian may not be positive '
                               'definite; use R > 0')
        st = {'iter_limit': int(settings.max_iter), 'primal_tol': float(settings.primal_tol)}
        if settings.time_limit_s > 0:
            st['time_limit'] = float(settings.time_limit_s)
        self.model.settings = st
        # a warm input this close to a bound starts with that bound active (made once: the bounds are fixed)
        tol = 1e-9 * max(1.0, float(np.max(np.abs(self.c.ub))))
        self._ub_near, self._lb_near = self.c.ub - tol, self.c.lb + tol

    def _sense(self, warm_U):
        u = np.asarray(warm_U, dtype=float).reshape(-1)
        # ACTIVE at the upper bound, ACTIVE | LOWER (3) at the lower: the two never both hold
        sense = np.multiply(u <= self._lb_near, self._ACTIVE | self._LOWER, dtype=np.intc)
        sense += u >= self._ub_near
        return sense

    def solve(self, z0, Zr, u_prev, d=None, warm_U=None, u_ref=None):
        return self.solve_f(self.c.linear_term(z0, Zr, u_prev, d, u_ref), warm_U)

    def solve_f(self, f, warm_U=None):
        """The solve for the linear term f (H n_u,) itself (the lean step folds it, lean.py)."""
        t0 = time.perf_counter()
        if warm_U is not None:
            self.model.update(f=f, sense=self._sense(warm_U))
        else:
            self.model.update(f=f)
        x, _fval, flag, info = self.model.solve()
        dt = time.perf_counter() - t0
        ok = flag > 0 and x is not None and math.isfinite(x.dot(x))    # |x|^2 finite: every x finite (|x| ~ 1)
        status = 'solved' if ok else f'daqp exitflag {flag} ({self.EXIT_FLAGS.get(flag, "unknown")})'
        if ok and self._timed_out(dt):
            ok, status = False, f'timeout {dt * 1e3:.2f} ms'
        U = np.asarray(x, dtype=float).reshape(self.p.horizon, self.p.n_u) if x is not None else None
        return QPResult(U, ok, status, int(info.get('iterations', 0)), dt)


class _OSQPBase(QPSolver):
    def _osqp_settings(self):
        s = self.settings
        kw = dict(verbose=False, eps_abs=s.eps_abs, eps_rel=s.eps_rel, max_iter=int(s.max_iter),
                  check_termination=int(s.check_termination), polishing=False, warm_starting=True)
        if s.time_limit_s > 0:
            kw['time_limit'] = float(s.time_limit_s)
        return kw

    def _result(self, res, dt, nvar_offset):
        status = str(res.info.status)
        x = res.x
        ok = status == 'solved' and x is not None and np.all(np.isfinite(x))
        if ok and self._timed_out(dt):
            ok, status = False, f'timeout {dt * 1e3:.2f} ms'
        U = None
        if x is not None and np.all(np.isfinite(x)):
            U = np.asarray(x[nvar_offset:], dtype=float).reshape(self.p.horizon, self.p.n_u)
        return QPResult(U, ok, status, int(res.info.iter), dt)


class OSQPSparseSolver(_OSQPBase):
    """Variables w = [z_1..z_H, u_0..u_{H-1}]; dynamics as equality rows; box rows on u."""

    name = 'osqp'

    def __init__(self, problem, settings, condensed=None):
        super().__init__(problem, settings, condensed)
        import osqp
        import scipy.sparse as sp
        H, nz, nu = problem.horizon, problem.n_z, problem.n_u
        c = self.c
        self.nZ, self.nU = H * nz, H * nu
        Pz = sp.diags(2.0 * c.Qb)
        Pu = sp.csc_matrix(2.0 * (np.diag(c.Rb) + (c.D.T * c.Sb) @ c.D))
        P = sp.block_diag([Pz, Pu], format='csc')
        # the tail's terminal cost on (z_H, u_{H-1}): the last nz of the z's, the last nu of the u's
        self.tail_idx = np.r_[self.nZ - nz:self.nZ, self.nZ + self.nU - nu:self.nZ + self.nU]
        if c.P is not None:
            i, j = np.meshgrid(self.tail_idx, self.tail_idx, indexing='ij')
            P = (P + sp.csc_matrix((2.0 * c.P.ravel(), (i.ravel(), j.ravel())), shape=P.shape)).tocsc()
        Ax = sp.eye(self.nZ) - sp.kron(sp.eye(H, k=-1), problem.A)
        Au = -sp.kron(sp.eye(H), problem.B)
        Aeq = sp.hstack([Ax, Au])
        Abox = sp.hstack([sp.csc_matrix((self.nU, self.nZ)), sp.eye(self.nU)])
        Acon = sp.vstack([Aeq, Abox], format='csc')
        self._beq = np.zeros(self.nZ)
        self.l = np.concatenate([self._beq, c.lb])
        self.u = np.concatenate([self._beq, c.ub])
        self.prob = osqp.OSQP()
        self.prob.setup(sp.triu(P, format='csc'), np.zeros(self.nZ + self.nU), Acon, self.l, self.u,
                        **self._osqp_settings())

    def solve(self, z0, Zr, u_prev, d=None, warm_U=None, u_ref=None):
        nz = self.p.n_z
        beq = np.zeros(self.nZ) if d is None else np.tile(d, self.p.horizon)
        beq[:nz] += self.p.A @ z0
        self.l[:self.nZ] = beq
        self.u[:self.nZ] = beq
        zr = np.asarray(Zr, dtype=float).reshape(-1)
        qu = self.c.F_up @ u_prev
        if u_ref is not None:
            qu = qu - 2.0 * self.c.Rb * np.asarray(u_ref, dtype=float).reshape(-1)
        q = np.concatenate([-2.0 * self.c.Qb * zr, qu])
        if self.c.P is not None:
            us = np.zeros(self.p.n_u) if u_ref is None else np.asarray(u_ref, dtype=float)[-1]
            q[self.tail_idx] -= 2.0 * self.c.P @ np.concatenate([zr[-nz:], us])
        t0 = time.perf_counter()
        self.prob.update(q=q, l=self.l, u=self.u)
        if warm_U is not None:
            Zw = self.c.predict(warm_U, z0, d).reshape(-1)
            self.prob.warm_start(x=np.concatenate([Zw, np.asarray(warm_U, dtype=float).reshape(-1)]))
        res = self.prob.solve(raise_error=False)
        return self._result(res, time.perf_counter() - t0, self.nZ)


class OSQPCondensedSolver(_OSQPBase):
    name = 'osqp_condensed'

    def __init__(self, problem, settings, condensed=None):
        super().__init__(problem, settings, condensed)
        import osqp
        import scipy.sparse as sp
        n = self.c.Hc.shape[0]
        self.prob = osqp.OSQP()
        self.prob.setup(sp.triu(sp.csc_matrix(self.c.Hc), format='csc'), np.zeros(n),
                        sp.eye(n, format='csc'), self.c.lb, self.c.ub, **self._osqp_settings())

    def solve(self, z0, Zr, u_prev, d=None, warm_U=None, u_ref=None):
        return self.solve_f(self.c.linear_term(z0, Zr, u_prev, d, u_ref), warm_U)

    def solve_f(self, f, warm_U=None):
        t0 = time.perf_counter()
        self.prob.update(q=f)
        if warm_U is not None:
            self.prob.warm_start(x=np.asarray(warm_U, dtype=float).reshape(-1))
        res = self.prob.solve(raise_error=False)
        return self._result(res, time.perf_counter() - t0, 0)


def make_solver(name, problem: MPCProblem, settings: SolverSettings | None = None,
                condensed: CondensedQP | None = None) -> QPSolver:
    settings = settings or SolverSettings()
    classes = {'daqp': DAQPSolver, 'osqp': OSQPSparseSolver, 'osqp_condensed': OSQPCondensedSolver}
    if name not in classes:
        raise ValueError(f'unknown QP solver {name!r}; choose one of {", ".join(BACKENDS)}')
    return classes[name](problem, settings, condensed)
