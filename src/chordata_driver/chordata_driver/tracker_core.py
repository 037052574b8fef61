"""The tracker's core (no rclpy): frames from a backend -> tip samples in chordata_base.

A backend (mtc_backend, udp_backend) yields Frame(time_s, seen, position_mm, quaternion_xyzw) in
the camera frame and the device's clock.  TrackerCore applies the marker-to-tip offset and the
calibration (camera -> chordata_base), drops tips outside the plausible volume (a unit mistake
must not reach the controller), maps the device time to host (ROS) time, and keeps the figures
and the status that /diagnostics reports: frame rate, dropouts, implausible tips, latency.
"""
import collections
import math
from dataclasses import dataclass

import numpy as np

from chordata_driver.rigid_transform import (  # noqa: F401
    RigidTransform,
    quat_multiply,
    quat_normalized,
    quat_to_matrix,
    unit_quaternion,
)
from chordata_driver.tracker_clock import ClockMapper
from dkmpc_common.arm_geometry import PlausibleVolume, fmt_vector, read_as_millimetres
from dkmpc_common.conversions import ERROR, OK, WARN


@dataclass
class Frame:
    """One tracker frame in the camera frame and the device's clock."""
    time_s: float
    seen: bool
    position_mm: np.ndarray | None = None      # (3,) marker origin in the camera frame, mm
    quaternion_xyzw: np.ndarray | None = None  # (4,) marker orientation in the camera frame, or None


class TrackerBackend:
    """open(); read_frame(timeout_s) -> Frame or None (nothing within the timeout); close().

    epoch_s: host time (s, same clock as time.time()) of device time 0, when the backend knows
    it (the mtc backend resets the MicronTracker clock on open); None otherwise.
    stats: counters for diagnostics; info: other facts for diagnostics (text or counts).
    """
    epoch_s = None

    def __init__(self):
        self.stats = {}
        self.info = {}

    def diagnostics(self):
        return {**self.stats, **self.info}

    def open(self):
        raise NotImplementedError

    def read_frame(self, timeout_s):
        raise NotImplementedError

    def close(self):
        raise NotImplementedError


@dataclass
class TipSample:
    stamp_s: float                         # host time of the measurement
    position_m: np.ndarray                 # (3,) tip in chordata_base, metres
    orientation_xyzw: np.ndarray | None    # (4,) marker orientation in chordata_base, or None


