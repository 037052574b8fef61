"""Kinematics and statics of the Chordata arm (plain numpy, batched over leading axes).

Frame ``chordata_base``: origin at the centre of the base plate, z along the arm's axis at
rest pointing down (towards the tip), x towards the first bellows of the base segment, y = z
cross x.  The arm hangs straight down (gravity along +z) unless ``arm.mount_tilt_deg`` tilts it.

Configuration ``q`` (..., 6): per segment s the bending rotation vector
``w_s = (q[2s], q[2s+1])`` of the segment's end platform relative to its base platform,
expressed in the segment's base frame (it lies in that frame's xy plane: no twist).  Its norm is
the bending angle theta of that segment; the backbone is a circular arc of fixed length L
(piecewise constant curvature, inextensible spine).  Then, with a = sin(theta)/theta and
b = (1 - cos(theta))/theta^2 (smooth, series near 0):

    end position  p = L * (b * (w_y, -w_x, 0) + a * e_z)
    end rotation  R = I + a [w]x + b [w]x^2     (Rodrigues)

Statics: each bellows (area A, at radius r, angle psi) pushes its platform away from the base
with A * p; about the central pivot that is a moment r A p (sin psi, -cos psi), so pressurising a
bellows bends the segment away from it and equal pressures cancel.  The spine and the bellows
walls resist with k (1 + beta pbar/pmax)(1 + c theta^2) w.  Gravity acts on a lumped mass at
the middle of each arc, on each platform and on the payload at the tip: its generalised force
couples the segments and depends on the whole configuration.
"""
from __future__ import annotations

import numpy as np

from .config import N_CHANNELS, N_SEGMENTS, SimConfig

_FD_STEP = 1e-6   # rad, central differences of the gravitational potential


def _ab(th2):
    """a = sin(t)/t, b = (1-cos t)/t^2 for t^2 = th2 (arrays), without cancellation:
    b = 2 sin(t/2)^2 / t^2, and a tiny offset makes t = 0 give the limits 1 and 1/2 exactly."""
    th = np.sqrt(th2) + 1e-30
    s = np.sin(0.5 * th) / th
    return np.sin(th) / th, 2.0 * s * s


def segment_transform(w, length):
    """Rotation (..., 3, 3) and end position (..., 3) of PCC segments with bending vectors
    w (..., 2) and lengths broadcasting against w[..., 0]."""
    wx, wy = w[..., 0], w[..., 1]
    th2 = wx * wx + wy * wy
    a, b = _ab(th2)
    bxy = b * wx * wy
    aw_x, aw_y = a * wx, a * wy
    R = np.empty(w.shape[:-1] + (9,))
    R[..., 0] = 1.0 + b * (wx * wx - th2)
    R[..., 1] = bxy
    R[..., 2] = aw_y
    R[..., 3] = bxy
    R[..., 4] = 1.0 + b * (wy * wy - th2)
    R[..., 5] = -aw_x
    R[..., 6] = -aw_y
    R[..., 7] = aw_x
    R[..., 8] = 1.0 - b * th2
    R = R.reshape(w.shape[:-1] + (3, 3))
    bl = b * length
    p = np.empty(w.shape[:-1] + (3,))
    p[..., 0] = bl * wy
    p[..., 1] = -bl * wx
    p[..., 2] = a * length
    return R, p


