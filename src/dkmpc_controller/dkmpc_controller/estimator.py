"""The estimator between the arm and the plan: the lifted state and the disturbance.  No ROS imports.

Every step the MPC encodes the model state the StateBuffer holds, z_m = T phi(x) (T: the MPC's
coordinates, whose first n_tip entries are the tip readout; mpc.py), and measures the tip
y_m = (tip - mid) / scale - c_y in the same units.  An estimator turns (z_m, y_m) into an Estimate:
the latent the plan starts from (predicted over the inputs sent after the measurement) and the
disturbance the plan and the target calculation (targets.py) assume constant.

Offset-free by an observer (offset_free: kalman).  The model is augmented with a constant
disturbance d (Muske & Badgwell 2002; Pannocchia & Rawlings 2003):

    z+ = A z + B u + Bd d,     d+ = d,     [z_m; y_m] = [z; E z + Cd d] + v

E = [I 0] picks the tip.  ``observer_disturbance`` chooses (Bd, Cd):
- output: d (n_tip) an offset of the tip (Bd = 0, Cd = I): the readout's bias, a calibration error;
- input:  d (n_u) an offset of the inputs (Bd = B, Cd = 0): a payload or a stiffer arm needs other
  pressures for the same tip;
- both:   input and output (n_u + n_tip);
- latent: every latent coordinate and the tip (Bd = [I 0], Cd = [0 I], n_z + n_tip): as many
  disturbances as measured outputs, the case in which offset-free tracking follows for any
  constant disturbance once the loop is stable and the target reachable.
A steady-state Kalman gain (the discrete Riccati equation, solved once) weighs the model's
one-step prediction against the measurement: process noise W on z from the training residuals
(model.residual_cov(), residuals.py), a random walk on d (``observer_*_rate`` knobs), measurement
noise on z_m from the tracker's noise pushed through the encoder (sampled at load) and on y_m
from the tracker's noise itself.  The filter also smooths the tracker's noise instead of planning
from each raw sample.

The other estimators keep today's behaviour for comparison: none (plan from z_m), integral (a
bounded integral of the tip error shifts the references), latent (a first-order filter of the
one-step latent residual).
"""
from dataclasses import dataclass

import numpy as np

DISTURBANCES = ('output', 'input', 'both', 'latent')


@dataclass
class Estimate:
    z: np.ndarray                          # (n_z,) the latent at the measurement (filtered where a filter runs)
    z0: np.ndarray                         # (n_z,) the plan's start: z predicted over the inputs sent since
    d_latent: np.ndarray | None = None     # (n_z,) Bd d: added to every predicted step (None: no such term)
    tip_offset: np.ndarray | None = None   # (n_tip,) Cd d: the model's tip plus this is the measured tip
    ref_shift_m: np.ndarray | None = None  # (n_tip,) integral mode: added to the references, m
    d: np.ndarray | None = None            # the disturbance estimate itself (observer coordinates)


def rollout(A, B, z, inputs, d_latent=None):
    """z predicted over inputs (oldest first, normalised) with z+ = A z + B u (+ d_latent)."""
    for u in inputs:
        z = A @ z + B @ u
        if d_latent is not None:
            z = z + d_latent
    return z


class PlainEstimator:
    """offset_free none: the plan starts from the encoded measurement."""

    def __init__(self, A, B):
        self.A, self.B = A, B

    def reset(self):
        pass

    def take_state(self, old):
        """Carry the running estimate of ``old`` (the same kind, other gains) over: a retune between two
        steps (KoopmanMPC.swap) goes on from it instead of starting again."""

    def update(self, z_m, y_m, before, after, fresh, reach=True, tip_err_m=None):
        """z_m, y_m: this step's measurement; before: the inputs of the samples since the previous
        fresh measurement (oldest first); after: the inputs sent after the measurement (oldest
        first); fresh: a new sample (False: the pose planned on before)."""
        return Estimate(z_m, rollout(self.A, self.B, z_m, after))


