"""The model artifact: one .npz file, loadable and evaluated with numpy only (no torch).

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
    (history + 1) + n_pressure + input_history n_u; history.py), and free-form
    entries written by training: ``options``, ``bags`` (names), ``bags_hash``, ``metrics``,
    ``dt``, ``created``.
``A`` (n_z, n_z), ``B`` (n_z, n_u)
    latent dynamics in normalised units: ``z+ = A z + B u_n``.
``x_lo``, ``x_hi`` (n_x,), ``u_lo``, ``u_hi`` (n_u,)
    min-max normalisation ranges (paper Eq. 12): ``v_n = 2 (v - lo) / (hi - lo) - 1``, applied by
    ``scaling.MinMaxScaler`` (the scaler training used: ``model.x_scaler``, ``model.u_scaler``).
Per kind (one lifting class each, ``LIFTINGS``):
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
arrays except ``meta``; loading recomputes it, so a damaged archive is reported as such.
"""
import hashlib
import json
import os
import zipfile

import numpy as np

from .scaling import MinMaxScaler, ScalingError

FORMAT = 'dkmpc-koopman'
FORMAT_VERSION = 1


class ArtifactError(Exception):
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


def _layers(arrays, prefix):
    layers = []
    i = 0
    while f'{prefix}_W{i}' in arrays:
        if f'{prefix}_b{i}' not in arrays:
            raise ArtifactError(f'mismatched dimensions: {prefix}_W{i} has no {prefix}_b{i}')
        layers.append((np.asarray(arrays[f'{prefix}_W{i}'], dtype=np.float64),
                       np.asarray(arrays[f'{prefix}_b{i}'], dtype=np.float64)))
        i += 1
    if not layers:
        raise ArtifactError(f'mismatched dimensions: no {prefix}_W0 layer in a deep model')
    return layers


def _check_chain(layers, prefix, n_in, n_out):
    width = n_in
    for i, (W, b) in enumerate(layers):
        if W.ndim != 2 or W.shape[1] != width or b.shape != (W.shape[0],):
            raise ArtifactError(
                f'mismatched dimensions: {prefix} layer {i} has W {W.shape} and b {b.shape}, '
                f'expected W (*, {width}) and b (W rows,)')
        width = W.shape[0]
    if width != n_out:
        raise ArtifactError(f'mismatched dimensions: {prefix} ends at width {width}, expected {n_out}')



def _mlp(h, layers):
    """The MLP's forward pass: (W^T, b) layers, ReLU between them, a linear output layer."""
    last = len(layers) - 1
    for i, (Wt, b) in enumerate(layers):
        h = h @ Wt
        h += b
        if i < last:
            np.maximum(h, 0.0, out=h)
    return h


class DeepLifting:
    """The deep model's lift: z = MLP_enc(x_n), x_n = MLP_dec(z) (ReLU between layers)."""

    def __init__(self, arrays, meta, n_x, n_z):
        enc, dec = _layers(arrays, 'enc'), _layers(arrays, 'dec')
        _check_chain(enc, 'encoder', n_x, n_z)
        _check_chain(dec, 'decoder', n_z, n_x)
        # Inference layout: h @ W.T as a contiguous (in, out) matrix.
        self._enc_t = [(np.ascontiguousarray(W.T), b) for W, b in enc]
        self._dec_t = [(np.ascontiguousarray(W.T), b) for W, b in dec]

    @staticmethod
    def file_entries(encoder, decoder):
        """(arrays, meta) a model file holds for these layers: lists of (W (out, in), b (out,))."""
        arrays = {}
        for prefix, layers in (('enc', encoder), ('dec', decoder)):
            for i, (W, b) in enumerate(layers):
                arrays[f'{prefix}_W{i}'], arrays[f'{prefix}_b{i}'] = W, b
        return arrays, {'activation': 'relu'}

    def encode(self, xn):
        return _mlp(xn, self._enc_t)

    def decode(self, z):
        return _mlp(z, self._dec_t)

    def state_encoder(self, scaler):
        """x (n_x,) float64, m -> z (n_z,): encode for one state on buffers made here, the same
        arithmetic as ``encode`` (bitwise); see KoopmanModel.state_encoder."""
        lo, scale, layers = scaler.lo, scaler._scale, self._enc_t
        xn = np.empty(lo.shape)
        hidden = [(Wt, b, np.empty(Wt.shape[1])) for Wt, b in layers[:-1]]
        W_last, b_last = layers[-1]

        def encode_one(x):
            h = np.subtract(x, lo, out=xn)      # the scaler's (x - lo) * scale - 1, in place
            h *= scale
            h -= 1.0
            for Wt, b, out in hidden:
                np.matmul(h, Wt, out=out)
                out += b
                np.maximum(out, 0.0, out=out)
                h = out
            z = h @ W_last           # a fresh array: the caller may keep it
            z += b_last
            return z
        return encode_one


