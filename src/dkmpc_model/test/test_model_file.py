"""The model file and KoopmanModel: round trips, numpy inference, and every loading error."""
import json
import zipfile

import numpy as np
import pytest

from dkmpc_model.models.koopman_model import KoopmanModel, load_model
from dkmpc_model.models.liftings import LIFTINGS
from dkmpc_model.models.model_file import FORMAT_VERSION, ModelFileError

X_RANGE = (np.array([-0.1, -0.1, 0.3]), np.array([0.1, 0.12, 0.45]))
U_RANGE = (np.zeros(9), np.full(9, 40.0))


def random_deep(seed=0, n_x=3, n_u=9, n_z=12, widths=(128, 256)):
    rng = np.random.default_rng(seed)

    def mlp(sizes):
        return [(rng.normal(size=(o, i)) / np.sqrt(i), rng.normal(size=o) * 0.1)
                for i, o in zip(sizes[:-1], sizes[1:])]

    A = 0.9 * np.linalg.qr(rng.normal(size=(n_z, n_z)))[0]
    B = rng.normal(size=(n_z, n_u)) * 0.1
    return KoopmanModel.deep(mlp([n_x, *widths, n_z]), mlp([n_z, *widths[::-1], n_x]), A, B,
                             X_RANGE if n_x == 3 else (np.zeros(n_x), np.ones(n_x)), U_RANGE[:] if n_u == 9
                             else (np.zeros(n_u), np.ones(n_u)), meta={'options': {'epochs': 3}})


def random_rbf(seed=0, n_c=20):
    rng = np.random.default_rng(seed)
    n_z = 3 + n_c
    C = np.hstack([np.eye(3), np.zeros((3, n_c))])
    return KoopmanModel.rbf(rng.uniform(-1, 1, size=(n_c, 3)), 0.5, 0.9 * np.eye(n_z),
                            rng.normal(size=(n_z, 9)) * 0.1, C, X_RANGE, U_RANGE)


def reference_mlp(layers, h):
    for i, (W, b) in enumerate(layers):
        h = h @ W.T + b
        if i < len(layers) - 1:
            h = np.maximum(h, 0.0)
    return h


def test_normalisation_maps_range_to_unit_interval():
    m = random_deep()
    assert np.allclose(m.normalize_x(X_RANGE[0]), -1.0)
    assert np.allclose(m.normalize_x(X_RANGE[1]), 1.0)
    assert np.allclose(m.normalize_u(np.full(9, 20.0)), 0.0)
    x = np.array([0.01, -0.02, 0.4])
    assert np.allclose(m.denormalize_x(m.normalize_x(x)), x)
    assert np.allclose(m.denormalize_u(m.normalize_u(np.arange(9.0))), np.arange(9.0))


def test_deep_encode_decode_match_reference_and_batch():
    m = random_deep()
    arr = m.arrays()
    enc = [(arr[f'enc_W{i}'], arr[f'enc_b{i}']) for i in range(3)]
    dec = [(arr[f'dec_W{i}'], arr[f'dec_b{i}']) for i in range(3)]
    x = np.random.default_rng(1).uniform(X_RANGE[0], X_RANGE[1], size=(7, 3))
    z = m.encode(x)
    assert z.shape == (7, 12)
    assert np.allclose(z, reference_mlp(enc, m.normalize_x(x)))
    assert np.allclose(m.encode(x[2]), z[2])                       # batch 1 == row of a batch
    assert np.allclose(m.decode(z), m.denormalize_x(reference_mlp(dec, z)))
    assert m.encode(x.reshape(7, 1, 3)).shape == (7, 1, 12)


def test_rbf_lift_contains_state_and_gaussians():
    m = random_rbf()
    x = np.array([0.02, 0.01, 0.4])
    z = m.encode(x)
    xn = m.normalize_x(x)
    assert np.allclose(z[:3], xn)
    expect = np.exp(-np.sum((xn - m.centers) ** 2, axis=1) / (2 * 0.5 ** 2))
    assert np.allclose(z[3:], expect)
    assert np.allclose(m.decode(z), x)                               # C = [I 0]


