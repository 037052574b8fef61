"""The Koopman model: a lifting, linear latent dynamics and the normalisation, evaluated with numpy only.

    m = load_model('runs/dk.npz')          # ModelFileError says why a file cannot be used
    z = m.encode(x); x = m.decode(z); X = m.rollout(x0, U_kpa)

The file it is read from and written to is model_file.py's format; the lifting of each kind is
liftings.py's.  No torch: the controller loads model files with this module alone.
"""
import os

import numpy as np

from .liftings import LIFTINGS, MODEL_KINDS, DeepLifting, RbfLifting
from .model_file import FORMAT, FORMAT_VERSION, ModelFileError, model_id_for, read_model_file, write_model_file
from .scaling import MinMaxScaler, ScalingError


def model_entries(A, B, x_range, u_range, lifting_entries, meta=None):
    """(arrays, meta) of a model from its parts: the dynamics, the (lo, hi) normalisation ranges of x and u,
    and the lifting's own (arrays, meta) (``DeepLifting.file_entries``, ``RbfLifting.file_entries``)."""
    lift_arrays, lift_meta = lifting_entries
    arrays = {'A': A, 'B': B, 'x_lo': x_range[0], 'x_hi': x_range[1],
              'u_lo': u_range[0], 'u_hi': u_range[1], **lift_arrays}
    return arrays, dict(meta or {}, **lift_meta)


class KoopmanModel:
    """A lifted linear model of the tip: encode, linear latent dynamics, decode.

    Build one with :meth:`deep` or :meth:`rbf`, save it with :meth:`save`, read it with
    :func:`load_model`. All inputs accept leading batch dimensions; results are float64.
    """

    def __init__(self, kind, arrays, meta=None):
        if kind not in MODEL_KINDS:
            raise ModelFileError(f'unknown model kind {kind!r} (known: {", ".join(MODEL_KINDS)})')
        self.kind = kind
        self._arrays = {k: np.array(v, dtype=np.float64) for k, v in arrays.items() if k != 'meta'}
        a = self._arrays
        for name in ('A', 'B', 'x_lo', 'x_hi', 'u_lo', 'u_hi'):
            if name not in a:
                raise ModelFileError(f'mismatched dimensions: the model has no {name} array')
        self.A, self.B = a['A'], a['B']
        if self.A.ndim != 2 or self.A.shape[0] != self.A.shape[1]:
            raise ModelFileError(f'mismatched dimensions: A is {self.A.shape}, expected square')
        self.n_z = self.A.shape[0]
        if self.B.ndim != 2 or self.B.shape[0] != self.n_z:
            raise ModelFileError(f'mismatched dimensions: B is {self.B.shape}, expected ({self.n_z}, n_u)')
        self.n_u = self.B.shape[1]
        self.n_x = a['x_lo'].shape[0] if a['x_lo'].ndim == 1 else -1
        for name, n in (('x_lo', self.n_x), ('x_hi', self.n_x), ('u_lo', self.n_u), ('u_hi', self.n_u)):
            if a[name].shape != (n,) or n <= 0:
                raise ModelFileError(f'mismatched dimensions: {name} is {a[name].shape}, expected ({n},)')
        try:
            self.x_scaler = MinMaxScaler(a['x_lo'], a['x_hi'])
            self.u_scaler = MinMaxScaler(a['u_lo'], a['u_hi'])
        except ScalingError as e:
            raise ModelFileError(f'bad normalisation ranges: {e}') from None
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
            raise ModelFileError(f'mismatched dimensions: n_x = {self.n_x} is not n_tip = {self.n_tip} '
                                f'times history + 1 = {self.history + 1}, plus n_pressure = '
                                f'{self.n_pressure}, plus input_history = {self.input_history} times '
                                f'n_u = {self.n_u}')
        for key, val in (('n_x', self.n_x), ('n_u', self.n_u), ('n_z', self.n_z)):
            if key in self.metadata and self.metadata[key] != val:
                raise ModelFileError(
                    f'mismatched dimensions: metadata says {key} = {self.metadata[key]}, arrays give {val}')
        if 'readout' in a and a['readout'].shape != (self.n_tip, self.n_z + 1):
            raise ModelFileError(f'mismatched dimensions: readout is {a["readout"].shape}, expected '
                                f'({self.n_tip}, {self.n_z + 1})')
        if 'residual_cov' in a and a['residual_cov'].shape != (self.n_z, self.n_z):
            raise ModelFileError(f'mismatched dimensions: residual_cov is {a["residual_cov"].shape}, expected '
                                f'({self.n_z}, {self.n_z})')
        self.metadata.update(format=FORMAT, format_version=FORMAT_VERSION, kind=kind,
                             model_id=self.model_id, n_x=self.n_x, n_u=self.n_u, n_z=self.n_z,
                             history=self.history, n_tip=self.n_tip, input_history=self.input_history,
                             n_pressure=self.n_pressure)

    # ---------------------------------------------------------------- construction
    @classmethod
    def deep(cls, encoder, decoder, A, B, x_range, u_range, meta=None):
        """encoder/decoder: lists of (W (out, in), b (out,)); x_range/u_range: (lo, hi)."""
        return cls('deep', *model_entries(A, B, x_range, u_range, DeepLifting.file_entries(encoder, decoder), meta))

    @classmethod
    def rbf(cls, centers, width, A, B, C, x_range, u_range, meta=None):
        """centers (n_c, n_x) normalised; width: Gaussian sigma in normalised units."""
        return cls('rbf', *model_entries(A, B, x_range, u_range, RbfLifting.file_entries(centers, width, C), meta))

    @property
    def centers(self):
        """The RBF centres (n_c, n_x) in normalised units (rbf models only)."""
        return self.lifting.centers

    def arrays(self):
        """A copy of the model's arrays (what the file holds besides meta)."""
        return {k: v.copy() for k, v in self._arrays.items()}

    def save(self, path):
        """Write the model to `path` (an .npz file; written whole, then renamed into place)."""
        return write_model_file(path, self._arrays, self.metadata)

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
        """The model state from its parts (state.StateSpec.assemble, the one assembly that training's
        stack_state and the controller's StateBuffer match): recent tips (history+1, n_tip) newest
        first, the measured pressures (n_pressure,) kPa, the previous inputs (input_history, n_u) kPa
        newest first (u_{k-1} first). Each part must have its size; a missing one is refused."""
        from .state import StateSpec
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


def load_model(path, n_x=None, n_u=None):
    """Read a model file. Optional n_x / n_u: the dimensions the caller needs.

    Raises ModelFileError naming the problem: the file is missing, truncated or not a model
    file, of another format version, or of mismatched dimensions.
    """
    path = os.fspath(path)
    arrays, meta = read_model_file(path)
    try:
        model = KoopmanModel(meta.get('kind'), arrays, meta)
    except ModelFileError as e:
        raise ModelFileError(f'model file {path}: {e}') from None
    if meta.get('model_id') and meta['model_id'] != model.model_id:
        raise ModelFileError(f'model file {path} is corrupt: its arrays hash to {model.model_id}, '
                             f'the file says {meta["model_id"]}')
    for name, want, got in (('n_x', n_x, model.n_x), ('n_u', n_u, model.n_u)):
        if want is not None and want != got:
            raise ModelFileError(f'model file {path} has mismatched dimensions: {name} = {got}, '
                                 f'expected {want}')
    return model
