"""The integration error of the PCC plant's step (README "Numerics"): one definition of the run for
the test that pins it and the benchmark that prints it."""
from __future__ import annotations

import numpy as np

from .config import SimConfig
from .simulator import Simulator

FINE_STEP_S = 0.0005


def tip_run(substep_s: float, seconds: float = 10.0) -> np.ndarray:
    """The true tip (m) every 50 ms over `seconds` of 40 kPa bang-bang steps (a new 0/40 kPa vector
    every 0.5 s, the same for every substep), integrated at substep_s."""
    cfg = SimConfig()
    cfg.integrator.substep_s = substep_s
    sim = Simulator(cfg, seed=0)
    rng = np.random.default_rng(1)
    out = []
    for k in range(int(seconds / 0.05)):
        if k % 10 == 0:
            sim.command(rng.choice([0.0, 40.0], 9))
        sim.advance(0.05)
        out.append(sim.tip())
    return np.array(out)


def step_error_m(substep_s: float | None = None, seconds: float = 10.0) -> np.ndarray:
    """The tip's distance (m), frame by frame, between the run at substep_s (default: the default
    step) and the same run at FINE_STEP_S."""
    if substep_s is None:
        substep_s = SimConfig().integrator.substep_s
    return np.linalg.norm(tip_run(substep_s, seconds) - tip_run(FINE_STEP_S, seconds), axis=1)
