"""The linear tip readout: fitted by least squares, stored in the model file, exact for RBF models."""
import numpy as np
import pytest

from dkmpc_model.models.koopman_model import KoopmanModel, load_model
from dkmpc_model.models.model_file import ModelFileError
from dkmpc_model.models.readout import fit_readout, with_readout

X_RANGE = (np.array([-0.1, -0.1, 0.3]), np.array([0.1, 0.12, 0.45]))
U_RANGE = (np.zeros(9), np.full(9, 40.0))


def random_deep(seed=0, n_z=12):
    rng = np.random.default_rng(seed)
    mlp = lambda sizes: [(rng.normal(size=(o, i)) / np.sqrt(i), 0.1 * rng.normal(size=o))
                         for i, o in zip(sizes[:-1], sizes[1:])]
    return KoopmanModel.deep(mlp([3, 32, n_z]), mlp([n_z, 32, 3]), 0.9 * np.eye(n_z),
                             0.1 * rng.normal(size=(n_z, 9)), X_RANGE, U_RANGE)


def random_rbf(seed=0, n_c=20):
    rng = np.random.default_rng(seed)
    C = np.hstack([np.eye(3), np.zeros((3, n_c))])
    return KoopmanModel.rbf(rng.uniform(-1, 1, size=(n_c, 3)), 0.5, 0.9 * np.eye(3 + n_c),
                            0.1 * rng.normal(size=(3 + n_c, 9)), C, X_RANGE, U_RANGE)


def test_fit_readout_recovers_an_affine_map_and_reports_its_error():
    rng = np.random.default_rng(0)
    Z = rng.normal(size=(500, 7))
    W, b = rng.normal(size=(3, 7)), np.array([0.1, -0.2, 0.3])
    coef, rmse = fit_readout(Z, Z @ W.T + b)
    np.testing.assert_allclose(coef, np.hstack([W, b[:, None]]), atol=1e-10)
    assert np.all(rmse < 1e-10)
    _, rmse = fit_readout(Z, Z @ W.T + b + 0.01 * rng.normal(size=(500, 3)))
    np.testing.assert_allclose(rmse, 0.01, rtol=0.15)


def test_with_readout_stores_it_in_the_file_and_it_reads_the_tip(tmp_path):
    m = random_deep(n_z=12)
    assert m.tip_readout() is None                 # a deep model has none until training fits one
    X = m.denormalize_x(np.random.default_rng(1).uniform(-1, 1, (2000, 3)))
    m2, info = with_readout(m, X)
    assert info['fit_states'] == 2000 and len(info['rmse_m']) == 3
    assert m2.model_id != m.model_id and m2.metadata['readout'] == info
    back = load_model(m2.save(tmp_path / 'm.npz'))
    W, b = back.tip_readout()
    assert W.shape == (3, 12) and b.shape == (3,)
    # the readout is the least-squares one: its error on the states is what info says
    Xn = m.normalize_x(X)
    err = (m.encode(X) @ W.T + b - Xn) * (m.x_scaler.hi - m.x_scaler.lo) / 2
    np.testing.assert_allclose(np.sqrt(np.mean(err ** 2, axis=0)), info['rmse_m'], rtol=1e-9)


def test_an_rbf_models_readout_is_its_exact_output_map():
    m = random_rbf()
    W, b = m.tip_readout()
    x = m.denormalize_x(np.array([0.2, -0.4, 0.7]))
    np.testing.assert_allclose(W @ m.encode(x) + b, m.normalize_x(x), atol=1e-12)


def test_a_readout_of_the_wrong_shape_is_refused():
    m = random_deep(n_z=12)
    with pytest.raises(ModelFileError, match=r'readout is \(3, 12\), expected \(3, 13\)'):
        KoopmanModel('deep', dict(m.arrays(), readout=np.zeros((3, 12))), m.metadata)
