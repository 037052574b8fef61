"""The simulator as other packages use it in-process: the plant plus the tracker.

    sim = Simulator(config=None, seed=0)      # plant='rod': the Cosserat rod (rod_plant.py)
    applied = sim.command(pressures_kpa)      # clamped (9,), in effect from sim.t on
    samples = sim.advance(0.05)               # list[TipSample] delivered in (t, t + 0.05]

See docs/python-apis.md and the package README for the model.
"""
from __future__ import annotations

from collections import deque

import numpy as np

from .config import N_CHANNELS, SimConfig
from .plant import NS, ChordataPlant, to_ns
from .tracker import TipSample, Tracker

__all__ = ['Simulator', 'TipSample', 'SimConfig', 'PLANTS', 'make_plant']

# The mechanics behind the one Simulator API: 'pcc' (piecewise constant curvature, plant.py)
# and 'rod' (a Cosserat rod in PyElastica, rod_plant.py; imported only when asked for).
PLANTS = ('pcc', 'rod')


def make_plant(plant, config, seed):
    if plant == 'pcc':
        return ChordataPlant(config, seed)
    if plant == 'rod':
        try:
            from .rod_plant import RodPlant
        except ImportError as e:
            raise RuntimeError(f"plant 'rod' needs pyelastica and numba (requirements.txt; ./dkmpc setup "
                               f"installs them): {e}") from None
        return RodPlant(config, seed)
    raise ValueError(f'unknown plant {plant!r}; known: {", ".join(PLANTS)}')


class Simulator:
    n_channels = N_CHANNELS

    def __init__(self, config: SimConfig | None = None, seed: int | None = 0, plant: str = 'pcc'):
        self.config = config if config is not None else SimConfig()
        self.plant_name = plant
        self.plant = make_plant(plant, self.config, seed)
        self.tracker = Tracker(self.config.tracker, self.plant.tip, seed)
        self.period_ns = to_ns(1.0 / self.config.tracker.rate_hz)
        self.latency_ns = to_ns(self.config.tracker.latency_s)
        self.pressure_limits_kpa = (self.plant.p_lo, self.plant.p_hi)
        self.reset(seed)

    @property
    def kinematics(self):
        return self.plant.kinematics

    @property
    def tracker_period(self):
        """s between tracker frames (0.05 by default)."""
        return self.period_ns / NS

    @property
    def t(self):
        """s, simulation time (0 after reset)."""
        return self.plant.t_ns / NS

    def reset(self, seed=None):
        """Back to rest, zero pressures, t = 0.  An int ``seed`` reseeds every noise source;
        None keeps the random streams running (fresh noise, not a repeat)."""
        if seed is not None:
            self.seed = int(seed)
        elif not hasattr(self, 'seed'):
            self.seed = 0
        self.plant.reset(seed)
        self.tracker.reset(seed)
        self._pending = deque()
        self._last_due = 0                 # the latest delivery time given (ns): delivery in order
        self._next_frame_ns = 0
        self.stats = dict(frames=0, dropouts=0, commands=0, clamped=0, clamped_channels=0,
                          rejected=0, substeps=0)
        self._sample_due()

    def command(self, pressures_kpa):
        """Setpoints (9,) kPa from now on; returns the clamped array.  ValueError on a wrong
        length or non-finite values (counted in stats['rejected'])."""
        try:
            p, n_clamped = self.plant.clamp(pressures_kpa)
        except ValueError:
            self.stats['rejected'] += 1
            raise
        self.stats['commands'] += 1
        if n_clamped:
            self.stats['clamped'] += 1
            self.stats['clamped_channels'] += n_clamped
        return self.plant.command(p)

    def advance(self, duration):
        """Step the physics by ``duration`` s; the TipSamples delivered in (t, t + duration]."""
        duration = float(duration)
        if not np.isfinite(duration) or duration < 0:
            raise ValueError(f'advance: duration must be finite and >= 0, got {duration}')
        end_ns = self.plant.t_ns + to_ns(duration)
        while self.plant.t_ns < end_ns:
            self.plant.advance_to(min(end_ns, self._next_frame_ns))
            self._sample_due()
        out = []
        while self._pending and self._pending[0][0] <= end_ns:
            out.append(self._pending.popleft()[1])
        self.stats['substeps'] = self.plant.n_steps
        return out

    def _sample_due(self):
        while self._next_frame_ns <= self.plant.t_ns:
            stamp_ns = self._next_frame_ns
            s = self.tracker.sample(stamp_ns / NS)
            # a stall holds the delivery back; frames are delivered in the order measured
            due = stamp_ns + self.latency_ns + self.tracker.stall_frames() * self.period_ns
            due = self._last_due = max(due, self._last_due)
            self.stats['frames'] += 1
            if s is None:
                self.stats['dropouts'] += 1
            else:
                if due != stamp_ns + self.latency_ns:
                    s = s._replace(available=due / NS)
                self._pending.append((due, s))
            self._next_frame_ns += self.period_ns

    # -- state ---------------------------------------------------------------------------------
    def pressures_kpa(self):
        """(9,) measured pressures after the pneumatic lag (with sensor noise)."""
        return self.plant.pressures_kpa()

    def setpoints_kpa(self):
        """(9,) the setpoints in effect (clamped; they reach the valves after the dead time)."""
        return self.plant.setpoints_kpa()

    def tip(self):
        """(3,) m, true tip position (no noise, no latency)."""
        return self.plant.tip()

    def static_tip(self, pressures_kpa):
        """(3,) m (or (N, 3) for (N, 9)): steady-state tip for constant pressures, on the
        centre line of the hysteresis loop."""
        return self.plant.static_tip(pressures_kpa)

    def backbone(self, n_per_segment=8):
        """(3 n + 1, 3) m: points along the backbone now, base first."""
        return self.plant.backbone(n_per_segment)