class IntegralEstimator(PlainEstimator):
    """offset_free integral: the references shifted by a bounded integral of the tip error."""

    def __init__(self, A, B, n_tip, gain, limit_m, window_m):
        super().__init__(A, B)
        self.n_tip, self.gain, self.limit_m, self.window_m = n_tip, gain, limit_m, window_m
        self.reset()

    def reset(self):
        self.integral = np.zeros(self.n_tip)

    def take_state(self, old):
        self.integral = np.clip(old.integral, -self.limit_m, self.limit_m)   # within the new bound

    def integrate(self, tip_err_m, reach=True):
        """The integral's step on the tip error (reference - tip, m)."""
        e = np.asarray(tip_err_m, dtype=float)
        if self.window_m > 0:            # a bounded increment: no wind-up in transients
            n = float(np.linalg.norm(e))
            if n > self.window_m:
                e = e * (self.window_m / n)
        if reach:                        # anti-windup: no integration towards an unreachable reference
            self.integral = np.clip(self.integral + self.gain * e, -self.limit_m, self.limit_m)

    def update(self, z_m, y_m, before, after, fresh, reach=True, tip_err_m=None):
        self.integrate(tip_err_m, reach)
        est = super().update(z_m, y_m, before, after, fresh)
        est.ref_shift_m = self.integral.copy()
        return est


class LatentFilterEstimator(PlainEstimator):
    """offset_free latent: d = a first-order filter of z_m - (A z_prev + B u), added to each step."""

    def __init__(self, A, B, gain):
        super().__init__(A, B)
        self.gain = gain
        self.reset()

    def reset(self):
        self.d, self.z_prev = np.zeros(self.A.shape[0]), None

    def take_state(self, old):
        self.d, self.z_prev = old.d.copy(), old.z_prev

    def update(self, z_m, y_m, before, after, fresh, reach=True, tip_err_m=None):
        if self.z_prev is not None and before:
            resid = z_m - (self.A @ self.z_prev + self.B @ before[-1])
            self.d = (1 - self.gain) * self.d + self.gain * resid
        self.z_prev = z_m
        return Estimate(z_m, rollout(self.A, self.B, z_m, after, self.d), d_latent=self.d.copy(), d=self.d.copy())


@dataclass
class ObserverTuning:
    disturbance: str = 'latent'
    tip_noise: float = 2.5e-4 / 0.1     # tracker noise per axis, in the MPC's tip units
    output_rate: float = 1e-3           # per-step random walk of the tip offset, tip units
    input_rate: float = 0.01            # per-step random walk of the input offset, normalised units
    latent_ratio: float = 0.1           # latent disturbance's random walk: this times W


