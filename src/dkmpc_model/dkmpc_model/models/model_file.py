"""The model file: one .npz archive, read and written with numpy only (no torch).

File format (``FORMAT_VERSION`` 1)
----------------------------------
A numpy ``.npz`` archive, read with ``allow_pickle=False``, holding

``meta``
    a 0-d unicode array with a JSON object: ``format`` (``'dkmpc-koopman'``),
    ``format_version``, ``kind`` (``'deep'`` | ``'rbf'``), ``model_id``, ``n_x``, ``n_u``, ``n_z``,
    ``activation`` (deep: ``'relu'``), ``rbf_kernel`` / ``rbf_width`` (rbf), and free-form
    ``history`` / ``n_tip`` (the state is the tip now and ``history`` earlier samples, newest
    first: n_x = n_tip (history + 1); history 0, the paper's model, by default), ``n_pressure``
    / ``input_history`` (then the measured pressures and the previous inputs: n_x = n_tip
    (history + 1) + n_pressure + input_history n_u; state.py), and free-form
    entries written by training: ``options``, ``bags`` (names), ``bags_hash``, ``metrics``,
    ``dt``, ``created``.
``A`` (n_z, n_z), ``B`` (n_z, n_u)
    latent dynamics in normalised units: ``z+ = A z + B u_n``.
``x_lo``, ``x_hi`` (n_x,), ``u_lo``, ``u_hi`` (n_u,)
    min-max normalisation ranges (paper Eq. 12): ``v_n = 2 (v - lo) / (hi - lo) - 1``, applied by
    ``scaling.MinMaxScaler`` (the scaler training used: ``model.x_scaler``, ``model.u_scaler``).
Per kind (one lifting class each, ``liftings.LIFTINGS``):
deep: ``enc_W0, enc_b0, ..., dec_W0, dec_b0, ...``
    MLP layers in torch layout (W: (out, in)); ReLU between layers, none after the last.
rbf: ``centers`` (n_c, n_x) in normalised units, ``C`` (n_x, n_z)
    lifted state ``z = [x_n; exp(-|x_n - c_i|^2 / (2 w^2))]``, ``x_n = C z``.
``readout`` (n_tip, n_z + 1), optional (deep models written by training)
    the linear tip readout ``tip_n ~= readout[:, :n_z] z + readout[:, n_z]`` (readout.py); the RBF
    model's is the first n_tip rows of C.

``residual_cov`` (n_z, n_z), optional (written by training)
    the covariance of the one-step latent residuals phi(x+) - A phi(x) - B u_n on the training
    tuples (residuals.py): the process noise of the controller's observer.

The model id is ``<kind>-<12 hex digits>``: a SHA-256 over the names, shapes and bytes of all
arrays except ``meta``; loading recomputes it (koopman_model.load_model), so a damaged archive is
reported as such.
"""
import hashlib
import json
import os
import zipfile

import numpy as np

FORMAT = 'dkmpc-koopman'
FORMAT_VERSION = 1


class ModelFileError(Exception):
    """A model file cannot be used; the message says why (missing, truncated, version, dims)."""


def model_id_for(kind, arrays):
    """The id of a model: kind plus a hash of its arrays (names, shapes, float64 bytes)."""
    h = hashlib.sha256()
    for name in sorted(arrays):
        if name == 'meta':
            continue
        a = np.ascontiguousarray(arrays[name], dtype=np.float64)
        h.update(name.encode())
        h.update(repr(a.shape).encode())
        h.update(a.tobytes())
    return f'{kind}-{h.hexdigest()[:12]}'


def _json_default(o):
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(f'{type(o).__name__} is not JSON serialisable')


def write_model_file(path, arrays, meta):
    """Write the arrays and the metadata to `path` (an .npz file; written whole, then renamed into place)."""
    path = os.fspath(path)
    tmp = path + '.tmp'
    text = json.dumps(meta, sort_keys=True, default=_json_default)
    with open(tmp, 'wb') as f:
        np.savez(f, meta=np.array(text), **arrays)
    os.replace(tmp, path)
    return path


def read_model_file(path):
    """(arrays without meta, meta dict) of a model file, checked as a file.

    Raises ModelFileError naming the problem: the file is missing, truncated or not a model file, or
    of another format version (what the arrays hold is KoopmanModel's to check).
    """
    path = os.fspath(path)
    if not os.path.exists(path):
        raise ModelFileError(f'model file {path} is missing (no such file)')
    if os.path.isdir(path):
        raise ModelFileError(f'model file {path} is a directory, not a model file')
    with open(path, 'rb') as f:
        head = f.read(4)
    if head != b'PK\x03\x04':
        if not head:
            raise ModelFileError(f'model file {path} is truncated (empty file)')
        raise ModelFileError(f'model file {path} is not a dkmpc model (not an .npz archive)')
    try:
        with np.load(path, allow_pickle=False) as npz:
            arrays = {name: npz[name] for name in npz.files}
    except (zipfile.BadZipFile, EOFError, OSError, ValueError, KeyError) as e:
        raise ModelFileError(f'model file {path} is truncated or corrupt ({type(e).__name__}: {e})') from e
    if 'meta' not in arrays:
        raise ModelFileError(f'model file {path} is not a dkmpc model (no meta entry)')
    try:
        meta = json.loads(str(arrays.pop('meta')))
    except ValueError as e:
        raise ModelFileError(f'model file {path} is corrupt (meta is not JSON: {e})') from e
    if not isinstance(meta, dict) or meta.get('format') != FORMAT:
        raise ModelFileError(f'model file {path} is not a dkmpc model (format {meta.get("format")!r})'
                             if isinstance(meta, dict) else f'model file {path} is not a dkmpc model')
    version = meta.get('format_version')
    if version != FORMAT_VERSION:
        raise ModelFileError(f'model file {path} has format version {version}; this code reads '
                             f'version {FORMAT_VERSION} (retrain or convert the model)')
    return arrays, meta
