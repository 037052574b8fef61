"""The steady-state target calculation of offset-free MPC (numpy and DAQP; no ROS imports).

Given the disturbance estimate d (estimator.py) and a reference tip y_r (the MPC's tip units, the
readout's constant removed), the steady state w = (z_s, u_s) of the augmented model solves

    K w = [(I - A) z_s - B u_s;  E z_s] = [Bd d;  y_r - Cd d],        lo <= u_s <= hi

The arm has more inputs than the tip has axes, and a learned A may hold an eigenvalue at 1 (a
latent the inputs do not move at steady state), so K has many solutions: the one nearest
w_nom = (the current latent, the last input applied) is taken, w = w_nom + K^+ (rhs - K w_nom),
in closed form while u_s stays in the bounds.  Otherwise, for the horizon's last reference (the
steady state the plan ends at; the others are clipped to the bounds: they only centre the small
input weight), a small box QP, min c |K w - rhs|^2 +
|w - w_nom|^2 (c large: the equalities where they can be met, the least-squares nearest steady
state where they cannot), gives it; a target that then misses y_r by more than tol is
unreachable, and the step's report says so.

The MPC penalises (u_k - u_s,k)' R (u_k - u_s,k) instead of u_k' R u_k: at the target every term of
the cost vanishes, so a constant disturbance leaves no offset (Pannocchia & Rawlings 2003).
"""
import numpy as np


class TargetCalculator:
    def __init__(self, A, B, n_tip, lo, hi, Bd=None, Cd=None, tol=1e-3, weight=1e4):
        n_z, n_u = B.shape
        self.n_z, self.n_u, self.n_tip = n_z, n_u, n_tip
        E = np.eye(n_tip, n_z)
        self.K = np.block([[np.eye(n_z) - A, -B], [E, np.zeros((n_tip, n_u))]])
        Kp = np.linalg.pinv(self.K, rcond=1e-10)                       # (n_z + n_u, n_z + n_tip)
        self.Kp = Kp
        self.exact = np.linalg.matrix_rank(self.K) == self.K.shape[0]  # every rhs has a solution
        self.Bd = np.zeros((n_z, 0)) if Bd is None else Bd
        self.Cd = np.zeros((n_tip, 0)) if Cd is None else Cd
        # the u part of w = (I - K^+ K) w_nom + K^+ rhs, rhs = [Bd d; y - Cd d], split for speed:
        # u = Nu w_nom + Md d + My y
        N = np.eye(n_z + n_u) - Kp @ self.K
        self.Nu = np.ascontiguousarray(N[n_z:])
        self.My = np.ascontiguousarray(Kp[n_z:, n_z:])                  # (n_u, n_tip)
        self.Md = np.ascontiguousarray(Kp[n_z:, :n_z] @ self.Bd - self.My @ self.Cd)
        self.lo, self.hi, self.tol, self.weight = lo, hi, float(tol), float(weight)
        self._qp, self._sense = None, None

    def _rhs(self, y, d):
        return np.concatenate([self.Bd @ d, y - self.Cd @ d])

    def _bounded(self, rhs, w_nom):
        """min c |K w - rhs|^2 + |w - w_nom|^2 with lo <= u_s <= hi (DAQP, built on first use, warm-started
        with the previous active set)."""
        import daqp
        K, n = self.K, self.K.shape[1]
        if self._qp is None:
            self._qp = daqp.Model()
            big = np.full(self.n_z, 1e9)
            self._ub, self._lb = np.concatenate([big, self.hi]), np.concatenate([-big, self.lo])
            self._qp.setup(2.0 * (self.weight * K.T @ K + np.eye(n)), np.zeros(n), np.zeros((0, n)),
                           self._ub.copy(), self._lb.copy(), np.zeros(n, dtype=np.intc))
        f = -2.0 * (self.weight * K.T @ rhs + w_nom)
        if self._sense is not None:
            self._qp.update(f=f, sense=self._sense)
        else:
            self._qp.update(f=f)
        x, _f, flag, _info = self._qp.solve()
        if flag <= 0 or x is None:
            self._sense = None
            return np.concatenate([w_nom[:self.n_z], np.clip(w_nom[self.n_z:], self.lo, self.hi)])
        x = np.asarray(x, dtype=float)
        sense = np.zeros(n, dtype=np.intc)       # DAQP: ACTIVE = 1, LOWER = 2 (solvers.DAQPSolver)
        sense[x >= self._ub - 1e-9] = 1
        sense[x <= self._lb + 1e-9] = 3
        self._sense = sense
        return x

    def inputs(self, Y, d, z, u_nom):
        """Targets u_s (H, n_u) for reference tips Y (H, n_tip), the disturbance d, the current latent z
        and input u_nom; and whether the last target is reachable."""
        Y = np.asarray(Y, dtype=float)
        d = np.zeros(self.Bd.shape[1]) if d is None else d
        w_nom = np.concatenate([z, u_nom])
        U = (self.Nu @ w_nom + self.Md @ d) + Y @ self.My.T
        ok = self.exact
        if np.any(U[-1] < self.lo - 1e-9) or np.any(U[-1] > self.hi + 1e-9) or not ok:
            rhs = self._rhs(Y[-1], d)
            w = self._bounded(rhs, w_nom)             # the steady state the plan ends at: exact
            U[-1] = w[self.n_z:]
            ok = float(np.max(np.abs(self.K @ w - rhs))) <= self.tol
        # the horizon's other targets only centre the small input weight R: clipped, not solved (one box
        # QP a step at most instead of up to H)
        return np.clip(U, self.lo, self.hi), ok