class KalmanEstimator:
    """offset_free kalman: a steady-state Kalman filter on the model augmented with a disturbance."""

    def __init__(self, A, B, n_tip, W, Vz, tuning: ObserverTuning):
        from scipy.linalg import solve_discrete_are
        n_z, n_u = B.shape
        if tuning.disturbance not in DISTURBANCES:
            raise ValueError(f'observer_disturbance={tuning.disturbance!r}: choose one of {", ".join(DISTURBANCES)}')
        self.A, self.B, self.n_z, self.n_tip = A, B, n_z, n_tip
        E = np.eye(n_tip, n_z)
        blocks = []      # (Bd, Cd, random-walk covariance) of each disturbance part
        if tuning.disturbance in ('input', 'both'):
            blocks.append((B, np.zeros((n_tip, n_u)), np.eye(n_u) * tuning.input_rate ** 2))
        if tuning.disturbance == 'latent':
            blocks.append((np.eye(n_z), np.zeros((n_tip, n_z)), tuning.latent_ratio * W))
        if tuning.disturbance in ('output', 'both', 'latent'):
            blocks.append((np.zeros((n_z, n_tip)), np.eye(n_tip), np.eye(n_tip) * tuning.output_rate ** 2))
        self.Bd = np.hstack([b[0] for b in blocks])
        self.Cd = np.hstack([b[1] for b in blocks])
        n_d = self.Bd.shape[1]
        self.n_d = n_d
        # augmented model [z; d]: the measurement is [z_m; y_m]
        self.Aa = np.block([[A, self.Bd], [np.zeros((n_d, n_z)), np.eye(n_d)]])
        self.Ba = np.vstack([B, np.zeros((n_d, n_u))])
        self.Ca = np.block([[np.eye(n_z), np.zeros((n_z, n_d))], [E, self.Cd]])
        Wd = np.zeros((n_d, n_d))
        i = 0
        for _, _, cov in blocks:
            k = cov.shape[0]
            Wd[i:i + k, i:i + k] = cov
            i += k
        Wa = np.block([[W, np.zeros((n_z, n_d))], [np.zeros((n_d, n_z)), Wd]])
        Va = np.block([[Vz, np.zeros((n_z, n_tip))], [np.zeros((n_tip, n_z)), np.eye(n_tip) * tuning.tip_noise ** 2]])
        # a floor: directions the measurement fixes exactly (the past inputs) would make V singular
        floor = 1e-9 * max(float(np.trace(Va)) / len(Va), 1e-12)
        Wa = 0.5 * (Wa + Wa.T) + floor * np.eye(len(Wa))
        Va = 0.5 * (Va + Va.T) + floor * np.eye(len(Va))
        # detectable iff rank [[I - A, -Bd], [I, 0], [E, Cd]] = n_z + n_d, i.e. rank [Bd; Cd] = n_d
        rank = np.linalg.matrix_rank(np.vstack([self.Bd, self.Cd]))
        if rank < n_d:
            raise ValueError(f'observer_disturbance={tuning.disturbance}: the augmented model is not '
                             f'detectable (rank [Bd; Cd] = {rank} < {n_d})')
        try:
            P = solve_discrete_are(self.Aa.T, self.Ca.T, Wa, Va)
        except (np.linalg.LinAlgError, ValueError) as e:
            raise ValueError(f'observer: no steady-state Kalman gain for observer_disturbance='
                             f'{tuning.disturbance} ({e})') from None
        S = self.Ca @ P @ self.Ca.T + Va
        self.L = np.linalg.solve(S, self.Ca @ P).T            # (n_z + n_d, n_z + n_tip)
        self._Wa, self._Va = Wa, Va
        self._P_post = P - self.L @ self.Ca @ P               # the steady state's covariance after a correction
        self._gains = {1: self.L}
        self.reset()

    def gain(self, n):
        """The Kalman gain for a measurement n >= 1 predictions after the previous one (a dropped frame,
        ticks without a new pose): the steady state's covariance predicted over n steps.  The steady-state
        gain L is for n = 1 alone: after a gap of 2-4 steps it grew the estimate's error (the spectral
        radius of (I - L C) A^n was 1.03, 2.1 and 2.4 on the demo's model) and a run of such gaps made
        the estimate diverge (a soak on a starved core: docs/results.md, "The observer after a gap")."""
        n = max(int(n), 1)
        L = self._gains.get(n)
        if L is None:
            P = self._P_post
            for _ in range(n):
                P = self.Aa @ P @ self.Aa.T + self._Wa
            P = 0.5 * (P + P.T)
            S = self.Ca @ P @ self.Ca.T + self._Va
            L = self._gains[n] = np.linalg.solve(S, self.Ca @ P).T
        return L

    def reset(self):
        self.x = None

    def take_state(self, old):
        self.x = None if old.x is None else old.x.copy()     # same disturbance model: same size

    def update(self, z_m, y_m, before, after, fresh, reach=True, tip_err_m=None):
        n_z = self.n_z
        if self.x is None:                # the first measurement: z as measured, no disturbance yet
            self.x = np.concatenate([z_m, np.zeros(self.n_d)])
        elif fresh:
            x = self.x
            for u in before:              # predict over the samples since the previous measurement
                x = self.Aa @ x + self.Ba @ u
            innov = np.concatenate([z_m, y_m]) - self.Ca @ x
            self.x = x + self.gain(len(before)) @ innov
        z, d = self.x[:n_z], self.x[n_z:]
        d_lat = self.Bd @ d
        return Estimate(z.copy(), rollout(self.A, self.B, z, after, d_lat), d_latent=d_lat,
                        tip_offset=self.Cd @ d, d=d.copy())


def encoder_noise_cov(model, T, tip_noise_m, n=256, seed=0):
    """Covariance (n_z, n_z) of T (phi(x + v) - phi(x)): the tracker's noise v (tip_noise_m per axis on
    every tip in the state) pushed through the encoder, x uniform over the training box."""
    rng = np.random.default_rng(seed)
    n_x, n_tip = int(model.n_x), int(getattr(model, 'n_tip', model.n_x))
    n_tips = n_tip * (int(getattr(model, 'history', 0) or 0) + 1)
    X = np.asarray(model.denormalize_x(rng.uniform(-1.0, 1.0, (n, n_x))), dtype=float)
    V = np.zeros_like(X)
    V[:, :n_tips] = tip_noise_m * rng.standard_normal((n, n_tips))
    D = np.asarray(model.encode(X + V), dtype=float) - np.asarray(model.encode(X), dtype=float)
    if T is not None:
        D = D @ T.T
    return D.T @ D / n
