"""Bring-up check of the valves and tubes (pure: numpy only): pulse each channel in turn and see
where the tip goes, in chordata_base (the tracker calibrated).

Per channel: moved or not (lateral move of the held pulse over min_move_mm), how far (mm, mean
over the last average_s of the pulse against the rest before it), which direction (azimuth about
the base z, degrees), the delay (command step to the first tip sample a fifth of the way there).
Expected: channel 3s + j bends away from bellows j of segment s, so the tip goes towards
`phase_s + 120 j + 180` degrees.  Flags: `dead` (no move), `swapped with N` (it moves the way N
should and N the way it should), `moves like N` (it moves the way channel N should: N's tube on
this valve?), `weak` (less than a third of its segment's strongest), `slow` (delay over
slow_after_s).
"""
import math
from dataclasses import dataclass, field

import numpy as np

from chordata_driver.arm_protocol import Step, constant_runs, window_mean
from chordata_driver.calibration import expected_azimuth_deg, wrap_deg


@dataclass
class ChannelResult:
    channel: int
    moved: bool
    distance_mm: float
    azimuth_deg: float
    expected_deg: float
    delay_ms: float
    flags: list = field(default_factory=list)

    @property
    def ok(self):
        return not self.flags


def plan(channels=range(9), kpa=10.0, pulse_s=2.0, rest_s=2.5):
    return [Step(int(c), float(kpa), pulse_s, rest_s, 0.0) for c in channels]


def analyse(recording, average_s=0.5, min_move_mm=1.0, tol_deg=30.0, phases_deg=(0.0, 0.0, 0.0),
            slow_after_s=0.5, min_run_s=0.3):
    t, p = recording.tip_arrays()
    runs = [r for r in constant_runs(recording.commands) if r.t1 - r.t0 >= min_run_s]
    results, last_rest = {}, None
    for r in runs:
        if r.rest:
            last_rest, _ = window_mean(t, p, r.t1 - average_s, r.t1)
            continue
        c = r.single
        if c is None or last_rest is None:
            continue
        held, _ = window_mean(t, p, r.t1 - average_s, r.t1)
        if held is None:
            continue
        d = held - last_rest
        lateral = float(np.hypot(d[0], d[1])) * 1e3
        az = math.degrees(math.atan2(d[1], d[0])) % 360.0
        m = (t >= r.t0) & (t < r.t1)
        delay = float('nan')
        if lateral > 0:
            reach = np.hypot(p[m, 0] - last_rest[0], p[m, 1] - last_rest[1]) * 1e3
            over = np.flatnonzero(reach >= max(0.2 * lateral, 0.5))
            if over.size:
                delay = (t[m][over[0]] - r.t0) * 1e3
        results[c] = ChannelResult(c, lateral >= min_move_mm, round(lateral, 2), round(az, 1),
                                   expected_azimuth_deg(c, phases_deg), round(delay, 1))
        last_rest = None
    _flag(results, tol_deg, phases_deg, slow_after_s)
    return [results[c] for c in sorted(results)]


def _flag(results, tol_deg, phases_deg, slow_after_s):
    def like(r):
        """The channels (its own segment first) whose expected direction r's move matches."""
        seg = r.channel // 3
        order = sorted(range(9), key=lambda c: (c // 3 != seg, c))
        return [c for c in order if c != r.channel
                and abs(wrap_deg(r.azimuth_deg - expected_azimuth_deg(c, phases_deg))) <= tol_deg]
    for r in results.values():
        if not r.moved:
            r.flags.append('dead')
            continue
        if abs(wrap_deg(r.azimuth_deg - r.expected_deg)) > tol_deg:
            partners = [c for c in like(r) if c in results and results[c].moved and abs(wrap_deg(
                results[c].azimuth_deg - r.expected_deg)) <= tol_deg]
            if partners:
                r.flags.append(f'swapped with {partners[0]}')
            else:
                others = like(r)
                r.flags.append(f'moves like {others[0]}' if others else
                               f'wrong direction ({r.azimuth_deg:.0f} deg, expected {r.expected_deg:.0f})')
        if math.isfinite(r.delay_ms) and r.delay_ms > slow_after_s * 1e3:
            r.flags.append('slow')
    for s in range(3):
        seg = [results[3 * s + j] for j in range(3) if 3 * s + j in results and results[3 * s + j].moved]
        if len(seg) >= 2:
            top = max(x.distance_mm for x in seg)
            for x in seg:
                if x.distance_mm < top / 3:
                    x.flags.append('weak')


def report(results):
    lines = ['channel  moved  distance_mm  azimuth_deg  expected_deg  delay_ms  verdict']
    for r in results:
        lines.append(f'{r.channel:7d}  {"yes" if r.moved else "no":>5}  {r.distance_mm:11.2f}  {r.azimuth_deg:11.1f}  '
                     f'{r.expected_deg:12.1f}  {r.delay_ms:8.1f}  {", ".join(r.flags) or "ok"}')
    bad = [r for r in results if not r.ok]
    lines.append('all channels ok' if not bad else f'{len(bad)} channel(s) flagged: ' +
                 '; '.join(f'{r.channel}: {", ".join(r.flags)}' for r in bad))
    return '\n'.join(lines)
