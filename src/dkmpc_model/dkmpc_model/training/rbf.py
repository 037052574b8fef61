"""The K-MPC baseline: an RBF-lifted Koopman model fitted by EDMD with control (numpy/scipy).

Lifted state (normalised units, paper Eq. 12):
    z = [x_n; exp(-|x_n - c_1|^2 / (2 w^2)); ...; exp(-|x_n - c_K|^2 / (2 w^2))]
Gaussian kernel, width w (sigma) in normalised units, centres c_i from the training states:
k-means (k-means++ seeding, seeded) by default, or states sampled at random ('sample').
Output map C = [I 0] (x is part of the lift, so the least-squares map back to x is exact).

Fit (EDMDc, ridge): [A B] = argmin (1/N) sum ||z_{k+1} - A z_k - B u_k||^2 + ridge ||[A B]||_F^2,
i.e. [A B] = Y G^T (G G^T + N ridge I)^-1 with G = [Z; U]. Stability check: if the spectral
radius of A exceeds ``max_radius``, the ridge grows tenfold (up to ``ridge_tries`` times) and
the fit is repeated; the radius and the ridge used go into the model's metadata.
"""
from dataclasses import asdict, dataclass

import numpy as np
from scipy.cluster.vq import kmeans2

from dkmpc_model.models.koopman_model import KoopmanModel, model_entries
from dkmpc_model.models.liftings import RbfLifting
from dkmpc_model.models.stability import spectral_radius


@dataclass
class RBFConfig:
    n_centers: int = 100
    width: float = 0.5
    ridge: float = 1e-6
    centers: str = 'kmeans'        # 'kmeans' | 'sample'
    max_radius: float = 1.0 + 1e-6
    ridge_tries: int = 6
    seed: int = 0

    def to_dict(self):
        return asdict(self)


class RBFFitError(ValueError):
    pass


def choose_centers(Xn, n, method='kmeans', seed=0):
    """n centres (n, n_x) from the normalised training states Xn (N, n_x)."""
    Xn = np.asarray(Xn, dtype=np.float64)
    if n < 0 or n > len(Xn):
        raise RBFFitError(f'n_centers = {n} must be in 0..{len(Xn)} (the number of training states)')
    if n == 0:
        return np.zeros((0, Xn.shape[1]))
    rng = np.random.default_rng(seed)
    if method == 'sample':
        return Xn[rng.choice(len(Xn), size=n, replace=False)].copy()
    if method == 'kmeans':
        centers, _ = kmeans2(Xn, n, minit='++', seed=rng, iter=20)
        return centers
    raise RBFFitError(f"unknown centre method {method!r} (use 'kmeans' or 'sample')")


def lift(Xn, centers, width):
    """Normalised states (..., n_x) -> lifted states (..., n_x + n_c), by the model file's own
    encoding (liftings.RbfLifting): training lifts exactly as inference will."""
    centers = np.asarray(centers, dtype=np.float64)
    n_x = centers.shape[1]
    C = np.eye(n_x, n_x + len(centers))
    arrays, meta = RbfLifting.file_entries(centers, width, C)
    return RbfLifting(arrays, meta, n_x, C.shape[1]).encode(np.asarray(Xn, dtype=np.float64))


def fit_edmdc(Z, Un, Z_next, ridge):
    """Least squares with ridge: Z (N, n_z), Un (N, n_u), Z_next (N, n_z) -> A, B."""
    N = len(Z)
    G = np.hstack([Z, Un])                               # (N, n_z + n_u)
    gram = G.T @ G + N * ridge * np.eye(G.shape[1])
    K = np.linalg.solve(gram, G.T @ Z_next).T            # (n_z, n_z + n_u)
    n_z = Z.shape[1]
    return K[:, :n_z], K[:, n_z:]


def fit_rbf_entries(X, U, X_next, x_scaler, u_scaler, config=None, meta=None):
    """Fit the RBF Koopman model on tuples in physical units; returns the model file's (arrays, meta).

    X, X_next: (N, n_x) m; U: (N, n_u) kPa; x_scaler, u_scaler: scaling.MinMaxScaler (fitted on
    the training data, e.g. Trajectories.fit_scalers()); the model file keeps their ranges.
    """
    cfg = config or RBFConfig()
    if cfg.width <= 0:
        raise RBFFitError(f'rbf width must be positive, got {cfg.width}')
    if cfg.ridge < 0:
        raise RBFFitError(f'ridge must be >= 0, got {cfg.ridge}')
    n_x = X.shape[1]
    Xn, Xn_next, Un = x_scaler.transform(X), x_scaler.transform(X_next), u_scaler.transform(U)
    centers = choose_centers(Xn, cfg.n_centers, cfg.centers, cfg.seed)
    Z, Z_next = lift(Xn, centers, cfg.width), lift(Xn_next, centers, cfg.width)
    ridge = cfg.ridge
    for attempt in range(cfg.ridge_tries + 1):
        A, B = fit_edmdc(Z, Un, Z_next, ridge)
        radius = spectral_radius(A)
        if radius <= cfg.max_radius or attempt == cfg.ridge_tries:
            break
        ridge = max(ridge * 10.0, 1e-9)
    n_z = Z.shape[1]
    C = np.hstack([np.eye(n_x), np.zeros((n_x, n_z - n_x))])
    info = {'spectral_radius': radius, 'ridge_used': ridge, 'stable': radius <= cfg.max_radius,
            'rbf': cfg.to_dict()}
    return model_entries(A, B, x_scaler.range, u_scaler.range, RbfLifting.file_entries(centers, cfg.width, C),
                         dict(meta or {}, fit=info))


def fit_rbf(X, U, X_next, x_scaler, u_scaler, config=None, meta=None):
    """fit_rbf_entries as a KoopmanModel."""
    return KoopmanModel('rbf', *fit_rbf_entries(X, U, X_next, x_scaler, u_scaler, config, meta))
