"""Randomised pressure excitation for data collection (pure: no rclpy).

Every channel holds a random level (uniform within its bounds) for a random duration (uniform
in [hold_min_s, hold_max_s]), then moves to the next level: at once ('step'), linearly over
``transition_s`` ('ramp'), or along a half cosine over ``transition_s`` ('smooth').  Channels
switch independently (``independent``) or all together.  The schedule is a pure function of
the seed and time: ``value(t)`` gives the same pressures wherever and however often it is
asked, which is what lets the live node and the in-process simulator collector agree.
"""
from __future__ import annotations

import bisect
import math
from dataclasses import asdict, dataclass, fields

import numpy as np

from dkmpc_ros.settings import SettingsError, from_flat, param

MODES = ('step', 'ramp', 'smooth')


class ExcitationError(SettingsError):
    """An excitation setting out of range; the message names it."""


@dataclass
class ExcitationConfig:
    n_channels: int = param(9, 'number of pressure channels', lo=1, hi=64)
    lower_kpa: list = param([0.0], 'lowest level per channel (one value: all channels)', lo=0.0, hi=1000.0,
                            unit='kPa')
    upper_kpa: list = param([40.0], 'highest level per channel (one value: all channels); at most '
                            'rated_max_kpa', lo=0.0, hi=1000.0, unit='kPa')
    rated_max_kpa: float = param(40.0, 'rated pressure of the valves and bellows: levels above it are refused '
                                 '(raise it only for hardware rated higher)', lo=0.0, hi=1000.0, unit='kPa')
    hold_min_s: float = param(0.3, 'shortest time a level is held', lo=0.001, hi=3600.0, unit='s')
    hold_max_s: float = param(2.0, 'longest time a level is held', lo=0.001, hi=3600.0, unit='s')
    mode: str = param('step', 'how levels change: step | ramp | smooth (half cosine)', choices=MODES)
    transition_s: float = param(0.3, 'ramp / smooth transition time (<= hold_min_s)', lo=0.0, hi=3600.0, unit='s')
    independent: bool = param(True, 'channels switch at their own random times (false: all together)')
    rate_hz: float = param(20.0, 'command publish rate', lo=0.1, hi=1000.0, unit='Hz')
    duration_s: float = param(60.0, 'stop after this long (0: no limit)', lo=0.0, hi=1e7, unit='s')
    count: int = param(0, 'stop after this many commands (0: no limit)', lo=0, hi=2**31 - 1)
    final_kpa: list = param([0.0], 'pressure left on the valves at the end (one value: all channels)', lo=0.0,
                            hi=1000.0, unit='kPa')
    seed: int = param(0, 'seed of the random schedule', lo=0, hi=2**31 - 1)

    @classmethod
    def from_dict(cls, d, where='excitation settings'):
        try:
            cfg = from_flat(cls, d, where)
        except SettingsError as e:
            raise ExcitationError(str(e)) from None
        cfg.validate(where)
        return cfg

    def to_dict(self):
        return asdict(self)

    def _per_channel(self, name):
        v = np.atleast_1d(np.asarray(getattr(self, name), dtype=np.float64))
        if v.size == 1:
            v = np.full(self.n_channels, v[0])
        if v.size != self.n_channels:
            raise ExcitationError(f'{name} has {v.size} values; give 1 or n_channels={self.n_channels}')
        if not np.isfinite(v).all():
            raise ExcitationError(f'{name} must be finite, got {v.tolist()}')
        return v

    def bounds(self):
        return self._per_channel('lower_kpa'), self._per_channel('upper_kpa')

    def final(self):
        lo, hi = self.bounds()
        f = self._per_channel('final_kpa')
        return np.clip(f, lo, hi)

    def validate(self, where='excitation settings'):
        def bad(msg):
            raise ExcitationError(f'{where}: {msg}')
        if int(self.n_channels) < 1:
            bad(f'n_channels must be >= 1, got {self.n_channels}')
        lo, hi = self.bounds()
        if hi.max() > self.rated_max_kpa:       # final_kpa is clamped to [lower, upper]
            bad(f'upper_kpa up to {hi.max():g} kPa is above rated_max_kpa = {self.rated_max_kpa:g} kPa '
                '(the rating of the valves and bellows)')
        if (hi < lo).any():
            bad(f'upper_kpa must be >= lower_kpa on every channel (lower {lo.tolist()}, upper {hi.tolist()})')
        self._per_channel('final_kpa')
        if not 0 < self.hold_min_s <= self.hold_max_s:
            bad(f'need 0 < hold_min_s <= hold_max_s, got {self.hold_min_s}, {self.hold_max_s}')
        if self.mode not in MODES:
            bad(f"mode must be one of {', '.join(MODES)}, got {self.mode!r}")
        if self.transition_s < 0 or (self.mode != 'step' and self.transition_s > self.hold_min_s):
            bad(f'transition_s must be in [0, hold_min_s={self.hold_min_s}], got {self.transition_s}')
        if not self.rate_hz > 0:
            bad(f'rate_hz must be > 0, got {self.rate_hz}')
        if self.duration_s < 0 or self.count < 0:
            bad(f'duration_s and count must be >= 0 (0: no limit), got {self.duration_s}, {self.count}')


