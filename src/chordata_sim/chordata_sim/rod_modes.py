"""The rod's modes at rest: eigenvalues of its linearised one-step map (damping included).

The rod is first relaxed to its hanging equilibrium; the map of one time step, from positions,
director rotations, velocities and angular velocities of the free nodes and elements to the same
one step later, is differentiated by central differences, and each eigenvalue lambda gives
s = log(lambda) / dt: a frequency |Im s| / 2 pi and a damping ratio -Re s / |s|.  Bending modes
come in x/y pairs (twist and stretch modes singly); the three lowest pairs are returned.
"""
from __future__ import annotations

import numpy as np

EPS = 1e-7


def _skew(v):
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def _rot(v):
    """exp of skew(v) (Rodrigues)."""
    th = np.linalg.norm(v)
    K = _skew(v)
    if th < 1e-12:
        return np.eye(3) + K
    return np.eye(3) + np.sin(th) / th * K + (1 - np.cos(th)) / th ** 2 * K @ K


def _vec(state, ref):
    x, Q, v, w = state
    xr, Qr = ref[0], ref[1]
    rot = np.empty((3, Q.shape[2] - 1))
    for i in range(1, Q.shape[2]):
        E = Qr[:, :, i].T @ Q[:, :, i]
        rot[:, i - 1] = 0.5 * np.array([E[2, 1] - E[1, 2], E[0, 2] - E[2, 0], E[1, 0] - E[0, 1]])
    return np.concatenate([(x - xr)[:, 1:].ravel(), rot.ravel(), v[:, 1:].ravel(), w[:, 1:].ravel()])


def _perturbed(ref, k, eps):
    x, Q, v, w = (a.copy() for a in ref)
    n_x, n_r = 3 * (x.shape[1] - 1), 3 * (Q.shape[2] - 1)
    if k < n_x:
        x[k // (x.shape[1] - 1), 1 + k % (x.shape[1] - 1)] += eps
    elif k < n_x + n_r:
        j = k - n_x
        axis, i = j // (Q.shape[2] - 1), 1 + j % (Q.shape[2] - 1)
        d = np.zeros(3)
        d[axis] = eps
        Q[:, :, i] = Q[:, :, i] @ _rot(d)
    elif k < 2 * n_x + n_r:
        j = k - n_x - n_r
        v[j // (v.shape[1] - 1), 1 + j % (v.shape[1] - 1)] += eps
    else:
        j = k - 2 * n_x - n_r
        w[j // (w.shape[1] - 1), 1 + j % (w.shape[1] - 1)] += eps
    return x, Q, v, w


def linear_modes(arm, n_pairs=3):
    """(frequencies Hz (2 n_pairs,), damping ratios (2 n_pairs,)) of a RodArm at rest."""
    from .rod_arm import RodArm
    relax = RodArm(arm.config, damping_scale=1.0 / max(arm.config.arm.damping_ratio, 1e-3))
    zero = np.zeros((3, arm.n_elems - 1))
    relax.run(int(round(4.0 / relax.dt)), zero)
    ref = relax._state()
    ref[2][...] = 0.0
    ref[3][...] = 0.0
    cols = []
    n = _vec(ref, ref).size
    for k in range(n):
        out = []
        for sign in (1.0, -1.0):
            arm.set_state(_perturbed(ref, k, sign * EPS))
            arm.kappa_now = zero
            arm.run(1, zero)
            out.append(_vec(arm._state(), ref))
        cols.append((out[0] - out[1]) / (2 * EPS))
    arm.reset()
    lam = np.linalg.eigvals(np.array(cols).T)
    s = np.log(lam.astype(complex)) / arm.dt
    osc = s[s.imag > 1e-6]
    f = osc.imag / (2 * np.pi)
    zeta = -osc.real / np.abs(osc)
    order = np.argsort(f)
    f, zeta = f[order], zeta[order]
    freqs, ratios, i = [], [], 0
    while i < len(f) - 1 and len(freqs) < 2 * n_pairs:
        if abs(f[i + 1] - f[i]) <= 1e-3 * f[i]:
            freqs += [f[i], f[i + 1]]
            ratios += [zeta[i], zeta[i + 1]]
            i += 2
        else:
            i += 1
    return np.array(freqs), np.array(ratios)
