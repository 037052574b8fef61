"""The record of one tracking run and its metrics (mm, us), from any runner (no rclpy)."""
from dataclasses import dataclass, field

import numpy as np


@dataclass
class ClosedLoopResult:
    t: np.ndarray                 # (N,) sample stamps over the path, s (0 = path start)
    tip: np.ndarray               # (N, 3) measured tip, m
    ref: np.ndarray               # (N, 3) reference at those stamps, m
    true_tip: np.ndarray          # (N, 3) true tip at the control ticks nearest those stamps, m
    u: np.ndarray                 # (K, 9) commands, kPa, every control tick
    t_u: np.ndarray               # (K,) control tick times, s (0 = path start)
    step_s: np.ndarray            # (K_mpc,) wall time of each MPC step, s
    statuses: dict = field(default_factory=dict)   # status word -> count
    solve_s: np.ndarray = field(default_factory=lambda: np.zeros(0))   # QP solve wall time per MPC step, s
    iterations: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int))
    stages: dict = field(default_factory=dict)    # stage (timing.STAGES) -> wall time per MPC step, s
    # how far ahead the controller saw the reference (horizon x period + lead), s: it may leave a
    # set-point this long before the next step, which is no failure to settle
    preview_s: float = 0.0
    # over DDS: the mpc node's own count since it started (timing.StepTiming), {'ticks', 'missed_deadlines'}
    deadlines: dict = field(default_factory=dict)

    @property
    def error(self):
        return np.linalg.norm(self.tip - self.ref, axis=1)

    def steps(self, jump_m=0.005, band_m=0.001):
        """Per set-point step of the reference (a jump of more than jump_m between two samples):
        [{'t_s', 'size_mm', 'overshoot_mm', 'rise_s', 'settle_s', 'settle_true_s'}].  overshoot: the
        largest excursion past the new set-point along the step direction; rise: until 90 % of the
        step is covered; settle: until the measured tip stays within band_m of the set-point up to
        preview_s before the next step (the run's end after the last), NaN: it never does;
        settle_true: the same for the true tip (the simulator's; NaN where unknown), which the
        tracker's noise does not push out of the band.  Times from the first sample of the new
        set-point (one sample's resolution)."""
        jumps = np.flatnonzero(np.linalg.norm(np.diff(self.ref, axis=0), axis=1) > jump_m) + 1
        ends = list(jumps[1:]) + [len(self.t)]
        out = []
        for j, end in zip(jumps, ends):
            p0, p1 = self.ref[j - 1], self.ref[j]
            length = float(np.linalg.norm(p1 - p0))
            seg_t, seg_x = self.t[j:end] - self.t[j], self.tip[j:end]
            progress = (seg_x - p0) @ ((p1 - p0) / length)
            risen = np.flatnonzero(progress >= 0.9 * length)
            held = slice(j, end if end == len(self.t) else
                         j + int(np.sum(self.t[j:end] < self.t[end] - self.preview_s)))
            out.append(dict(t_s=float(self.t[j]), size_mm=length * 1e3,
                            overshoot_mm=max(0.0, float(progress.max()) - length) * 1e3,
                            rise_s=float(seg_t[risen[0]]) if risen.size else float('nan'),
                            settle_s=self._settle(self.tip[held], p1, self.t[held] - self.t[j], band_m),
                            settle_true_s=self._settle(self.true_tip[held], p1, self.t[held] - self.t[j], band_m)))
        return out

    @staticmethod
    def _settle(x, p, t, band_m):
        """From when x stays within band_m of p to its end (NaN: never, or x unknown)."""
        if len(t) == 0 or not np.all(np.isfinite(x)):
            return float('nan')
        outside = np.flatnonzero(np.linalg.norm(x - p, axis=1) > band_m)
        if outside.size == 0:
            return 0.0
        return float(t[outside[-1] + 1]) if outside[-1] + 1 < len(t) else float('nan')

    def step_metrics(self):
        """Means and maxima over the steps (empty without steps); NaN settle counts as not settled."""
        st = self.steps()
        if not st:
            return {}
        get = lambda k: np.array([s[k] for s in st])
        settle, settle_true = get('settle_s'), get('settle_true_s')
        every = lambda f, v: float(f(v)) if np.all(np.isfinite(v)) else float('nan')
        rise = get('rise_s')
        return {'steps': len(st), 'overshoot_mm': float(np.mean(get('overshoot_mm'))),
                'overshoot_max_mm': float(np.max(get('overshoot_mm'))),
                'rise_s': float(np.nanmean(rise)) if np.any(np.isfinite(rise)) else float('nan'),
                'settle_s': every(np.mean, settle), 'settle_max_s': every(np.max, settle),
                'settled_steps': int(np.sum(np.isfinite(settle))),
                'settle_true_s': every(np.mean, settle_true), 'settle_true_max_s': every(np.max, settle_true)}

    def metrics(self):
        e = self.error * 1e3
        et = np.linalg.norm(self.true_tip - self.ref, axis=1) * 1e3
        us = self.step_s * 1e6
        return {
            'mean_error_mm': float(np.mean(e)),
            'rmse_mm': float(np.sqrt(np.mean(e ** 2))),
            'p95_error_mm': float(np.percentile(e, 95)),
            'max_error_mm': float(np.max(e)),
            'true_mean_error_mm': float(np.mean(et)),
            'step_p50_us': float(np.percentile(us, 50)) if us.size else float('nan'),
            'step_p99_us': float(np.percentile(us, 99)) if us.size else float('nan'),
            'samples': int(e.size),
            # commands per second of the path's (simulated) time: the control rate the arm got
            'commands_per_s': float(np.sum((self.t_u >= self.t[0]) & (self.t_u < self.t[-1])) / (self.t[-1] - self.t[0]))
            if len(self.t) > 1 and self.t[-1] > self.t[0] else float('nan'),
            'fallbacks': int(self.statuses.get('fallback', 0)),
            **self.deadlines,
            **self.step_metrics(),
        }
