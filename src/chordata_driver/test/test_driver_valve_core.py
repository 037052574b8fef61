"""The valve safety core, the serial frame format and the serial transport against the fake MCU."""
import time

import numpy as np
import pytest

from chordata_driver import serial_protocol as sp
from chordata_driver.valve_core import ValveLimits, ValveSafetyCore
from chordata_driver.valve_driver import ValveDriver
from chordata_driver.valve_transports import NullTransport, SerialTransport, TransportError
from dkmpc_common.conversions import ERROR, OK, WARN


def core(**kw):
    return ValveSafetyCore(ValveLimits.uniform(9, 0.0, 40.0, **kw))


# --- safety core -----------------------------------------------------------------------------

def test_starts_vented_and_clamps_per_channel():
    lim = ValveLimits(np.zeros(9), np.array([40.0] * 8 + [10.0]), max_rate_kpa_s=1e6)
    c = ValveSafetyCore(lim)
    assert c.vented and np.all(c.step(0.0) == 0)
    v = c.command([50.0, -3.0, 20.0, 1e30, 0, 0, 0, 0, 25.0], now=0.0)
    assert v.accepted and v.clamped == 4
    out = c.step(0.05)
    assert out.tolist() == [40.0, 0.0, 20.0, 40.0, 0, 0, 0, 0, 10.0]
    assert c.counters['clamped'] == 4 and not c.vented


@pytest.mark.parametrize('bad, why', [([1.0] * 8, '8 channels'), ([1.0] * 10, '10 channels'),
                                      ([np.nan] + [1.0] * 8, 'channel 0 is nan'),
                                      ([1.0] * 5 + [np.inf] + [1.0] * 3, 'channel 5 is inf'),
                                      ([1.0] * 8 + [-np.inf], 'channel 8 is -inf'),
                                      ('abc', 'not a list of numbers'), ([], '0 channels')])
def test_rejects_malformed_commands_keeping_the_last_good_one(bad, why):
    c = core(max_rate_kpa_s=1e6)
    v = c.command(bad, now=0.0)
    assert not v.accepted and why in v.reason
    assert c.vented and 'no good command' in c.status          # nothing good yet: stays vented
    assert c.command([5.0] * 9, now=0.0).accepted
    c.step(0.0), c.step(0.01)
    v = c.command(bad, now=0.02)
    assert not v.accepted and 'keeping the last good command' in c.status
    assert np.allclose(c.step(0.03), 5.0)
    assert c.counters['rejected'] == 2 and c.counters['accepted'] == 1


def test_rate_limit_both_ways_and_dt_cap():
    c = core(max_rate_kpa_s=100.0, max_step_dt_s=0.1)
    c.command([40.0] * 9, now=0.0)
    c.step(0.0)
    assert np.allclose(c.step(0.02), 2.0)                     # 100 kPa/s * 0.02 s
    assert np.allclose(c.step(0.04), 4.0)
    c.command([40.0] * 9, now=1.0)
    assert np.allclose(c.step(1.0), 14.0)                     # a 0.96 s stall counts as 0.1 s
    c.command([0.0] * 9, now=1.0)
    assert np.allclose(c.step(1.05), 9.0)                     # going down is rate-limited too


def test_watchdog_vents_and_resumes_from_zero():
    c = core(max_rate_kpa_s=100.0, watchdog_timeout_s=0.25)
    c.command([10.0] * 9, now=0.0)
    t = 0.0
    while t < 0.2:
        t += 0.05
        c.step(t)
    assert np.allclose(c.setpoints, 10.0) and not c.vented
    assert np.allclose(c.step(0.25), 10.0)                   # exactly the timeout: not yet
    out = c.step(0.30)
    assert c.vented and np.all(out == 0) and 'watchdog' in c.status
    assert c.counters['watchdog_trips'] == 1
    assert np.all(c.step(0.35) == 0)
    c.command([10.0] * 9, now=0.4)
    assert np.allclose(c.step(0.40), 5.0)                     # ramps up again from 0 (dt 0.05 s)
    assert c.counters['watchdog_trips'] == 1


