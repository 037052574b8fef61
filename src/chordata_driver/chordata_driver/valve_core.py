"""The valve driver's safety core (no rclpy): what goes on the wire.

ValveSafetyCore decides it; ValveDriver (valve_driver.py) ties it to a ValveTransport.
Safety behaviour (the package README repeats it):
- a command with the wrong channel count, or any NaN/inf, is rejected whole and counted; the last
  good command stays in force (the driver starts vented, so with no good command it stays vented);
- finite values are clamped per channel to [lo, hi] (default 0-40 kPa), clamped channels counted;
- setpoints move towards the target by at most max_rate_kpa_s * dt per step (dt capped at
  max_step_dt_s, so a stalled loop cannot make a jump); venting (all channels to 0 kPa) is the
  only change that skips the rate limit;
- the watchdog vents when no valid command arrived for watchdog_timeout_s; the next valid command
  resumes, ramping up from 0 kPa under the rate limit (passing below a channel's lo on the way);
- while inactive (lifecycle not active) the output is vented.
"""
import math
from dataclasses import dataclass
from typing import Any, Self

import numpy as np
from numpy.typing import ArrayLike


@dataclass
class ValveLimits:
    """Per-channel limits and timing of the safety core."""
    lo_kpa: np.ndarray
    hi_kpa: np.ndarray
    max_rate_kpa_s: float = 200.0
    watchdog_timeout_s: float = 0.25
    max_step_dt_s: float = 0.1

    @classmethod
    def uniform(cls, n_channels: int = 9, lo: float = 0.0, hi: float = 40.0, **kw: Any) -> Self:
        return cls(np.full(n_channels, float(lo)), np.full(n_channels, float(hi)), **kw)

    def __post_init__(self) -> None:
        self.lo_kpa = np.asarray(self.lo_kpa, dtype=float).reshape(-1)
        self.hi_kpa = np.asarray(self.hi_kpa, dtype=float).reshape(-1)
        n = self.lo_kpa.size
        if n == 0 or self.hi_kpa.size != n:
            raise ValueError(f'limits: lo has {n} channels, hi has {self.hi_kpa.size}; both need the channel count')
        if not (np.all(np.isfinite(self.lo_kpa)) and np.all(np.isfinite(self.hi_kpa))):
            raise ValueError('limits: every channel limit must be finite')
        bad = np.flatnonzero((self.lo_kpa < 0) | (self.hi_kpa < self.lo_kpa))
        if bad.size:
            i = int(bad[0])
            raise ValueError(f'limits: channel {i} has lo={self.lo_kpa[i]} hi={self.hi_kpa[i]} kPa; '
                             'need 0 <= lo <= hi')
        for name in ('max_rate_kpa_s', 'watchdog_timeout_s', 'max_step_dt_s'):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f'limits: {name} must be a positive number, got {v!r}')

    @property
    def n_channels(self) -> int:
        return self.lo_kpa.size


@dataclass
class Verdict:
    accepted: bool
    reason: str = 'ok'
    clamped: int = 0


class ValveSafetyCore:
    """Validate, clamp, rate-limit and watchdog pressure setpoints; times are seconds (any clock)."""

    def __init__(self, limits: ValveLimits) -> None:
        self.limits = limits
        n = limits.n_channels
        self.target = np.zeros(n)
        self.setpoints = np.zeros(n)
        self.vented = True
        self.status = 'vented: no command yet'
        self._last_cmd_t: float | None = None
        self._last_step_t: float | None = None
        self.counters = dict(received=0, accepted=0, rejected=0, clamped=0, watchdog_trips=0)
        self.last_reject = ''

    @property
    def n_channels(self) -> int:
        return self.limits.n_channels

    def command(self, pressures_kpa: ArrayLike, now: float) -> Verdict:
        """Offer a command; returns whether it was accepted and why not."""
        self.counters['received'] += 1
        n = self.n_channels
        try:
            p = np.asarray(pressures_kpa, dtype=float).reshape(-1)
        except (TypeError, ValueError):
            return self._reject('rejected: not a list of numbers')
        if p.size != n:
            return self._reject(f'rejected: {p.size} channels, expected {n}')
        bad = np.flatnonzero(~np.isfinite(p))
        if bad.size:
            return self._reject(f'rejected: channel {int(bad[0])} is {p[bad[0]]}')
        clipped = np.clip(p, self.limits.lo_kpa, self.limits.hi_kpa)
        n_clamped = int(np.count_nonzero(clipped != p))
        self.counters['accepted'] += 1
        self.counters['clamped'] += n_clamped
        self.target = clipped
        self._last_cmd_t = float(now)
        if self.vented:
            self.vented = False
        self.status = f'ok (clamped {n_clamped} channels)' if n_clamped else 'ok'
        return Verdict(True, self.status, n_clamped)

    def _reject(self, reason: str) -> Verdict:
        self.counters['rejected'] += 1
        self.last_reject = reason
        if not self.vented:
            self.status = reason + ' (keeping the last good command)'
        else:
            self.status = reason + ' (vented: no good command)'
        return Verdict(False, reason)

    def vent(self, reason: str) -> None:
        """Go to the safe state now: all setpoints 0 kPa until the next valid command."""
        self.vented = True
        self.target = np.zeros(self.n_channels)
        self.setpoints = np.zeros(self.n_channels)
        self._last_cmd_t = None
        self.status = 'vented: ' + reason

    def step(self, now: float) -> np.ndarray:
        """The setpoints to send at time `now` (a copy)."""
        now = float(now)
        if not self.vented and self._last_cmd_t is not None:
            age = now - self._last_cmd_t
            if age > self.limits.watchdog_timeout_s:
                self.counters['watchdog_trips'] += 1
                self.vent(f'watchdog: no valid command for {age:.2f} s')
        if self.vented:
            self.setpoints = np.zeros(self.n_channels)
        else:
            dt = 0.0 if self._last_step_t is None else now - self._last_step_t
            dt = min(max(dt, 0.0), self.limits.max_step_dt_s)
            max_delta = self.limits.max_rate_kpa_s * dt
            delta = np.clip(self.target - self.setpoints, -max_delta, max_delta)
            # never above hi; below lo only while ramping up from a vent towards a target >= lo
            self.setpoints = np.clip(self.setpoints + delta, 0.0, self.limits.hi_kpa)
        self._last_step_t = now
        return self.setpoints.copy()
