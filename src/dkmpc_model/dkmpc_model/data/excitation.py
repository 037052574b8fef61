"""Randomised pressure excitation for data collection (pure: no rclpy).

The ``signal`` picks the kind:

- ``random`` (the paper's): every channel holds a random level (uniform within its bounds) for
  a random duration (uniform in [hold_min_s, hold_max_s]), then moves to the next level: at once
  ('step'), linearly over ``transition_s`` ('ramp'), or along a half cosine ('smooth');
- ``multiscale``: the same levels, held for log-uniform times in [multiscale_min_s,
  multiscale_max_s], so fast changes (the lag and ringing) and long holds (the static gain) both
  come often;
- ``multisine``: per channel a sum of ``multisine_tones`` sines, log-spaced in [multisine_f_min_hz,
  multisine_f_max_hz], with random phases, scaled to the bounds (clipped at them);
- ``mix``: ``multiscale`` and ``multisine`` alternating every ``mix_period_s``.

Channels switch independently (``independent``) or all together.  The schedule is a pure
function of the seed and time: ``value(t)`` gives the same pressures wherever and however often
it is asked, which is what lets the live node and the in-process simulator collector agree.
"""
from __future__ import annotations

import bisect
import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass, fields
from typing import Any, NoReturn, Self

import numpy as np

from dkmpc_common import topics
from dkmpc_common.settings import SettingsError, from_flat, param

MODES = ('step', 'ramp', 'smooth')
SIGNALS = ('random', 'multiscale', 'multisine', 'mix')
# The multisine's sum has a standard deviation of this fraction of the half-range: clipped rarely.
MULTISINE_STD = 0.5
# A held level: one channel's (float) when channels switch independently, else every channel's (n,).
Level = float | np.ndarray


class ExcitationError(SettingsError):
    """An excitation setting out of range; the message names it."""


@dataclass
class ExcitationConfig:
    signal: str = param('random', 'kind of excitation: random (levels held a uniform time: the paper) | '
                        'multiscale (levels held a log-uniform time) | multisine | mix (multiscale and '
                        'multisine alternating)', choices=SIGNALS)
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
    multiscale_min_s: float = param(0.1, 'multiscale: shortest hold', lo=0.001, hi=3600.0, unit='s')
    multiscale_max_s: float = param(5.0, 'multiscale: longest hold', lo=0.001, hi=3600.0, unit='s')
    multisine_f_min_hz: float = param(0.05, 'multisine: lowest tone', lo=1e-4, hi=100.0, unit='Hz')
    multisine_f_max_hz: float = param(2.0, 'multisine: highest tone (below half of rate_hz)', lo=1e-4, hi=100.0,
                                      unit='Hz')
    multisine_tones: int = param(8, 'multisine: tones per channel, log-spaced', lo=1, hi=256)
    mix_period_s: float = param(20.0, 'mix: time spent in each kind before switching', lo=0.1, hi=3600.0, unit='s')
    independent: bool = param(True, 'channels switch at their own random times (false: all together)')
    rate_hz: float = param(20.0, 'command publish rate', lo=0.1, hi=1000.0, unit='Hz')
    duration_s: float = param(60.0, 'stop after this long (0: no limit)', lo=0.0, hi=1e7, unit='s')
    count: int = param(0, 'stop after this many commands (0: no limit)', lo=0, hi=2**31 - 1)
    final_kpa: list = param([0.0], 'pressure left on the valves at the end (one value: all channels)', lo=0.0,
                            hi=1000.0, unit='kPa')
    seed: int = param(0, 'seed of the random schedule', lo=0, hi=2**31 - 1)

    @classmethod
    def from_dict(cls, d: Mapping[str, Any], where: str = 'excitation settings') -> Self:
        try:
            cfg = from_flat(cls, d, where)
        except SettingsError as e:
            raise ExcitationError(str(e)) from None
        cfg.validate(where)
        return cfg

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    def _per_channel(self, name: str) -> np.ndarray:
        v = np.atleast_1d(np.asarray(getattr(self, name), dtype=np.float64))
        if v.size == 1:
            v = np.full(self.n_channels, v[0])
        if v.size != self.n_channels:
            raise ExcitationError(f'{name} has {v.size} values; give 1 or n_channels={self.n_channels}')
        if not np.isfinite(v).all():
            raise ExcitationError(f'{name} must be finite, got {v.tolist()}')
        return v

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        return self._per_channel('lower_kpa'), self._per_channel('upper_kpa')

    def final(self) -> np.ndarray:
        lo, hi = self.bounds()
        f = self._per_channel('final_kpa')
        return np.clip(f, lo, hi)

    def validate(self, where: str = 'excitation settings') -> None:
        def bad(msg: str) -> NoReturn:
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
        if self.signal not in SIGNALS:
            bad(f"signal must be one of {', '.join(SIGNALS)}, got {self.signal!r}")
        if not 0 < self.multiscale_min_s <= self.multiscale_max_s:
            bad(f'need 0 < multiscale_min_s <= multiscale_max_s, got {self.multiscale_min_s}, '
                f'{self.multiscale_max_s}')
        if self.signal in ('multiscale', 'mix') and self.mode != 'step' and self.transition_s > self.multiscale_min_s:
            bad(f'transition_s must be <= multiscale_min_s={self.multiscale_min_s}, got {self.transition_s}')
        if not 0 < self.multisine_f_min_hz <= self.multisine_f_max_hz < self.rate_hz / 2:
            bad(f'need 0 < multisine_f_min_hz <= multisine_f_max_hz < rate_hz / 2 = {self.rate_hz / 2:g} Hz, got '
                f'{self.multisine_f_min_hz}, {self.multisine_f_max_hz}')
        if self.duration_s < 0 or self.count < 0:
            bad(f'duration_s and count must be >= 0 (0: no limit), got {self.duration_s}, {self.count}')


