"""The two dense linear-algebra routines the PCC plant needs, in numpy alone (no scipy).

The robot PC's install (requirements-robot.txt) carries no scipy (143 MB of its 472): the simulator
runs there with numpy only.  Both agree with scipy.linalg to round-off (test_sim_linalg.py).
"""
import numpy as np
from numpy.typing import ArrayLike

# Pade 13 coefficients and the 1-norm bound up to which it is accurate (Higham 2005, as scipy.linalg.expm)
_B13 = (64764752532480000., 32382376266240000., 7771770303897600., 1187353796428800., 129060195264000.,
        10559470521600., 670442572800., 33522128640., 1323241920., 40840800., 960960., 16380., 182., 1.)
_THETA13 = 5.371920351148152


def expm(A: ArrayLike) -> np.ndarray:
    """The matrix exponential of a square matrix: Pade 13 with scaling and squaring."""
    A = np.asarray(A, dtype=float)
    norm = float(np.linalg.norm(A, 1))
    s = max(0, int(np.ceil(np.log2(norm / _THETA13)))) if norm > _THETA13 else 0
    A = A / 2.0 ** s
    b = _B13
    eye = np.eye(A.shape[0])
    A2 = A @ A
    A4 = A2 @ A2
    A6 = A2 @ A4
    U = A @ (A6 @ (b[13] * A6 + b[11] * A4 + b[9] * A2) + b[7] * A6 + b[5] * A4 + b[3] * A2 + b[1] * eye)
    V = A6 @ (b[12] * A6 + b[10] * A4 + b[8] * A2) + b[6] * A6 + b[4] * A4 + b[2] * A2 + b[0] * eye
    R = np.linalg.solve(V - U, V + U)
    for _ in range(s):
        R = R @ R
    return R


def generalized_eigh(K: ArrayLike, M: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """(w, V) with K V = M V diag(w), V^T M V = I, w ascending: K symmetric, M symmetric positive definite."""
    L = np.linalg.cholesky(np.asarray(M, dtype=float))
    Li = np.linalg.inv(L)
    C = Li @ np.asarray(K, dtype=float) @ Li.T
    w, W = np.linalg.eigh(0.5 * (C + C.T))
    return w, Li.T @ W


# What the plant uses: scipy's routines where scipy is installed (the workspace's venv: every figure in
# the READMEs was measured with them, and the eigenvectors of the arm's repeated mode pairs are a
# different, equally valid basis here, which moves the simulation at round-off), these otherwise (the
# robot PC's install).
try:
    import scipy.linalg as _scipy_linalg
except ImportError:
    plant_expm, plant_eigh = expm, generalized_eigh
else:
    plant_expm, plant_eigh = _scipy_linalg.expm, _scipy_linalg.eigh
