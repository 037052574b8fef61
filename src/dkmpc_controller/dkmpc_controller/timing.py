"""Where a control step's time goes, over a window of ticks: per stage p50 / p99 / max, the tick
period's jitter and the missed deadlines (no rclpy; the mpc node publishes it on /diagnostics).

Stages (StepReport fields, seconds): encode (the checks of the step's inputs, the state buffer and the
encoder), estimate (the observer and the latency roll-out; in the lean step, lean.py, the two folded
products, which hold the targets before their clip and the QP's linear term too), target (references
and the steady-state target; lean: the targets' clip, their check and their term in the linear term),
qp (the QP's vector update and solve, the plan's clip and cost, the command in kPa), solve (the solver
alone, inside qp), step (the whole KoopmanMPC.step), and the node's publish (the command and the
status).  A deadline is missed when a tick comes more than half
a period late (its interval to the previous tick is above 1.5 periods: the arm kept the old command for
that slot).  The level is WARN when the step's p99 passes step_warn_fraction of the period or the
missed-deadline rate passes missed_warn_rate.
"""
from collections import deque

import numpy as np

STAGES = ('encode', 'estimate', 'target', 'qp', 'solve', 'step', 'publish')
STATUS_NAME = 'step timing'   # the DiagnosticStatus is 'NODE: step timing' (the node's name first)
STEP_WARN_FRACTION = 0.5      # of the control period
MISSED_WARN_RATE = 0.001      # missed deadlines per tick (0.1 %)


class StepTiming:
    def __init__(self, period_s, window=400):
        self.period_s = float(period_s)
        self.times = {k: deque(maxlen=window) for k in STAGES}
        self.intervals = deque(maxlen=window)
        self.last_tick_s = None
        self.ticks = 0
        self.missed = 0

    def tick(self, now_s):
        """A timer tick at now_s (the node's clock): its interval and whether it missed its slot."""
        if self.last_tick_s is not None:
            dt = now_s - self.last_tick_s
            self.intervals.append(dt)
            if dt > 1.5 * self.period_s:
                self.missed += 1
        self.last_tick_s = now_s
        self.ticks += 1

    def record(self, report, publish_s=None):
        """The stage times of a StepReport of a planning tick (hold, vent and refused ticks have none)."""
        if report.status.planning:
            for k in STAGES[:-1]:
                self.times[k].append(getattr(report, f'{k}_time_s'))
        if publish_s is not None:
            self.times['publish'].append(publish_s)

    def summary(self):
        """(level 0 OK | 1 WARN, message, {key: text}) over the window, times in microseconds."""
        values = {}
        for k, v in self.times.items():
            if v:
                a = np.asarray(v) * 1e6
                p50, p99, mx = np.percentile(a, 50), np.percentile(a, 99), a.max()
                values[f'{k}_us'] = f'p50 {p50:.0f} p99 {p99:.0f} max {mx:.0f}'
        jitter = np.abs(np.asarray(self.intervals) - self.period_s) * 1e6 if self.intervals else np.zeros(0)
        if jitter.size:
            values['period_jitter_us'] = f'p50 {np.percentile(jitter, 50):.0f} p99 {np.percentile(jitter, 99):.0f} ' \
                                         f'max {jitter.max():.0f}'
        values['ticks'] = str(self.ticks)
        values['missed_deadlines'] = str(self.missed)
        problems = []
        step = self.times['step']
        if step and np.percentile(step, 99) > STEP_WARN_FRACTION * self.period_s:
            problems.append(f'step p99 {np.percentile(step, 99) * 1e3:.1f} ms > {STEP_WARN_FRACTION:g} of the period')
        if self.ticks and self.missed / self.ticks > MISSED_WARN_RATE:
            problems.append(f'{self.missed} of {self.ticks} ticks missed their deadline')
        return (1, '; '.join(problems), values) if problems else (0, 'on time', values)