class RbfLifting:
    """The RBF model's lift: z = [x_n; exp(-|x_n - c_i|^2 / (2 w^2))], x_n = C z."""

    def __init__(self, arrays, meta, n_x, n_z):
        if 'centers' not in arrays or 'C' not in arrays:
            raise ArtifactError('mismatched dimensions: an rbf model needs centers and C arrays')
        self.centers = arrays['centers']
        if self.centers.ndim != 2 or self.centers.shape[1] != n_x:
            raise ArtifactError(
                f'mismatched dimensions: centers is {self.centers.shape}, expected (n_c, {n_x})')
        if n_z != n_x + self.centers.shape[0]:
            raise ArtifactError(
                f'mismatched dimensions: n_z = {n_z} but n_x + centres = '
                f'{n_x} + {self.centers.shape[0]}')
        self.C = arrays['C']
        if self.C.shape != (n_x, n_z):
            raise ArtifactError(f'mismatched dimensions: C is {self.C.shape}, expected ({n_x}, {n_z})')
        width = meta.get('rbf_width')
        if not isinstance(width, (int, float)) or not width > 0:
            raise ArtifactError(f'an rbf model needs a positive rbf_width in its metadata, got {width!r}')
        self._gamma = 1.0 / (2.0 * float(width) ** 2)
        self._C_t = np.ascontiguousarray(self.C.T)
        self._c_t = np.ascontiguousarray(self.centers.T)
        self._c_sq = np.sum(self.centers ** 2, axis=1)

    @staticmethod
    def file_entries(centers, width, C):
        """(arrays, meta) a model file holds: centres (n_c, n_x) and sigma, normalised units."""
        return {'C': C, 'centers': centers}, {'rbf_kernel': 'gaussian', 'rbf_width': float(width)}

    def encode(self, xn):
        # |x - c|^2 = |x|^2 - 2 x.c + |c|^2: one matrix product for all centres.
        d2 = np.sum(xn * xn, axis=-1, keepdims=True) - 2.0 * (xn @ self._c_t) + self._c_sq
        np.maximum(d2, 0.0, out=d2)
        d2 *= -self._gamma
        return np.concatenate([xn, np.exp(d2, out=d2)], axis=-1)

    def decode(self, z):
        return z @ self._C_t


# One lifting class per model kind: built from the file's arrays and metadata, it encodes
# normalised states and decodes latents. A new kind is one class here, nothing else.
LIFTINGS = {'deep': DeepLifting, 'rbf': RbfLifting}
KINDS = tuple(LIFTINGS)


