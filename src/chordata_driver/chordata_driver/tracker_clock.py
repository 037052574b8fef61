"""Device time -> host time for the tracker (no rclpy)."""
import collections

import numpy as np


class ClockMapper:
    """Device time -> host time.

    mode 'device': stamp = epoch + t (epoch from the backend, 0 if it has none: t is host time);
    mode 'estimate': the offset is the smallest (arrival - t) over the last `window` frames (the
      frame that travelled fastest), plus latency_s, the known minimum delivery latency;
    mode 'arrival': stamp = arrival - latency_s (the device time is ignored).

    Whatever the mode, observe() keeps (arrival, arrival - (epoch + t)) of recent frames:
    offset_ms() is how far the device clock (mapped with the epoch) is behind the host now,
    drift_ppm() the rate at which that changes (a least-squares slope; a device clock that runs
    slow shows as a positive drift), moved_ms() how far the offset moved since the first frames.
    """
    MODES = ('device', 'estimate', 'arrival')

    def __init__(self, mode='device', epoch_s=None, latency_s=0.0, window=200, history=2000):
        if mode not in self.MODES:
            raise ValueError(f'clock.mode must be one of {self.MODES}, got {mode!r}')
        self.mode, self.epoch_s, self.latency_s = mode, epoch_s, float(latency_s)
        self._offsets = collections.deque(maxlen=int(window))
        self._history = collections.deque(maxlen=int(history))
        self._first_offsets = []

    def observe(self, t_device, arrival_s):
        off = arrival_s - ((self.epoch_s or 0.0) + t_device)
        self._history.append((arrival_s, off))
        if len(self._first_offsets) < 20:
            self._first_offsets.append(off)

    def offset_ms(self, n=20):
        if not self._history:
            return float('nan')
        recent = [o for _, o in list(self._history)[-n:]]
        return float(np.median(recent)) * 1e3

    def moved_ms(self):
        if len(self._history) < 40:
            return 0.0
        return self.offset_ms() - float(np.median(self._first_offsets)) * 1e3

    def drift_ppm(self, min_span_s=1.0):
        if len(self._history) < 10:
            return float('nan')
        a = np.array(self._history)
        t, o = a[:, 0] - a[0, 0], a[:, 1]
        if t[-1] < min_span_s:
            return float('nan')
        slope = np.polyfit(t, o, 1)[0]
        return float(slope) * 1e6

    def stamp(self, t_device, arrival_s):
        if self.mode == 'device':
            return (self.epoch_s or 0.0) + t_device
        if self.mode == 'arrival':
            return arrival_s - self.latency_s
        self._offsets.append(arrival_s - t_device)
        return t_device + min(self._offsets) - self.latency_s
