"""Property: no command stream, however malformed, puts a setpoint outside the limits on the wire.

Hypothesis drives the valve driver's core (and, in the second test, the serial transport into the
fake microcontroller on a pty, with random lost and corrupted frames) with random streams of
commands: NaN, inf, huge values, wrong lengths, bursts, and gaps that trip the watchdog.
"""
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from chordata_driver.testing.fake_valve_mcu import RandomFaults
from chordata_driver.valve_core import ValveLimits, ValveSafetyCore
from chordata_driver.valve_driver import ValveDriver
from chordata_driver.valve_transports import SerialTransport

N = 9
Q = 0.01 + 1e-9           # one count on the wire (values are rounded down to 0.01 kPa)

value = st.one_of(st.floats(-1e12, 1e12, allow_nan=False),
                  st.sampled_from([math.nan, math.inf, -math.inf, 1e308, -1e308, 0.0, 40.0, 5e-324]))
good = st.lists(value, min_size=N, max_size=N)
wrong_length = st.lists(value, min_size=0, max_size=12).filter(lambda v: len(v) != N)
gap = st.one_of(st.floats(0.0, 0.06), st.floats(0.15, 1.0))          # the second kind trips the watchdog
event = st.tuples(gap, st.lists(st.one_of(good, wrong_length), min_size=0, max_size=4))


@st.composite
def limits(draw):
    hi = np.array(draw(st.lists(st.floats(1.0, 40.0), min_size=N, max_size=N)))
    lo = hi * np.array(draw(st.lists(st.floats(0.0, 0.5), min_size=N, max_size=N)))
    return ValveLimits(lo, hi, max_rate_kpa_s=draw(st.floats(10.0, 500.0)),
                       watchdog_timeout_s=draw(st.floats(0.1, 0.5)), max_step_dt_s=0.1)


def within_lo(v, prev, lo, tol):
    """Each channel is >= lo, or still ramping up from below lo (after a vent)."""
    return bool(np.all((v >= lo - tol) | ((v >= prev - tol) & (prev < lo))))


def is_valid(cmd):
    return len(cmd) == N and all(math.isfinite(v) for v in cmd)


def run_stream(lim, events, write):
    """Feed the events to a driver; returns [(t, setpoints)] as sent and checks the sent stream."""
    driver_core = ValveSafetyCore(lim)
    sent, t, last_valid = [], 0.0, None
    for dt, cmds in events:
        t += dt
        for c in cmds:
            verdict = write.command(driver_core, c, t)
            assert verdict.accepted == is_valid(c)
            if verdict.accepted:
                last_valid = t
        sp = write.tick(driver_core, t)
        stale = last_valid is None or t - last_valid > lim.watchdog_timeout_s
        if stale:
            assert np.all(sp == 0), f'not vented at t={t:.3f} with the last valid command at {last_valid}'
        assert np.all(sp <= lim.hi_kpa) and np.all(sp >= 0), sp
        if sent and np.any(sp != 0):
            assert within_lo(sp, sent[-1][1], lim.lo_kpa, 1e-9), (sp, sent[-1][1])
        if sent and np.any(sp != 0):
            step = np.abs(sp - sent[-1][1])
            assert np.all(step <= lim.max_rate_kpa_s * (t - sent[-1][0]) + 1e-9), (step, t - sent[-1][0])
        sent.append((t, sp))
    return sent


class CoreOnly:
    def command(self, core, c, t):
        return core.command(c, t)

    def tick(self, core, t):
        return core.step(t)


@pytest.mark.slow
@settings(max_examples=300, deadline=None, derandomize=True)
@given(lim=limits(), events=st.lists(event, min_size=1, max_size=60))
def test_core_output_stays_within_limits_rates_and_watchdog(lim, events):
    run_stream(lim, events, CoreOnly())


class ThroughSerial:
    """The full driver: core + serial transport + fake device; logs what each sequence number carried."""

    def __init__(self, transport):
        self.tr = transport
        self.log = {}
        self.driver = None

    def command(self, core, c, t):
        verdict = self.driver.command(c, t)
        if verdict.accepted:                 # the node's write_on_command: an extra write at once
            self.tick(core, t)
        return verdict

    def tick(self, core, t):
        state = self.driver.tick(t)
        self.log[self.tr._seq] = (t, state.setpoints_kpa)
        return state.setpoints_kpa


@pytest.mark.slow
@settings(max_examples=25, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(lim=limits(), events=st.lists(event, min_size=1, max_size=40), seed=st.integers(0, 2**16))
def test_every_frame_the_device_receives_is_within_limits(lim, events, seed, valve_device):
    """Against the Python model (its limits: the drawn ones) and the firmware (its own 40 kPa)."""
    faults = RandomFaults(seed, drop_request=0.03, corrupt_request=0.03, drop_ack=0.03, corrupt_ack=0.03,
                          truncate_ack=0.02)
    dev = valve_device(faults, max_kpa=lim.hi_kpa.tolist()) if valve_device.kind == 'fake' \
        else valve_device(faults)
    try:
        tr = SerialTransport(dev.port, ack_timeout_s=0.03, retries=2)
        w = ThroughSerial(tr)
        core = ValveSafetyCore(lim)
        w.driver = ValveDriver(core, tr)
        w.driver.open()
        w.driver.activate()
        try:
            run_stream(lim, events, _Bound(w, core))
        finally:
            w.driver.close()
        received, violations, counts = dev.snapshot()
    finally:
        dev.stop()
    assert violations == []
    prev = None
    for r in received:
        v = np.array(r.kpa)
        if r.seq in w.log:                                   # the device got what the host sent
            assert np.all(np.abs(v - w.log[r.seq][1]) <= Q), (r.seq, v, w.log[r.seq][1])
        assert np.all(v <= lim.hi_kpa) and np.all(v >= 0), v
        if prev is not None and np.any(v != 0):
            assert within_lo(v, np.array(prev.kpa), lim.lo_kpa, Q), (v, prev.kpa)
        if prev is not None and r.seq in w.log and prev.seq in w.log:
            dt = w.log[r.seq][0] - w.log[prev.seq][0]
            rise = v - np.array(prev.kpa)
            assert np.all(rise <= lim.max_rate_kpa_s * dt + Q), (rise, dt)
        prev = r
    assert len(received) >= 1


class _Bound:
    """run_stream's interface over a ThroughSerial that owns its own core."""

    def __init__(self, w, core):
        self.w, self.core = w, core

    def command(self, _core, c, t):
        return self.w.command(self.core, c, t)

    def tick(self, _core, t):
        return self.w.tick(self.core, t)
