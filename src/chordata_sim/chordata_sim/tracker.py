"""The stereo tracker: samples the tip at a fixed rate with noise, latency and dropouts."""
from __future__ import annotations

from typing import Callable, NamedTuple

import numpy as np

from .config import TrackerConfig


class TipSample(NamedTuple):
    """One tracker frame: ``stamp`` = measurement time (s, the header stamp), ``available`` =
    when the tracker delivers it (stamp + latency, the publish time), ``position`` (3,) m."""
    stamp: float
    available: float
    position: np.ndarray


class Tracker:
    """``sample(t)`` measures ``source()`` (the true tip) now, stamped t.

    Every frame draws its noise and its dropout decision from the tracker's own random streams,
    whether or not it is dropped, so one seed gives the same noise sequence whatever happens.
    Dropouts: a frame starts one with probability ``dropout_rate``; a dropout lasts a
    geometric number of frames with mean ``dropout_mean_frames``.  Every reported position is
    the true tip plus ``bias_m`` (a calibration error, constant) plus the noise.  Stalls
    (``stall_frames``, from a stream of their own, so that they change no noise or dropout): a frame
    starts one with probability ``stall_rate``; its delivery is held 1 to ``stall_max_frames``
    periods, each later frame one period less, which delivers them late and together.
    """

    def __init__(self, config: TrackerConfig, source: Callable[[], np.ndarray], seed=0):
        self.config = config
        self.source = source
        self.period = 1.0 / config.rate_hz
        self.noise = float(config.noise_std_m)
        self.bias = np.asarray(config.bias_m, dtype=float).reshape(3)
        self.latency = float(config.latency_s)
        self.p_start = float(config.dropout_rate)
        self.p_continue = 1.0 - 1.0 / float(config.dropout_mean_frames)
        self.stall_rate = float(config.stall_rate)
        self.stall_max = int(config.stall_max_frames)
        self.reset(seed)

    def reset(self, seed=None):
        if seed is not None or not hasattr(self, '_rng'):
            self._rng = np.random.default_rng(np.random.SeedSequence(
                [0 if seed is None else int(seed), 2]))
            self._stall_rng = np.random.default_rng(np.random.SeedSequence(
                [0 if seed is None else int(seed), 3]))
        self._in_dropout = False
        self._stall = 0
        self.frames = 0
        self.dropouts = 0
        self.stalls = 0

    def stall_frames(self) -> int:
        """The periods this frame's delivery is held back (0 but in a stall); once per frame."""
        u = self._stall_rng.random()
        k = int(self._stall_rng.integers(1, self.stall_max + 1))
        if u < self.stall_rate:
            self._stall = k
            self.stalls += 1
        held, self._stall = self._stall, max(self._stall - 1, 0)
        return held

    def sample(self, t) -> TipSample | None:
        """The frame measured at time t, or None if the marker is not seen in it."""
        u = self._rng.random()
        n = self._rng.standard_normal(3)
        self.frames += 1
        self._in_dropout = u < (self.p_continue if self._in_dropout else self.p_start)
        if self._in_dropout:
            self.dropouts += 1
            return None
        return TipSample(float(t), float(t) + self.latency, self.source() + self.bias + self.noise * n)