@dataclass
class ExciteSettings(ExcitationConfig):
    """The excite node's parameters: the schedule's settings plus the node's own."""
    command_topic: str = param(topics.PRESSURE_CMD, 'topic the PressureCommands go to')
    final_repeats: int = param(5, 'times the final command is sent (at rate_hz)', lo=1, hi=1000)
    wait_for_subscriber_s: float = param(10.0, 'wait up to this long for a subscriber before starting '
                                         '(0: start at once)', lo=0.0, hi=3600.0, unit='s')

    def excitation_config(self) -> ExcitationConfig:
        return ExcitationConfig(**{f.name: getattr(self, f.name) for f in fields(ExcitationConfig)})


class Excitation:
    """The random schedule of one seed: ``value(t)`` (kPa, shape (n,)) for t >= 0 s since the start."""

    def __init__(self, config: ExcitationConfig | None = None, **overrides: Any) -> None:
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
        self._times: list[list[float]] = [[0.0] for _ in range(streams)]
        self._levels: list[list[Level]] = [[self._draw(i)] for i in range(streams)]
        # multisine: tones (Hz) and per channel phases from their own stream (the levels' draws
        # stay those of the same seed); with `independent` false all channels share the phases.
        tones = int(cfg.multisine_tones)
        self._freqs = np.geomspace(cfg.multisine_f_min_hz, cfg.multisine_f_max_hz, tones)
        phase_rng = np.random.default_rng([int(cfg.seed), 1 << 20])
        phases = phase_rng.uniform(0.0, 2 * math.pi, size=(self.n if cfg.independent else 1, tones))
        self._phases = np.broadcast_to(phases, (self.n, tones))
        self._tone_amp = MULTISINE_STD / math.sqrt(tones / 2)    # sum of `tones` unit sines: std sqrt(tones / 2)

    # -- schedule ---------------------------------------------------------------------------
    def _draw(self, i: int) -> Level:
        u = self._rngs[i].uniform(size=1 if self.config.independent else self.n)
        if self.config.independent:
            return self.lo[i] + u[0] * (self.hi[i] - self.lo[i])
        return self.lo + u * (self.hi - self.lo)

    def _hold(self, rng: np.random.Generator) -> float:
        c = self.config
        if c.signal == 'random':
            return rng.uniform(c.hold_min_s, c.hold_max_s)
        return math.exp(rng.uniform(math.log(c.multiscale_min_s), math.log(c.multiscale_max_s)))

    def _extend(self, i: int, t: float) -> None:
        times, levels, rng = self._times[i], self._levels[i], self._rngs[i]
        while times[-1] <= t:
            times.append(times[-1] + self._hold(rng))
            levels.append(self._draw(i))

    def _stream_value(self, i: int, t: float) -> Level:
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

    def _multisine(self, t: float) -> np.ndarray:
        mid, half = 0.5 * (self.hi + self.lo), 0.5 * (self.hi - self.lo)
        s = np.sin(2 * math.pi * self._freqs * t + self._phases).sum(axis=1) * self._tone_amp
        return mid + half * s

    def value(self, t: float) -> np.ndarray:
        """Pressures (kPa) of the schedule at time t (s since the start; t < 0 gives the first level)."""
        t = max(float(t), 0.0)
        signal = self.config.signal
        if signal == 'mix':
            signal = 'multisine' if int(t // self.config.mix_period_s) % 2 else 'multiscale'
        if signal == 'multisine':
            return np.clip(self._multisine(t), self.lo, self.hi)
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
