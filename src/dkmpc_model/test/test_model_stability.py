"""A stable lifted model: the deep model's A is projected onto spectral radius <= 1 at training."""

import numpy as np
import pytest
import torch

from dkmpc_model.data.dataset import Segment, Trajectories
from dkmpc_model.models.network import DeepKoopman, NetConfig
from dkmpc_model.models.stability import project_stable, spectral_radius
from dkmpc_model.training import deep
from dkmpc_model.training.pipeline import fit


def test_projection_moves_only_the_unstable_eigenvalues():
    rng = np.random.default_rng(0)
    V = rng.normal(size=(6, 6))
    lam = np.array([1.02, 0.5, -0.3, 0.9, 0.1, 0.7])
    A = V @ np.diag(lam) @ np.linalg.inv(V)
    # a conjugate pair outside the circle too
    R = np.array([[1.001, -0.2], [0.2, 1.001]])
    A[:2, :2] = A[:2, :2] * 0 + R
    A[:2, 2:] = 0
    A[2:, :2] = 0
    A2, info = project_stable(A)
    assert spectral_radius(A) > 1 and info['projected'] and info['spectral_radius_trained'] > 1
    assert spectral_radius(A2) <= 1.0 and info['spectral_radius'] <= 1.0
    assert np.isrealobj(A2)
    before = np.sort(np.abs(np.linalg.eigvals(A)))
    after = np.sort(np.abs(np.linalg.eigvals(A2)))
    np.testing.assert_allclose(after[before < 1], before[before < 1], atol=1e-9)   # stable modes kept
    same, info = project_stable(0.5 * np.eye(3))
    assert not info['projected'] and np.array_equal(same, 0.5 * np.eye(3))


def _tiny_trajectories():
    rng = np.random.default_rng(1)
    x = np.cumsum(rng.normal(scale=1e-3, size=(400, 3)), axis=0) + [0, 0, 0.45]
    u = rng.uniform(0, 40, size=(399, 9))
    return Trajectories([Segment(x, u, np.arange(400) * 0.05, 'synthetic')], 3, 9, 0.05)


def test_training_stores_a_stable_A_even_when_the_net_learnt_an_unstable_one(monkeypatch):
    """Fails if the projection in pipeline.fit is removed: the trained net's A is made unstable."""
    trajs = _tiny_trajectories()

    def unstable_train(train, val, scalers, cfg, progress, log, **kw):
        net = DeepKoopman(NetConfig(n_x=3, n_u=9, n_z=4, encoder_widths=(8,), decoder_widths=(8,)))
        with torch.no_grad():
            net.A.weight.copy_(torch.eye(4) * 1.0005)
        return deep.TrainResult(net, [], 1, 'test', 0.0)

    monkeypatch.setattr(deep, 'train_deep', unstable_train)
    lines = []
    model, info, _ = fit('deep', trajs, trajs, progress=False, log=lines.append)
    assert spectral_radius(model.A) <= 1.0
    st = model.metadata['stability']
    assert st['projected'] and abs(st['spectral_radius_trained'] - 1.0005) < 1e-6
    assert st['spectral_radius'] <= 1.0 and info['spectral_radius'] <= 1.0
    assert any('spectral radius of A' in line and '1.00050' in line for line in lines)


def test_spectral_radius_is_the_largest_eigenvalue_modulus_and_has_one_home():
    """A rotation by 90 degrees scaled by 2 has eigenvalues +-2i: radius 2 (not its real parts, 0);
    the RBF fit's stability check uses this same function."""
    from dkmpc_model.training import rbf
    assert spectral_radius([[0.0, -2.0], [2.0, 0.0]]) == pytest.approx(2.0)
    assert spectral_radius(np.zeros((0, 0))) == 0.0
    assert rbf.spectral_radius is spectral_radius