@pytest.mark.parametrize('make', [random_deep, random_rbf])
def test_a_model_lifts_through_the_lifting_of_its_kind(make):
    m = make()
    assert type(m.lifting) is LIFTINGS[m.kind]
    x = np.array([[0.02, 0.01, 0.4], [-0.05, 0.1, 0.33]])
    z = m.encode(x)
    assert np.array_equal(z, m.lifting.encode(m.normalize_x(x)))
    assert np.array_equal(m.decode(z), m.denormalize_x(m.lifting.decode(z)))
    assert (m.C is None) == (m.kind == 'deep')


@pytest.mark.parametrize('make', [random_deep, random_rbf])
def test_the_state_encoder_gives_encode_to_the_bit_and_fresh_arrays(make):
    m = make()
    one = m.state_encoder()
    X = np.random.default_rng(2).uniform(X_RANGE[0], X_RANGE[1], size=(20, 3))
    Z = [one(x) for x in X]                     # kept: a later call must not overwrite an earlier result
    for x, z in zip(X, Z):
        assert np.array_equal(z, m.encode(x))


def test_unknown_kinds_and_incomplete_rbf_models_are_refused():
    arrays = random_rbf().arrays()
    with pytest.raises(ModelFileError, match=r"unknown model kind 'linear' \(known: deep, rbf\)"):
        KoopmanModel('linear', arrays)
    with pytest.raises(ModelFileError, match='positive rbf_width in its metadata, got None'):
        KoopmanModel('rbf', arrays)
    with pytest.raises(ModelFileError, match='needs centers and C arrays'):
        KoopmanModel('rbf', {k: v for k, v in arrays.items() if k != 'C'}, {'rbf_width': 0.5})
    with pytest.raises(ModelFileError, match='no enc_W0 layer'):
        KoopmanModel('deep', arrays)


@pytest.mark.parametrize('make', [random_deep, random_rbf])
def test_predict_rolls_out_in_lifted_space(make):
    m = make()
    rng = np.random.default_rng(2)
    U = rng.uniform(0, 40, size=(5, 9))
    x0 = np.array([0.0, 0.01, 0.42])
    z = m.encode(x0)
    want = []
    for u in U:
        z = m.A @ z + m.B @ m.normalize_u(u)
        want.append(m.decode(z))
    got = m.predict(x0, U)
    assert got.shape == (5, 3)
    assert np.allclose(got, want)
    batch = m.rollout(np.stack([x0, x0 + 0.01]), np.stack([U, U]))
    assert batch.shape == (2, 5, 3)
    assert np.allclose(batch[0], got)


@pytest.mark.parametrize('make', [random_deep, random_rbf])
def test_round_trip_keeps_everything(tmp_path, make):
    m = make()
    m.metadata['bags'] = ['a.mcap']
    m.metadata['metrics'] = {'n_step_rmse_mm': np.float64(1.5)}
    path = m.save(tmp_path / 'model.npz')
    back = load_model(path)
    assert back.kind == m.kind and back.model_id == m.model_id
    assert (back.n_x, back.n_u, back.n_z) == (m.n_x, m.n_u, m.n_z)
    assert back.model_id.startswith(m.kind + '-')
    assert back.metadata['bags'] == ['a.mcap']
    assert back.metadata['metrics']['n_step_rmse_mm'] == 1.5
    assert back.metadata['format_version'] == FORMAT_VERSION
    x = np.array([[0.01, 0.0, 0.41], [-0.05, 0.02, 0.35]])
    assert np.array_equal(back.encode(x), m.encode(x))
    assert np.array_equal(back.A, m.A) and np.array_equal(back.B, m.B)
    with np.load(path, allow_pickle=False) as npz:                  # no pickled objects inside
        assert 'meta' in npz.files


def test_model_id_depends_on_weights():
    assert random_deep(0).model_id == random_deep(0).model_id
    assert random_deep(0).model_id != random_deep(1).model_id


def test_bad_inputs_raise_value_error():
    m = random_deep()
    with pytest.raises(ValueError, match='last dimension 3'):
        m.encode(np.zeros(4))
    with pytest.raises(ValueError, match='last dimension 12'):
        m.decode(np.zeros(3))
    with pytest.raises(ValueError, match='last dimension 9'):
        m.predict(np.zeros(3), np.zeros((4, 8)))


