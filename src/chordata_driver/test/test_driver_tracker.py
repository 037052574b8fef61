"""The tracker core, the UDP backend over loopback and the mtc backend against a fake libMTC.so."""
import math
import socket
import time
from pathlib import Path

import numpy as np
import pytest

from chordata_driver.mtc_backend import MTCError, MtcTrackerBackend
from chordata_driver.settings import Plausible
from chordata_driver.tracker_core import OK, WARN, ClockMapper, Frame, PlausibleVolume, RigidTransform, TrackerCore
from chordata_driver.udp_backend import UdpTrackerBackend, format_datagram, parse_datagram

Z90 = [0.0, 0.0, math.sin(math.pi / 4), math.cos(math.pi / 4)]      # +90 deg about z, (x, y, z, w)


# --- core ----------------------------------------------------------------------------------------

def test_core_applies_calibration_units_and_tip_offset():
    cal = RigidTransform([0.1, 0.0, -0.2], Z90)
    core = TrackerCore(cal, ClockMapper('device', epoch_s=1000.0), tip_offset_m=[0.0, 0.0, 0.01])
    s = core.process(Frame(2.5, True, np.array([10.0, 20.0, 300.0]), np.array([0, 0, 0, 1.0])), 1002.51)
    # camera point (0.01, 0.02, 0.30) + offset along the marker's z -> (0.01, 0.02, 0.31);
    # rotated +90 deg about z -> (-0.02, 0.01, 0.31); shifted -> (0.08, 0.01, 0.11)
    assert s.position_m == pytest.approx([0.08, 0.01, 0.11])
    assert s.stamp_s == pytest.approx(1002.5)
    assert s.orientation_xyzw == pytest.approx(Z90)
    assert core.process(Frame(2.55, False), 1002.56) is None
    assert core.process(Frame(2.6, True, np.array([1.0, 2, 3]), np.zeros(4)), 1002.61) is None
    assert core.process(Frame(2.65, True, np.array([np.nan, 2, 3])), 1002.66) is None
    d = core.diagnostics()
    assert d['frames'] == 4 and d['dropouts'] == 3 and d['published'] == 1 and d['bad_frames'] == 2
    assert d['latency_median_ms'] == pytest.approx(10.0, abs=1e-3)
    assert d['frame_rate_hz'] == pytest.approx(1 / 0.05, rel=1e-6)


def test_clock_modes():
    est = ClockMapper('estimate', latency_s=0.002)
    arrivals = [100.0 + 0.013, 100.05 + 0.004, 100.10 + 0.020]        # device clock 100 s behind
    stamps = [est.stamp(t, a) for t, a in zip([0.0, 0.05, 0.10], arrivals)]
    assert stamps[-1] == pytest.approx(100.10 + 0.004 - 0.002)          # fastest frame sets the offset
    assert ClockMapper('arrival', latency_s=0.01).stamp(5.0, 7.0) == pytest.approx(6.99)
    assert ClockMapper('device').stamp(1.7e9, 0.0) == 1.7e9
    with pytest.raises(ValueError, match='clock.mode'):
        ClockMapper('gps')


def default_volume():
    p = Plausible()
    return PlausibleVolume(p.min_m, p.max_m)


def test_millimetres_sent_as_metres_are_not_published_and_warn():
    """A MicronTracker's millimetres streamed over UDP (`t 0 0 450`, read as 450 m) never reach the
    controller; /diagnostics warns with the value and the likely mistake."""
    cal = RigidTransform([0.0, 0.0, 0.8], [1.0, 0.0, 0.0, 0.0])       # the README's camera below the arm
    core = TrackerCore(cal, ClockMapper('arrival'), plausible=default_volume())
    good = core.process(parse_datagram(b'10.0 0.01 0.0 0.35'), 10.0)
    assert good.position_m == pytest.approx([0.01, 0.0, 0.45])         # the tip at rest is plausible
    assert core.process(parse_datagram(b'10.05 10 0 350'), 10.05) is None
    d = core.diagnostics()
    assert d['implausible'] == 1 and d['published'] == 1 and d['dropouts'] == 0
    assert d['last_implausible_m'] == '[10, 0, -349.2]'
    level, msg, _ = core.report(10.1)
    assert level == WARN and '1 implausible tip(s)' in msg and '[10, 0, -349.2] m not published' in msg, msg
    assert 'millimetres sent as metres?' in msg, msg
    core.process(parse_datagram(b'10.15 0.0 0.0 0.35'), 10.15)
    assert core.report(10.2)[0] == OK                                  # a clean period: OK again
    # implausible but not a unit mistake (a wrong calibration): no millimetres hint
    assert core.process(parse_datagram(b'10.25 0.0 0.0 -1.5'), 10.25) is None
    level, msg, _ = core.report(10.3)
    assert level == WARN and '[0, 0, 2.3] m not published' in msg and 'millimetres' not in msg, msg