@pytest.mark.parametrize('kw', [dict(max_rate_kpa_s=0.0), dict(watchdog_timeout_s=-1.0),
                                dict(max_rate_kpa_s=float('nan'))])
def test_bad_limits_are_refused(kw):
    with pytest.raises(ValueError):
        core(**kw)
    with pytest.raises(ValueError, match='channel 2'):
        ValveLimits(np.zeros(9), np.array([40.0, 40.0, -1.0] + [40.0] * 6))
    with pytest.raises(ValueError, match='channels'):
        ValveLimits(np.zeros(9), np.ones(8))


def test_driver_lifecycle_semantics_with_null_transport():
    tr = NullTransport(9)
    d = ValveDriver(core(max_rate_kpa_s=1e6), tr)
    assert not d.command([5.0] * 9, 0.0).accepted            # not active: refused
    with pytest.raises(RuntimeError):
        d.activate()
    d.open()
    assert tr.is_open and tr.stats['frames_sent'] == 1 and np.all(tr.last == 0)   # vented on configure
    d.activate()
    assert d.command([5.0] * 9, 0.0).accepted
    d.tick(0.0)
    s = d.tick(0.01)
    assert np.allclose(s.setpoints_kpa, 5.0) and np.allclose(s.measured_kpa, 5.0) and not s.vented
    d.deactivate()
    assert np.all(tr.last == 0) and d.core.vented
    s = d.tick(0.02)
    assert s.vented and np.all(s.setpoints_kpa == 0) and s.status.startswith('inactive')
    d.close()
    assert not tr.is_open


class FailingTransport(NullTransport):
    """A null transport whose writes raise while `down` is set."""
    down = False

    def write_setpoints(self, kpa):
        if self.down:
            raise OSError('unplugged')
        return super().write_setpoints(kpa)


def test_diagnostics_warn_for_a_period_with_rejections_or_watchdog_vents():
    """The newcomer sends NaN, or stops the command stream: /diagnostics says so, counted, for one period."""
    tr = FailingTransport(9)
    d = ValveDriver(core(watchdog_timeout_s=0.25), tr)
    assert d.report()[0] == WARN                                  # unconfigured driver: inactive
    d.open()
    d.activate()
    d.command([5.0] * 9, 0.0)
    d.tick(0.0)
    assert d.report()[:2] == (OK, 'ok')
    d.command([float('nan')] * 9, 0.1)
    d.command([5.0] * 8, 0.1)
    d.tick(0.1)
    level, msg, values = d.report()
    assert level == WARN and '2 command(s) rejected since the last report' in msg, msg
    assert 'rejected: 8 channels, expected 9' in msg and values['rejected'] == 2
    assert d.report()[0] == OK                                    # a clean period: OK again
    d.tick(0.5)                                                   # no command for 0.4 s: watchdog vents
    level, msg, _ = d.report()
    assert level == WARN and 'watchdog vented 1 time(s) since the last report' in msg, msg
    assert d.report()[0] == OK
    tr.down = True
    for k in range(5):
        d.tick(0.6 + 0.02 * k)
    level, msg, _ = d.report()
    assert level == ERROR and msg.startswith('link down: 5 writes failed'), msg      # kept: link down
    tr.down = False
    d.tick(0.8)
    assert d.report()[0] == OK
    d.deactivate()
    d.command([5.0] * 9, 0.9)
    level, msg, _ = d.report()
    assert level == WARN and msg.startswith('inactive (vented); 1 command(s) rejected') and 'not active' in msg


# --- frame format ------------------------------------------------------------------------------

def test_crc_matches_the_standard_check_value():
    assert sp.crc16_ccitt(b'123456789') == 0x29B1          # CRC-16/CCITT-FALSE check value


