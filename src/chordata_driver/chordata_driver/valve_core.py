"""The valve driver's safety core and its driver loop (no rclpy).

ValveSafetyCore decides what goes on the wire; ValveDriver ties it to a ValveTransport.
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
ValveDriver.report() is the /diagnostics status: WARN for a period in which commands were rejected,
the watchdog vented or writes failed, OK again after a clean one, ERROR while the link is down.
A device that vanishes (the transport raises LinkLost) is reopened every reconnect_interval_s;
meanwhile the output is vented and commands are refused; once it is back the first thing written
is a vent, and only vents follow until a new valid command arrives.
"""
import math
from dataclasses import dataclass
from datetime import datetime, timezone

import numpy as np

from chordata_driver.valve_transports import LinkLost
from dkmpc_ros.conversions import ERROR, OK, WARN

LINK_DOWN_AFTER = 5        # writes in a row without an answer: the link is down (ERROR)


def stamp(t):
    """A time for the humans reading /diagnostics: UTC for a wall clock, seconds otherwise."""
    if t > 1e9:
        return datetime.fromtimestamp(t, timezone.utc).isoformat(timespec='milliseconds')
    return f't={t:.3f} s'


@dataclass
class ValveLimits:
    """Per-channel limits and timing of the safety core."""
    lo_kpa: np.ndarray
    hi_kpa: np.ndarray
    max_rate_kpa_s: float = 200.0
    watchdog_timeout_s: float = 0.25
    max_step_dt_s: float = 0.1

    @classmethod
    def uniform(cls, n_channels=9, lo=0.0, hi=40.0, **kw):
        return cls(np.full(n_channels, float(lo)), np.full(n_channels, float(hi)), **kw)

    def __post_init__(self):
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
    def n_channels(self):
        return self.lo_kpa.size


@dataclass
class Verdict:
    accepted: bool
    reason: str = 'ok'
    clamped: int = 0


class ValveSafetyCore:
    """Validate, clamp, rate-limit and watchdog pressure setpoints; times are seconds (any clock)."""

    def __init__(self, limits: ValveLimits):
        self.limits = limits
        n = limits.n_channels
        self.target = np.zeros(n)
        self.setpoints = np.zeros(n)
        self.vented = True
        self.status = 'vented: no command yet'
        self._last_cmd_t = None
        self._last_step_t = None
        self.counters = dict(received=0, accepted=0, rejected=0, clamped=0, watchdog_trips=0)
        self.last_reject = ''

    @property
    def n_channels(self):
        return self.limits.n_channels

    def command(self, pressures_kpa, now) -> Verdict:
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

    def _reject(self, reason):
        self.counters['rejected'] += 1
        self.last_reject = reason
        if not self.vented:
            self.status = reason + ' (keeping the last good command)'
        else:
            self.status = reason + ' (vented: no good command)'
        return Verdict(False, reason)

    def vent(self, reason):
        """Go to the safe state now: all setpoints 0 kPa until the next valid command."""
        self.vented = True
        self.target = np.zeros(self.n_channels)
        self.setpoints = np.zeros(self.n_channels)
        self._last_cmd_t = None
        self.status = 'vented: ' + reason

    def step(self, now) -> np.ndarray:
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


@dataclass
class DriverState:
    """What one driver step did: the setpoints written, what the device measured."""
    stamp: float
    setpoints_kpa: np.ndarray
    measured_kpa: np.ndarray = None      # None when the device did not answer (or has no sensors)
    vented: bool = True
    status: str = ''
    active: bool = False


