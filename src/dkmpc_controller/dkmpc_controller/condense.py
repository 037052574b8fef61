"""The MPC problem of the paper's Eq. 11 as matrices: built once, only vectors change per step.

Decision variables: the inputs u_0..u_{H-1} (normalised units, n_u each).  Predicted latents
z_1..z_H follow z_{k+1} = A z_k + B u_k (+ d, an optional constant latent disturbance).

    J = sum_{k=1..H} (z_k - zr_k)' Q_k (z_k - zr_k) + sum_{k=0..H-1} (u_k - us_k)' R (u_k - us_k)
        + sum_{k=0..H-1} (u_k - u_{k-1})' S (u_k - u_{k-1}),      u_{-1} = the last applied input
    s.t. lo <= u_k <= hi

Q_H = terminal_weight * Q; us_k the input targets of offset-free MPC (targets.py; 0 without).

With a tail (MPCProblem.tail_steps N > 0) the last stage's cost is instead the cost of N more steps
with the inputs unconstrained, from the state (z_H, u_{H-1}) to the steady state (zr_H, us_{H-1}):

    (z_H - zr_H)' Q (z_H - zr_H) + W_N(z_H - zr_H, u_{H-1} - us_{H-1})      (terminal_weight times it)

W_N from N steps of the Riccati recursion of the same stage cost (tail_cost), and zr_H the whole
steady-state latent, not only its tip.  A short horizon is myopic on an arm whose slow directions
(across the thin workspace shell) pay off only after it ends; the tail makes H = 10 plan as a
horizon of H + N would, unconstrained after H, at the cost of a QP of the same size.
CondensedQP: J = 0.5 U' Hc U + f' U + c with f = F_z0 z0 + F_zr (Zr - Psi d) + F_up u_prev - 2 R Us
(- F_us us_{H-1} with a tail).
No solver and no rclpy here.
"""
from dataclasses import dataclass

import numpy as np


def clip(a, lo, hi):
    """np.clip(a, lo, hi) (the same values) as two ufunc calls: np.clip's Python wrapper costs a few
    microseconds a call, and the control step clips five times."""
    out = np.maximum(a, lo)
    return np.minimum(out, hi, out=out)


def as_diag(value, n, what):
    """A scalar or a length-n sequence -> (n,) non-negative float array; ValueError naming `what`."""
    arr = np.asarray(value, dtype=float)
    if arr.size == 1:                   # one value (a scalar or [v]) for every coordinate
        arr = np.full(n, float(arr.ravel()[0]))
    if arr.shape != (n,):
        raise ValueError(f'{what}: expected a scalar or {n} values, got shape {arr.shape}')
    if not np.all(np.isfinite(arr)) or np.any(arr < 0):
        raise ValueError(f'{what}: weights must be finite and >= 0, got {arr.tolist()}')
    return arr


@dataclass
class MPCProblem:
    """Everything constant about the QP (see the module docstring)."""

    A: np.ndarray          # (n_z, n_z)
    B: np.ndarray          # (n_z, n_u)
    q: np.ndarray          # (n_z,) diagonal of Q
    r: np.ndarray          # (n_u,) diagonal of R
    s: np.ndarray          # (n_u,) diagonal of S (input-rate penalty)
    horizon: int
    lo: np.ndarray         # (n_u,) lower input bound, normalised
    hi: np.ndarray         # (n_u,) upper input bound, normalised
    terminal_weight: float = 1.0
    tail_steps: int = 0    # > 0: the terminal cost is the tail's (module docstring; tail_cost)

    def __post_init__(self):
        self.A = np.asarray(self.A, dtype=float)
        self.B = np.asarray(self.B, dtype=float)
        nz, nu = self.B.shape
        if self.A.shape != (nz, nz):
            raise ValueError(f'A must be ({nz}, {nz}) to match B {self.B.shape}, got {self.A.shape}')
        if int(self.horizon) < 1:
            raise ValueError(f'horizon must be >= 1, got {self.horizon}')
        self.horizon = int(self.horizon)
        if np.any(self.lo > self.hi):
            raise ValueError(f'input bounds: lo > hi somewhere (lo={self.lo}, hi={self.hi})')

    @property
    def n_z(self):
        return self.A.shape[0]

    @property
    def n_u(self):
        return self.B.shape[1]

    def q_blocks(self):
        """(H, n_z): the diagonal of Q_k for k = 1..H (with a tail the last is 0: terminal() weighs z_H)."""
        qb = np.tile(self.q, (self.horizon, 1))
        qb[-1] *= 0.0 if self.tail_steps else self.terminal_weight
        return qb

    def terminal(self):
        """The tail's terminal cost matrix on (z_H - zr_H, u_{H-1} - us_{H-1}), terminal_weight times
        tail_cost's; None without a tail."""
        if not self.tail_steps:
            return None
        return self.terminal_weight * tail_cost(self.A, self.B, self.q, self.r, self.s, self.tail_steps)