class ArmKinematics:
    """Geometry, masses and static forces of the arm for one SimConfig (immutable)."""

    def __init__(self, config: SimConfig):
        arm, pn = config.arm, config.pneumatics
        self.config = config
        self.lengths = np.asarray(arm.segment_lengths_m, float)
        self._len_full_half = np.concatenate([self.lengths, 0.5 * self.lengths])
        self.total_length = float(self.lengths.sum())
        self.tip_offset = float(arm.tip_offset_m)
        # lumped masses: [mid_0, end_0, mid_1, end_1, mid_2, end_2, tip]
        m = []
        for s in range(N_SEGMENTS):
            m += [arm.segment_mass_kg[s], arm.platform_mass_kg[s]]
        m.append(arm.payload_kg)
        self.masses = np.asarray(m, float)
        tilt = np.deg2rad(arm.mount_tilt_deg)
        # gravity in the base frame: +z when hanging, towards +y as the mount tilts about x
        self.gravity = arm.gravity_mps2 * np.array([0.0, np.sin(tilt), np.cos(tilt)])
        self.p_max_pa = pn.pressure_max_kpa * 1e3
        # actuation: moment (6,) = B_act (6, 9) @ p_eff (Pa)
        self.B_act = np.zeros((2 * N_SEGMENTS, N_CHANNELS))
        for s in range(N_SEGMENTS):
            gain = arm.bellows_radius_m[s] * arm.bellows_area_m2[s]
            for j in range(3):
                psi = np.deg2rad(arm.bellows_phase_deg[s]) + j * 2.0 * np.pi / 3.0
                self.B_act[2 * s, 3 * s + j] = gain * np.sin(psi)
                self.B_act[2 * s + 1, 3 * s + j] = -gain * np.cos(psi)
        self.k0 = np.asarray(arm.bending_stiffness_nm_per_rad, float)
        self.c_stiff = float(arm.stiffening_per_rad2)
        self.beta = float(arm.pressure_stiffening)
        self._beta_per_kpa = self.beta / pn.pressure_max_kpa
        self._pair_sum = np.kron(np.eye(N_SEGMENTS), np.ones((2, 1)))          # (6, 3)
        self._triple_mean = np.kron(np.eye(N_SEGMENTS), np.ones((3, 1))) / 3.0  # (9, 3)
        self._seg_of_coord = np.repeat(np.arange(N_SEGMENTS), 2)
        # rotational inertia of the lumped bodies about transverse axes (rod, disc)
        self.inertia_mid = np.asarray(arm.segment_mass_kg) * self.lengths ** 2 / 12.0
        self.inertia_end = np.asarray(arm.platform_mass_kg) * np.asarray(arm.bellows_radius_m) ** 2 / 4.0
        # per segment: the mass at its arc middle, and the mass its end platform carries
        self._m_mid = self.masses[0:-1:2].copy()
        self._m_carried = np.array([self.masses[2 * s + 1:].sum() for s in range(N_SEGMENTS)])
        self._Y_tip = self.masses[-1] * self.tip_offset * np.array([0.0, 0.0, 1.0])
        self._m_mid3 = self._m_mid[:, None, None]
        self._m_carried3 = self._m_carried[:, None, None]
        self._seg_fd = np.array([[0, 0], [1, 0], [-1, 0], [0, 1], [0, -1]], float) * _FD_STEP
        self._len_var = np.concatenate([np.repeat(self.lengths[:, None], 5, axis=1),
                                        np.repeat(0.5 * self.lengths[:, None], 5, axis=1)], axis=1)
        # finite-difference perturbations of q for the gravitational generalised force
        self._fd = np.concatenate([np.eye(6), -np.eye(6)]) * _FD_STEP

    # -- kinematics ---------------------------------------------------------------------------
    def frames(self, q):
        """Base origin and segment ends: positions (..., 4, 3) and rotations (..., 4, 3, 3)."""
        q = np.asarray(q, float)
        w = q.reshape(q.shape[:-1] + (N_SEGMENTS, 2))
        Rl, pl = segment_transform(w, self.lengths)
        R = np.broadcast_to(np.eye(3), q.shape[:-1] + (3, 3))
        o = np.zeros(q.shape[:-1] + (3,))
        Rs, os_ = [R], [o]
        for s in range(N_SEGMENTS):
            o = o + (R @ pl[..., s, :, None])[..., 0]
            R = R @ Rl[..., s, :, :]
            Rs.append(R)
            os_.append(o)
        return np.stack(os_, axis=-2), np.stack(Rs, axis=-3)

    def mass_points(self, q):
        """Positions (..., 7, 3) of the lumped masses (arc middles, platforms, tip)."""
        q = np.asarray(q, float)
        w = q.reshape(q.shape[:-1] + (N_SEGMENTS, 2))
        # the arc middle of a PCC segment is the PCC segment of half the angle and length
        Rl, pl = segment_transform(np.concatenate([w, 0.5 * w], axis=-2), self._len_full_half)
        pts = []
        R = None
        o = None
        for s in range(N_SEGMENTS):
            if R is None:
                pts.append(pl[..., N_SEGMENTS, :])
                o = pl[..., 0, :]
                R = Rl[..., 0, :, :]
            else:
                pts.append(o + (R @ pl[..., N_SEGMENTS + s, :, None])[..., 0])
                o = o + (R @ pl[..., s, :, None])[..., 0]
                R = R @ Rl[..., s, :, :]
            pts.append(o)
        pts.append(o + self.tip_offset * R[..., :, 2])
        return np.stack(pts, axis=-2)

    def tip(self, q):
        """Tip (marker) position (..., 3) in m."""
        return self.mass_points(q)[..., -1, :]

    def backbone(self, q, n_per_segment=8):
        """Points along the backbone (..., 3 * n_per_segment + 1, 3), base first."""
        q = np.asarray(q, float)
        shp = q.shape[:-1]
        R = np.broadcast_to(np.eye(3), shp + (3, 3))
        o = np.zeros(shp + (3,))
        pts = [o]
        fr = np.arange(1, n_per_segment + 1) / n_per_segment
        for s in range(N_SEGMENTS):
            w = q[..., None, 2 * s:2 * s + 2] * fr[:, None]
            _, pl = segment_transform(w, self.lengths[s] * fr)
            pts.append(o[..., None, :] + np.einsum('...ij,...kj->...ki', R, pl))
            Rl, pe = segment_transform(q[..., 2 * s:2 * s + 2], self.lengths[s])
            o = o + np.einsum('...ij,...j->...i', R, pe)
            R = R @ Rl
        return np.concatenate([pts[0][..., None, :]] + pts[1:], axis=-2)

    # -- statics ------------------------------------------------------------------------------
    def potential(self, q):
        """Gravitational potential energy (...,) in J (zero at the base)."""
        return -np.einsum('...k,k->...', self.mass_points(q) @ self.gravity, self.masses)

    def gravity_force(self, q):
        """Generalised gravitational force -dU/dq (..., 6) in N m."""
        q = np.asarray(q, float)
        return self.gravity_force_single(q) if q.ndim == 1 else self.gravity_force_reference(q)

    def gravity_force_reference(self, q):
        """-dU/dq (..., 6) by central differences of the whole potential (batched)."""
        q = np.asarray(q, float)
        U = self.potential(q[..., None, :] + self._fd)
        return -(U[..., :6] - U[..., 6:]) / (2.0 * _FD_STEP)

    def gravity_force_single(self, q):
        """Generalised gravitational force -dU/dq (6,) in N m for one configuration q (6,).

        Everything distal to segment s rides on its end frame, so only segment s's own
        transform depends on w_s: dU/dw_s = -d/dw_s [ g_s . (m_mid pm_s(w) + M_s p_s(w) +
        R_s(w) Y_s) ], with g_s gravity in the base frame of s, M_s the mass carried by the end
        platform of s and Y_s its first moment in the end frame.  That derivative is taken by
        central differences of the segment transforms alone (one batched call)."""
        q = np.asarray(q, float)
        w = q.reshape(N_SEGMENTS, 2)
        # variants per segment: nominal, +x, -x, +y, -y; full arcs then half arcs (midpoints)
        W = w[:, None, :] + self._seg_fd                                   # (3, 5, 2)
        R, p = segment_transform(np.concatenate([W, 0.5 * W], axis=1), self._len_var)   # (3, 10, ...)
        Rn, pn = R[:, 0], p[:, 0]
        # gravity in each segment's base frame: g_0 = g, g_{s+1} = R_s^T g_s
        G = np.empty((N_SEGMENTS, 3))
        G[0] = self.gravity
        for s in range(N_SEGMENTS - 1):
            G[s + 1] = G[s] @ Rn[s]                                        # R_s^T g_s
        # first mass moments Y_s of what the end platform of s carries, in its end frame
        Yv = np.empty((N_SEGMENTS, 3))
        Y = self._Y_tip
        Yv[-1] = Y
        for s in range(N_SEGMENTS - 1, 0, -1):
            # about the end of s-1: the midpoint of s, the mass at the end of s and beyond
            Y = self._m_mid[s] * p[s, 5] + self._m_carried[s] * pn[s] + Rn[s] @ Y
            Yv[s - 1] = Y
        X = (self._m_mid3 * p[:, 5:] + self._m_carried3 * p[:, :5]
             + (R[:, :5] @ Yv[:, None, :, None])[..., 0])                   # (3, 5, 3)
        f = (X @ G[:, :, None])[..., 0]                                    # (3, 5): g . X
        dfx = (f[:, 1] - f[:, 2]) / (2.0 * _FD_STEP)
        dfy = (f[:, 3] - f[:, 4]) / (2.0 * _FD_STEP)
        return np.stack([dfx, dfy], axis=-1).reshape(6)

    def elastic_force(self, q, p_eff_kpa):
        """Restoring moment (..., 6) of spine and bellows walls, nonlinear in q and pressure:
        k0 (1 + beta pbar / pmax)(1 + c theta^2) w per segment (pbar: its mean pressure)."""
        q = np.asarray(q, float)
        th2 = (q * q) @ self._pair_sum                        # (..., 3)
        pbar = np.asarray(p_eff_kpa, float) @ self._triple_mean   # (..., 3) kPa
        k = self.k0 * (1.0 + self._beta_per_kpa * pbar) * (1.0 + self.c_stiff * th2)
        return k[..., self._seg_of_coord] * q

    def actuation_force(self, p_eff_kpa):
        """Bellows moments (..., 6) in N m for effective pressures (..., 9) in kPa."""
        return np.asarray(p_eff_kpa, float) @ self.B_act.T * 1e3

    def residual(self, q, p_eff_kpa):
        """Net static generalised force (..., 6): zero at equilibrium."""
        return self.actuation_force(p_eff_kpa) + self.gravity_force(q) - self.elastic_force(q, p_eff_kpa)

    def stiffness(self, q, p_eff_kpa, eps=1e-6):
        """-d residual / dq (..., 6, 6) by central differences."""
        q = np.asarray(q, float)
        d = np.eye(6) * eps
        p = np.asarray(p_eff_kpa, float)[..., None, :]
        rp = self.residual(q[..., None, :] + d, p)
        rm = self.residual(q[..., None, :] - d, p)
        return -np.swapaxes(rp - rm, -1, -2) / (2 * eps)

    def equilibrium(self, p_eff_kpa, q0=None, tol=1e-9, max_iter=50):
        """Static configuration (..., 6) for effective pressures (..., 9) (damped Newton)."""
        p = np.asarray(p_eff_kpa, float)
        q = np.zeros(p.shape[:-1] + (6,)) if q0 is None else np.array(q0, float)
        for _ in range(max_iter):
            r = self.residual(q, p)
            if np.max(np.abs(r)) < tol:
                break
            K = self.stiffness(q, p)
            dq = np.linalg.solve(K, r[..., None])[..., 0]
            # limit the step to 0.2 rad per coordinate (keeps Newton inside the basin)
            scale = np.minimum(1.0, 0.2 / np.maximum(np.max(np.abs(dq), axis=-1, keepdims=True), 1e-300))
            q = q + scale * dq
        else:
            raise RuntimeError(f'static equilibrium did not converge (residual {np.max(np.abs(r)):.3g} N m)')
        return q

    def mass_matrix(self, q):
        """Generalised mass matrix (6, 6) at configuration q (6,): translational part exact
        (numerical Jacobians of the lumped masses), rotational part in the small-angle form."""
        q = np.asarray(q, float)
        eps = 1e-6
        d = np.eye(6) * eps
        J = (self.mass_points(q + d) - self.mass_points(q - d)) / (2 * eps)   # (6 dq, 7, 3)
        M = np.einsum('k,akx,bkx->ab', self.masses, J, J)
        for s in range(N_SEGMENTS):
            for _body, inertia, frac in (('mid', self.inertia_mid[s], 0.5), ('end', self.inertia_end[s], 1.0)):
                Jw = np.zeros((2, 6))
                for j in range(s):
                    Jw[:, 2 * j:2 * j + 2] = np.eye(2)
                Jw[:, 2 * s:2 * s + 2] = frac * np.eye(2)
                M += inertia * Jw.T @ Jw
        return 0.5 * (M + M.T)