def test_plausible_defaults_hold_the_arm_and_refuse_a_bad_box():
    v = default_volume()
    assert v.contains([0.0, 0.0, 0.45]) and v.contains([0.3, -0.2, 0.2]) and not v.contains([0.0, 0.0, 450.0])
    with pytest.raises(ValueError, match=r'plausible.min_m \[0.0, 0.0, 1.0\] must be below plausible.max_m'):
        PlausibleVolume([0.0, 0.0, 1.0], [1.0, 1.0, 0.5])


def test_frame_rate_is_zero_once_frames_stop():
    core = TrackerCore(RigidTransform([0, 0, 0], [0, 0, 0, 1]), ClockMapper('arrival'), stale_after_s=0.5)
    for k in range(10):
        core.process(Frame(0.05 * k, True, np.array([0.0, 0.0, 300.0])), 0.05 * k)
    assert core.diagnostics(0.5)['frame_rate_hz'] == pytest.approx(20.0)
    level, msg, d = core.report(0.9)                                  # 0.45 s without a frame: fresh
    assert msg != 'no frames' and d['frame_rate_hz'] > 0.0
    level, msg, d = core.report(0.96)                                 # 0.51 s > stale_after_s
    assert d['frame_rate_hz'] == 0.0 and (level, msg) == (WARN, 'no frames')
    level, msg, d = core.report(2.0)                                  # 1.55 s without a frame
    assert d['frame_rate_hz'] == 0.0 and (level, msg) == (WARN, 'no frames')


@pytest.mark.parametrize('q, match', [
    ([0.0, 0.0, 0.0, 0.0], r'calibration.rotation_xyzw \[0.0, 0.0, 0.0, 0.0\] is a zero quaternion \(norm 0\)'),
    ([1.0, 0.0, 0.0, 1.0], r'calibration.rotation_xyzw \[1.0, 0.0, 0.0, 1.0\] has norm 1.41421, not 1: normalise it'),
    ([0.0, 0.0, 0.0, 0.998], 'has norm 0.998, not 1: normalise it')])
def test_a_calibration_quaternion_must_be_unit(q, match):
    with pytest.raises(ValueError, match=match):
        RigidTransform([0, 0, 0], q)


def test_a_calibration_quaternion_within_1e_3_of_unit_is_normalised():
    cal = RigidTransform([0, 0, 0], [0.0, 0.0, 0.0, 1.0009])
    assert cal.q == pytest.approx([0, 0, 0, 1], abs=1e-12) and cal.apply([1, 2, 3]) == pytest.approx([1, 2, 3])


@pytest.mark.parametrize('t, q, match', [([0, 0], [0, 0, 0, 1], 'translation'),
                                         ([0, 0, 0], [0, 0, 0, 0], 'zero quaternion'),
                                         ([0, 0, 0], [0, 0, 1], '4 finite'),
                                         ([0, 0, math.nan], [0, 0, 0, 1], 'translation')])
def test_bad_calibration_is_refused(t, q, match):
    with pytest.raises(ValueError, match=match):
        RigidTransform(t, q)


# --- udp backend ---------------------------------------------------------------------------------

def test_datagram_format():
    f = parse_datagram(format_datagram(12.5, [0.01, -0.02, 0.3], [0, 0, 0, 1]))
    assert f.seen and f.time_s == 12.5 and f.position_mm == pytest.approx([10, -20, 300])
    assert f.quaternion_xyzw == pytest.approx([0, 0, 0, 1])
    assert parse_datagram(b'3.0 1 2 3\n').quaternion_xyzw is None
    assert not parse_datagram(format_datagram(4.0)).seen


@pytest.mark.parametrize('data, match', [(b'', '0 fields'), (b'1 2 3', '3 fields'), (b'1 a 2 3', 'not a number'),
                                         (b'1 nan 2 3', 'non-finite'), (b'1 2 3 4 0 0 0 0', 'zero quaternion'),
                                         (b'\xff\xfe', 'ASCII'), (b'1 ' * 300, 'bytes')])
def test_malformed_datagrams(data, match):
    with pytest.raises(ValueError, match=match):
        parse_datagram(data)


def test_udp_backend_over_loopback_drops_malformed():
    be = UdpTrackerBackend('127.0.0.1', 0)
    be.open()
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        for d in [b'garbage', format_datagram(1.0, [0.0, 0.0, 0.1]), b'1 2', format_datagram(1.05),
                  format_datagram(1.1, [0.0, 0.0, 0.2], Z90)]:
            tx.sendto(d, ('127.0.0.1', be.port))
        frames = [be.read_frame(2.0) for _ in range(3)]
        assert be.read_frame(0.05) is None
    finally:
        tx.close()
        be.close()
    assert [f.seen for f in frames] == [True, False, True]
    assert frames[2].position_mm == pytest.approx([0, 0, 200]) and frames[2].quaternion_xyzw == pytest.approx(Z90)
    assert be.stats == {'datagrams': 5, 'malformed': 2}


# --- mtc backend against the fake libMTC.so -----------------------------------------------------------

