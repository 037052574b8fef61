"""The rod's time step as one numba loop over PyElastica's own Cosserat-rod kernels.

``advance`` does, per step, what PyElastica's ``PositionVerlet.step`` does for a rod in a
``BaseSystemCollection`` with ``OneEndFixedBC`` (node 0 and element 0 clamped), ``GravityForces``
and ``AnalyticalLinearDamper`` (uniform constant), in the same order and with the same kernels
(test_rod_plant checks the two agree to the bit), plus what that collection has not:

* the bellows as a rest curvature that moves linearly from ``kappa_a`` to ``kappa_b`` over the
  call (evaluated at each step's middle, when the internal torques are computed);
* the bending-stiffness-proportional half of a Rayleigh damping, implicit (so it has no time-step
  limit): after the mass-proportional decay the free nodes' velocities v solve
  (M + dt beta K_b) v' = M v, per axis, with the banded Cholesky factor ``chol`` (upper, in
  scipy's ``cholesky_banded`` layout, two off-diagonals) of that pentadiagonal matrix and the
  free nodes' masses ``m_free`` (rod_arm.py).

One loop of many steps avoids PyElastica's Python dispatch per step (about 4x faster: 9 against
38 us a step with 30 elements on this machine).  Compiled once; numba caches it on disk.
"""
import numba
import numpy as np
from elastica.rod.cosserat_rod import _compute_internal_forces, _compute_internal_torques, _update_accelerations
from elastica.rod.data_structures import overload_operator_kinematic_numba


@numba.njit(cache=True)
def _clamp(pos, dirs, fixed_pos, fixed_dir):
    for i in range(3):
        pos[i, 0] = fixed_pos[i]
        for j in range(3):
            dirs[i, j, 0] = fixed_dir[i, j]


@numba.njit(cache=True)
def _banded_damping(vel, chol, m_free, buf):
    """vel[:, -n:] <- (U^T U)^-1 diag(m_free) vel[:, -n:] per axis (U: upper band of width 2)."""
    n = m_free.shape[0]
    off = vel.shape[1] - n
    for i in range(3):
        for j in range(n):                   # U^T y = M v
            s = m_free[j] * vel[i, off + j]
            for k in range(max(0, j - 2), j):
                s -= chol[2 + k - j, j] * buf[k]
            buf[j] = s / chol[2, j]
        for j in range(n - 1, -1, -1):       # U x = y
            s = buf[j]
            for k in range(j + 1, min(n, j + 3)):
                s -= chol[2 + j - k, k] * vel[i, off + k]
            vel[i, off + j] = s / chol[2, j]


@numba.njit(cache=True)
def advance(n_steps, dt, kappa_a, kappa_b, weight, fixed_pos, fixed_dir, decay, chol, m_free,
            pos, vol, lengths, tangents, radius, rest_lengths, rest_voronoi_lengths, dilatation,
            voronoi_dilatation, dirs, sigma, rest_sigma, shear_matrix, internal_stress,
            internal_forces, ghost_elems_idx, vel, bend_matrix, rest_kappa, kappa, inertia, omega,
            internal_couple, dilatation_rate, internal_torques, ghost_voronoi_idx, acc, ext_f,
            mass, alpha, inv_inertia, ext_t):
    """``n_steps`` steps of ``dt``; returns False if the state stopped being finite."""
    half = 0.5 * dt
    n_nodes = pos.shape[1]
    n_elems = omega.shape[1]
    buf = np.empty(m_free.shape[0])
    for step in range(n_steps):
        frac = (step + 0.5) / n_steps
        for i in range(3):
            for k in range(rest_kappa.shape[1]):
                rest_kappa[i, k] = kappa_a[i, k] + (kappa_b[i, k] - kappa_a[i, k]) * frac
        overload_operator_kinematic_numba(half, pos, dirs, vel, omega)
        _clamp(pos, dirs, fixed_pos, fixed_dir)
        _compute_internal_forces(pos, vol, lengths, tangents, radius, rest_lengths,
                                 rest_voronoi_lengths, dilatation, voronoi_dilatation, dirs, sigma,
                                 rest_sigma, shear_matrix, internal_stress, internal_forces,
                                 ghost_elems_idx)
        _compute_internal_torques(pos, vel, tangents, lengths, rest_lengths, dirs,
                                  rest_voronoi_lengths, bend_matrix, rest_kappa, kappa,
                                  voronoi_dilatation, inertia, omega, internal_stress,
                                  internal_couple, dilatation, dilatation_rate, internal_torques,
                                  ghost_voronoi_idx)
        for i in range(3):
            for k in range(n_nodes):
                ext_f[i, k] = weight[i, k]
            for k in range(n_elems):
                ext_t[i, k] = 0.0
        _update_accelerations(acc, internal_forces, ext_f, mass, alpha, inv_inertia,
                              internal_torques, ext_t, dilatation)
        for i in range(3):
            for k in range(n_nodes):
                vel[i, k] += dt * acc[i, k]
            for k in range(n_elems):
                omega[i, k] += dt * alpha[i, k]
            vel[i, 0] = 0.0
            omega[i, 0] = 0.0
            for k in range(n_nodes):
                vel[i, k] *= decay
            for k in range(n_elems):
                omega[i, k] *= decay
        if m_free.shape[0] > 0:
            _banded_damping(vel, chol, m_free, buf)
        overload_operator_kinematic_numba(half, pos, dirs, vel, omega)
        _clamp(pos, dirs, fixed_pos, fixed_dir)
    for i in range(3):
        for k in range(n_nodes):
            if not np.isfinite(pos[i, k]):
                return False
    return True
