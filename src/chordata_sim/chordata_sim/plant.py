"""The arm's dynamics: pneumatics (dead time, first-order lag, saturation), bellows hysteresis,
and the mechanics M q'' + C q' + f(q) = tau(p) with lightly damped modes.

Integration: a fixed step h (``integrator.substep_s``) on a global time grid, split only where a
delayed command takes effect.  The pneumatics live in pneumatics.py (shared with the rod plant):
per channel the pressure follows its (delayed, clamped) setpoint in closed form,
p(t+h) = s + (p - s) exp(-h/tau), with tau_fill or tau_vent by direction (exact).  The hysteresis is a Prandtl-Ishlinskii sum of
play operators on that pressure.  The mechanics are split as

    M q'' + C q' + K0 (q - q0) = tau_act(p_eff) + [g(q) - f_el(q, p_eff) + K0 (q - q0)]

with M and K0 the mass and stiffness matrices at the zero-pressure rest pose q0 and C modal
damping.  The left side is discretised exactly (matrix exponential, cached per step length);
tau_act enters as the quadratic through its values at the start, middle and end of the step, the
bracket (the nonlinear remainder: gravity, stiffening) by a predictor-corrector: held to predict
the end state, then linear between start and predicted end (trapezoidal, second order); the end
value is reused at the next step.  Time is kept in integer nanoseconds so that grids and stamps
are exact.
"""
from __future__ import annotations

from collections import OrderedDict

import numpy as np

from .config import N_CHANNELS, SimConfig
from .kinematics import ArmKinematics
from .linalg import plant_eigh, plant_expm
from .pneumatics import NS, PneumaticPlant, Pneumatics, check_pressures, to_ns

__all__ = ['ChordataPlant', 'NS', 'check_pressures', 'to_ns']


