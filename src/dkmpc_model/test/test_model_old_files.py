"""Model files written before the shared scaler and the lifting classes load unchanged: the
same model id and the same outputs (pinned from the code of commit e55708d)."""
import json

import numpy as np
import pytest

from dkmpc_model.models.koopman_model import load_model
from dkmpc_model.models.model_file import FORMAT, FORMAT_VERSION

# Exact binary fractions, so the arrays (and their hash) are the same on every machine.
# The z range is degenerate (hi == lo): the old files read it with a span of 1.
RANGES = {'x_lo': np.array([-0.125, -0.25, 0.5]), 'x_hi': np.array([0.125, 0.25, 0.5]),
          'u_lo': np.zeros(2), 'u_hi': np.array([40.0, 20.0])}
DEEP = dict(RANGES, A=np.arange(16.0).reshape(4, 4) / 32 - 0.25, B=np.arange(8.0).reshape(4, 2) / 8 - 0.5,
            enc_W0=(np.arange(15.0).reshape(5, 3) - 7) / 8, enc_b0=np.arange(5.0) / 16,
            enc_W1=(np.arange(20.0).reshape(4, 5) - 10) / 16, enc_b1=np.zeros(4),
            dec_W0=(np.arange(20.0).reshape(5, 4) - 9) / 16, dec_b0=-np.arange(5.0) / 16,
            dec_W1=(np.arange(15.0).reshape(3, 5) - 7) / 8, dec_b1=np.array([0.5, -0.5, 0.25]))
RBF = dict(RANGES, A=np.arange(25.0).reshape(5, 5) / 64 - 0.1875, B=np.arange(10.0).reshape(5, 2) / 16 - 0.25,
           C=np.hstack([np.eye(3), np.arange(6.0).reshape(3, 2) / 8]),
           centers=np.array([[0.5, -0.5, 0.0], [-0.25, 0.75, -1.0]]))
X = np.array([[0.0625, -0.125, 0.5], [-0.1, 0.2, 0.5]])
U = np.array([[[10.0, 5.0], [30.0, 15.0]], [[0.0, 20.0], [40.0, 0.0]]])

# What the old code gave for these files.
OLD = {
    'deep': {
        'meta': {'activation': 'relu'},
        'model_id': 'deep-ca0009d7943d',
        'z': [[-0.4921875, -0.23828125, 0.015625, 0.26953125],
              [-0.7351562500000001, -0.3484375, 0.03828125, 0.42500000000000004]],
        'rollout': [[[0.0625, -0.125, 1.125],
                     [0.01541164517402649, -0.14889150857925415, 1.2177873849868774]],
                    [[0.055433082580566395, -0.11598243713378906, 1.189337921142578],
                     [0.019298303127288807, -0.14748504161834716, 1.207866621017456]]],
    },
    'rbf': {
        'meta': {'rbf_kernel': 'gaussian', 'rbf_width': 0.5},
        'model_id': 'rbf-fd460790771f',
        'z': [[0.5, -0.5, -1.0, 0.1353352832366127, 0.014264233908999256],
              [-0.8, 0.8, -1.0, 0.00015688460858652214, 0.5433508690744996]],
        'rollout': [[[0.03674384950178189, -0.014828989861469744, 0.7937086425469934],
                     [-0.02403653156339107, 0.000543515671879935, 1.098320188941084]],
                    [[0.02073637325366265, 0.037367754929613584, 1.0665255267038036],
                     [-0.01743248759768587, -0.027654418640945394, 0.9591122758269619]]],
    },
}


def write_old_file(path, kind):
    """The file as the old KoopmanModel.save wrote it: raw arrays plus the JSON meta."""
    arrays = DEEP if kind == 'deep' else RBF
    n_z, n_u = arrays['B'].shape
    meta = dict(OLD[kind]['meta'], format=FORMAT, format_version=FORMAT_VERSION, kind=kind,
                model_id=OLD[kind]['model_id'], n_x=3, n_u=n_u, n_z=n_z, history=0, n_tip=3)
    with open(path, 'wb') as f:
        np.savez(f, meta=np.array(json.dumps(meta, sort_keys=True)), **arrays)
    return path


@pytest.mark.parametrize('kind', ['deep', 'rbf'])
def test_an_old_file_loads_with_its_id_and_outputs(tmp_path, kind):
    m = load_model(write_old_file(tmp_path / f'{kind}.npz', kind))    # a changed hash: 'corrupt'
    assert m.kind == kind and m.model_id == OLD[kind]['model_id']
    # The normalisation is bit for bit the old arithmetic, the degenerate z range included.
    span = np.where(RANGES['x_hi'] > RANGES['x_lo'], RANGES['x_hi'] - RANGES['x_lo'], 1.0)
    assert np.array_equal(m.normalize_x(X), (X - RANGES['x_lo']) * (2.0 / span) - 1.0)
    assert np.array_equal(m.normalize_x(X)[:, 2], [-1.0, -1.0])
    assert np.array_equal(m.normalize_u(U), (U - RANGES['u_lo']) * (2.0 / RANGES['u_hi']) - 1.0)
    np.testing.assert_allclose(m.encode(X), OLD[kind]['z'], rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(m.rollout(X, U), OLD[kind]['rollout'], rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize('kind', ['deep', 'rbf'])
def test_resaving_an_old_file_keeps_its_arrays_and_id(tmp_path, kind):
    m = load_model(write_old_file(tmp_path / 'old.npz', kind))
    back = load_model(m.save(tmp_path / 'new.npz'))
    assert back.model_id == OLD[kind]['model_id']
    with np.load(tmp_path / 'old.npz') as old, np.load(tmp_path / 'new.npz') as new:
        assert sorted(old.files) == sorted(new.files)
        for name in old.files:
            if name != 'meta':
                assert np.array_equal(old[name], new[name]) and old[name].dtype == new[name].dtype
