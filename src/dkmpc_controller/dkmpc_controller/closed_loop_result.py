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

    @property
    def error(self):
        return np.linalg.norm(self.tip - self.ref, axis=1)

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
            'fallbacks': int(self.statuses.get('fallback', 0)),
        }
