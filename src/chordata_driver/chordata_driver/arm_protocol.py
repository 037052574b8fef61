"""Bounded move plans on the arm and what was recorded while they ran (no rclpy, no simulator).

An *arm* is anything with ``n_channels``, ``now()``, ``command(pressures_kpa)`` and
``wait(duration_s)``, keeping a ``Recording``: the commands it sent ``(t, pressures)`` and the tip
samples it saw ``(t, xyz_m)`` (t: measurement time, the same clock).  ``SimArm`` wraps an
in-process ``chordata_sim.simulator.Simulator`` (passed in: this module does not import it);
the ROS arm of the calibrate and check nodes publishes ``/chordata/pressure_cmd`` and listens to
the tracker.  ``run_plan`` runs a list of ``Step``s (each vents after itself) and ends vented.
``constant_runs`` cuts a recording (live or from a bag) into intervals of constant command,
which the calibration and the bring-up check read.
"""
from dataclasses import dataclass, field

import numpy as np

REST_KPA = 0.05          # a channel below this counts as vented
HARD_MAX_KPA = 25.0      # no plan here commands more than this (the valves' limit is 40)


@dataclass
class Recording:
    commands: list = field(default_factory=list)      # (t, np.ndarray pressures_kpa)
    tips: list = field(default_factory=list)          # (t, np.ndarray xyz_m)

    def tip_arrays(self):
        if not self.tips:
            return np.zeros(0), np.zeros((0, 3))
        t = np.array([s[0] for s in self.tips])
        p = np.array([s[1] for s in self.tips])
        order = np.argsort(t, kind='stable')
        return t[order], p[order]


@dataclass
class Step:
    """Vented for rest_s, then `channel` ramps to kpa over ramp_s and holds for hold_s, then vents."""
    channel: int
    kpa: float
    hold_s: float
    rest_s: float = 2.0
    ramp_s: float = 0.0


@dataclass
class Run:
    """An interval of constant command: [t0, t1), pressures."""
    t0: float
    t1: float
    pressures: np.ndarray

    @property
    def active(self):
        return [int(c) for c in np.flatnonzero(self.pressures > REST_KPA)]

    @property
    def rest(self):
        return not self.active

    @property
    def single(self):
        a = self.active
        return a[0] if len(a) == 1 else None


def check_pressures(p, n_channels, max_kpa=HARD_MAX_KPA):
    p = np.asarray(p, dtype=float).reshape(-1)
    if p.size != n_channels or not np.all(np.isfinite(p)) or np.any(p < 0) or np.any(p > max_kpa):
        raise ValueError(f'refusing to command {p.tolist()}: need {n_channels} values in 0..{max_kpa:g} kPa')
    return p


def run_plan(arm, steps, period_s=0.05, end_rest_s=1.0, max_kpa=HARD_MAX_KPA):
    """Run the steps (validated first: one channel each, 0 < kpa <= max_kpa); vent at the end and
    on any error.  Commands are repeated every period_s (the valve driver's watchdog vents a
    silent command stream)."""
    n = arm.n_channels
    for s in steps:
        if not 0 <= s.channel < n or not 0 < s.kpa <= max_kpa:
            raise ValueError(f'step {s}: channel must be 0..{n - 1} and kpa in (0, {max_kpa:g}]')
    zero = np.zeros(n)

    def hold(p, duration):
        p = check_pressures(p, n, max_kpa)
        k = max(1, int(round(duration / period_s)))
        for _ in range(k):
            arm.command(p)
            arm.wait(duration / k)
    try:
        for s in steps:
            hold(zero, s.rest_s)
            k = int(round(s.ramp_s / period_s))
            for i in range(1, k):
                p = zero.copy()
                p[s.channel] = s.kpa * i / k
                hold(p, period_s)
            p = zero.copy()
            p[s.channel] = s.kpa
            hold(p, s.hold_s)
        hold(zero, end_rest_s)
    finally:
        arm.command(zero)
    return arm.recording


def constant_runs(commands, tol_kpa=1e-6):
    """[(t, pressures)] -> [Run]; a run ends where a different command starts (the last one at its
    last repetition plus the median period)."""
    if not commands:
        return []
    cmds = sorted(commands, key=lambda c: c[0])
    ts = np.array([c[0] for c in cmds])
    period = float(np.median(np.diff(ts))) if len(ts) > 1 else 0.0
    runs = []
    t0, p0 = cmds[0][0], np.asarray(cmds[0][1], float)
    for t, p in cmds[1:]:
        p = np.asarray(p, float)
        if p.shape != p0.shape or np.max(np.abs(p - p0)) > tol_kpa:
            runs.append(Run(t0, t, p0))
            t0, p0 = t, p
    runs.append(Run(t0, cmds[-1][0] + period, p0))
    return runs


def window_mean(t, p, t0, t1, min_samples=5):
    """Mean and std of the tip samples with t0 <= t < t1, or (None, None) when there are too few."""
    m = (t >= t0) & (t < t1)
    if m.sum() < min_samples:
        return None, None
    return p[m].mean(axis=0), p[m].std(axis=0)


class SimArm:
    """An in-process Simulator as the arm.  to_frame(p_base) -> the point as the tracker reports it
    (e.g. in a camera frame); channel_map(p) -> what the valves really get (swapped tubes, a dead
    channel)."""

    def __init__(self, sim, to_frame=None, channel_map=None):
        self.sim, self.to_frame, self.channel_map = sim, to_frame, channel_map
        self.n_channels = sim.n_channels
        self.recording = Recording()

    def now(self):
        return self.sim.t

    def command(self, p):
        p = np.asarray(p, dtype=float)
        self.recording.commands.append((self.sim.t, p.copy()))
        self.sim.command(self.channel_map(p) if self.channel_map else p)

    def wait(self, duration_s):
        for s in self.sim.advance(duration_s):
            if s.position is None:
                continue
            xyz = np.asarray(s.position, dtype=float)
            self.recording.tips.append((s.stamp, self.to_frame(xyz) if self.to_frame else xyz))