class TrackerCore:
    def __init__(self, calibration: RigidTransform, clock: ClockMapper, tip_offset_m=(0, 0, 0),
                 stats_window=100, plausible: PlausibleVolume | None = None, stale_after_s=1.0,
                 clock_warn_ms=20.0):
        self.calibration, self.clock, self.clock_warn_ms = calibration, clock, float(clock_warn_ms)
        self.tip_offset = np.asarray(tip_offset_m, dtype=float).reshape(3)
        self.plausible, self.stale_after_s = plausible, float(stale_after_s)
        self.counters = dict(frames=0, dropouts=0, published=0, bad_frames=0, implausible=0)
        self._arrivals: collections.deque[float] = collections.deque(maxlen=stats_window)
        self._latencies: collections.deque[float] = collections.deque(maxlen=stats_window)
        self.last_stamp: float | None = None
        self.last_arrival: float | None = None
        self.last_implausible: tuple[np.ndarray, bool] | None = None   # (tip in chordata_base, m; looks like millimetres?)
        self._implausible_reported = 0

    def process(self, frame: Frame, arrival_s):
        """A frame -> TipSample, or None when the marker was not seen (a dropout) or the tip is
        outside the plausible volume."""
        self.counters['frames'] += 1
        self._arrivals.append(arrival_s)
        self.last_arrival = arrival_s
        if math.isfinite(frame.time_s):
            self.clock.observe(frame.time_s, arrival_s)
        if not frame.seen:
            self.counters['dropouts'] += 1
            return None
        p_mm = np.asarray(frame.position_mm, dtype=float).reshape(-1)
        if p_mm.size != 3 or not np.all(np.isfinite(p_mm)) or not math.isfinite(frame.time_s):
            self.counters['bad_frames'] += 1
            self.counters['dropouts'] += 1
            return None
        p_marker = p_mm / 1000.0
        q_cam, offset = None, np.zeros(3)
        if frame.quaternion_xyzw is not None:
            try:
                q_cam = quat_normalized(frame.quaternion_xyzw, 'frame orientation')
            except ValueError:
                self.counters['bad_frames'] += 1
                self.counters['dropouts'] += 1
                return None
            offset = quat_to_matrix(q_cam) @ self.tip_offset
        p_base = self.calibration.apply(p_marker + offset)
        if self.plausible is not None and not self.plausible.contains(p_base):
            self._implausible(p_base, p_marker, offset)
            return None
        stamp = self.clock.stamp(frame.time_s, arrival_s)
        self._latencies.append(arrival_s - stamp)
        self.counters['published'] += 1
        self.last_stamp = stamp
        q = None if q_cam is None else self.calibration.rotate_quat(q_cam)
        return TipSample(stamp, p_base, q)

    def _implausible(self, p_base, p_marker, offset):
        self.counters['implausible'] += 1
        # the camera point read as millimetres: plausible then, and too far for any tracker now?
        looks_mm = read_as_millimetres(p_marker, self.plausible, lambda q: self.calibration.apply(q + offset))
        self.last_implausible = (p_base, looks_mm)

    def implausible_message(self):
        """What the last implausible tip was, and the likely mistake."""
        if self.last_implausible is None:
            return ''
        p, looks_mm = self.last_implausible
        msg = f'implausible tip {fmt_vector(p)} m not published (outside {self.plausible.describe()})'
        if looks_mm:
            msg += ('; about 1000x a plausible tip: millimetres sent as metres? '
                    '(udp frames are in metres)')
        return msg

    def frame_rate_hz(self, now=None):
        """Frames per second over the last stats_window frames; 0 when none came for stale_after_s."""
        a = self._arrivals
        if now is not None and self.is_stale(now):
            return 0.0
        return (len(a) - 1) / (a[-1] - a[0]) if len(a) >= 2 and a[-1] > a[0] else 0.0

    def is_stale(self, now):
        return self.last_arrival is None or now - self.last_arrival > self.stale_after_s

    def diagnostics(self, now=None):
        lat = np.array(self._latencies) if self._latencies else np.zeros(0)
        d = dict(self.counters)
        d['frame_rate_hz'] = round(self.frame_rate_hz(now), 2)
        d['latency_median_ms'] = round(float(np.median(lat)) * 1e3, 3) if lat.size else float('nan')
        d['latency_max_ms'] = round(float(lat.max()) * 1e3, 3) if lat.size else float('nan')
        d['last_implausible_m'] = fmt_vector(self.last_implausible[0]) if self.last_implausible else ''
        d['clock_mode'] = self.clock.mode
        d['clock_offset_ms'] = round(self.clock.offset_ms(), 3)
        d['clock_drift_ppm'] = round(self.clock.drift_ppm(), 1)
        d['clock_moved_ms'] = round(self.clock.moved_ms(), 3)
        return d

    def report(self, now, device_errors=0, device_error=''):
        """(level, message, values) of one /diagnostics message.  Implausible tips warn for the
        report after they came; a clean period is OK again."""
        d = self.diagnostics(now)
        new_implausible = d['implausible'] - self._implausible_reported
        self._implausible_reported = d['implausible']
        stale = self.is_stale(now)
        if device_errors and stale:
            return ERROR, 'device error: ' + device_error, d
        if stale:
            return WARN, 'no frames', d
        if new_implausible:
            return WARN, f'{new_implausible} implausible tip(s) since the last report; last: ' \
                         + self.implausible_message(), d
        if d['published'] == 0:
            return WARN, 'marker not seen', d
        if self.clock.mode == 'device' and abs(d['clock_moved_ms']) > self.clock_warn_ms:
            return WARN, (f'device clock moved {d["clock_moved_ms"]:+.1f} ms against the host since the start '
                          f'(drift {d["clock_drift_ppm"]:+.0f} ppm): stamps drift; use clock.mode arrival or '
                          'estimate'), d
        return OK, f'{d["frame_rate_hz"]} Hz', d