PATH = [(0.01 * i, 5.0 * i, -2.0 * i, 400.0 + i, 0.0, 0.0, math.sin(0.05 * i), math.cos(0.05 * i),
         0 if i in (3, 4) else 1) for i in range(8)]


@pytest.fixture
def mtc_dirs(tmp_path):
    calib, markers = tmp_path / 'calib', tmp_path / 'markers'
    calib.mkdir(), markers.mkdir()
    (calib / 'HXC_23901514.calib').write_text('calibration')
    (calib / 'fake_path.txt').write_text('\n'.join(' '.join(map(str, r)) for r in PATH) + '\n')
    (markers / 'base').write_text('template')
    (markers / 'tip').write_text('template')
    return str(calib), str(markers)


def test_mtc_backend_plays_back_the_path_with_dropouts(libmtc, mtc_dirs):
    be = MtcTrackerBackend(libmtc, *mtc_dirs, 'tip')
    t0 = time.time()
    be.open()
    try:
        assert abs(be.epoch_s - t0) < 1.0 and be.serial_number == 23901514
        frames = [be.read_frame() for _ in range(len(PATH) + 2)]
    finally:
        be.close()
    for f, row in zip(frames, PATH + PATH[:2]):
        assert f.seen == bool(row[8])
        if f.seen:
            # 'tip' is the second template: the fake puts it 100 mm along x of the path
            assert f.position_mm == pytest.approx([row[1] + 100.0, row[2], row[3]])
            assert f.quaternion_xyzw == pytest.approx(row[4:8])
    assert [f.time_s for f in frames[:len(PATH)]] == pytest.approx([r[0] for r in PATH])
    assert frames[-1].time_s == pytest.approx(0.08 + 0.01)            # the path loops on
    core = TrackerCore(RigidTransform([0, 0, 0], [0, 0, 0, 1]), ClockMapper('device', be.epoch_s))
    samples = [core.process(f, time.time()) for f in frames]
    assert sum(s is None for s in samples) == 2 and core.counters['dropouts'] == 2
    assert samples[0].position_m == pytest.approx([0.1, 0.0, 0.4])


def test_mtc_backend_picks_the_marker_by_name(libmtc, mtc_dirs):
    be = MtcTrackerBackend(libmtc, *mtc_dirs, 'base')
    be.open()
    try:
        assert be.read_frame().position_mm == pytest.approx([0.0, 0.0, 400.0])
    finally:
        be.close()
    be = MtcTrackerBackend(libmtc, *mtc_dirs, 'wand')
    with pytest.raises(MTCError, match=r"marker 'wand' is not among the templates .*\['base', 'tip'\]"):
        be.open()
    be.close()


@pytest.mark.parametrize('fail', ['Cameras_StreamingModeSet@1', 'Markers_LoadTemplates@1',
                                  'Cameras_GrabFrame@3', 'Markers_ProcessFrame@2',
                                  'Markers_IdentifiedMarkersGet@1', 'Marker_Marker2CameraXfGet@2'])
def test_mtc_errors_name_the_call(libmtc, mtc_dirs, monkeypatch, fail):
    monkeypatch.setenv('FAKE_MTC_FAIL', fail)
    fn = fail.split('@')[0]
    be = MtcTrackerBackend(libmtc, *mtc_dirs, 'tip', streaming_mode=(3, 3, 2))   # set: not the default
    with pytest.raises(MTCError, match=f'{fn} failed with code 3: fake: injected failure in {fn}'):
        be.open()
        for _ in range(4):
            be.read_frame()
    be.close()


def test_mtc_open_errors(libmtc, mtc_dirs, tmp_path):
    calib, markers = mtc_dirs
    (Path(calib) / 'HXC_23901514.calib').unlink()
    with pytest.raises(MTCError, match='Cameras_AttachAvailableCameras failed with code 42: no calibration file'):
        MtcTrackerBackend(libmtc, calib, markers, 'tip').open()
    with pytest.raises(MTCError, match='Cameras_StreamingModeSet failed .* out of range'):
        (Path(calib) / 'x.calib').write_text('')
        MtcTrackerBackend(libmtc, calib, markers, 'tip', streaming_mode=(9, 1, 1)).open()
    with pytest.raises(MTCError, match='cannot load'):
        MtcTrackerBackend(str(tmp_path / 'nope.so'), calib, markers, 'tip').open()
    with pytest.raises(MTCError, match='libm.* has no function MTLastErrorString .not a MicronTracker'):
        MtcTrackerBackend(ctypes_libm(), calib, markers, 'tip').open()
    with pytest.raises(ValueError, match='mtc.marker_name is required'):
        MtcTrackerBackend(libmtc, calib, markers, '')
    with pytest.raises(ValueError, match='mtc.calibration_dir .* is not a directory'):
        MtcTrackerBackend(libmtc, str(tmp_path / 'none'), markers, 'tip')


def ctypes_libm():
    import ctypes.util
    return ctypes.util.find_library('m') or 'libm.so.6'
