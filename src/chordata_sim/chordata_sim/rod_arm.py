"""Chordata as one PyElastica Cosserat rod: built from SimConfig, stepped by rod_kernels.advance.

Frame ``chordata_base`` as in kinematics.py: the rod starts at the origin, clamped (node 0 and element
0 fixed), along +z (down), with its first director along +x.  Per segment s (``arm`` section):

* ``rod.elements_per_segment[s]`` elements of equal rest length; the segment's distributed mass
  spread evenly over them (nodes get half of each neighbour element), its platform a point mass at
  the segment's end node (its disc inertia m r^2 / 4 split over the two elements beside it), the
  payload a point mass at the tip node.  Section inertia m r^2 / 2 (the bellows ring).
* EI = bending stiffness x segment length (so a uniform moment M bends the segment by M / k, as
  in the PCC model); a joint's Voronoi region takes the series (harmonic) mean of its halves, and
  the first one also the clamped first element's half (else the base segment would be 1 / 22 too
  stiff).  GJ = rod.torsion_ratio EI; EA, GA from the rod section.
* The bellows of segment s act as a uniform internal moment M_s (model.ArmKinematics.actuation_force:
  r A p, the PCC model's own moment): a rest curvature M_s / EI over the segment, weighted by the
  span of each Voronoi region inside it.
* Gravity on every node mass.  Rest lengths are shortened by the stretch under the arm's own
  weight at rest, so the hanging rod is as long as the (inextensible) spine.
* Damping: Rayleigh, alpha M + beta K_b, with alpha, beta giving ``arm.damping_ratio`` at the two
  ``rod.damping_anchor_hz``; alpha decays every velocity exactly (AnalyticalLinearDamper's rule),
  beta K_b (the nodes' bending stiffness, second differences) is implicit.
"""
from __future__ import annotations

import numpy as np

from .config import N_SEGMENTS, SimConfig
from .kinematics import ArmKinematics
from .pneumatics import NS, to_ns


def rayleigh(zeta, f1_hz, f2_hz):
    """(alpha 1/s, beta s): alpha / (2 w) + beta w / 2 = zeta at both frequencies."""
    w1, w2 = 2 * np.pi * f1_hz, 2 * np.pi * f2_hz
    beta = 2.0 * zeta / (w1 + w2)
    return beta * w1 * w2, beta


