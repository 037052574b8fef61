"""A stable lifted model: project the latent dynamics A onto spectral radius <= 1 (numpy only).

The deep model's A is learnt freely (it starts at the identity) and can end slightly unstable
(spectral radius 1.0005 measured on the simulator bags): rolled out over long horizons its
predictions then grow without bound. ``project_stable`` moves every eigenvalue of modulus above
``max_radius`` radially onto that circle and keeps the eigenvectors (A = V diag(lambda) V^-1, so
the stable modes are unchanged); conjugate pairs stay conjugate, so A stays real. Should the
eigenvectors be too ill-conditioned for that, the whole matrix is scaled by max_radius / rho. The
result is checked, and scaled down by the remaining excess if rounding left it above the limit.
"""
import numpy as np


def spectral_radius(A):
    A = np.asarray(A, dtype=np.float64)
    return float(np.max(np.abs(np.linalg.eigvals(A)))) if A.size else 0.0


def project_stable(A, max_radius=1.0, max_cond=1e8):
    """(A' with spectral radius <= max_radius, info dict). A' is A itself when A is already stable."""
    A = np.asarray(A, dtype=np.float64)
    rho = spectral_radius(A)
    info = {'spectral_radius_trained': rho, 'max_radius': float(max_radius), 'projected': False,
            'method': 'none', 'eigenvalues_moved': 0}
    if rho <= max_radius:
        return A.copy(), dict(info, spectral_radius=rho)
    lam, V = np.linalg.eig(A)
    big = np.abs(lam) > max_radius
    out = None
    if np.linalg.cond(V) < max_cond:
        lam2 = np.where(big, lam / np.abs(lam) * max_radius, lam)
        out = np.real(V @ np.diag(lam2) @ np.linalg.inv(V))
        method = 'eigenvalues clipped to the radius'
    if out is None or not np.all(np.isfinite(out)):
        out, method = A * (max_radius / rho), 'scaled by max_radius / rho'
    for _ in range(20):                       # rounding: scale off any excess that is left
        r = spectral_radius(out)
        if r <= max_radius:
            break
        out = out * (max_radius / r) * (1.0 - 1e-12)
    return out, dict(info, projected=True, method=method, eigenvalues_moved=int(big.sum()),
                     spectral_radius=spectral_radius(out))
