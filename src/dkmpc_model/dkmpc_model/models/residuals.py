"""The model's one-step residuals in the latent, for the controller's observer (numpy only).

An observer on the lifted model needs to know how far to trust one step of ``z+ = A z + B u``
against a new measurement.  Training measures it: on the training tuples (x_k, u_k, x_{k+1}),
the covariance of ``phi(x_{k+1}) - A phi(x_k) - B u_k`` (the process noise W of the Kalman
filter, dkmpc_controller/estimator.py).  It is stored in the model file as ``residual_cov``
(n_z, n_z); its trace and the tuples it came from go into the metadata (``residuals``).
"""
import numpy as np


def latent_residuals(encode_normalized, x_scaler, u_scaler, A, B, X, U, Xn):
    """phi(x_{k+1}) - A phi(x_k) - B u_k (N, n_z) for tuples in physical units (m, kPa); encode_normalized:
    the lifting's x_n -> z, the scalers: the model's."""
    Z = np.asarray(encode_normalized(x_scaler.transform(np.asarray(X, dtype=np.float64))), dtype=np.float64)
    Zn = np.asarray(encode_normalized(x_scaler.transform(np.asarray(Xn, dtype=np.float64))), dtype=np.float64)
    Un = np.asarray(u_scaler.transform(np.asarray(U, dtype=np.float64)), dtype=np.float64)
    return Zn - Z @ A.T - Un @ B.T


def residual_cov(encode_normalized, x_scaler, u_scaler, A, B, X, U, Xn):
    """The ``residual_cov`` array (n_z, n_z) measured on the tuples, and its info (training measures it
    before the model is built)."""
    E = latent_residuals(encode_normalized, x_scaler, u_scaler, A, B, X, U, Xn)
    if len(E) < 2:
        raise ValueError('residual covariance: fewer than 2 tuples')
    n_z = A.shape[0]
    W = np.cov(E, rowvar=False).reshape(n_z, n_z)
    W = 0.5 * (W + W.T)
    return W, {'tuples': int(len(E)), 'trace': float(np.trace(W)), 'mean': float(np.linalg.norm(E.mean(axis=0)))}
