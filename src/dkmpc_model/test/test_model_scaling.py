"""The one scaler (dkmpc_model.models.scaling): to [-1, 1] and back, constant features, padding, errors,
and that training, the dataset and the model file all scale with it."""
import numpy as np
import pytest

from dkmpc_model.models.koopman_model import KoopmanModel, load_model
from dkmpc_model.models.scaling import MinMaxScaler, ScalingError, ScalingWarning


def test_fit_maps_the_data_onto_the_unit_box_and_back():
    rng = np.random.default_rng(1)
    X = rng.normal(size=(500, 4)) * [1, 10, 0.01, 3] + [0, 5, 0.4, -2]
    sc = MinMaxScaler.fit(X)
    Xs = sc.transform(X)
    np.testing.assert_allclose(Xs.min(axis=0), -1.0)
    np.testing.assert_allclose(Xs.max(axis=0), 1.0)
    np.testing.assert_allclose(sc.inverse_transform(Xs), X, rtol=1e-12, atol=1e-15)
    assert np.array_equal(sc.lo, X.min(axis=0)) and np.array_equal(sc.hi, X.max(axis=0))
    assert sc.n == 4
    # windows (..., n) too
    assert np.array_equal(sc.transform(X.reshape(50, 10, 4)), Xs.reshape(50, 10, 4))
    # the paper's formula (Eq. 12)
    np.testing.assert_allclose(Xs, 2 * (X - sc.lo) / (sc.hi - sc.lo) - 1, rtol=1e-12, atol=1e-12)
    lo, hi = sc.range
    lo[0] = 99.0                                                 # a copy: the scaler is unchanged
    assert sc.lo[0] != 99.0


def test_a_constant_feature_maps_to_zero_and_back_with_a_warning():
    X = np.column_stack([np.linspace(0, 1, 10), np.full(10, 0.45)])
    with pytest.warns(ScalingWarning, match='point.z = 0.45'):
        sc = MinMaxScaler.fit(X, names=['point.x', 'point.z'])
    Xs = sc.transform(X)
    assert np.isfinite(Xs).all() and np.all(Xs[:, 1] == 0.0)
    np.testing.assert_allclose(sc.inverse_transform(Xs), X)
    assert sc.lo[1] == pytest.approx(-0.55) and sc.hi[1] == pytest.approx(1.45)
    with pytest.warns(ScalingWarning, match='feature 0 = 3'):
        MinMaxScaler.fit(np.full((4, 1), 3.0))


def test_pad_widens_every_range_by_its_fraction():
    X = np.array([[0.0, 10.0, 5.0], [2.0, 30.0, 5.0]])
    with pytest.warns(ScalingWarning):
        sc = MinMaxScaler.fit(X, pad=0.25)
    np.testing.assert_allclose(sc.lo, [-0.5, 5.0, 4.0])     # constant: v - 1 (its span 0 pads nothing)
    np.testing.assert_allclose(sc.hi, [2.5, 35.0, 6.0])
    np.testing.assert_allclose(sc.transform(X)[:, :2], [[-2 / 3, -2 / 3], [2 / 3, 2 / 3]])


def test_given_ranges_with_hi_equal_lo_read_as_model_files_always_did():
    sc = MinMaxScaler([0.0, 2.0], [1.0, 2.0])                # span 0 is read as 1: no NaN
    assert np.array_equal(sc.transform([0.5, 2.0]), [0.0, -1.0])
    assert np.array_equal(sc.inverse_transform([0.0, -1.0]), [0.5, 2.0])


def test_bad_data_and_ranges_are_refused():
    X = np.ones((5, 2))
    X[3, 1] = np.nan
    with pytest.raises(ScalingError, match='1 NaN/inf values in 1 rows'):
        MinMaxScaler.fit(X)
    with pytest.raises(ScalingError, match='no data'):
        MinMaxScaler.fit(np.zeros((0, 3)))
    with pytest.raises(ScalingError, match='hi >= lo'):
        MinMaxScaler([0.0, 1.0], [1.0, 0.5])
    with pytest.raises(ScalingError, match='one length'):
        MinMaxScaler([0.0, 1.0], [1.0])
    sc = MinMaxScaler(np.zeros(4), np.ones(4))
    with pytest.raises(ScalingError, match='expected 4 features'):
        sc.transform(np.zeros((3, 5)))
    with pytest.raises(ScalingError, match='expected 4 features'):
        sc.inverse_transform(np.zeros(3))
    assert issubclass(ScalingError, ValueError)


def test_the_model_file_scales_with_the_scaler_it_was_built_from(tmp_path):
    rng = np.random.default_rng(2)
    X, U = rng.uniform(-0.1, 0.2, (50, 3)), rng.uniform(0, 40, (50, 9))
    sx, su = MinMaxScaler.fit(X), MinMaxScaler.fit(U)
    m = KoopmanModel.rbf(np.zeros((0, 3)), 1.0, np.eye(3), np.zeros((3, 9)), np.eye(3),
                         sx.range, su.range)
    back = load_model(m.save(tmp_path / 'm.npz'))
    assert np.array_equal(back.normalize_x(X), sx.transform(X))
    assert np.array_equal(back.normalize_u(U), su.transform(U))
    assert np.array_equal(back.denormalize_x(sx.transform(X)), sx.inverse_transform(sx.transform(X)))
    assert np.array_equal(back.x_scaler.lo, sx.lo) and np.array_equal(back.u_scaler.hi, su.hi)


def test_the_half_range_is_one_normalised_unit_in_physical_units():
    """half_range, the one home of (hi - lo) / 2 (the deep model's physical weights and the readout's
    rmse use it): one normalised unit back in physical units, and a span of 1 where hi == lo."""
    sc = MinMaxScaler([0.0, -1.0, 2.0], [4.0, 1.0, 2.0])
    np.testing.assert_array_equal(sc.half_range, [2.0, 1.0, 0.5])
    np.testing.assert_allclose(sc.inverse_transform(np.ones(3)) - sc.inverse_transform(np.zeros(3)), sc.half_range)
