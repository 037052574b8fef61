"""The MPC problem of the paper's Eq. 11 as matrices: built once, only vectors change per step.

Decision variables: the inputs u_0..u_{H-1} (normalised units, n_u each).  Predicted latents
z_1..z_H follow z_{k+1} = A z_k + B u_k (+ d, an optional constant latent disturbance).

    J = sum_{k=1..H} (z_k - zr_k)' Q_k (z_k - zr_k) + sum_{k=0..H-1} (u_k - us_k)' R (u_k - us_k)
        + sum_{k=0..H-1} (u_k - u_{k-1})' S (u_k - u_{k-1}),      u_{-1} = the last applied input
    s.t. lo <= u_k <= hi

Q_H = terminal_weight * Q; us_k the input targets of offset-free MPC (targets.py; 0 without).
CondensedQP: J = 0.5 U' Hc U + f' U + c with f = F_z0 z0 + F_zr (Zr - Psi d) + F_up u_prev - 2 R Us.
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
        """(H, n_z): the diagonal of Q_k for k = 1..H."""
        qb = np.tile(self.q, (self.horizon, 1))
        qb[-1] *= self.terminal_weight
        return qb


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
        return float(e @ (self.Qb * e) + eu @ (self.Rb * eu) + du @ (self.Sb * du))

    def predict(self, U, z0, d=None):
        """Predicted latents z_1..z_H (H, n_z) for a plan U."""
        Z = self.Phi @ z0 + self.Gamma @ np.asarray(U, dtype=float).reshape(-1)
        if d is not None:
            Z = Z + self.Psi @ d
        return Z.reshape(self.p.horizon, self.p.n_z)