def test_frame_layout_and_roundtrip():
    f = sp.Frame(sp.SETPOINTS, 0x1234, 0, sp.kpa_to_counts([0.0, 40.0, 12.345] + [1.0] * 6))
    data = sp.encode(f)
    assert data[0] == sp.SOF and data[1] == 5 + 18 and len(data) == 2 + 23 + 2
    assert data[2] == sp.SETPOINTS and data[3:5] == b'\x34\x12' and data[6] == 9
    assert data[7:9] == (0).to_bytes(2, 'little') and data[9:11] == (4000).to_bytes(2, 'little')
    dec = sp.FrameDecoder()
    assert dec.feed(data[:10]) == [] and dec.feed(data[10:]) == [f]
    assert f.kpa[2] == pytest.approx(12.34)                  # rounded down, never up


def test_decoder_resynchronises_after_corruption_and_junk():
    a = sp.encode(sp.Frame(sp.ACK, 1, 0, (100,) * 9))
    b = sp.encode(sp.Frame(sp.ACK, 2, 0, (200,) * 9))
    bad = bytearray(a)
    bad[8] ^= 0x10
    longer = bytearray(a)
    longer[1] = 5 + 2 * 20                                    # a LEN that swallows the next frame
    dec = sp.FrameDecoder()
    frames = dec.feed(b'\xa5\x00junk' + bytes(bad) + bytes(longer) + b + a)
    assert [fr.seq for fr in frames] == [2, 1]
    assert dec.crc_errors >= 2


@pytest.mark.parametrize('v', [-0.01, 655.36, float('nan'), float('inf')])
def test_values_that_cannot_be_encoded_raise(v):
    with pytest.raises(ValueError, match='channel 1'):
        sp.kpa_to_counts([0.0, v])


# --- serial transport through the fake microcontroller ----------------------------------------

def test_serial_transport_round_trip_and_vent(valve_device):
    dev = valve_device(tau_s=1e-3) if valve_device.kind == 'fake' else valve_device()
    tr = SerialTransport(dev.port, ack_timeout_s=0.5)
    tr.open()
    try:
        m = tr.write_setpoints(np.full(9, 12.0))
        m = tr.write_setpoints(np.full(9, 12.0))
        assert m.shape == (9,) and np.all(m > 0)
        tr.vent()
    finally:
        tr.close()
    rec, violations, counts = dev.snapshot()
    assert violations == []
    assert [r.type for r in rec] == [sp.SETPOINTS, sp.SETPOINTS, sp.VENT]
    assert rec[0].kpa == pytest.approx((12.0,) * 9) and rec[2].kpa == (0.0,) * 9
    assert [r.seq for r in rec] == [1, 2, 3] and counts['seq_gaps'] == 0


@pytest.mark.parametrize('fault', ['drop_request', 'corrupt_request', 'drop_ack', 'corrupt_ack', 'junk_ack',
                                   'truncate_ack'])
def test_serial_transport_retries_through_faults(fault, valve_device):
    plan = {1: fault}                                        # the second request meets the fault
    dev = valve_device(faults=lambda i: plan.get(i, 'ok'))
    tr = SerialTransport(dev.port, ack_timeout_s=0.2, retries=2)
    tr.open()
    try:
        answers = [tr.write_setpoints(np.full(9, float(k))) for k in range(3)]
    finally:
        tr.close()
    rec, violations, counts = dev.snapshot()
    assert violations == []
    assert all(a is not None for a in answers)
    assert tr.stats['lost'] == 0
    if fault == 'junk_ack':                                  # resynchronised without a retry
        assert tr.stats['retries'] == 0 and tr.stats['rx_junk_bytes'] + tr.stats['rx_crc_errors'] > 0
    else:
        assert tr.stats['retries'] >= 1
    assert [r.seq for r in rec] == [1, 2, 3]                 # each request applied exactly once
    assert counts['duplicates'] == (1 if fault in ('drop_ack', 'corrupt_ack', 'truncate_ack') else 0)
    assert counts[fault] == 1
    if fault == 'corrupt_request':                           # the broken bytes met the device's decoder
        assert counts.get('rx_errors', 1) >= 1