def tail_cost(A, B, q, r, s, steps):
    """P ((n_z + n_u) square): x' P x is the least cost of `steps` stages after the horizon's end,
    inputs unconstrained, from x = (e_z, e_u) = (z_H - z_s, u_{H-1} - u_s), the z_H term included:

        e_z' Q e_z + min sum_{k=H..H+steps-1} e_u,k' R e_u,k + (e_u,k - e_u,k-1)' S (e_u,k - e_u,k-1)
                                               + e_z,k+1' Q e_z,k+1,      e_z,k+1 = A e_z,k + B e_u,k

    by the Riccati recursion on the state (e_z, e_u,k-1) with input e_u,k (0 steps: diag(Q, 0), the
    plain terminal weight).  A fixed number of steps, not a convergence test: a learned A may keep an
    eigenvalue at 1 that no input moves, along which an infinite tail has no finite cost."""
    nz, nu = B.shape
    Ab = np.zeros((nz + nu, nz + nu))
    Ab[:nz, :nz] = A
    Bb = np.vstack([B, np.eye(nu)])
    S = np.diag(s)
    Qb = np.zeros((nz + nu, nz + nu))                 # the stage's own state cost: e_u,k-1' S e_u,k-1
    Qb[nz:, nz:] = S
    Nb = np.vstack([np.zeros((nz, nu)), -S])          # its cross term 2 x' Nb e_u,k
    Rb = np.diag(r) + S
    M = np.zeros((nz + nu, nz + nu))                  # the cost of the next state, its z term included
    M[:nz, :nz] = np.diag(q)
    for _ in range(int(steps)):
        MB = M @ Bb
        G = Ab.T @ MB + Nb
        W = Qb + Ab.T @ M @ Ab - G @ np.linalg.solve(Rb + Bb.T @ MB, G.T)
        M = 0.5 * (W + W.T)
        M[:nz, :nz] += np.diag(q)
    return M


