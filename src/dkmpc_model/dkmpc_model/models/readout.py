"""A linear tip readout of the lifted state: tip_n ~= W z + b (numpy only).

The MPC can weigh the tip itself instead of the whole latent (``cost: tip``): with a state that
holds more than the tip (past tips, pressures, inputs) the latent reference phi(x_ref) needs a
guess of those parts along the path, and a wrong guess is tracked as faithfully as the tip.  A
linear map from z to the tip makes the tip cost a quadratic in z, so the QP keeps its form.

The RBF model's lift holds x_n itself (z = [x_n; rbf]): its readout is exact (the first n_tip
rows of C).  The deep model's decoder is nonlinear: training fits W, b by least squares from the
encoded training states to their normalised tips and stores them in the model file (``readout``,
(n_tip, n_z + 1)); the fit's RMSE on those states goes into the metadata (``readout``).
"""
import numpy as np


def fit_readout(Z, tip_n):
    """Least squares tip_n (N, n_tip) ~= Z (N, n_z) W' + b -> (n_tip, n_z + 1) [W | b], rmse per axis."""
    Z = np.asarray(Z, dtype=np.float64)
    Y = np.asarray(tip_n, dtype=np.float64)
    Za = np.hstack([Z, np.ones((len(Z), 1))])
    coef, *_ = np.linalg.lstsq(Za, Y, rcond=None)
    rmse = np.sqrt(np.mean((Za @ coef - Y) ** 2, axis=0))
    return np.ascontiguousarray(coef.T), rmse


def tip_readout(encode_normalized, x_scaler, X, n_tip):
    """The readout fitted on states X (N, n_x) m: ((n_tip, n_z + 1) array, info); encode_normalized: the
    lifting's x_n -> z, x_scaler: the model's (training fits the readout before the model is built)."""
    Xn = np.asarray(x_scaler.transform(X), dtype=np.float64)
    coef, rmse = fit_readout(encode_normalized(Xn), Xn[:, :n_tip])
    half = x_scaler.half_range[:n_tip]
    return coef, {'fit_states': int(len(X)), 'rmse_m': (rmse * half).tolist()}


def with_readout(model, X):
    """The model with a `readout` array fitted on states X (N, n_x) m; (model, info)."""
    from .koopman_model import KoopmanModel
    coef, info = tip_readout(model.encode_normalized, model.x_scaler, X, model.n_tip)
    meta = dict(model.metadata, readout=info)
    meta.pop('model_id', None)
    return KoopmanModel(model.kind, dict(model.arrays(), readout=coef), meta), info
