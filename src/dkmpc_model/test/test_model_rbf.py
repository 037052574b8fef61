"""The RBF EDMDc baseline: exact recovery of a linear system, stability check, artifact."""
import numpy as np
import pytest

from dkmpc_model.models.koopman_model import KoopmanModel, load_model
from dkmpc_model.models.scaling import MinMaxScaler
from dkmpc_model.training.rbf import RBFConfig, RBFFitError, choose_centers, fit_edmdc, fit_rbf, lift


def linear_data(n=2000, seed=0):
    rng = np.random.default_rng(seed)
    A = np.array([[0.9, 0.1, 0.0], [-0.1, 0.9, 0.05], [0.0, 0.0, 0.8]])
    B = rng.normal(size=(3, 4)) * 0.1
    X = np.zeros((n + 1, 3))
    U = rng.uniform(-1, 1, size=(n, 4))
    for k in range(n):
        X[k + 1] = A @ X[k] + B @ U[k]
    return A, B, X[:-1], U, X[1:]


def test_edmdc_recovers_a_linear_system_exactly():
    A, B, X, U, Xn = linear_data()
    centers = choose_centers(X, 15, 'kmeans', seed=0)
    Z, Zn = lift(X, centers, 0.5), lift(Xn, centers, 0.5)
    Ah, Bh = fit_edmdc(Z, U, Zn, ridge=0.0)
    # The x rows of the lifted model are the true system, with nothing from the RBFs.
    assert np.allclose(Ah[:3, :3], A, atol=1e-8)
    assert np.allclose(Ah[:3, 3:], 0.0, atol=1e-8)
    assert np.allclose(Bh[:3], B, atol=1e-8)


def test_fit_rbf_predicts_a_linear_system_in_physical_units():
    A, B, X, U, Xn = linear_data()
    # Symmetric ranges: normalisation is a pure scaling, so the system stays linear.
    r = np.abs(np.concatenate([X, Xn])).max(axis=0)
    x_range, u_range = (-r, r), (-np.ones(4), np.ones(4))
    model = fit_rbf(X * 1e-2, U, Xn * 1e-2, MinMaxScaler(x_range[0] * 1e-2, x_range[1] * 1e-2),
                    MinMaxScaler(*u_range),
                    RBFConfig(n_centers=10, ridge=0.0))
    x0 = X[100] * 1e-2
    want, x = [], X[100]
    for u in U[100:120]:
        x = A @ x + B @ u
        want.append(x * 1e-2)
    assert np.allclose(model.predict(x0, U[100:120]), want, atol=1e-9)
    assert model.kind == 'rbf' and model.n_z == 13
    assert model.metadata['fit']['stable']


def test_lift_matches_artifact_encoding(tmp_path):
    rng = np.random.default_rng(1)
    X = rng.uniform(0, 1, size=(500, 3))
    U = rng.uniform(0, 40, size=(500, 9))
    model = fit_rbf(X, U, X + 0.01, MinMaxScaler.fit(X), MinMaxScaler.fit(U), RBFConfig(n_centers=20))
    back = load_model(model.save(tmp_path / 'rbf.npz'))
    xn = back.normalize_x(X[:5])
    assert np.allclose(back.encode(X[:5]), lift(xn, back.centers, 0.5))
    assert back.centers.shape == (20, 3)


def test_unstable_fit_raises_the_ridge():
    # x_{k+1} = 1.02 x_k, no RBFs: with ridge r the fitted a is about 1.02 m2 / (m2 + r), m2 = mean x^2
    # (1/3): unstable at r = 1e-3 (1.017), stable after one tenfold retry at r = 1e-2 (0.990)
    rng = np.random.default_rng(2)
    X = rng.uniform(-1, 1, (4000, 1))
    U = rng.uniform(-1, 1, (4000, 1))
    sx, su = MinMaxScaler(np.array([-1.0]), np.array([1.0])), MinMaxScaler(np.array([-1.0]), np.array([1.0]))
    m2 = float(np.mean(X ** 2))
    cfg = dict(n_centers=0, ridge=1e-3)
    plain = fit_rbf(X, U, 1.02 * X, sx, su, RBFConfig(**cfg, ridge_tries=0))
    assert plain.metadata['fit']['stable'] is False and plain.metadata['fit']['ridge_used'] == 1e-3
    assert plain.A[0, 0] == pytest.approx(1.02 * m2 / (m2 + 1e-3), abs=2e-3) and plain.A[0, 0] > 1.01
    fixed = fit_rbf(X, U, 1.02 * X, sx, su, RBFConfig(**cfg, ridge_tries=3))
    info = fixed.metadata['fit']
    assert info['stable'] is True and info['ridge_used'] == pytest.approx(1e-2)    # the first retry
    assert fixed.A[0, 0] == pytest.approx(1.02 * m2 / (m2 + 1e-2), abs=2e-3) and fixed.A[0, 0] < 1.0
    assert info['spectral_radius'] == pytest.approx(abs(fixed.A[0, 0]))


def test_centres_and_bad_options():
    X = np.random.default_rng(0).uniform(-1, 1, size=(100, 3))
    s = choose_centers(X, 10, 'sample', seed=4)
    assert s.shape == (10, 3) and all(any(np.allclose(c, x) for x in X) for c in s)
    assert np.array_equal(choose_centers(X, 10, 'kmeans', 1), choose_centers(X, 10, 'kmeans', 1))
    with pytest.raises(RBFFitError, match='n_centers'):
        choose_centers(X, 101)
    with pytest.raises(RBFFitError, match='centre method'):
        choose_centers(X, 3, 'grid')
    with pytest.raises(RBFFitError, match='width'):
        fit_rbf(X, X, X, MinMaxScaler.fit(X), MinMaxScaler.fit(X), RBFConfig(width=0.0))


def test_rbf_model_without_centres_and_inputs_is_persistence():
    m = KoopmanModel.rbf(np.zeros((0, 3)), 1.0, np.eye(3), np.zeros((3, 9)), np.eye(3),
                         (np.zeros(3), np.ones(3)), (np.zeros(9), np.full(9, 40.0)))
    x0 = np.array([0.2, 0.5, 0.9])
    assert np.allclose(m.predict(x0, np.full((4, 9), 13.0)), np.tile(x0, (4, 1)))