class ValveDriver:
    """The safety core in front of a transport; the lifecycle node calls these methods.

    open() (configure), activate(), deactivate() / close() vent; tick(now) writes one step.
    """

    def __init__(self, core: ValveSafetyCore, transport, reconnect_interval_s=0.5):
        self.core = core
        self.transport = transport
        self.reconnect_interval_s = float(reconnect_interval_s)
        self.active = False
        self.opened = False
        self.link_down_since = None        # the time the device vanished; None while it is there
        self._next_reconnect = 0.0
        self._restored = False             # reconnected since the last report()
        self.counters = dict(writes=0, no_answer=0, transport_errors=0, reconnects=0)
        self.consecutive_failures = 0      # writes in a row that failed or got no answer
        self.last_error = ''
        self.last_measured = None
        self._reported = {}                # counters at the previous report()

    def open(self):
        self.transport.open()
        self.opened = True
        self._vent_device('configured')

    def activate(self):
        if not self.opened:
            raise RuntimeError('valve driver: activate() before open()')
        self.core.vent('activated: waiting for a command')
        self.active = True

    def deactivate(self, reason='deactivated'):
        self.active = False
        self.core.vent(reason)
        if self.opened:
            self._vent_device(reason)

    def close(self, reason='closed'):
        if self.opened:
            self.deactivate(reason)
            self.transport.close()
            self.opened = False

    def command(self, pressures_kpa, now) -> Verdict:
        why = ('driver not active' if not self.active else
               f'link down since {stamp(self.link_down_since)}' if self.link_down_since is not None else '')
        if why:                            # a command sent while the device was gone never applies
            self.core.counters['received'] += 1
            self.core.counters['rejected'] += 1
            self.core.last_reject = 'rejected: ' + why
            return Verdict(False, self.core.last_reject)
        return self.core.command(pressures_kpa, now)

    def _link_lost(self, e, now):
        self.link_down_since = float(now)
        self._next_reconnect = float(now) + self.reconnect_interval_s
        self.counters['transport_errors'] += 1
        self.consecutive_failures += 1
        self.last_error = f'{type(e).__name__}: {e}'
        self.core.vent(f'link down since {stamp(now)}')

    def _try_reconnect(self, now):
        if now < self._next_reconnect:
            return
        self._next_reconnect = float(now) + self.reconnect_interval_s
        try:
            self.transport.reconnect()
            self.transport.vent()          # the first thing the device hears again: vent
        except Exception as e:             # still gone (LinkLost, TransportError, OSError)
            self.last_error = f'reconnect: {type(e).__name__}: {e}'
            return
        self.counters['reconnects'] += 1
        self.link_down_since = None
        self.consecutive_failures = 0
        self._restored = True
        self.core.vent('link restored: vented until a new command')

    def tick(self, now) -> DriverState:
        if not self.active and not self.core.vented:
            self.core.vent('inactive')
        if self.opened and self.link_down_since is not None:
            self._try_reconnect(now)
        sp = self.core.step(now)
        measured = None
        if self.opened and self.active and self.link_down_since is None:
            try:
                measured = self.transport.write_setpoints(sp)
                self.counters['writes'] += 1
                if getattr(self.transport, 'last_ok', True):
                    self.consecutive_failures = 0
                else:
                    self.counters['no_answer'] += 1
                    self.consecutive_failures += 1
            except LinkLost as e:   # the device is gone: vented here, reopened now and then
                self._link_lost(e, now)
                sp = self.core.step(now)   # what stands now: vented
            except Exception as e:  # the link failed: report, keep trying next tick
                self.counters['transport_errors'] += 1
                self.consecutive_failures += 1
                self.last_error = f'{type(e).__name__}: {e}'
        if measured is not None:
            self.last_measured = np.asarray(measured, dtype=float)
        status = self.core.status if self.active else 'inactive (vented)'
        if self.link_down_since is not None:
            status = f'link down since {stamp(self.link_down_since)}: vented, reconnecting'
        elif self.active and self.consecutive_failures:
            status = f'link: {self.consecutive_failures} writes without an answer; ' + status
        return DriverState(float(now), sp, None if measured is None else np.asarray(measured, float),
                           self.core.vented or not self.active, status, self.active)

    def _vent_device(self, reason):
        if self.link_down_since is not None:
            return                         # nothing to reach; the board's own watchdog vents it
        try:
            self.transport.vent()
        except Exception as e:
            self.counters['transport_errors'] += 1
            self.last_error = f'vent on {reason}: {type(e).__name__}: {e}'

    def diagnostics(self):
        """Flat key -> value for /diagnostics."""
        d = {k: v for k, v in self.core.counters.items()}
        d.update(self.counters)
        d.update(getattr(self.transport, 'stats', {}))
        d['consecutive_failures'] = self.consecutive_failures
        d['active'] = self.active
        d['vented'] = self.core.vented
        d['status'] = self.core.status
        d['last_error'] = self.last_error
        d['link'] = 'up' if self.link_down_since is None else f'down since {stamp(self.link_down_since)}'
        return d

    def report(self):
        """(level, message, values) of one /diagnostics message; "new" counts since the previous call."""
        d = self.diagnostics()
        new = {k: d[k] - self._reported.get(k, 0) for k in ('rejected', 'watchdog_trips', 'no_answer',
                                                             'transport_errors')}
        self._reported = {k: d[k] for k in new}
        restored, self._restored = self._restored, False
        if self.link_down_since is not None:
            return ERROR, (f'link down since {stamp(self.link_down_since)} ({self.last_error}); vented, '
                           f'reconnecting every {self.reconnect_interval_s:g} s'), d
        if d['consecutive_failures'] >= LINK_DOWN_AFTER:
            return ERROR, f'link down: {d["consecutive_failures"]} writes failed {d["last_error"]}', d
        events = self._events(new)
        if restored:
            events.insert(0, f'link restored (reconnects: {d["reconnects"]}): vented until a new command')
        if not d['active']:
            return WARN, '; '.join(['inactive (vented)'] + events), d
        if events:
            return WARN, '; '.join(events), d
        return OK, d['status'], d

    def _events(self, new):
        """What went wrong since the last report, counted, for the diagnostics message."""
        events = []
        if new['rejected']:
            events.append(f'{new["rejected"]} command(s) rejected since the last report '
                          f'(last: {self.core.last_reject})')
        if new['watchdog_trips']:
            events.append(f'watchdog vented {new["watchdog_trips"]} time(s) since the last report '
                          f'(no valid command for {self.core.limits.watchdog_timeout_s:g} s)')
        if new['no_answer'] or new['transport_errors'] or self.consecutive_failures:
            events.append(f'link: {new["no_answer"]} write(s) without an answer, {new["transport_errors"]} '
                          f'transport error(s) since the last report')
        return events