def _rewrite(src, dst, edit_meta=None, edit_arrays=None):
    with np.load(src, allow_pickle=False) as npz:
        arrays = {k: npz[k] for k in npz.files}
    meta = json.loads(str(arrays.pop('meta')))
    if edit_meta:
        edit_meta(meta)
    if edit_arrays:
        edit_arrays(arrays)
    np.savez(dst, meta=np.array(json.dumps(meta)), **arrays)
    return dst


@pytest.fixture
def saved(tmp_path):
    return random_deep().save(tmp_path / 'good.npz')


def test_missing_file(tmp_path):
    with pytest.raises(ModelFileError, match='missing'):
        load_model(tmp_path / 'nope.npz')


def test_truncated_file(tmp_path, saved):
    data = open(saved, 'rb').read()
    for n in (len(data) // 2, len(data) - 10, 100):
        bad = tmp_path / f'cut{n}.npz'
        bad.write_bytes(data[:n])
        with pytest.raises(ModelFileError, match='truncated'):
            load_model(bad)
    empty = tmp_path / 'empty.npz'
    empty.write_bytes(b'')
    with pytest.raises(ModelFileError, match='truncated'):
        load_model(empty)


def test_not_a_model_file(tmp_path):
    bad = tmp_path / 'text.npz'
    bad.write_text('hello')
    with pytest.raises(ModelFileError, match='not a dkmpc model'):
        load_model(bad)
    other = tmp_path / 'other.npz'
    np.savez(other, a=np.zeros(3))
    with pytest.raises(ModelFileError, match='not a dkmpc model'):
        load_model(other)


def test_other_version(tmp_path, saved):
    bad = _rewrite(saved, tmp_path / 'v2.npz',
                   edit_meta=lambda m: m.update(format_version=FORMAT_VERSION + 1))
    with pytest.raises(ModelFileError, match=f'format version {FORMAT_VERSION + 1}'):
        load_model(bad)


def test_mismatched_dimensions(tmp_path, saved):
    cases = {
        'A.npz': lambda a: a.update(A=np.zeros((12, 11))),
        'B.npz': lambda a: a.update(B=np.zeros((11, 9))),
        'enc.npz': lambda a: a.update(enc_W0=np.zeros((128, 4))),
        'dec.npz': lambda a: a.update(dec_W2=np.zeros((2, 256)), dec_b2=np.zeros(2)),
        'ulo.npz': lambda a: a.update(u_lo=np.zeros(8)),
    }
    for name, edit in cases.items():
        bad = _rewrite(saved, tmp_path / name, edit_meta=lambda m: m.pop('model_id'), edit_arrays=edit)
        with pytest.raises(ModelFileError, match='mismatched dimensions'):
            load_model(bad)
    bad = _rewrite(saved, tmp_path / 'meta.npz', edit_meta=lambda m: m.update(n_u=6))
    with pytest.raises(ModelFileError, match='mismatched dimensions: metadata says n_u = 6'):
        load_model(bad)
    with pytest.raises(ModelFileError, match='mismatched dimensions: n_x = 3, expected 2'):
        load_model(saved, n_x=2)
    with pytest.raises(ModelFileError, match='n_u = 9, expected 6'):
        load_model(saved, n_u=6)
    assert load_model(saved, n_x=3, n_u=9).n_z == 12


def test_altered_weights_are_detected(tmp_path, saved):
    bad = _rewrite(saved, tmp_path / 'tampered.npz',
                   edit_arrays=lambda a: a.update(A=a['A'] * 1.01))
    with pytest.raises(ModelFileError, match='corrupt'):
        load_model(bad)


def test_corrupt_member_is_reported(tmp_path, saved):
    # Flip bytes inside the stored A array: the zip CRC check catches it.
    data = bytearray(open(saved, 'rb').read())
    with zipfile.ZipFile(saved) as zf:
        info = zf.getinfo('A.npy')
    start = info.header_offset + 30 + len(info.filename) + 200
    data[start:start + 8] = b'\xff' * 8
    bad = tmp_path / 'flipped.npz'
    bad.write_bytes(bytes(data))
    with pytest.raises(ModelFileError, match='corrupt'):
        load_model(bad)