@dataclass
class ExciteSettings(ExcitationConfig):
    """The excite node's parameters: the schedule's settings plus the node's own."""
    command_topic: str = param('/chordata/pressure_cmd', 'topic the PressureCommands go to')
    final_repeats: int = param(5, 'times the final command is sent (at rate_hz)', lo=1, hi=1000)
    wait_for_subscriber_s: float = param(10.0, 'wait up to this long for a subscriber before starting '
                                         '(0: start at once)', lo=0.0, hi=3600.0, unit='s')

    def excitation_config(self) -> ExcitationConfig:
        return ExcitationConfig(**{f.name: getattr(self, f.name) for f in fields(ExcitationConfig)})


class Excitation:
    """The random schedule of one seed: ``value(t)`` (kPa, shape (n,)) for t >= 0 s since the start."""

    def __init__(self, config: ExcitationConfig | None = None, **overrides):
        cfg = config or ExcitationConfig()
        if overrides:
            cfg = ExcitationConfig.from_dict({**cfg.to_dict(), **overrides})
        cfg.validate()
        self.config = cfg
        self.n = int(cfg.n_channels)
        self.lo, self.hi = cfg.bounds()
        streams = self.n if cfg.independent else 1
        self._rngs = [np.random.default_rng([int(cfg.seed), i]) for i in range(streams)]
        # per stream: switch times (start of each hold) and the level vectors held
        self._times = [[0.0] for _ in range(streams)]
        self._levels = [[self._draw(i)] for i in range(streams)]

    # -- schedule ---------------------------------------------------------------------------
    def _draw(self, i):
        u = self._rngs[i].uniform(size=1 if self.config.independent else self.n)
        if self.config.independent:
            return self.lo[i] + u[0] * (self.hi[i] - self.lo[i])
        return self.lo + u * (self.hi - self.lo)

    def _extend(self, i, t):
        times, levels, rng = self._times[i], self._levels[i], self._rngs[i]
        while times[-1] <= t:
            times.append(times[-1] + rng.uniform(self.config.hold_min_s, self.config.hold_max_s))
            levels.append(self._draw(i))

    def _stream_value(self, i, t):
        self._extend(i, t)
        times, levels = self._times[i], self._levels[i]
        j = bisect.bisect_right(times, t) - 1          # hold j started at times[j] <= t
        level = levels[j]
        T = self.config.transition_s
        if j == 0 or self.config.mode == 'step' or T <= 0 or t - times[j] >= T:
            return level
        s = (t - times[j]) / T
        if self.config.mode == 'smooth':
            s = 0.5 - 0.5 * math.cos(math.pi * s)
        return levels[j - 1] + s * (level - levels[j - 1])

    def value(self, t: float) -> np.ndarray:
        """Pressures (kPa) of the schedule at time t (s since the start; t < 0 gives the first level)."""
        t = max(float(t), 0.0)
        if self.config.independent:
            out = np.array([self._stream_value(i, t) for i in range(self.n)], dtype=np.float64)
        else:
            out = np.array(self._stream_value(0, t), dtype=np.float64)
        return np.clip(out, self.lo, self.hi)

    def switch_times(self, i: int = 0, until: float | None = None) -> np.ndarray:
        """The times hold levels of stream i start (channel i when independent), up to ``until``."""
        if until is not None:
            self._extend(i, until)
        return np.array(self._times[i])

    # -- publishing plan --------------------------------------------------------------------
    @property
    def period(self) -> float:
        return 1.0 / self.config.rate_hz

    def n_commands(self) -> int | None:
        """How many commands the run publishes before the final one (None: no limit)."""
        limits = []
        if self.config.duration_s > 0:
            limits.append(int(math.floor(self.config.duration_s * self.config.rate_hz + 1e-9)))
        if self.config.count > 0:
            limits.append(int(self.config.count))
        return min(limits) if limits else None

    def command(self, k: int) -> np.ndarray:
        """The k-th command of the run (k = 0, 1, ...), published at k * period."""
        return self.value(k * self.period)

    def final(self) -> np.ndarray:
        return self.config.final()