class RodArm:
    """The rod, its derived arrays and its state; ``run(n, kappa_a, kappa_b)`` steps it."""

    def __init__(self, config: SimConfig, damping_scale=1.0):
        import elastica as ea

        from . import rod_kernels
        self._kernel = rod_kernels.advance
        arm, rc = config.arm, config.rod
        self.config = config
        self.dt = float(rc.time_step_s)
        self.dt_ns = to_ns(self.dt)
        if abs(self.dt_ns / NS - self.dt) > 1e-15 * max(1.0, self.dt) or self.dt_ns <= 0:
            raise ValueError(f'rod.time_step_s = {self.dt} is not a whole number of nanoseconds')
        n = np.asarray(rc.elements_per_segment, int)
        L = np.asarray(arm.segment_lengths_m, float)
        self.n_per_segment = n
        seg = np.repeat(np.arange(N_SEGMENTS), n)
        N = int(n.sum())
        self.n_elems = N
        le = (L / n)[seg]
        m_e = (np.asarray(arm.segment_mass_kg, float) / n)[seg]
        mass = np.zeros(N + 1)
        mass[:-1] += 0.5 * m_e
        mass[1:] += 0.5 * m_e
        self.segment_end_nodes = np.cumsum(n)
        for s in range(N_SEGMENTS):
            mass[self.segment_end_nodes[s]] += arm.platform_mass_kg[s]
        mass[-1] += arm.payload_kg
        tilt = np.deg2rad(arm.mount_tilt_deg)
        self.gravity = arm.gravity_mps2 * np.array([0.0, np.sin(tilt), np.cos(tilt)])
        EA, GA = float(rc.axial_stiffness_n), float(rc.shear_stiffness_n)
        # rest lengths: the rod starts at the spine's length, its rest lengths shortened so that its
        # own weight at rest stretches it to that (PyElastica: tension = EA (e - 1) / e)
        tension = np.array([mass[e + 1:].sum() for e in range(N)]) * self.gravity[2]
        rest = le * (1.0 - tension / EA)
        position = np.zeros((3, N + 1))
        position[2] = np.concatenate([[0.0], np.cumsum(le)])
        rod = ea.CosseratRod.straight_rod(
            N, np.zeros(3), np.array([0.0, 0.0, 1.0]), np.array([1.0, 0.0, 0.0]),
            float(L.sum()), 0.02, 1000.0, youngs_modulus=1e6, position=position)
        rod.rest_lengths[:] = rest
        rod.rest_voronoi_lengths[:] = 0.5 * (rest[1:] + rest[:-1])
        # inertia of the sections (bellows ring) and of the platforms (discs)
        r = np.asarray(arm.bellows_radius_m, float)
        J = np.zeros((3, 3, N))
        J[0, 0] = J[1, 1] = m_e * r[seg] ** 2 / 2
        J[2, 2] = m_e * r[seg] ** 2
        for s in range(N_SEGMENTS):
            e = self.segment_end_nodes[s] - 1
            near = [e, e + 1] if s < N_SEGMENTS - 1 else [e]
            mp = arm.platform_mass_kg[s] / len(near)
            for k in near:
                J[0, 0, k] += mp * r[s] ** 2 / 4
                J[1, 1, k] += mp * r[s] ** 2 / 4
                J[2, 2, k] += mp * r[s] ** 2 / 2
        rod.mass[:] = mass
        rod.mass_second_moment_of_inertia[:] = J
        rod.inv_mass_second_moment_of_inertia[:] = np.linalg.inv(J.transpose(2, 0, 1)).transpose(1, 2, 0)
        # bending: EI per element, series mean per Voronoi region
        EI = (np.asarray(arm.bending_stiffness_nm_per_rad, float) * L)[seg]
        lv = rod.rest_voronoi_lengths.copy()      # curvature = angle / this
        span = np.stack([0.5 * le[:-1], 0.5 * le[1:]], axis=1)      # (N-1, 2): its two halves
        span[0, 0] += 0.5 * le[0]                                   # + the clamped element's half
        compliance = span[:, 0] / EI[:-1] + span[:, 1] / EI[1:]
        EIv = lv / compliance
        B = np.zeros((3, 3, N - 1))
        B[0, 0] = B[1, 1] = EIv
        B[2, 2] = rc.torsion_ratio * EIv
        rod.bend_matrix[:] = B
        S = np.zeros((3, 3, N))
        S[0, 0] = S[1, 1] = GA
        S[2, 2] = EA
        rod.shear_matrix[:] = S
        # rest curvature per unit segment moment: (N-1, 3), kappa_j = sum_s C[j, s] M_s
        C = np.zeros((N - 1, N_SEGMENTS))
        np.add.at(C, (np.arange(N - 1), seg[:-1]), span[:, 0] / EI[:-1] / lv)
        np.add.at(C, (np.arange(N - 1), seg[1:]), span[:, 1] / EI[1:] / lv)
        self._curv_per_moment = C
        self.kinematics = ArmKinematics(config)
        self.rod = rod
        self.mass = mass
        self.weight = np.ascontiguousarray(np.outer(self.gravity, mass))
        self.fixed_pos = rod.position_collection[:, 0].copy()
        self.fixed_dir = rod.director_collection[:, :, 0].copy()
        self._rest_state = self._state()
        # damping
        self.alpha, self.beta = rayleigh(float(arm.damping_ratio) * damping_scale, *rc.damping_anchor_hz)
        self.decay = float(np.exp(-self.alpha * self.dt))
        self.chol, self.m_free = self._implicit_bending_damping(rest, lv, EIv, self.beta)
        self._zero_kappa = np.zeros((3, N - 1))
        r_ = rod
        self._arrays = (r_.position_collection, r_.volume, r_.lengths, r_.tangents, r_.radius,
                        r_.rest_lengths, r_.rest_voronoi_lengths, r_.dilatation, r_.voronoi_dilatation,
                        r_.director_collection, r_.sigma, r_.rest_sigma, r_.shear_matrix,
                        r_.internal_stress, r_.internal_forces, r_.ghost_elems_idx,
                        r_.velocity_collection, r_.bend_matrix, r_.rest_kappa, r_.kappa,
                        r_.mass_second_moment_of_inertia, r_.omega_collection, r_.internal_couple,
                        r_.dilatation_rate, r_.internal_torques, r_.ghost_voronoi_idx,
                        r_.acceleration_collection, r_.external_forces, r_.mass, r_.alpha_collection,
                        r_.inv_mass_second_moment_of_inertia, r_.external_torques)
        self.reset()

    def _implicit_bending_damping(self, le, lv, EIv, beta):
        """Banded Cholesky factor of M + dt beta K_b on the free nodes 1..N (node 0 is clamped),
        and their masses; K_b: the bending stiffness of the node positions (second differences)."""
        import scipy.linalg
        N = self.n_elems
        if beta <= 0:
            return np.zeros((3, 0)), np.zeros(0)
        D = np.zeros((N - 1, N + 1))
        for j in range(N - 1):
            D[j, j] = 1.0 / le[j] / lv[j]
            D[j, j + 1] = -(1.0 / le[j] + 1.0 / le[j + 1]) / lv[j]
            D[j, j + 2] = 1.0 / le[j + 1] / lv[j]
        K = D.T @ np.diag(EIv * lv) @ D
        A = (np.diag(self.mass) + self.dt * beta * K)[1:, 1:]
        band = np.zeros((3, N))
        for d in range(3):
            band[2 - d, d:] = np.diagonal(A, d)
        return np.ascontiguousarray(scipy.linalg.cholesky_banded(band)), self.mass[1:].copy()

    # -- state ---------------------------------------------------------------------------------
    def _state(self):
        r = self.rod
        return tuple(a.copy() for a in (r.position_collection, r.director_collection,
                                        r.velocity_collection, r.omega_collection))

    def set_state(self, state):
        r = self.rod
        for dst, src in zip((r.position_collection, r.director_collection, r.velocity_collection,
                             r.omega_collection), state):
            dst[...] = src

    def reset(self):
        self.set_state(self._rest_state)
        self.rod.rest_kappa[:] = 0.0
        self.kappa_now = self._zero_kappa.copy()

    # -- actuation and stepping ----------------------------------------------------------------
    def rest_curvature(self, peff_kpa):
        """(3, N-1) rest curvature of the bellows at effective pressures (9,) kPa."""
        M = self.kinematics.actuation_force(peff_kpa).reshape(N_SEGMENTS, 2)
        k = np.zeros((3, self.n_elems - 1))
        k[:2] = (self._curv_per_moment @ M).T
        return k

    def run(self, n_steps, kappa_end):
        """``n_steps`` steps, the rest curvature moving linearly from the present to kappa_end."""
        if n_steps <= 0:
            return
        ok = self._kernel(int(n_steps), self.dt, self.kappa_now, kappa_end, self.weight,
                          self.fixed_pos, self.fixed_dir, self.decay, self.chol, self.m_free,
                          *self._arrays)
        self.kappa_now = kappa_end
        if not ok:
            raise FloatingPointError(f'the rod diverged (time step {self.dt} s too large for '
                                     f'rod.elements_per_segment {list(self.n_per_segment)} and the '
                                     f'stiffnesses; make rod.time_step_s smaller)')

    # -- readings ------------------------------------------------------------------------------
    def tip(self):
        r = self.rod
        return r.position_collection[:, -1] + self.config.arm.tip_offset_m * r.director_collection[2, :, -1]

    def backbone(self, n_per_segment=8):
        """(3 n + 1, 3): points along the rod, the segment ends among them, base first."""
        x = self.rod.position_collection
        pts = [x[:, 0]]
        start = 0
        for ne in self.n_per_segment:
            for k in range(1, n_per_segment + 1):
                u = start + k * ne / n_per_segment
                i = min(int(np.floor(u)), x.shape[1] - 2)
                pts.append(x[:, i] + (u - i) * (x[:, i + 1] - x[:, i]))
            start += ne
        return np.array(pts)

    def velocity_norm(self):
        return float(np.abs(self.rod.velocity_collection).max())
