"""Min-max scaling to [-1, 1] (paper Eq. 12): the one normalisation of the dataset, of training
and of the model file, so a model is always evaluated in the units it was trained in.

numpy only: the controller loads model files, and with them this module, without torch.
"""
import warnings

import numpy as np

CONSTANT_TOL = 1e-12   # a feature whose range is below this (relative to max(1, |lo|)) is constant


class ScalingError(ValueError):
    """Data or ranges a scaler cannot use; the message says why."""


class ScalingWarning(UserWarning):
    """A feature constant in the data a scaler is fitted on (it is scaled to 0)."""


class MinMaxScaler:
    """Per feature of arrays (..., n): v_n = 2 (v - lo) / (hi - lo) - 1, and back.

    :meth:`fit` gives a feature constant in the data the range (v - 1, v + 1), so it maps to 0
    and back to v, never to NaN. Ranges given with hi == lo (fit never makes them) are read
    with a span of 1, as model files always have been, so no NaN there either.
    """

    def __init__(self, lo, hi):
        self.lo = np.array(lo, dtype=np.float64)
        self.hi = np.array(hi, dtype=np.float64)
        if self.lo.ndim != 1 or self.lo.shape != self.hi.shape:
            raise ScalingError(f'scaler lo and hi must be 1-D of one length, got {self.lo.shape} '
                               f'and {self.hi.shape}')
        if not (np.isfinite(self.lo).all() and np.isfinite(self.hi).all()) or (self.hi < self.lo).any():
            raise ScalingError('scaler ranges must be finite with hi >= lo')
        span = self.hi - self.lo
        span = np.where(span > 0.0, span, 1.0)
        # This exact arithmetic is what model files have always been evaluated with: keep it,
        # so an existing model gives bit-identical outputs.
        self._scale = 2.0 / span                 # v_n = (v - lo) * scale - 1
        self._half = span / 2.0                  # v = (v_n + 1) * half + lo

    @classmethod
    def fit(cls, X, pad=0.0, names=None):
        """The scaler of data X (..., n): its min and max per feature, each range widened by the
        fraction `pad`; a constant feature gets (v - 1, v + 1) and a ScalingWarning naming it
        (names: one per feature, for that message)."""
        X = np.asarray(X, dtype=np.float64)
        if X.ndim == 0 or X.size == 0:
            raise ScalingError('cannot fit a scaler on no data')
        X = X.reshape(-1, X.shape[-1])
        bad = ~np.isfinite(X)
        if bad.any():
            rows = np.flatnonzero(bad.any(axis=1))
            raise ScalingError(f'cannot fit a scaler: {int(bad.sum())} NaN/inf values in {rows.size} '
                               f'rows (first rows {rows[:5].tolist()})')
        lo, hi = X.min(axis=0), X.max(axis=0)
        span = hi - lo
        const = span <= CONSTANT_TOL * np.maximum(1.0, np.abs(lo))
        if const.any():
            which = ', '.join(f'{names[i] if names else f"feature {i}"} = {lo[i]:g}'
                              for i in np.flatnonzero(const))
            warnings.warn(f'constant feature(s) in the data: {which}; they are scaled to 0',
                          ScalingWarning, stacklevel=2)
        lo, hi = lo - pad * span, hi + pad * span
        return cls(np.where(const, lo - 1.0, lo), np.where(const, hi + 1.0, hi))

    @property
    def n(self):
        return int(self.lo.size)

    @property
    def half_range(self):
        """(hi - lo) / 2 per feature: one normalised unit in physical units (span 1 where hi == lo)."""
        return self._half.copy()

    @property
    def range(self):
        """(lo, hi): what a model file stores of this scaler."""
        return self.lo.copy(), self.hi.copy()

    def _check(self, V):
        V = np.asarray(V, dtype=np.float64)
        if V.shape[-1:] != (self.n,):
            raise ScalingError(f'expected {self.n} features in the last axis, got shape {V.shape}')
        return V

    def transform(self, V):
        """Physical units (..., n) -> normalised (..., n)."""
        return (self._check(V) - self.lo) * self._scale - 1.0

    def inverse_transform(self, Vn):
        """Normalised (..., n) -> physical units (..., n)."""
        return (self._check(Vn) + 1.0) * self._half + self.lo

    def __repr__(self):
        return f'MinMaxScaler(lo={self.lo.tolist()}, hi={self.hi.tolist()})'