class CondensedQP:
    """The condensed QP 0.5 U'Hc U + f'U + c over U = [u_0; ...; u_{H-1}] (row-major (H, n_u))."""

    def __init__(self, p: MPCProblem):
        H, nz, nu = p.horizon, p.n_z, p.n_u
        self.p = p
        # Phi = [A; A^2; ...; A^H], Gamma[i, j] = A^{i-j} B (j <= i), Psi[i] = sum_{l<=i} A^l.
        powers = [np.eye(nz)]
        for _ in range(H):
            powers.append(p.A @ powers[-1])
        self.Phi = np.vstack(powers[1:])
        self.Gamma = np.zeros((H * nz, H * nu))
        for i in range(H):
            for j in range(i + 1):
                self.Gamma[i * nz:(i + 1) * nz, j * nu:(j + 1) * nu] = powers[i - j] @ p.B
        psi = []
        acc = np.zeros((nz, nz))
        for i in range(H):
            acc = acc + powers[i]
            psi.append(acc.copy())
        self.Psi = np.vstack(psi)
        self.Qb = p.q_blocks().reshape(-1)                       # (H nz,)
        self.Rb = np.tile(p.r, H)                                 # (H nu,)
        # D U - E u_prev = [u_0 - u_prev; u_1 - u_0; ...]
        self.D = np.eye(H * nu) - np.eye(H * nu, k=-nu)
        self.Sb = np.tile(p.s, H)
        GtQ = self.Gamma.T * self.Qb                              # Gamma' Qb
        self.Hc = 2.0 * (GtQ @ self.Gamma + np.diag(self.Rb) + (self.D.T * self.Sb) @ self.D)
        self.Hc = 0.5 * (self.Hc + self.Hc.T)
        self.F_z0 = 2.0 * GtQ @ self.Phi                          # (H nu, nz)
        self.F_zr = -2.0 * GtQ                                    # (H nu, H nz)
        E = np.zeros((H * nu, nu))
        E[:nu] = np.eye(nu)
        self.F_up = -2.0 * (self.D.T * self.Sb) @ E               # (H nu, nu)
        self.P = p.terminal()                                     # the tail's terminal cost, or None
        self.F_us = None
        if self.P is not None:
            # (z_H, u_{H-1}) = G U + (Phi_H z0, 0): the tail's quadratic and linear terms
            G = np.zeros((nz + nu, H * nu))
            G[:nz] = self.Gamma[-nz:]
            G[nz:, -nu:] = np.eye(nu)
            GtP = G.T @ self.P
            self.Hc += 2.0 * GtP @ G
            self.Hc = 0.5 * (self.Hc + self.Hc.T)
            self.F_z0 += 2.0 * GtP[:, :nz] @ self.Phi[-nz:]
            self.F_zr[:, -nz:] -= 2.0 * GtP[:, :nz]
            self.F_us = 2.0 * GtP[:, nz:]                          # (H nu, nu), on us_{H-1}
        self.lb = np.tile(p.lo, H)
        self.ub = np.tile(p.hi, H)

    def effective_reference(self, Zr, d=None):
        """Zr (H, n_z) -> flat Zr - Psi d (the disturbance folded into the reference)."""
        zr = np.asarray(Zr, dtype=float).reshape(-1)
        if d is not None:
            zr = zr - self.Psi @ d
        return zr

    def linear_term(self, z0, Zr, u_prev, d=None, u_ref=None):
        f = self.F_z0 @ z0 + self.F_zr @ self.effective_reference(Zr, d) + self.F_up @ u_prev
        if u_ref is not None:
            f = f - 2.0 * self.Rb * np.asarray(u_ref, dtype=float).reshape(-1)
            if self.F_us is not None:
                f = f - self.F_us @ np.asarray(u_ref, dtype=float)[-1]
        return f

    def cost(self, U, z0, Zr, u_prev, d=None, u_ref=None):
        """J of the module docstring for a plan U (H, n_u) (the paper's cost, not halved)."""
        U = np.asarray(U, dtype=float).reshape(-1)
        e = self.Phi @ z0 + self.Gamma @ U - self.effective_reference(Zr, d)
        nu = self.p.n_u
        du = U.copy()              # D U without the product: u_k - u_(k-1), u_(-1) = u_prev (bitwise)
        du[nu:] -= U[:-nu]
        du[:nu] -= u_prev
        eu = U if u_ref is None else U - np.asarray(u_ref, dtype=float).reshape(-1)
        J = float(e @ (self.Qb * e) + eu @ (self.Rb * eu) + du @ (self.Sb * du))
        if self.P is not None:
            x = np.concatenate([e[-self.p.n_z:], eu[-nu:]])
            J += float(x @ self.P @ x)
        return J

    def predict(self, U, z0, d=None):
        """Predicted latents z_1..z_H (H, n_z) for a plan U."""
        Z = self.Phi @ z0 + self.Gamma @ np.asarray(U, dtype=float).reshape(-1)
        if d is not None:
            Z = Z + self.Psi @ d
        return Z.reshape(self.p.horizon, self.p.n_z)
