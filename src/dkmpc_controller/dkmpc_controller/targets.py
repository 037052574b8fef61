"""The steady-state target calculation of offset-free MPC (numpy only; no ROS imports).

Given the disturbance estimate d (estimator.py) and a reference tip y_r (the MPC's tip units, the
readout's constant removed), the steady state w = (z_s, u_s) of the augmented model solves

    K w = [(I - A) z_s - B u_s;  E z_s] = [Bd d;  y_r - Cd d],        lo <= u_s <= hi

The arm has more inputs than the tip has axes, and a learned A may hold an eigenvalue at 1 (a
latent the inputs do not move at steady state), so K has many solutions: the one nearest
w_nom = (the current latent, the last input applied) is taken, w = w_nom + K^+ (rhs - K w_nom)
(closed form, precomputed in parts).  A u_s outside the input bounds is clipped to them.  The
clipped input may still hold the reference (nine bellows reach a tip in many ways, and the nearest
solution often asks a channel below 0 kPa): the step's report says the target is unreachable only
when the steady state of the clipped input misses the reference tip by more than `tolerance` (in
the MPC's tip units), measured as the least-squares residual of the equations above with u_s fixed.

The MPC penalises (u_k - u_s,k)' R (u_k - u_s,k) instead of u_k' R u_k: at the target every term of
the cost vanishes, so a constant disturbance leaves no offset (Pannocchia & Rawlings 2003).  The
target only centres the small input weight R; the tip cost itself is the least-squares fit of the
tip within the bounds, so an unreachable reference is followed as closely as the bounds allow.
(A box QP for the exact bounded target measured the same figures on the suite at three times the
target's cost, and was dropped.)
"""
import numpy as np
from numpy.typing import ArrayLike

from .condense import clip


class TargetCalculator:
    def __init__(self, A: np.ndarray, B: np.ndarray, n_tip: int, lo: np.ndarray, hi: np.ndarray,
                 Bd: np.ndarray | None = None, Cd: np.ndarray | None = None, tolerance: float = 1e-9) -> None:
        n_z, n_u = B.shape
        self.n_z, self.n_u, self.n_tip = n_z, n_u, n_tip
        E = np.eye(n_tip, n_z)
        self.K = np.block([[np.eye(n_z) - A, -B], [E, np.zeros((n_tip, n_u))]])
        Kp = np.linalg.pinv(self.K, rcond=1e-10)                       # (n_z + n_u, n_z + n_tip)
        # every rhs has a solution when K has full row rank; otherwise the closed form is least squares
        self.exact = np.linalg.matrix_rank(self.K) == self.K.shape[0]
        Bd = np.zeros((n_z, 0)) if Bd is None else Bd
        Cd = np.zeros((n_tip, 0)) if Cd is None else Cd
        self.n_d = Bd.shape[1]
        # the u part of w = (I - K^+ K) w_nom + K^+ rhs, rhs = [Bd d; y - Cd d]: u = Nz z + Nuu u_nom + Md d + My y
        N = np.eye(n_z + n_u) - Kp @ self.K
        self.Nz, self.Nuu = np.ascontiguousarray(N[n_z:, :n_z]), np.ascontiguousarray(N[n_z:, n_z:])
        self.MyT = np.ascontiguousarray(Kp[n_z:, n_z:].T)               # (n_tip, n_u)
        self.Md = np.ascontiguousarray(Kp[n_z:, :n_z] @ Bd - Kp[n_z:, n_z:] @ Cd)
        self.lo, self.hi = lo, hi
        # the residual of K w = rhs with u fixed, least squares over z: (I - Kz Kz^+)(rhs - Ku u)
        Kz, self.Ku = self.K[:, :n_z], np.ascontiguousarray(self.K[:, n_z:])
        Kzp = np.linalg.pinv(Kz, rcond=1e-10)
        self.P = np.eye(n_z + n_tip) - Kz @ Kzp
        # latent(): z_s = z + Kz^+ (rhs - Ku u - Kz z) in parts, made once (no rhs built per step)
        self.Lz = np.ascontiguousarray(np.eye(n_z) - Kzp @ Kz)
        self.Ly, self.Lu = np.ascontiguousarray(Kzp[:, n_z:]), np.ascontiguousarray(-Kzp @ self.Ku)
        self.Bd, self.Cd, self.tolerance = Bd, Cd, float(tolerance)
        self.Ld = np.ascontiguousarray(Kzp[:, :n_z] @ Bd - Kzp[:, n_z:] @ Cd)
        self._lo_ok, self._hi_ok = lo - 1e-9, hi + 1e-9          # "inside the bounds", made once

    def inputs(self, Y: ArrayLike, d: np.ndarray | None, z: np.ndarray,
               u_nom: np.ndarray) -> tuple[np.ndarray, bool]:
        """Targets u_s (H, n_u) for reference tips Y (H, n_tip), the disturbance d, the current latent z
        and input u_nom, clipped to the bounds; and whether the last one holds its tip (within tolerance)."""
        c = self.Nz @ z + self.Nuu @ u_nom
        if self.n_d and d is not None:
            c = c + self.Md @ d
        Y = np.asarray(Y, dtype=float)
        U = c + Y @ self.MyT
        last = U[-1]
        inside = bool((last >= self._lo_ok).all() and (last <= self._hi_ok).all())
        U = clip(U, self.lo, self.hi)
        # a target inside the bounds holds its tip; a clipped one may still: its residual decides
        return U, self.exact and (inside or self.residual(U[-1], Y[-1], d) <= self.tolerance)

    def latent(self, u: np.ndarray, y: np.ndarray, d: np.ndarray | None, z: np.ndarray) -> np.ndarray:
        """The steady-state latent z_s (n_z,) of the input u held constant, with the tip y: the least-squares
        solution of K w = rhs over z_s with u fixed, nearest the current latent z (along a latent no input
        moves, z_s stays where z is)."""
        zs = self.Lz @ z + self.Ly @ y + self.Lu @ u
        if self.n_d and d is not None:
            zs += self.Ld @ d
        return zs

    def residual(self, u: np.ndarray, y: np.ndarray, d: np.ndarray | None) -> float:
        """How far the input u (n_u,) held constant is from a steady state at the tip y: the norm of
        the least-squares residual of K w = rhs over z_s (0: some steady state of u has tip y)."""
        rhs = np.concatenate([np.zeros(self.n_z), y])
        if self.n_d and d is not None:
            rhs[:self.n_z] += self.Bd @ d
            rhs[self.n_z:] -= self.Cd @ d
        return float(np.linalg.norm(self.P @ (rhs - self.Ku @ u)))
