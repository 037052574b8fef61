"""The plant's numpy-only linear algebra (the robot install has no scipy) against scipy.linalg."""
import numpy as np
import pytest
import scipy.linalg

from chordata_sim.linalg import expm, generalized_eigh
from chordata_sim.plant import ChordataPlant


@pytest.mark.parametrize('scale', [1e-3, 0.5, 3.0, 40.0, 900.0])
def test_expm_matches_scipy(scale):
    rng = np.random.default_rng(1)
    A = scale * rng.standard_normal((30, 30)) / 30
    np.testing.assert_allclose(expm(A), scipy.linalg.expm(A), rtol=1e-10, atol=1e-12 * np.abs(scipy.linalg.expm(A)).max())


def test_the_plants_own_discretisation_matrix_as_scipy():
    plant = ChordataPlant()
    n = 12
    big = np.zeros((n + 18, n + 18))
    h = plant.config.integrator.substep_s
    big[:n, :n], big[:n, n:n + 6] = plant._A * h, plant._B * h
    big[n:n + 6, n + 6:n + 12] = np.eye(6)
    big[n + 6:n + 12, n + 12:] = np.eye(6)
    np.testing.assert_allclose(expm(big), scipy.linalg.expm(big), rtol=1e-10, atol=1e-13)


def test_generalized_eigh_matches_scipy_on_the_plants_matrices():
    plant = ChordataPlant()
    w, V = generalized_eigh(plant.K0, plant.M)
    w_ref, _ = scipy.linalg.eigh(plant.K0, plant.M)
    np.testing.assert_allclose(w, w_ref, rtol=1e-10)
    np.testing.assert_allclose(V.T @ plant.M @ V, np.eye(6), atol=1e-10)
    np.testing.assert_allclose(plant.K0 @ V, plant.M @ V @ np.diag(w), atol=1e-8 * np.abs(plant.K0).max())


def test_the_plant_uses_scipy_where_it_is_installed_and_numpy_where_not(monkeypatch):
    """With scipy (the workspace venv) the plant's numbers are those every README figure was measured
    with; without it (the robot install) the numpy routines above."""
    import importlib
    import sys

    from chordata_sim import linalg
    assert linalg.plant_expm is scipy.linalg.expm and linalg.plant_eigh is scipy.linalg.eigh
    monkeypatch.setitem(sys.modules, 'scipy.linalg', None)          # import scipy.linalg now fails
    try:
        bare = importlib.reload(linalg)
        assert bare.plant_expm is bare.expm and bare.plant_eigh is bare.generalized_eigh
    finally:
        monkeypatch.undo()
        importlib.reload(linalg)
