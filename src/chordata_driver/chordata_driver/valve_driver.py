"""The valve driver loop (no rclpy): ValveSafetyCore in front of a ValveTransport.

ValveDriver.report() is the /diagnostics status: WARN for a period in which commands were rejected,
the watchdog vented or writes failed, OK again after a clean one, ERROR while the link is down.
A device that vanishes (the transport raises LinkLost) is reopened every reconnect_interval_s;
meanwhile the output is vented and commands are refused; once it is back the first thing written
is a vent, and only vents follow until a new valid command arrives.
"""
from dataclasses import dataclass
from datetime import datetime, timezone

import numpy as np

from chordata_driver.valve_core import ValveSafetyCore, Verdict
from chordata_driver.valve_transports import LinkLost
from dkmpc_common.conversions import ERROR, OK, WARN

LINK_DOWN_AFTER = 5        # writes in a row without an answer: the link is down (ERROR)


def stamp(t):
    """A time for the humans reading /diagnostics: UTC for a wall clock, seconds otherwise."""
    if t > 1e9:
        return datetime.fromtimestamp(t, timezone.utc).isoformat(timespec='milliseconds')
    return f't={t:.3f} s'


@dataclass
class DriverState:
    """What one driver step did: the setpoints written, what the device measured."""
    stamp: float
    setpoints_kpa: np.ndarray
    measured_kpa: np.ndarray | None = None   # None when the device did not answer (or has no sensors)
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
        self.link_down_since: float | None = None   # the time the device vanished; None while it is there
        self._next_reconnect = 0.0
        self._restored = False             # reconnected since the last report()
        self.counters = dict(writes=0, no_answer=0, transport_errors=0, reconnects=0)
        self.consecutive_failures = 0      # writes in a row that failed or got no answer
        self.last_error = ''
        self.last_measured: np.ndarray | None = None
        self._reported: dict[str, int] = {}         # counters at the previous report()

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
        except Exception as e:  # noqa: BLE001 - still gone (LinkLost, TransportError, OSError, a driver's own)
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
            except Exception as e:  # noqa: BLE001 - the link failed, whatever the error: report, retry next tick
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
        except Exception as e:  # noqa: BLE001 - venting must never raise: the error is counted and said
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
