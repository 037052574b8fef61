"""The tracker's core (no rclpy): frames from a backend -> tip samples in chordata_base.

A backend (mtc_backend, udp_backend) yields Frame(time_s, seen, position_mm, quaternion_xyzw) in
the camera frame and the device's clock.  TrackerCore applies the marker-to-tip offset and the
calibration (camera -> chordata_base), maps the device time to host (ROS) time, and keeps the
figures that /diagnostics reports: frame rate, dropouts, latency.
"""
import collections
import math
from dataclasses import dataclass

import numpy as np


@dataclass
class Frame:
    """One tracker frame in the camera frame and the device's clock."""
    time_s: float
    seen: bool
    position_mm: np.ndarray = None         # (3,) marker origin in the camera frame, mm
    quaternion_xyzw: np.ndarray = None     # (4,) marker orientation in the camera frame, or None


class TrackerBackend:
    """open(); read_frame(timeout_s) -> Frame or None (nothing within the timeout); close().

    epoch_s: host time (s, same clock as time.time()) of device time 0, when the backend knows
    it (the mtc backend resets the MicronTracker clock on open); None otherwise.
    stats: counters for diagnostics.
    """
    epoch_s = None

    def __init__(self):
        self.stats = {}

    def open(self):
        raise NotImplementedError

    def read_frame(self, timeout_s):
        raise NotImplementedError

    def close(self):
        raise NotImplementedError


def quat_normalized(q, what='quaternion'):
    q = np.asarray(q, dtype=float).reshape(-1)
    if q.size != 4 or not np.all(np.isfinite(q)):
        raise ValueError(f'{what}: need 4 finite values (x, y, z, w), got {q.tolist()}')
    n = np.linalg.norm(q)
    if n < 1e-9:
        raise ValueError(f'{what}: zero quaternion')
    return q / n


def quat_to_matrix(q):
    x, y, z, w = quat_normalized(q)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def quat_multiply(a, b):
    """Hamilton product a * b, both (x, y, z, w)."""
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return np.array([aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw,
                     aw * bw - ax * bx - ay * by - az * bz])


class RigidTransform:
    """p_target = R(q) p_source + t; metres."""

    def __init__(self, translation_m, rotation_xyzw, what='calibration'):
        t = np.asarray(translation_m, dtype=float).reshape(-1)
        if t.size != 3 or not np.all(np.isfinite(t)):
            raise ValueError(f'{what}: translation needs 3 finite values in metres, got {t.tolist()}')
        self.t = t
        self.q = quat_normalized(rotation_xyzw, f'{what}: rotation')
        self.R = quat_to_matrix(self.q)

    def apply(self, p):
        return self.R @ np.asarray(p, dtype=float) + self.t

    def rotate_quat(self, q):
        return quat_multiply(self.q, quat_normalized(q))


class ClockMapper:
    """Device time -> host time.

    mode 'device': stamp = epoch + t (epoch from the backend, 0 if it has none: t is host time);
    mode 'estimate': the offset is the smallest (arrival - t) over the last `window` frames (the
      frame that travelled fastest), plus latency_s, the known minimum delivery latency;
    mode 'arrival': stamp = arrival - latency_s (the device time is ignored).
    """
    MODES = ('device', 'estimate', 'arrival')

    def __init__(self, mode='device', epoch_s=None, latency_s=0.0, window=200):
        if mode not in self.MODES:
            raise ValueError(f'clock.mode must be one of {self.MODES}, got {mode!r}')
        self.mode, self.epoch_s, self.latency_s = mode, epoch_s, float(latency_s)
        self._offsets = collections.deque(maxlen=int(window))

    def stamp(self, t_device, arrival_s):
        if self.mode == 'device':
            return (self.epoch_s or 0.0) + t_device
        if self.mode == 'arrival':
            return arrival_s - self.latency_s
        self._offsets.append(arrival_s - t_device)
        return t_device + min(self._offsets) - self.latency_s


@dataclass
class TipSample:
    stamp_s: float                 # host time of the measurement
    position_m: np.ndarray         # (3,) tip in chordata_base, metres
    orientation_xyzw: np.ndarray   # (4,) marker orientation in chordata_base, or None


class TrackerCore:
    def __init__(self, calibration: RigidTransform, clock: ClockMapper, tip_offset_m=(0, 0, 0),
                 stats_window=100):
        self.calibration, self.clock = calibration, clock
        self.tip_offset = np.asarray(tip_offset_m, dtype=float).reshape(3)
        self.counters = dict(frames=0, dropouts=0, published=0, bad_frames=0)
        self._arrivals = collections.deque(maxlen=stats_window)
        self._latencies = collections.deque(maxlen=stats_window)
        self.last_stamp = None

    def process(self, frame: Frame, arrival_s):
        """A frame -> TipSample, or None when the marker was not seen (a dropout)."""
        self.counters['frames'] += 1
        self._arrivals.append(arrival_s)
        if not frame.seen:
            self.counters['dropouts'] += 1
            return None
        p_mm = np.asarray(frame.position_mm, dtype=float).reshape(-1)
        if p_mm.size != 3 or not np.all(np.isfinite(p_mm)) or not math.isfinite(frame.time_s):
            self.counters['bad_frames'] += 1
            self.counters['dropouts'] += 1
            return None
        p_cam = p_mm / 1000.0
        q_cam = None
        if frame.quaternion_xyzw is not None:
            try:
                q_cam = quat_normalized(frame.quaternion_xyzw, 'frame orientation')
            except ValueError:
                self.counters['bad_frames'] += 1
                self.counters['dropouts'] += 1
                return None
            p_cam = p_cam + quat_to_matrix(q_cam) @ self.tip_offset
        stamp = self.clock.stamp(frame.time_s, arrival_s)
        self._latencies.append(arrival_s - stamp)
        self.counters['published'] += 1
        self.last_stamp = stamp
        q = None if q_cam is None else self.calibration.rotate_quat(q_cam)
        return TipSample(stamp, self.calibration.apply(p_cam), q)

    def frame_rate_hz(self):
        a = self._arrivals
        return (len(a) - 1) / (a[-1] - a[0]) if len(a) >= 2 and a[-1] > a[0] else 0.0

    def diagnostics(self):
        lat = np.array(self._latencies) if self._latencies else np.zeros(0)
        d = dict(self.counters)
        d['frame_rate_hz'] = round(self.frame_rate_hz(), 2)
        d['latency_median_ms'] = round(float(np.median(lat)) * 1e3, 3) if lat.size else float('nan')
        d['latency_max_ms'] = round(float(lat.max()) * 1e3, 3) if lat.size else float('nan')
        return d
