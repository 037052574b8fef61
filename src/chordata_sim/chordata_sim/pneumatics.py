"""The nine pneumatic channels: saturation, dead time, first-order lag, bellows hysteresis, sensors.

One home for what both mechanics (``ChordataPlant``, the PCC model, and ``RodPlant``, the Cosserat
rod) use, so that a difference between the two plants is a difference in the mechanics only.

Per channel the setpoint is clamped to the valve range, reaches the valve after the dead time,
and the pressure follows it in closed form, p(t+h) = s + (p - s) exp(-h/tau), with tau_fill or
tau_vent by direction (constant within a step while the target is constant, so exact).  The
pressure that bends the arm (``peff``) is a Prandtl-Ishlinskii sum of play operators of that
pressure.  Time is integer nanoseconds; the owner steps with ``step`` between activations
(``next_activation`` / ``activate_due``) or with ``advance_to``, which splits at them.
"""
from __future__ import annotations

from collections import OrderedDict, deque

import numpy as np

from .config import N_CHANNELS, PneumaticsConfig

NS = 1_000_000_000


def to_ns(seconds):
    return int(round(float(seconds) * NS))


def check_pressures(pressures_kpa, where='pressures_kpa'):
    """(9,) float array, or ValueError naming what is wrong."""
    try:
        p = np.array(pressures_kpa, dtype=float)
    except (TypeError, ValueError) as e:
        raise ValueError(f'{where}: not an array of numbers ({e})') from None
    if p.shape != (N_CHANNELS,):
        raise ValueError(f'{where}: expected {N_CHANNELS} channels (shape ({N_CHANNELS},)), '
                         f'got shape {p.shape}')
    bad = np.flatnonzero(~np.isfinite(p))
    if bad.size:
        raise ValueError(f'{where}: non-finite value(s) {p[bad].tolist()} on channel(s) {bad.tolist()}')
    return p