class KoopmanModel:
    """A lifted linear model of the tip: encode, linear latent dynamics, decode.

    Build one with :meth:`deep` or :meth:`rbf`, save it with :meth:`save`, read it with
    :func:`load_model`. All inputs accept leading batch dimensions; results are float64.
    """

    def __init__(self, kind, arrays, meta=None):
        if kind not in KINDS:
            raise ArtifactError(f'unknown model kind {kind!r} (known: {", ".join(KINDS)})')
        self.kind = kind
        self._arrays = {k: np.array(v, dtype=np.float64) for k, v in arrays.items() if k != 'meta'}
        a = self._arrays
        for name in ('A', 'B', 'x_lo', 'x_hi', 'u_lo', 'u_hi'):
            if name not in a:
                raise ArtifactError(f'mismatched dimensions: the model has no {name} array')
        self.A, self.B = a['A'], a['B']
        if self.A.ndim != 2 or self.A.shape[0] != self.A.shape[1]:
            raise ArtifactError(f'mismatched dimensions: A is {self.A.shape}, expected square')
        self.n_z = self.A.shape[0]
        if self.B.ndim != 2 or self.B.shape[0] != self.n_z:
            raise ArtifactError(f'mismatched dimensions: B is {self.B.shape}, expected ({self.n_z}, n_u)')
        self.n_u = self.B.shape[1]
        self.n_x = a['x_lo'].shape[0] if a['x_lo'].ndim == 1 else -1
        for name, n in (('x_lo', self.n_x), ('x_hi', self.n_x), ('u_lo', self.n_u), ('u_hi', self.n_u)):
            if a[name].shape != (n,) or n <= 0:
                raise ArtifactError(f'mismatched dimensions: {name} is {a[name].shape}, expected ({n},)')
        try:
            self.x_scaler = MinMaxScaler(a['x_lo'], a['x_hi'])
            self.u_scaler = MinMaxScaler(a['u_lo'], a['u_hi'])
        except ScalingError as e:
            raise ArtifactError(f'bad normalisation ranges: {e}') from None
        self.metadata = dict(meta or {})
        self.lifting = LIFTINGS[kind](a, self.metadata, self.n_x, self.n_z)
        self.C = getattr(self.lifting, 'C', None)           # the RBF output map; None for deep
        self.model_id = model_id_for(kind, self._arrays)
        self.history = int(self.metadata.get('history', 0) or 0)
        self.input_history = int(self.metadata.get('input_history', 0) or 0)
        self.n_pressure = int(self.metadata.get('n_pressure', 0) or 0)
        rest = self.n_x - self.n_pressure - self.input_history * self.n_u
        self.n_tip = int(self.metadata.get('n_tip', rest // (self.history + 1)))
        if self.history < 0 or self.input_history < 0 or self.n_pressure < 0 or \
                self.n_tip * (self.history + 1) != rest:
            raise ArtifactError(f'mismatched dimensions: n_x = {self.n_x} is not n_tip = {self.n_tip} '
                                f'times history + 1 = {self.history + 1}, plus n_pressure = '
                                f'{self.n_pressure}, plus input_history = {self.input_history} times '
                                f'n_u = {self.n_u}')
        for key, val in (('n_x', self.n_x), ('n_u', self.n_u), ('n_z', self.n_z)):
            if key in self.metadata and self.metadata[key] != val:
                raise ArtifactError(
                    f'mismatched dimensions: metadata says {key} = {self.metadata[key]}, arrays give {val}')
        if 'readout' in a and a['readout'].shape != (self.n_tip, self.n_z + 1):
            raise ArtifactError(f'mismatched dimensions: readout is {a["readout"].shape}, expected '
                                f'({self.n_tip}, {self.n_z + 1})')
        if 'residual_cov' in a and a['residual_cov'].shape != (self.n_z, self.n_z):
            raise ArtifactError(f'mismatched dimensions: residual_cov is {a["residual_cov"].shape}, expected '
                                f'({self.n_z}, {self.n_z})')
        self.metadata.update(format=FORMAT, format_version=FORMAT_VERSION, kind=kind,
                             model_id=self.model_id, n_x=self.n_x, n_u=self.n_u, n_z=self.n_z,
                             history=self.history, n_tip=self.n_tip, input_history=self.input_history,
                             n_pressure=self.n_pressure)

    # ---------------------------------------------------------------- construction
    @classmethod
    def deep(cls, encoder, decoder, A, B, x_range, u_range, meta=None):
        """encoder/decoder: lists of (W (out, in), b (out,)); x_range/u_range: (lo, hi)."""
        lift_arrays, lift_meta = DeepLifting.file_entries(encoder, decoder)
        return cls._build('deep', lift_arrays, lift_meta, A, B, x_range, u_range, meta)

    @classmethod
    def rbf(cls, centers, width, A, B, C, x_range, u_range, meta=None):
        """centers (n_c, n_x) normalised; width: Gaussian sigma in normalised units."""
        lift_arrays, lift_meta = RbfLifting.file_entries(centers, width, C)
        return cls._build('rbf', lift_arrays, lift_meta, A, B, x_range, u_range, meta)

    @classmethod
    def _build(cls, kind, lift_arrays, lift_meta, A, B, x_range, u_range, meta):
        arrays = {'A': A, 'B': B, 'x_lo': x_range[0], 'x_hi': x_range[1],
                  'u_lo': u_range[0], 'u_hi': u_range[1], **lift_arrays}
        return cls(kind, arrays, dict(meta or {}, **lift_meta))

    @property
    def centers(self):
        """The RBF centres (n_c, n_x) in normalised units (rbf models only)."""
        return self.lifting.centers

    def arrays(self):
        """A copy of the model's arrays (what the file holds besides meta)."""
        return {k: v.copy() for k, v in self._arrays.items()}

    def save(self, path):
        """Write the model to `path` (an .npz file; written whole, then renamed into place)."""
        path = os.fspath(path)
        tmp = path + '.tmp'
        meta = json.dumps(self.metadata, sort_keys=True, default=_json_default)
        with open(tmp, 'wb') as f:
            np.savez(f, meta=np.array(meta), **self._arrays)
        os.replace(tmp, path)
        return path

    # ---------------------------------------------------------------- state with history
    def stack_history(self, recent):
        """recent tips (..., history+1, n_tip), newest first -> model state (..., n_x).

        With history 0 (the paper's model: the state is the tip) this is the tip itself.
        """
        r = np.asarray(recent, dtype=np.float64)
        if r.shape[-2:] != (self.history + 1, self.n_tip):
            raise ValueError(f'recent tips must be (..., {self.history + 1}, {self.n_tip}) newest '
                             f'first, got shape {r.shape}')
        return r.reshape(*r.shape[:-2], (self.history + 1) * self.n_tip)

    @property
    def needs_pressure(self):
        return self.n_pressure > 0

    def state_of(self, recent, pressure=None, inputs=None):
        """The model state from its parts (history.StateSpec.assemble, the one assembly that training's
        stack_state and the controller's StateBuffer match): recent tips (history+1, n_tip) newest
        first, the measured pressures (n_pressure,) kPa, the previous inputs (input_history, n_u) kPa
        newest first (u_{k-1} first). Each part must have its size; a missing one is refused."""
        from .history import StateSpec
        return StateSpec.of(self).assemble(recent, pressure, inputs, f'model {self.model_id}')

    def tip_readout(self):
        """(W (n_tip, n_z), b (n_tip,)) with tip_n ~= W z + b (normalised tip), or None (readout.py)."""
        if 'readout' in self._arrays:
            r = self._arrays['readout']
            return r[:, :self.n_z].copy(), r[:, self.n_z].copy()
        if self.C is not None:
            return self.C[:self.n_tip].copy(), np.zeros(self.n_tip)
        return None

    def residual_cov(self):
        """(n_z, n_z) covariance of the one-step latent residuals on the training data, or None."""
        r = self._arrays.get('residual_cov')
        return None if r is None else r.copy()

    def tip_of(self, x):
        """The current tip (..., n_tip) of model states (..., n_x)."""
        return np.asarray(x)[..., :self.n_tip]

    # ---------------------------------------------------------------- normalisation
    def normalize_x(self, x):
        return self.x_scaler.transform(x)

    def denormalize_x(self, xn):
        return self.x_scaler.inverse_transform(xn)

    def normalize_u(self, u_kpa):
        return self.u_scaler.transform(u_kpa)

    def denormalize_u(self, u_n):
        return self.u_scaler.inverse_transform(u_n)

    # ---------------------------------------------------------------- lifting
    def _check_last(self, v, n, what):
        v = np.asarray(v, dtype=np.float64)
        if v.ndim == 0 or v.shape[-1] != n:
            raise ValueError(f'{what} must have last dimension {n}, got shape {v.shape}')
        return v

    def encode_normalized(self, xn):
        """Normalised state (..., n_x) -> z (..., n_z)."""
        return self.lifting.encode(xn)

    def decode_normalized(self, z):
        """z (..., n_z) -> normalised state (..., n_x)."""
        return self.lifting.decode(z)

    def encode(self, x):
        """x in metres (..., n_x) -> z (..., n_z) (normalisation included)."""
        x = self._check_last(x, self.n_x, 'x')
        return self.encode_normalized(self.normalize_x(x))

    def state_encoder(self):
        """A callable x (n_x,) -> z (n_z,) for one state at a time: the control step's encoder.  It gives
        what ``encode`` gives, to the bit, without its per-call checks and with its buffers made once
        (a deep model): the caller passes a float64 array of shape (n_x,)."""
        lifting = getattr(self.lifting, 'state_encoder', None)
        return lifting(self.x_scaler) if lifting is not None else self.encode

    def decode(self, z):
        """z (..., n_z) -> x in metres (..., n_x)."""
        z = self._check_last(z, self.n_z, 'z')
        return self.denormalize_x(self.decode_normalized(z))

    # ---------------------------------------------------------------- prediction
    def rollout(self, x0, U_kpa):
        """Batched open-loop prediction: x0 (..., n_x), U (..., H, n_u) kPa -> (..., H, n_x) m.

        The rollout stays in the lifted space (z+ = A z + B u_n) and decodes each step.
        """
        x0 = self._check_last(x0, self.n_x, 'x0')
        U = self._check_last(U_kpa, self.n_u, 'U_kpa')
        if U.ndim < 2 or U.shape[:-2] != x0.shape[:-1]:
            raise ValueError(f'U_kpa must be (..., H, {self.n_u}) matching x0 {x0.shape}, got {U.shape}')
        Bu = self.normalize_u(U) @ self.B.T                     # (..., H, n_z)
        At = self.A.T
        z = self.encode(x0)
        Z = np.empty(Bu.shape)
        for k in range(U.shape[-2]):
            z = z @ At + Bu[..., k, :]
            Z[..., k, :] = z
        return self.decode(Z)

    def predict(self, x0, U_kpa):
        """x0 (n_x,) m, U (H, n_u) kPa -> predicted tip positions (H, n_x) m after each input."""
        x0 = self._check_last(x0, self.n_x, 'x0')
        U = np.asarray(U_kpa, dtype=np.float64)
        if x0.ndim != 1 or U.ndim != 2:
            raise ValueError(f'predict takes x0 (n_x,) and U (H, n_u); got {x0.shape} and {U.shape} '
                             '(use rollout() for batches)')
        return self.rollout(x0, U)

    def __repr__(self):
        return (f'KoopmanModel(kind={self.kind!r}, id={self.model_id!r}, n_x={self.n_x}, '
                f'n_u={self.n_u}, n_z={self.n_z})')


def _json_default(o):
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(f'{type(o).__name__} is not JSON serialisable')


def load_model(path, n_x=None, n_u=None):
    """Read a model file. Optional n_x / n_u: the dimensions the caller needs.

    Raises ArtifactError naming the problem: the file is missing, truncated or not a model
    file, of another format version, or of mismatched dimensions.
    """
    path = os.fspath(path)
    if not os.path.exists(path):
        raise ArtifactError(f'model file {path} is missing (no such file)')
    if os.path.isdir(path):
        raise ArtifactError(f'model file {path} is a directory, not a model file')
    with open(path, 'rb') as f:
        head = f.read(4)
    if head != b'PK\x03\x04':
        if not head:
            raise ArtifactError(f'model file {path} is truncated (empty file)')
        raise ArtifactError(f'model file {path} is not a dkmpc model (not an .npz archive)')
    try:
        with np.load(path, allow_pickle=False) as npz:
            arrays = {name: npz[name] for name in npz.files}
    except (zipfile.BadZipFile, EOFError, OSError, ValueError, KeyError) as e:
        raise ArtifactError(f'model file {path} is truncated or corrupt ({type(e).__name__}: {e})') from e
    if 'meta' not in arrays:
        raise ArtifactError(f'model file {path} is not a dkmpc model (no meta entry)')
    try:
        meta = json.loads(str(arrays.pop('meta')))
    except ValueError as e:
        raise ArtifactError(f'model file {path} is corrupt (meta is not JSON: {e})') from e
    if not isinstance(meta, dict) or meta.get('format') != FORMAT:
        raise ArtifactError(f'model file {path} is not a dkmpc model (format {meta.get("format")!r})'
                            if isinstance(meta, dict) else f'model file {path} is not a dkmpc model')
    version = meta.get('format_version')
    if version != FORMAT_VERSION:
        raise ArtifactError(f'model file {path} has format version {version}; this code reads '
                            f'version {FORMAT_VERSION} (retrain or convert the model)')
    try:
        model = KoopmanModel(meta.get('kind'), arrays, meta)
    except ArtifactError as e:
        raise ArtifactError(f'model file {path}: {e}') from None
    if meta.get('model_id') and meta['model_id'] != model.model_id:
        raise ArtifactError(f'model file {path} is corrupt: its arrays hash to {model.model_id}, '
                            f'the file says {meta["model_id"]}')
    for name, want, got in (('n_x', n_x, model.n_x), ('n_u', n_u, model.n_u)):
        if want is not None and want != got:
            raise ArtifactError(f'model file {path} has mismatched dimensions: {name} = {got}, '
                                f'expected {want}')
    return model
