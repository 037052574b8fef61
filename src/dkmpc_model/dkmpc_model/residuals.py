"""The model's one-step residuals in the latent, for the controller's observer (numpy only).

An observer on the lifted model needs to know how far to trust one step of ``z+ = A z + B u``
against a new measurement.  Training measures it: on the training tuples (x_k, u_k, x_{k+1}),
the covariance of ``phi(x_{k+1}) - A phi(x_k) - B u_k`` (the process noise W of the Kalman
filter, dkmpc_controller/estimator.py).  It is stored in the model file as ``residual_cov``
(n_z, n_z); its trace and the tuples it came from go into the metadata (``residuals``).
"""
import numpy as np


def latent_residuals(model, X, U, Xn):
    """phi(x_{k+1}) - A phi(x_k) - B u_k (N, n_z) for tuples in physical units (m, kPa)."""
    Z = np.asarray(model.encode(np.asarray(X, dtype=np.float64)), dtype=np.float64)
    Zn = np.asarray(model.encode(np.asarray(Xn, dtype=np.float64)), dtype=np.float64)
    Un = np.asarray(model.normalize_u(np.asarray(U, dtype=np.float64)), dtype=np.float64)
    return Zn - Z @ model.A.T - Un @ model.B.T


def with_residual_cov(model, X, U, Xn):
    """The model with a ``residual_cov`` array measured on the tuples; (model, info)."""
    from .artifact import KoopmanModel
    E = latent_residuals(model, X, U, Xn)
    if len(E) < 2:
        raise ValueError('residual covariance: fewer than 2 tuples')
    W = np.cov(E, rowvar=False).reshape(model.n_z, model.n_z)
    W = 0.5 * (W + W.T)
    info = {'tuples': int(len(E)), 'trace': float(np.trace(W)), 'mean': float(np.linalg.norm(E.mean(axis=0)))}
    meta = dict(model.metadata, residuals=info)
    meta.pop('model_id', None)
    return KoopmanModel(model.kind, dict(model.arrays(), residual_cov=W), meta), info
