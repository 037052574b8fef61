"""Plant 'rod': Chordata as a Cosserat rod (PyElastica) behind ChordataPlant's interface.

The pneumatics are chordata_sim's own (pneumatics.py: saturation, dead time, lag, hysteresis,
sensor noise) and the Simulator adds the same tracker, so only the mechanics differ from plant
'pcc' (rod_arm.py says what the rod is).  Time: the pneumatics run exactly in integer ns; the
rod steps ``rod.time_step_s`` on a global grid, in chunks of at most CHUNK_S, with the bellows'
rest curvature linear within a chunk between its values from the effective pressures at the
chunk's ends.  A time asked for off that grid leaves the rod at the last grid point before it
(at most one rod step, 0.25 ms), and a command acts from the next grid point.

The first use compiles the rod's kernels (about 30 s, once per machine: numba caches them on disk).
"""
from __future__ import annotations

import numpy as np

from .config import N_CHANNELS, SimConfig
from .pneumatics import NS, PneumaticPlant, Pneumatics, check_pressures, to_ns
from .rod_arm import RodArm

CHUNK_S = 0.005        # s: the most rod time between two evaluations of the pneumatics
STATIC_TOL_M = 1e-8    # statics: the tip moves less than this over STATIC_WINDOW_S
STATIC_WINDOW_S = 0.1
STATIC_MAX_S = 20.0


class RodPlant(PneumaticPlant):
    """The rod arm without the tracker: the methods of ChordataPlant that Simulator uses."""

    kind = 'rod'

    def __init__(self, config: SimConfig | None = None, seed: int | None = 0):
        self.config = config if config is not None else SimConfig()
        self.config.validate()
        self.arm = RodArm(self.config)
        self.kinematics = self.arm.kinematics
        self.pn = Pneumatics(self.config.pneumatics, seed)
        self.p_lo, self.p_hi = self.pn.p_lo, self.pn.p_hi
        self.dt_ns = self.arm.dt_ns
        period_ns = to_ns(1.0 / self.config.tracker.rate_hz)
        if period_ns % self.dt_ns:
            raise ValueError(f'rod.time_step_s ({self.arm.dt}) must divide the tracker period '
                             f'({period_ns / NS} s)')
        self.chunk_steps = max(1, int(round(CHUNK_S * NS)) // self.dt_ns)
        self._statics = None
        self._modes = None
        self.reset(seed)

    # -- state --------------------------------------------------------------------------------
    def reset(self, seed=None):
        """Back to the hanging rest pose, zero pressures, t = 0; ``seed`` reseeds the sensors."""
        if seed is not None or not hasattr(self, 'seed'):
            self.seed = seed
        self.pn.reset(seed)
        self.arm.reset()
        self.t_ns = 0          # the time asked for
        self.grid_ns = 0       # the rod's (and the pneumatics') time, on the step grid
        self.n_steps = 0

    def tip(self):
        """(3,) m, the true tip position."""
        return self.arm.tip().copy()

    def backbone(self, n_per_segment=8):
        return self.arm.backbone(n_per_segment)

    def advance_to(self, t_end_ns):
        t_end_ns = int(t_end_ns)
        if t_end_ns < self.t_ns:
            raise ValueError(f'cannot step back in time (t = {self.t_ns} ns, asked {t_end_ns} ns)')
        target = (t_end_ns // self.dt_ns) * self.dt_ns
        while self.grid_ns < target:
            n = min(self.chunk_steps, (target - self.grid_ns) // self.dt_ns)
            self.grid_ns += n * self.dt_ns
            self.pn.advance_to(self.grid_ns)
            self.arm.run(n, self.arm.rest_curvature(self.pn.peff))
            self.n_steps += n
        self.t_ns = t_end_ns

    # -- statics and modes --------------------------------------------------------------------
    def static_tip(self, pressures_kpa):
        """(3,) m (or (N, 3) for (N, 9)): the rod at rest under constant pressures (the centre of
        the hysteresis loop), found by relaxing a second, more damped rod from the rest pose."""
        p = np.clip(np.asarray(pressures_kpa, float), self.p_lo, self.p_hi)
        if p.ndim > 1:
            return np.array([self.static_tip(row) for row in p.reshape(-1, N_CHANNELS)]).reshape(
                p.shape[:-1] + (3,))
        check_pressures(p)
        if self._statics is None:
            # critically damped first mode, and the higher ones more: a quick, clean relaxation
            self._statics = RodArm(self.config, damping_scale=1.0 / max(self.config.arm.damping_ratio, 1e-3))
        rod = self._statics
        rod.reset()
        kappa = rod.rest_curvature(p)
        n = int(round(STATIC_WINDOW_S / rod.dt))
        rod.run(n, kappa)
        last = rod.tip().copy()
        for _ in range(int(STATIC_MAX_S / STATIC_WINDOW_S)):
            rod.run(n, kappa)
            tip = rod.tip().copy()
            if np.linalg.norm(tip - last) < STATIC_TOL_M:
                return tip
            last = tip
        raise RuntimeError(f'the rod statics did not settle in {STATIC_MAX_S} s for {p.tolist()} kPa')

    @property
    def mode_freqs_hz(self):
        """The six lowest bending modes at rest (Hz, in x/y pairs), from the linearised step map."""
        return self._linear_modes()[0]

    @property
    def mode_damping(self):
        """Damping ratios of those modes."""
        return self._linear_modes()[1]

    def _linear_modes(self):
        if self._modes is None:              # computed once, on first use (a few seconds)
            from .rod_modes import linear_modes
            self._modes = linear_modes(RodArm(self.config))
        return self._modes