class Pneumatics:
    """Valves, lines and bellows of the nine channels, with their own clock ``t_ns``."""

    def __init__(self, config: PneumaticsConfig, seed: int | None = 0):
        self.p_lo, self.p_hi = float(config.pressure_min_kpa), float(config.pressure_max_kpa)
        self.tau_fill, self.tau_vent = float(config.tau_fill_s), float(config.tau_vent_s)
        self.dead_ns = to_ns(config.dead_time_s)
        self.play_r = np.asarray(config.hysteresis_widths_kpa, float)
        self.play_w = np.asarray(config.hysteresis_weights, float)
        self.sensor_noise = float(config.sensor_noise_kpa)
        self._half: OrderedDict[int, tuple[float, float]] = OrderedDict()   # step_ns -> half-step decays
        self.reset(seed)

    def reset(self, seed=None):
        """Zero pressures, empty queue, t = 0; ``seed`` reseeds the pressure sensors."""
        if seed is not None or not hasattr(self, '_rng'):
            self._rng = np.random.default_rng(np.random.SeedSequence(
                [0 if seed is None else int(seed), 1]))
        self.t_ns = 0
        self.p = np.zeros(N_CHANNELS)                # true (lagged) pressure, kPa
        self.play = np.zeros((N_CHANNELS, self.play_r.size))
        self.peff = np.zeros(N_CHANNELS)             # after the hysteresis
        self.target = np.zeros(N_CHANNELS)           # setpoint acting on the valves now
        self.setpoint = np.zeros(N_CHANNELS)         # last commanded (clamped) setpoint
        self._queue = deque()                        # (activation ns, setpoint) in time order

    # -- commands -----------------------------------------------------------------------------
    def clamp(self, pressures_kpa, where='pressures_kpa'):
        """(clamped array, number of clamped channels); ValueError on bad input."""
        p = check_pressures(pressures_kpa, where)
        c = np.clip(p, self.p_lo, self.p_hi)
        return c, int(np.count_nonzero(c != p))

    def command(self, pressures_kpa, now_ns):
        """Set the setpoints from ``now_ns`` on (they reach the valves after the dead time)."""
        p, _ = self.clamp(pressures_kpa)
        self.setpoint = p
        if self.dead_ns == 0:
            self.target = p
        else:
            self._queue.append((int(now_ns) + self.dead_ns, p))
        return p.copy()

    def next_activation(self):
        """ns at which the next queued setpoint reaches the valves, or None."""
        return self._queue[0][0] if self._queue else None

    def activate_due(self, now_ns):
        while self._queue and self._queue[0][0] <= now_ns:
            self.target = self._queue.popleft()[1]

    # -- stepping -----------------------------------------------------------------------------
    def _half_decay(self, step_ns):
        d = self._half.get(step_ns)
        if d is None:
            h = step_ns / NS
            d = (np.exp(-0.5 * h / self.tau_fill), np.exp(-0.5 * h / self.tau_vent))
            self._half[step_ns] = d
            if len(self._half) > 64:
                self._half.popitem(last=False)
        return d

    def step(self, step_ns):
        """Advance ``step_ns`` with the present target (the caller splits at activations);
        returns the effective pressures at the middle and at the end of the step."""
        hf, hv = self._half_decay(step_ns)
        tgt, p0 = self.target, self.p
        dec = np.where(tgt > p0, hf, hv)             # the direction is fixed within the step
        pm = tgt + (p0 - tgt) * dec
        p1 = tgt + (pm - tgt) * dec
        r, w = self.play_r, self.play_w
        pm2, p12 = pm[:, None], p1[:, None]
        play = np.minimum(np.maximum(self.play, pm2 - r), pm2 + r)
        peff_m = play @ w
        play = np.minimum(np.maximum(play, p12 - r), p12 + r)
        peff1 = play @ w
        self.p, self.play, self.peff = p1, play, peff1
        self.t_ns += int(step_ns)
        return peff_m, peff1

    def advance_to(self, t_end_ns):
        """Step to ``t_end_ns`` exactly, splitting at the activations on the way."""
        self.activate_due(self.t_ns)
        while self.t_ns < t_end_ns:
            nxt = self.next_activation()
            stop = t_end_ns if nxt is None else min(t_end_ns, max(nxt, self.t_ns))
            if stop > self.t_ns:
                self.step(stop - self.t_ns)
            self.activate_due(self.t_ns)

    # -- readings -----------------------------------------------------------------------------
    def measured(self):
        """(9,) measured pressures: the lagged pressure plus sensor noise."""
        if self.sensor_noise > 0:
            return self.p + self.sensor_noise * self._rng.standard_normal(N_CHANNELS)
        return self.p.copy()


class PneumaticPlant:
    """What every plant's mechanics share (ChordataPlant, RodPlant): the pneumatics ``self.pn``, the time
    ``self.t_ns``, commands and the measured pressures.  A plant adds ``tip()``, ``backbone()``,
    ``reset()`` and ``advance_to(t_end_ns)``."""

    @property
    def t(self):
        return self.t_ns / NS

    def true_pressures_kpa(self):
        return self.pn.p.copy()

    def effective_pressures_kpa(self):
        """The pressures after the hysteresis (what bends the arm)."""
        return self.pn.peff.copy()

    def pressures_kpa(self):
        """(9,) measured pressures: the lagged pressure plus sensor noise."""
        return self.pn.measured()

    def setpoints_kpa(self):
        return self.pn.setpoint.copy()

    def clamp(self, pressures_kpa, where='pressures_kpa'):
        """(clamped array, number of clamped channels); ValueError on bad input."""
        return self.pn.clamp(pressures_kpa, where)

    def command(self, pressures_kpa):
        """Set the setpoints from now on (they reach the valves after the dead time)."""
        return self.pn.command(pressures_kpa, self.t_ns)

    def step(self, pressures_kpa, dt):
        """Command ``pressures_kpa`` and advance ``dt`` seconds; returns the tip (3,)."""
        self.command(pressures_kpa)
        self.advance_to(self.t_ns + to_ns(dt))
        return self.tip()