def test_serial_transport_gives_up_after_retries_then_recovers(valve_device):
    plan = {1: 'drop_request', 2: 'drop_ack', 3: 'drop_request'}
    dev = valve_device(faults=lambda i: plan.get(i, 'ok'))
    tr = SerialTransport(dev.port, ack_timeout_s=0.1, retries=2)
    tr.open()
    try:
        first = tr.write_setpoints(np.full(9, 1.0))
        lost = tr.write_setpoints(np.full(9, 2.0))
        after = tr.write_setpoints(np.full(9, 3.0))
    finally:
        tr.close()
    rec, violations, _ = dev.snapshot()
    assert first is not None and lost is None and after is not None
    assert tr.stats['lost'] == 1 and tr.stats['retries'] == 2
    assert [r.kpa[0] for r in rec] == pytest.approx([1.0, 2.0, 3.0]) and violations == []


def test_device_refuses_out_of_range_frames_with_a_nak(valve_device):
    dev = valve_device(max_kpa=40.0) if valve_device.kind == 'fake' else valve_device()
    tr = SerialTransport(dev.port, ack_timeout_s=0.5)
    tr.open()
    try:
        with pytest.raises(TransportError, match='NAK code 3'):
            tr.write_setpoints(np.full(9, 41.0))
    finally:
        tr.close()
    rec, violations, _ = dev.snapshot()
    assert rec == [] and len(violations) == 1
    assert ('channel 0 = 41.00 kPa' if valve_device.kind == 'fake' else 'NAK 3') in violations[0]


def test_serial_open_names_the_port():
    with pytest.raises(TransportError, match='/dev/does-not-exist'):
        SerialTransport('/dev/does-not-exist').open()
    with pytest.raises(ValueError, match='serial.port'):
        SerialTransport('')


def test_driver_reports_a_silent_link_and_recovers(valve_device):
    mode = {'fault': 'ok'}
    dev = valve_device(faults=lambda i: mode['fault'])
    d = ValveDriver(core(max_rate_kpa_s=1e6), SerialTransport(dev.port, ack_timeout_s=0.05, retries=0))
    d.open()
    d.activate()
    try:
        d.command([5.0] * 9, 0.0)
        assert d.tick(0.0).measured_kpa is not None and d.consecutive_failures == 0
        mode['fault'] = 'drop_request'
        for k in range(3):
            s = d.tick(0.01 * (k + 1))
        assert s.measured_kpa is None and d.consecutive_failures == 3
        assert s.status.startswith('link: 3 writes without an answer')
        assert d.diagnostics()['no_answer'] == 3 and d.diagnostics()['lost'] == 3
        mode['fault'] = 'ok'
        s = d.tick(0.05)
        assert s.measured_kpa is not None and d.consecutive_failures == 0 and s.status == 'ok'
    finally:
        d.close()


def test_the_device_watchdog_is_reported_once(valve_device):
    dev = valve_device(watchdog_s=0.1, tau_s=1e-3) if valve_device.kind == 'fake' else valve_device()
    tr = SerialTransport(dev.port, ack_timeout_s=0.5)
    tr.open()
    try:
        tr.write_setpoints(np.full(9, 5.0))
        assert tr.stats['device_watchdog'] is False
        time.sleep(dev.watchdog_s + 0.3)                      # the host falls silent
        m = tr.write_setpoints(np.full(9, 5.0))
        assert tr.stats['device_watchdog'] is True and np.all(m < 1.0)   # the board had vented
        tr.write_setpoints(np.full(9, 5.0))
        assert tr.stats['device_watchdog'] is False
    finally:
        tr.close()
    assert dev.snapshot()[2]['watchdog_vents'] == 1
    if valve_device.kind == 'firmware':                        # and the valves themselves got 0
        log = dev.device.log
        i = next(k for k, line in enumerate(log) if line.startswith('WDT'))
        assert log[i - 9:i] == [f'PWM {pin} 0' for pin in range(2, 11)], log
