"""A reference path by time: interpolated, held at its last point after the end.  No rclpy.

    track = ReferenceTrack(t, xyz)          # t (N,) absolute or relative seconds, xyz (N, 3) m
    track.sample(times)                     # (len(times), 3): linear in time; before the first
                                            #   stamp -> the first point, after the last -> the last
    track.horizon(t0, dt, H)                # the MPC's references for t0 + dt, ..., t0 + H dt

A one-point path is a set-point: every sample is that point.
"""
import numpy as np


class ReferenceTrack:
    def __init__(self, t, xyz):
        t = np.asarray(t, dtype=float).reshape(-1)
        xyz = np.asarray(xyz, dtype=float)
        if xyz.ndim != 2 or xyz.shape[0] != t.size or t.size == 0:
            raise ValueError(f'reference: expected t (N,) and points (N, d) with N >= 1, got '
                             f'{t.shape} and {xyz.shape}')
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(xyz))):
            raise ValueError('reference: non-finite times or points')
        if np.any(np.diff(t) < 0):
            raise ValueError('reference: times must not decrease')
        self.t, self.xyz = t, xyz

    @property
    def start(self):
        return float(self.t[0])

    @property
    def end(self):
        return float(self.t[-1])

    @property
    def is_set_point(self):
        return self.t.size == 1

    def sample(self, times):
        times = np.atleast_1d(np.asarray(times, dtype=float))
        if self.is_set_point:
            return np.repeat(self.xyz, times.size, axis=0)
        return np.stack([np.interp(times, self.t, self.xyz[:, k]) for k in range(self.xyz.shape[1])],
                        axis=1)

    def horizon(self, t0, dt, H):
        return self.sample(t0 + dt * np.arange(1, H + 1))

    def shifted(self, offset):
        """The same path with every time moved by `offset` s."""
        return ReferenceTrack(self.t + offset, self.xyz)