class ChordataPlant(PneumaticPlant):
    """The arm without the tracker.  ``step(pressures_kpa, dt)`` is the low-level entry point."""

    def __init__(self, config: SimConfig | None = None, seed: int | None = 0):
        self.config = config if config is not None else SimConfig()
        self.config.validate()
        self.kinematics = ArmKinematics(self.config)
        self.pn = Pneumatics(self.config.pneumatics, seed)
        self.p_lo, self.p_hi = self.pn.p_lo, self.pn.p_hi
        self.h_ns = to_ns(self.config.integrator.substep_s)
        # linearisation at the zero-pressure rest pose
        self.q_rest = self.kinematics.equilibrium(np.zeros(N_CHANNELS))
        self.M = self.kinematics.mass_matrix(self.q_rest)
        K0 = self.kinematics.stiffness(self.q_rest, np.zeros(N_CHANNELS))
        self.K0 = 0.5 * (K0 + K0.T)
        w2, V = plant_eigh(self.K0, self.M)          # V^T M V = I
        if np.any(w2 <= 0):
            raise ValueError('the rest pose is not stable (check stiffness, masses, mount tilt)')
        self.mode_freqs_hz = np.sqrt(w2) / (2 * np.pi)
        zeta = float(self.config.arm.damping_ratio)
        MV = self.M @ V
        self.C = MV @ np.diag(2 * zeta * np.sqrt(w2)) @ MV.T
        Minv = np.linalg.inv(self.M)
        self._A = np.block([[np.zeros((6, 6)), np.eye(6)], [-Minv @ self.K0, -Minv @ self.C]])
        self._B = np.vstack([np.zeros((6, 6)), Minv])
        self._disc: OrderedDict[int, tuple[np.ndarray, np.ndarray]] = OrderedDict()   # step_ns -> (G, G1)
        self._B_act_pa = self.kinematics.B_act * 1e3            # N m per kPa
        self.reset(seed)

    # -- state --------------------------------------------------------------------------------
    def reset(self, seed=None):
        """Back to the rest pose, zero pressures, t = 0; ``seed`` reseeds the pressure sensors."""
        if seed is not None or not hasattr(self, 'seed'):
            self.seed = seed
        self.pn.reset(seed)
        self.t_ns = 0
        self._x = np.zeros(12)                       # [q - q_rest, q']
        self._r0 = None                              # nonlinear remainder at the step start
        self.n_steps = 0

    @property
    def q(self):
        return self._x[:6] + self.q_rest

    @property
    def qd(self):
        return self._x[6:].copy()

    def tip(self):
        """(3,) m, the true tip position."""
        return self.kinematics.tip(self.q)

    def backbone(self, n_per_segment=8):
        """(3 n + 1, 3) m: points along the backbone now, base first."""
        return self.kinematics.backbone(self.q, n_per_segment)

    # -- commands and stepping ----------------------------------------------------------------
    def advance_to(self, t_end_ns):
        """Integrate up to t_end_ns (integer ns), on the global step grid."""
        t_end_ns = int(t_end_ns)
        if t_end_ns < self.t_ns:
            raise ValueError(f'cannot step back in time (t = {self.t_ns} ns, asked {t_end_ns} ns)')
        h = self.h_ns
        while self.t_ns < t_end_ns:
            stop = min(t_end_ns, (self.t_ns // h + 1) * h)
            nxt = self.pn.next_activation()
            if nxt is not None and nxt < stop:
                stop = max(nxt, self.t_ns)
            if stop > self.t_ns:
                self._integrate(stop - self.t_ns)
                self.t_ns = stop
            self.pn.activate_due(self.t_ns)

    def _discretisation(self, step_ns):
        d = self._disc.get(step_ns)
        if d is None:
            h = step_ns / NS
            n = 12
            big = np.zeros((n + 18, n + 18))
            big[:n, :n] = self._A * h
            big[:n, n:n + 6] = self._B * h
            big[n:n + 6, n + 6:n + 12] = np.eye(6)
            big[n + 6:n + 12, n + 12:] = np.eye(6)
            F = plant_expm(big)
            # forcing u(s) = c0 + c1 (s/h) + c2 (s/h)^2 over the step:
            # x+ = Phi x + G0 c0 + G1 c1 + G2 c2, as one (12, 30) matrix
            G = np.hstack([F[:n, :n], F[:n, n:n + 6], F[:n, n + 6:n + 12], 2.0 * F[:n, n + 12:]])
            G1 = np.ascontiguousarray(F[:n, n + 6:n + 12])
            d = (G, G1)
            self._disc[step_ns] = d
            if len(self._disc) > 64:
                self._disc.popitem(last=False)
        return d

    def _remainder(self, x, peff):
        """The nonlinear part of the statics, beyond the rest-pose linearisation (6,)."""
        q = x[:6] + self.q_rest
        return self.kinematics.gravity_force(q) - self.kinematics.elastic_force(q, peff) + self.K0 @ x[:6]

    def _integrate(self, step_ns):
        G, G1 = self._discretisation(step_ns)
        peff0 = self.pn.peff
        # effective pressures at the middle and the end of the step (closed form)
        peff_m, peff1 = self.pn.step(step_ns)
        # actuation moments at the three points: a quadratic over the step
        t0, tm, t1 = (self._B_act_pa @ np.stack([peff0, peff_m, peff1], axis=1)).T
        x = self._x
        r0 = self._r0 if self._r0 is not None else self._remainder(x, peff0)
        c = np.concatenate([x, t0 + r0, 4.0 * tm - 3.0 * t0 - t1, 2.0 * (t0 + t1) - 4.0 * tm])
        xp = G @ c                                   # predictor: remainder held
        r1 = self._remainder(xp, peff1)
        self._x = xp + G1 @ (r1 - r0)                # corrector: remainder linear over the step
        self._r0 = r1      # reused at the next step start (P-E-C: one statics evaluation a step)
        self.n_steps += 1

    # -- statics ------------------------------------------------------------------------------
    def static_q(self, pressures_kpa):
        """Steady-state configuration for constant pressures (..., 9), hysteresis-free."""
        p = np.clip(np.asarray(pressures_kpa, float), self.p_lo, self.p_hi)
        return self.kinematics.equilibrium(p, q0=np.broadcast_to(self.q_rest, p.shape[:-1] + (6,)))

    def static_tip(self, pressures_kpa):
        return self.kinematics.tip(self.static_q(pressures_kpa))
