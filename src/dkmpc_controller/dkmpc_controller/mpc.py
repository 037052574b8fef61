"""Koopman MPC (the paper's Eq. 11) over a model artifact: encode, QP, clip.  No ROS imports.

    from dkmpc_model.models.koopman_model import load_model
    mpc = KoopmanMPC(load_model('runs/dk.npz'), MPCConfig(horizon=20))
    u_kpa, report = mpc.step(x_tip, ref_points)   # x_tip (n_tip,) m, ref_points (H, n_tip) m; a StepReport

Per step, three parts (``step`` composes them):
- the estimator (``measure``, ``estimate``): the tip into the StateBuffer, z = phi(state), the
  disturbance observer of ``offset_free`` and the prediction over the measurement latency with the
  inputs already sent -> an Estimate (estimator.py);
- the target calculation (``lifted_targets``): the references lifted into the QP's coordinates
  (shifted by the integral mode's reference shift; with kalman the steady-state inputs, targets.py);
- the QP (``solve`` -> Plan): one solve of the condensed QP built at start, warm-started with the
  shifted previous plan, the plan clipped to the bounds, the first input in kPa.  A failed or late
  solve returns the shifted previous plan (clipped) with a Status with the word 'fallback'.

Where it serves (cost tip, the condensed backends), ``step`` runs the same arithmetic as the lean step
(lean.py: after the encoder, two matrix products folded from these parts); otherwise, and as the
reference it is tested against, the parts one by one (``_general_step``).

Works with any object exposing the artifact API (kind, model_id, n_x, n_u, n_z, A, B,
encode, normalize_u, denormalize_u, normalize_x).
"""
import math
import time
from dataclasses import asdict, dataclass, field, fields

import numpy as np

from dkmpc_common.arm_geometry import PlausibleVolume, read_as_millimetres
from dkmpc_common.settings import from_flat, param
from dkmpc_model.models.state import StateSpec

from .condense import CondensedQP, MPCProblem, as_diag, clip
from .estimator import (
    DISTURBANCES,
    IntegralEstimator,
    KalmanEstimator,
    LatentFilterEstimator,
    ObserverTuning,
    PlainEstimator,
    encoder_noise_cov,
)
from .lean import SOLVED, DeepChain, LeanStep, StepBuffer, affine_of
from .solvers import BACKENDS, SolverSettings, make_solver
from .status import Status, StepReport
from .targets import TargetCalculator

OFFSET_FREE = ('none', 'integral', 'latent', 'kalman')
COSTS = ('latent', 'tip')
DELAY_SOURCES = ('stamps', 'fixed')
# a steady-state target whose clipped inputs miss the reference tip by more than this is reported
# unreachable (the tracker's noise is 0.25 mm per axis)
TARGET_TOLERANCE_M = 1e-3
MAX_DELAY = 20        # inputs kept for the latency prediction beyond the state's own
# why the limits that protect the arm stay read-only while it runs (the refusal of a change says it)
PRESSURE_BOUND = 'a pressure bound protects the arm: change it with a restart, deliberately'
POSE_LIMIT = 'a plausibility limit of the pose protects the arm: change it with a restart, deliberately'


@dataclass
class MPCConfig:
    """The controller's settings; the mpc node declares them as its parameters (same names)."""
    horizon: int = param(10, 'MPC horizon H', lo=1, hi=200, unit='steps', fixed="the QP's size is fixed at start")
    cost: str = param('tip', "what the tracking cost weighs: latent (the paper: z_k - phi(x_ref,k)) | tip "
                      "(the tip through the model's linear readout, in units of the training box's largest "
                      'half-width: for states that hold more than the tip)', choices=COSTS,
                      fixed="it chooses the QP's coordinates, fixed at start")
    q: list = param([100.0], 'tracking weight Q: one value, or n_z values (cost latent) / n_tip values (cost tip)',
                    lo=0.0, read_only=False)
    q_scaling: str = param('latent', "latent: Q divided by the latent's mean variance over the training "
                           'box (so q means the same for every model) | none (cost tip: always none)',
                           choices=('latent', 'none'), fixed="it scales the QP's coordinates, fixed at start")
    r: list = param([0.01], 'input weight R (normalised units): one value or n_u values', lo=0.0, read_only=False)
    r_rate: list = param([10.0], 'input-rate weight S on u_k - u_(k-1): one value or n_u values', lo=0.0,
                         read_only=False)
    terminal_weight: float = param(1.0, 'Q_H = terminal_weight * Q (with a tail: times the tail cost)', lo=0.0,
                                   hi=1e6, read_only=False)
    terminal_tail_steps: int = param(20, 'kalman: the terminal cost is that of this many more steps to the '
                                     'steady-state target, inputs unconstrained (condense.py; 0: Q_H alone)',
                                     lo=0, hi=10000, unit='control steps', read_only=False)
    solver: str = param('daqp', 'QP backend', choices=BACKENDS, fixed='the solver is made at start')
    eps_abs: float = param(1e-4, 'OSQP absolute tolerance', lo=1e-10, hi=1.0)
    eps_rel: float = param(1e-4, 'OSQP relative tolerance', lo=1e-10, hi=1.0)
    max_iter: int = param(4000, 'solver iteration limit', lo=1, hi=1_000_000)
    time_limit_s: float = param(0.0, 'a solve longer than this falls back to the shifted plan (0: none)',
                                lo=0.0, hi=10.0, unit='s',
                                fixed='the deadline of a solve keeps the commands on time: change it with a restart')
    u_min_kpa: float = param(0.0, 'lower pressure bound', lo=0.0, hi=1000.0, unit='kPa',
                             fixed=PRESSURE_BOUND)
    u_max_kpa: float = param(40.0, 'upper pressure bound', lo=0.0, hi=1000.0, unit='kPa',
                             fixed=PRESSURE_BOUND)
    u_init_kpa: float = param(0.0, 'the input assumed applied before the first step', lo=0.0, hi=1000.0,
                              unit='kPa')
    warm_start: bool = param(True, 'warm-start the solver with the shifted previous plan')
    delay_steps: int = param(0, 'measurement latency predicted over (delay_source fixed)', lo=0, hi=50,
                             unit='control steps')
    delay_source: str = param('stamps', 'the inputs the measured state is predicted over: stamps (those sent '
                              "at or after the pose's stamp: the tracker's latency measured each step) | fixed "
                              '(the delay_steps newest)', choices=DELAY_SOURCES)
    offset_free: str = param('kalman', 'none | integral (reference shift by a bounded integral of the tip '
                             'error) | latent (a filtered one-step latent residual) | kalman (a Kalman filter on '
                             'the model augmented with a disturbance, and a steady-state target; estimator.py)',
                             choices=OFFSET_FREE, fixed="it chooses the estimator's structure, made at start")
    observer_disturbance: str = param('latent', 'kalman: the disturbance estimated: output (a tip offset) | input '
                                      '(an input offset) | both | latent (every latent coordinate and the tip)',
                                      choices=DISTURBANCES,
                                      fixed="it chooses the observer's structure (its size), made at start")
    observer_tip_noise_m: float = param(2.5e-4, "kalman: the tracker's noise per axis (the measurement noise)",
                                        lo=1e-6, hi=0.1, unit='m', read_only=False)
    observer_output_rate_m: float = param(1e-4, 'kalman: how fast the tip offset may drift (its random walk per '
                                          'step)', lo=0.0, hi=0.1, unit='m', read_only=False)
    observer_input_rate_kpa: float = param(0.2, 'kalman: how fast the input offset may drift (its random walk '
                                           'per step)', lo=0.0, hi=100.0, unit='kPa', read_only=False)
    observer_encoder_noise_scale: float = param(1e6, "kalman: the encoded state's measurement noise, times the "
                                                "tracker's noise through the encoder (large: the latent follows "
                                                'the model, corrected by the tip)', lo=1e-3, hi=1e9, read_only=False)
    observer_latent_ratio: float = param(0.05, "kalman, latent: the latent disturbance's random walk as a "
                                         "fraction of the model's one-step residual covariance", lo=0.0, hi=100.0,
                                         read_only=False)
    integral_gain: float = param(0.03, 'integral mode: gain per step', lo=0.0, hi=1.0, read_only=False)
    integral_limit_m: float = param(0.02, 'integral mode: bound of the reference shift per axis', lo=0.0,
                                    hi=1.0, unit='m', read_only=False)
    integral_window_m: float = param(0.005, 'integral mode: the error integrated is clipped to this norm '
                                     '(anti-windup in transients; 0: no clip)', lo=0.0, hi=1.0, unit='m',
                                     read_only=False)
    disturbance_gain: float = param(0.2, 'latent mode: first-order filter gain', lo=0.0, hi=1.0, read_only=False)
    reach_margin: float = param(0.05, 'a reference further than 1 + margin outside the training range '
                                '(normalised) counts as unreachable', lo=0.0, hi=10.0)
    pose_margin_m: float = param(0.1, 'a pose further than this outside the training range of the tip (on '
                                 'any axis) is implausible: treated as no pose', lo=0.0, hi=10.0, unit='m',
                                 fixed=POSE_LIMIT)
    pose_limit_m: float = param(2.0, 'a pose further than this from the base is implausible whatever the '
                                'model (millimetres read as metres)', lo=0.01, hi=100.0, unit='m',
                                fixed=POSE_LIMIT)

    @classmethod
    def from_dict(cls, d, where='MPCConfig'):
        """Defaults with the mapping's values, validated (unknown names and bad values: SettingsError)."""
        return from_flat(cls, d, where)

    def to_dict(self):
        return asdict(self)

    def __post_init__(self):
        self.check()

    def check(self):
        """ValueError naming the field where a choice is unknown or the fields contradict each other (the
        ranges of single fields are the parameters' own, checked by dkmpc_common.settings).  Run when the
        config is made and again by KoopmanMPC, for a config changed after it was made."""
        for name, choices in (('solver', BACKENDS), ('offset_free', OFFSET_FREE), ('delay_source', DELAY_SOURCES),
                              ('cost', COSTS), ('q_scaling', ('latent', 'none'))):
            if getattr(self, name) not in choices:
                raise ValueError(f'MPCConfig.{name}={getattr(self, name)!r}: choose one of {", ".join(choices)}')
        if not self.u_min_kpa < self.u_max_kpa:
            raise ValueError(f'MPCConfig: u_min_kpa ({self.u_min_kpa}) must be < u_max_kpa ({self.u_max_kpa})')
        if self.delay_steps < 0:
            raise ValueError(f'MPCConfig.delay_steps must be >= 0, got {self.delay_steps}')
        if self.offset_free == 'kalman' and self.cost != 'tip':
            raise ValueError('MPCConfig: offset_free: kalman needs cost: tip (the observer and the target weigh '
                             'the tip through the readout); with cost: latent choose offset_free integral, '
                             'latent or none (config/paper_state.yaml)')


def latent_variance(model, n=512, seed=0):
    """Mean over latent coordinates of the variance of phi(x), x uniform over the training box."""
    xn = np.random.default_rng(seed).uniform(-1.0, 1.0, (n, int(model.n_x)))
    Z = np.asarray(model.encode(np.asarray(model.denormalize_x(xn), dtype=float)), dtype=float)
    v = float(np.mean(np.var(Z, axis=0)))
    if not np.isfinite(v) or v <= 0:
        raise ValueError(f'model {model.model_id}: the latent does not vary over the training box; '
                         "use q_scaling='none'")
    return v


# What a run-time change may touch (the fields the node declares writable) and, of those, what the
# estimator is built from; every other field fixes the QP's size, the bounds or the model's use.
LIVE = tuple(f.name for f in fields(MPCConfig) if not f.metadata.get('read_only', True))
LIVE_FIXED = tuple(f.name for f in fields(MPCConfig) if f.name not in LIVE)
ESTIMATOR_FIELDS = tuple(n for n in LIVE if n.startswith(('integral_', 'observer_', 'disturbance_')))


@dataclass
class Tuning:
    """What a run-time change builds (KoopmanMPC.retune) and a step boundary swaps in (swap)."""
    cfg: MPCConfig
    problem: MPCProblem
    condensed: CondensedQP
    solver: object
    estimator: object = None       # None: the running estimator is kept
    targets: object = None
    warnings: list = field(default_factory=list)
    lean: object = None            # the lean step of this QP and estimator (lean.py); None: the general path


@dataclass
class LiftedTargets:
    """What the target calculation gives the QP."""
    Zr: np.ndarray                       # (H, n_z) the references of the horizon, in the QP's coordinates
    u_ref: np.ndarray | None = None      # (H, n_u) steady-state inputs (kalman), normalised; None: u_ref = 0
    reachable: bool | None = None        # whether the last target's inputs lie inside the bounds (None: no target)


@dataclass
class Plan:
    """What one solve gives (KoopmanMPC.solve): the plan, its first input in kPa, the solver's figures."""
    U: np.ndarray                        # (H, n_u) normalised; a fallback: the shifted previous plan
    u_kpa: np.ndarray                    # (n_u,) the first input, kPa, clipped to the bounds
    status: Status                       # solved | fallback (why)
    iterations: int = 0
    solve_time_s: float = 0.0
    cost: float = math.nan               # the plan's cost (condense.py); NaN on a fallback

    @property
    def fallback(self):
        return self.status.word == 'fallback'


@dataclass
class _State:
    plan: np.ndarray | None = None     # (H, n_u) last plan, normalised, clipped
    steps: int = 0
    fallbacks: int = 0


class KoopmanMPC:
    def __init__(self, model, config: MPCConfig | None = None):
        self.model = model
        self.cfg = cfg = config or MPCConfig()
        cfg.check()
        self.n_x, self.n_u, self.n_z = int(model.n_x), int(model.n_u), int(model.n_z)
        # a model whose state is the tip now and `history` earlier samples (newest first)
        self.history = int(getattr(model, 'history', 0) or 0)
        self.n_pressure = int(getattr(model, 'n_pressure', 0) or 0)          # measured pressures in the state
        self.input_history = int(getattr(model, 'input_history', 0) or 0)    # previous inputs in the state
        rest = self.n_x - self.n_pressure - self.input_history * self.n_u
        self.n_tip = int(getattr(model, 'n_tip', rest // (self.history + 1)))
        if self.n_tip * (self.history + 1) != rest:
            raise ValueError(f'model {model.model_id}: n_x={self.n_x} is not n_tip={self.n_tip} times '
                             f'history+1={self.history + 1} plus {self.n_pressure} pressures and '
                             f'{self.input_history} inputs')
        A, B = np.asarray(model.A, dtype=float), np.asarray(model.B, dtype=float)
        if A.shape != (self.n_z, self.n_z) or B.shape != (self.n_z, self.n_u):
            raise ValueError(f'model {model.model_id}: A {A.shape} / B {B.shape} do not match '
                             f'n_z={self.n_z}, n_u={self.n_u}')
        self._check_input_range(model, cfg)
        self.tip_lo, self.tip_hi = self._tip_range(model)
        a = np.asarray(model.normalize_u(np.full(self.n_u, cfg.u_min_kpa)), dtype=float)
        b = np.asarray(model.normalize_u(np.full(self.n_u, cfg.u_max_kpa)), dtype=float)
        self.lo, self.hi = np.minimum(a, b), np.maximum(a, b)
        # kPa = a + s u_n: the one conversion of the commands and plans (the lean step's too), or None
        self._u_inv = affine_of(model.denormalize_u, self.n_u)
        self.tip_cost = cfg.cost == 'tip'
        self.warnings = []
        if self.tip_cost and not (self.history or self.n_pressure or self.input_history):
            self.warnings.append(f"model {model.model_id} has the paper's state (the tip alone): with cost: tip "
                                 'and its default weight such a model rang unstable on the simulator; use '
                                 'config/paper_state.yaml (cost: latent)')
        if self.tip_cost:
            A, B = self._tip_coordinates(model, A, B)
            self.latent_scale = 1.0
        else:
            self.T = None
            self.latent_scale = latent_variance(model) if cfg.q_scaling == 'latent' else 1.0
        self._A, self._B = A, B             # in the QP's coordinates; the model's, so never retuned
        self.u_init_n = np.clip(np.asarray(model.normalize_u(np.full(self.n_u, cfg.u_init_kpa)), float),
                                self.lo, self.hi)
        self.spec = StateSpec(self.n_tip, self.history, self.n_pressure, self.input_history, self.n_u)
        # the hot path's constants, made once: the one-state encoder (buffers, no per-call checks) and
        # the reach test's span
        self._encode = model.state_encoder() if hasattr(model, 'state_encoder') else model.encode
        # a deep model's encoder as one chain of arrays, in the QP's coordinates (lean.py)
        self._chain = DeepChain.of(model, self.T) if self.tip_cost else None
        self._tip_span = np.maximum(self.tip_hi - self.tip_lo, 1e-12)
        # reachable: |2 (p - lo) / span - 1| <= 1 + margin, as two bounds on p
        half_margin = 0.5 * cfg.reach_margin * self._tip_span
        self._reach_lo, self._reach_hi = self.tip_lo - half_margin, self.tip_lo + self._tip_span + half_margin
        self._reach_lo_h, self._reach_hi_h = (np.tile(b, (cfg.horizon, 1)) for b in (self._reach_lo, self._reach_hi))
        self._last_u = (None, None)          # (the input kPa object last normalised, it normalised)
        self._shift_rows = np.minimum(np.arange(1, cfg.horizon + 1), cfg.horizon - 1)
        self.estimator = self.targets = None
        t = self._build(cfg, None)
        self.warnings += t.warnings
        self.problem, self.condensed, self.solver = t.problem, t.condensed, t.solver
        self.estimator, self.targets, self.lean = t.estimator, t.targets, t.lean
        self.reset()

    def _build(self, cfg, old):
        """The QP (problem, condensed matrices, solver) and the estimator of ``cfg``: a Tuning.

        ``old``: the config in use; its estimator is kept (with its state) where cfg changes no
        estimator field (None: build one)."""
        warnings = []
        if self.tip_cost:
            q = np.zeros(self.n_z)
            q[:self.n_tip] = as_diag(cfg.q, self.n_tip, 'q (cost tip: one value or n_tip values)')
        else:
            q = as_diag(cfg.q, self.n_z, 'q')
        problem = MPCProblem(self._A, self._B, q / self.latent_scale, as_diag(cfg.r, self.n_u, 'r'),
                             as_diag(cfg.r_rate, self.n_u, 'r_rate'), cfg.horizon, self.lo, self.hi,
                             cfg.terminal_weight,
                             # the tail ends at the steady-state target: kalman's alone
                             cfg.terminal_tail_steps if cfg.offset_free == 'kalman' else 0)
        condensed = CondensedQP(problem)
        solver = make_solver(cfg.solver, problem, SolverSettings(eps_abs=cfg.eps_abs, eps_rel=cfg.eps_rel,
                                                                  max_iter=cfg.max_iter, time_limit_s=cfg.time_limit_s),
                             condensed)
        if old is not None and all(getattr(cfg, f) == getattr(old, f) for f in ESTIMATOR_FIELDS):
            estimator, targets = None, None          # unchanged: the swap keeps the running one
        else:
            estimator, targets = self._estimator(self.model, cfg, problem, warnings)
        lean = None
        if self.tip_cost and hasattr(solver, 'solve_f'):
            est, tg = (estimator, targets) if estimator is not None else (self.estimator, self.targets)
            lean = LeanStep(self, cfg, problem, condensed, est, tg)
        return Tuning(cfg, problem, condensed, solver, estimator, targets, warnings, lean)

    def retune(self, cfg):
        """A Tuning for the config ``cfg`` (an MPCConfig differing from the running one only in fields
        that may change at run time: the weights, the estimator gains), built now: the heavy part of a
        change, off the control step.  ``swap`` puts it in use.  ValueError: a field that may not
        change, or a value that does not build (a weight of the wrong length)."""
        fixed = [f for f in LIVE_FIXED if getattr(cfg, f) != getattr(self.cfg, f)]
        if fixed:
            raise ValueError(f'{", ".join(fixed)} cannot change while the controller runs')
        return self._build(cfg, self.cfg)

    def swap(self, tuning):
        """Put a Tuning in use (between two steps): a few references assigned, nothing computed.  The
        plan (the next warm start), the state buffer and the estimator's state carry over."""
        if tuning.estimator is not None:
            tuning.estimator.take_state(self.estimator)
            self.estimator, self.targets = tuning.estimator, tuning.targets
        self.problem, self.condensed, self.solver = tuning.problem, tuning.condensed, tuning.solver
        self.cfg, self.lean = tuning.cfg, tuning.lean

    def _estimator(self, model, cfg, problem, warnings):
        """The estimator of offset_free and, for kalman, its target calculation (estimator.py, targets.py)."""
        A, B = problem.A, problem.B
        if cfg.offset_free == 'none':
            return PlainEstimator(A, B), None
        if cfg.offset_free == 'integral':
            return IntegralEstimator(A, B, self.n_tip, cfg.integral_gain, cfg.integral_limit_m,
                                     cfg.integral_window_m), None
        if cfg.offset_free == 'latent':
            return LatentFilterEstimator(A, B, cfg.disturbance_gain), None
        W = model.residual_cov() if hasattr(model, 'residual_cov') else None
        Vz = encoder_noise_cov(model, self.T, cfg.observer_tip_noise_m)
        if W is None:
            warnings.append(f'model {model.model_id} has no residual_cov (trained before it was stored): '
                                 "the observer takes the encoder's noise as the model's process noise; retrain it")
            W = Vz
        else:
            W = self.T @ W @ self.T.T
        half_u = float(np.mean(np.asarray(model.denormalize_u(np.ones(self.n_u)), float)
                               - np.asarray(model.denormalize_u(-np.ones(self.n_u)), float))) / 2.0
        tuning = ObserverTuning(cfg.observer_disturbance, cfg.observer_tip_noise_m / self.tip_scale,
                                cfg.observer_output_rate_m / self.tip_scale, cfg.observer_input_rate_kpa / half_u,
                                cfg.observer_latent_ratio)
        est = KalmanEstimator(A, B, self.n_tip, W, cfg.observer_encoder_noise_scale * Vz, tuning)
        return est, TargetCalculator(A, B, self.n_tip, self.lo, self.hi, est.Bd, est.Cd,
                                     tolerance=TARGET_TOLERANCE_M / self.tip_scale)

    def _tip_coordinates(self, model, A, B):
        """cost tip: the latent in coordinates whose first n_tip are the tip readout, (A', B').

        With y = Cy z + cy the tip in units of the box's largest half-width s (y = (tip - mid) / s)
        and T = [Cy; N] (N an orthonormal basis of the rest), z' = T z has y - cy as its first n_tip
        coordinates: weighing those alone is the tip cost, and the QP keeps a diagonal Q."""
        ro = model.tip_readout() if hasattr(model, 'tip_readout') else None
        if ro is None:
            raise ValueError(f'model {model.model_id} has no tip readout (a deep model trained before it '
                             'was stored): retrain it, or use cost: latent (config/paper_state.yaml for a '
                             "model of the paper's state)")
        W, b = (np.asarray(v, dtype=float) for v in ro)
        half = (self.tip_hi - self.tip_lo) / 2.0
        self.tip_mid, self.tip_scale = (self.tip_hi + self.tip_lo) / 2.0, float(np.max(half))
        Cy = (half / self.tip_scale)[:, None] * W
        self.cy = half / self.tip_scale * b
        N = np.linalg.svd(Cy)[2][self.n_tip:]
        T = np.vstack([Cy, N])
        if np.linalg.cond(T) > 1e8:
            raise ValueError(f'model {model.model_id}: its tip readout has rank below {self.n_tip}; '
                             'use cost: latent')
        self.T, Ti = T, np.linalg.inv(T)
        return T @ A @ Ti, T @ B

    def _check_input_range(self, model, cfg):
        """Bounds outside what the model was trained on are refused: it knows nothing of the arm there."""
        lo = np.asarray(model.denormalize_u(-np.ones(self.n_u)), dtype=float)
        hi = np.asarray(model.denormalize_u(np.ones(self.n_u)), dtype=float)
        tol = 0.05 * float(np.max(hi - lo))          # the data's own extremes fall just inside a range
        if cfg.u_max_kpa > hi.max() + tol or cfg.u_min_kpa < lo.min() - tol:
            raise ValueError(f'u_min_kpa / u_max_kpa = {cfg.u_min_kpa:g} / {cfg.u_max_kpa:g} kPa are outside model '
                             f'{model.model_id}\'s training input range [{lo.min():g}, {hi.max():g}] kPa')

    def _tip_range(self, model):
        """(lo, hi) of the current tip over the training data, m (the first n_tip state coordinates)."""
        lo = np.asarray(model.denormalize_x(-np.ones(self.n_x)), dtype=float)[:self.n_tip]
        hi = np.asarray(model.denormalize_x(np.ones(self.n_x)), dtype=float)[:self.n_tip]
        return np.minimum(lo, hi), np.maximum(lo, hi)

    def implausible(self, x):
        """Why a measured tip (n_tip,) m cannot be the arm's, or None: beyond pose_limit_m from the base,
        or further than pose_margin_m outside the training range on some axis."""
        x = np.asarray(x, dtype=float)
        text = '[' + ', '.join(f'{v:.4g}' for v in x) + '] m'
        if float(np.linalg.norm(x)) > self.cfg.pose_limit_m:
            hint = ' (millimetres read as metres?)' if read_as_millimetres(x, PlausibleVolume()) else ''
            return f'{text} is more than pose_limit_m = {self.cfg.pose_limit_m:g} m from the base{hint}'
        m = self.cfg.pose_margin_m
        if np.any(x < self.tip_lo - m) or np.any(x > self.tip_hi + m):
            rng = ', '.join(f'{a:.3f}..{b:.3f}' for a, b in zip(self.tip_lo, self.tip_hi))
            return f'{text} is more than {m:g} m outside the training range ({rng} m)'
        return None

    @property
    def horizon(self):
        return self.cfg.horizon

    def reset(self):
        """Forget the plan, the state buffer and the estimator's state."""
        keep = self.cfg.delay_steps if self.cfg.delay_source == 'fixed' else max(self.cfg.delay_steps, MAX_DELAY)
        self.buffer = StepBuffer(self.spec, self.initial_command_kpa(), keep_inputs=keep)
        self.state = _State()
        self.estimator.reset()
        self._stale = 0          # poses planned on again since the last fresh one

    # -- helpers ---------------------------------------------------------------------------------
    def _refs(self, ref_points, check_finite=True):
        R = np.asarray(ref_points, dtype=float)
        if R.shape != (self.horizon, self.n_tip):
            if R.ndim == 1:
                R = R[None, :]
            if R.ndim != 2 or R.shape[1] != self.n_tip or R.shape[0] not in (1, self.horizon):
                raise ValueError(f'ref_points: expected ({self.horizon}, {self.n_tip}) or ({self.n_tip},), '
                                 f'got {np.shape(ref_points)}')
            if R.shape[0] == 1:
                R = np.repeat(R, self.horizon, axis=0)
        if check_finite and not np.isfinite(R).all():
            raise ValueError('ref_points contain NaN or inf')
        return R

    def _to_kpa(self, u_n):
        u = clip(u_n, self.lo, self.hi)
        if self._u_inv is None:
            u = np.asarray(self.model.denormalize_u(u), dtype=float)
        else:
            u = np.multiply(u, self._u_inv[1])
            u += self._u_inv[0]
        return clip(u, self.cfg.u_min_kpa, self.cfg.u_max_kpa)

    def _shifted_plan(self):
        plan = self.state.plan
        if plan is None:
            return np.repeat(self._last_input()[None, :], self.horizon, axis=0)
        return plan.take(self._shift_rows, axis=0)        # rows 1..H-1, then H-1 again

    def reachable(self, points):
        """True where tip points (m, (..., n_tip)) lie within the training data's range (+ margin)."""
        pts = np.asarray(points, dtype=float)
        if self._tip_reach:                               # the tip's own range
            return ((pts >= self._reach_lo) & (pts <= self._reach_hi)).all(axis=-1)
        xn = np.asarray(self.model.normalize_x(np.concatenate([pts] * (self.history + 1), axis=-1)))
        return np.all(np.abs(xn) <= 1.0 + self.cfg.reach_margin, axis=-1)

    @property
    def _tip_reach(self):
        return bool(self.n_pressure or self.input_history or self.tip_cost)

    def _norm_u(self, inputs_kpa):
        return [np.asarray(self.model.normalize_u(u), dtype=float) for u in inputs_kpa]

    def _ref_states(self, R, r_now, plan=None, past=None, pressure=None):
        """Reference tips (H, n_tip) -> reference states (H, n_x): each with its own past points and, in a
        state with pressures or inputs, those of the plan (the warm start: the previous plan shifted)
        with the applied inputs before it; pressures taken as the setpoint in effect."""
        if self.history == 0:
            Xr = R
        else:
            seq = np.vstack([np.repeat(r_now[None, :], self.history + 1, axis=0), R])   # r_{-D}..r_0, r_1..r_H
            D = self.history
            Xr = np.stack([np.concatenate([seq[D + k - j] for j in range(D + 1)])
                           for k in range(1, self.horizon + 1)])
        if not (self.n_pressure or self.input_history):
            return Xr
        K = max(self.input_history, 1)
        useq = np.asarray(self.model.denormalize_u(np.vstack([past[:K][::-1], plan])), float)   # u_-K..u_-1, plan
        parts = [Xr]
        if self.n_pressure == self.n_u:
            parts.append(useq[K - 1:K - 1 + self.horizon])    # the setpoint in effect
        elif self.n_pressure:                                 # pressures of other channels: as measured
            parts.append(np.repeat(pressure[None, :], self.horizon, axis=0))
        for j in range(1, self.input_history + 1):                         # u_{k-j} of reference step k
            parts.append(useq[K - j:K - j + self.horizon])
        return np.hstack(parts)

    def keep_plan(self, U, u_kpa):
        """What a step keeps of its plan U (H, n_u) normalised: the plan (the next warm start), its first
        input u_kpa as sent (the state buffer) and, as the last input normalised, U[0] itself (u_kpa is
        U[0] in kPa: no normalising back)."""
        self.state.plan = U
        self.buffer.push_input(u_kpa)
        self._last_u = (self.buffer.inputs[-1], U[0].copy())

    def notify_applied(self, u_kpa):
        """Tell the controller what was really sent when it was not the step's output (hold, vent)."""
        self.buffer.push_input(np.asarray(u_kpa, dtype=float))
        self.state.plan = None

    # -- the control step ------------------------------------------------------------------------
    @property
    def needs_pressure(self):
        return self.n_pressure > 0

    def step(self, x_tip, ref_points, ref_now=None, pressure=None, delay=None, fresh=True, since_previous=None):
        """One control step -> (u_kpa (n_u,), StepReport): the estimator (measure, estimate), the
        target calculation (lifted_targets) and the QP (solve), composed (folded: the lean step,
        lean.py, where it serves).

        x_tip: measured tip (n_tip,) m.  ref_points: the references for z_1..z_H, (H, n_tip) m, or one
        point (a set-point).  ref_now: the reference at the measurement's time (for the tracking
        error and the integral); default ref_points[0].  pressure: the measured pressures (kPa) paired
        with the pose, for a model whose state has them (required then).  delay: how many of the
        inputs already sent were sent at or after the measurement (ControlLoop counts them from the
        stamps); default delay_steps.  fresh: False for a pose already planned on (a dropped tracker
        frame): it is not appended to the tip history again.  since_previous: for a fresh pose, the model
        steps (tracker periods) from the previous fresh pose to this one, which the estimator predicts
        over (ControlLoop: alignment.periods_between of their stamps; a pose delivered late after ticks
        without one follows the previous by fewer periods than ticks); default: the ticks since then.
        """
        t0 = time.perf_counter()
        R = self._refs(ref_points, check_finite=False)
        reach = bool(self.reachable(R).all()) if not self._tip_reach else \
            bool(np.count_nonzero((R >= self._reach_lo_h) & (R <= self._reach_hi_h)) == R.size)
        if not reach and not np.isfinite(R).all():        # a NaN is never within the range
            raise ValueError('ref_points contain NaN or inf')
        x = np.asarray(x_tip, dtype=float)
        if x.shape != (self.n_tip,):
            x = x.reshape(-1)
            if x.shape != (self.n_tip,):
                raise ValueError(f'x_tip: expected ({self.n_tip},), got {np.shape(x_tip)}')
        if self.n_pressure:
            pressure = np.asarray(pressure if pressure is not None else np.full(self.n_pressure, np.nan),
                                  dtype=float).reshape(-1)
            if pressure.shape != (self.n_pressure,):
                raise ValueError(f'pressure: expected ({self.n_pressure},) kPa, got {pressure.shape}')
        delay = self.cfg.delay_steps if delay is None else int(delay)
        delay = min(max(delay, 0), len(self.buffer.inputs) - 1)
        # the model steps from the previous fresh pose to this one (estimate, lean.py)
        n_new = max(int(since_previous), 1) if fresh and since_previous is not None else self._stale + 1
        r_now = R[0] if ref_now is None else np.asarray(ref_now, dtype=float).reshape(self.n_tip)
        dx = x - r_now
        e2 = float(dx.dot(dx))              # |x - r_now|^2: finite only if x is (np.linalg.norm's sum)
        finite = math.isfinite(e2) or bool(np.isfinite(x).all())
        err = math.sqrt(e2) if finite else math.nan
        u_prev = self._last_input()
        info = StepReport(SOLVED, tracking_error_m=err, reference_reachable=reach)

        if not finite or (self.n_pressure and not np.isfinite(pressure).all()):
            held = self._held(self._shifted_plan(), 'non-finite tip' if not finite else 'no finite pressure state')
            U, u_kpa, status = held.U, held.u_kpa, held.status
        elif self.lean is not None and self.lean.usable(self, n_new, delay):
            U, u_kpa, status = self.lean.step(self, x, R, r_now, delay, fresh, n_new, pressure, reach, u_prev, info,
                                              t0)
        else:
            plan = self._general_step(x, R, r_now, pressure, delay, fresh, n_new, reach, u_prev, info, t0)
            U, u_kpa, status = plan.U, plan.u_kpa, plan.status
        if status.word == 'fallback':
            info.fallback = True
            self.state.fallbacks += 1
        if info.target_reachable is False:
            status = status.with_note('target unreachable: its steady-state inputs are clipped to the bounds')
        self.keep_plan(U, u_kpa)
        self.state.steps += 1
        info.status = status
        info.step_time_s = time.perf_counter() - t0
        return u_kpa, info

    def _general_step(self, x, R, r_now, pressure, delay, fresh, n_new, reach, u_prev, info, t0):
        """The step's parts called one by one (measure, estimate, lifted_targets, solve) -> the Plan: what
        the lean step (lean.py) does not serve, and the reference it is tested against."""
        warm = self._shifted_plan()
        z_m, y_m = self.measure(x, pressure, delay, fresh)
        t1 = time.perf_counter()
        est = self.estimate(z_m, y_m, delay, fresh, reach, r_now - x, n_new)
        t2 = time.perf_counter()
        targets = self.lifted_targets(R, r_now, est, warm, delay, pressure, u_prev)
        info.target_reachable = targets.reachable
        t3 = time.perf_counter()
        plan = self.solve(est.z0, targets, est.d_latent, u_prev, warm)
        info.iterations, info.solve_time_s, info.cost = plan.iterations, plan.solve_time_s, plan.cost
        info.encode_time_s, info.estimate_time_s, info.target_time_s = t1 - t0, t2 - t1, t3 - t2
        info.qp_time_s = time.perf_counter() - t3
        return plan

    # -- the estimator: the state buffer, encode, the disturbance observer and the latency roll-out ---
    def measure(self, x, pressure, delay, fresh):
        """The tip into the state buffer and the model state encoded: (z_m (n_z,) in the QP's
        coordinates, y_m (n_tip,) the tip in the cost's units, or None for cost latent)."""
        self.buffer.push_tip(x, fresh)
        z_m = np.asarray(self._encode(self.buffer.state(delay, pressure)), dtype=float)
        if self.T is not None:
            z_m = self.T @ z_m
        y_m = (x - self.tip_mid) / self.tip_scale - self.cy if self.tip_cost else None
        return z_m, y_m

    def estimate(self, z_m, y_m, delay, fresh, reach, tip_err_m, n_new=1):
        """The measurement through the estimator (offset_free): an Estimate with the lifted state the
        plan starts from (predicted over the inputs sent after the measurement) and the disturbance.
        n_new: the model steps since the previous fresh pose (dropped frames, late poses; step)."""
        self._stale = 0 if fresh else self._stale + 1
        before = self._norm_u(self.buffer.inputs_before(delay, n_new)[::-1])
        after = self._norm_u(self.buffer.inputs_after(delay))
        return self.estimator.update(z_m, y_m, before, after, fresh, reach, tip_err_m)

    # -- the target calculation -------------------------------------------------------------------
    def lifted_targets(self, R, r_now, est, warm, delay, pressure, u_prev):
        """The reference tips R (H, n_tip) m -> LiftedTargets: the lifted references of the horizon in
        the QP's coordinates and, with a target calculator (kalman), the steady-state inputs."""
        if est.ref_shift_m is not None:
            R = R + est.ref_shift_m
        if not self.tip_cost:
            past = self._norm_u(self.buffer.inputs_before(delay, self.input_history + 1))
            Xr = self._ref_states(R, r_now + (est.ref_shift_m if est.ref_shift_m is not None else 0.0),
                                  warm, past, pressure)
            return LiftedTargets(np.asarray(self.model.encode(Xr), dtype=float))
        Zr = np.zeros((self.horizon, self.n_z))
        Zr[:, :self.n_tip] = (R - self.tip_mid) / self.tip_scale - self.cy
        if self.targets is None:
            return LiftedTargets(Zr)
        u_ref, target_ok = self.targets.inputs(Zr[:, :self.n_tip], est.d, est.z, u_prev)
        if self.problem.tail_steps:     # the tail ends at the whole steady-state latent, not its tip alone
            Zr[-1] = self.targets.latent(u_ref[-1], Zr[-1, :self.n_tip], est.d, est.z)
            Zr[:-1, :self.n_tip] -= est.tip_offset      # (the target's latent has the offset removed)
        else:
            Zr[:, :self.n_tip] -= est.tip_offset
        return LiftedTargets(Zr, u_ref, target_ok)

    # -- the QP -------------------------------------------------------------------------------------
    def solve(self, z0, targets, d_latent, u_prev, warm):
        """One solve of the condensed QP built at start (only its vectors change: z0, the targets,
        u_prev, d), warm-started with the shifted previous plan -> Plan.  A failed or late solve
        gives the shifted previous plan, clipped, with a 'fallback' status."""
        Zr, u_ref = targets.Zr, targets.u_ref
        res = self.solver.solve(z0, Zr, u_prev, d_latent, warm if self.cfg.warm_start else None, u_ref)
        cost = float('nan')
        if res.ok:
            plan, status = clip(res.U, self.lo, self.hi), Status('solved')
            cost = self.condensed.cost(plan, z0, Zr, u_prev, d_latent, u_ref)
        else:
            plan, status = clip(warm, self.lo, self.hi), Status('fallback', res.status)
        return Plan(plan, self._to_kpa(plan[0]), status, res.iterations, res.solve_time_s, cost)

    def _held(self, warm, why):
        """The plan without a solve (no usable measurement): the shifted previous plan, a fallback."""
        return Plan(warm, self._to_kpa(warm[0]), Status('fallback', why))

    def initial_command_kpa(self):
        """The input assumed applied before the first step, kPa, within the bounds."""
        return self._to_kpa(self.u_init_n)

    @property
    def last_input_n(self):
        """The input applied last, normalised (clipped to the bounds)."""
        return self._last_input().copy()

    def _last_input(self):
        u = self.buffer.inputs[-1]
        if u is not self._last_u[0]:      # each push is a new array: normalise it once, not per use
            self._last_u = (u, clip(np.asarray(self.model.normalize_u(u), float), self.lo, self.hi))
        return self._last_u[1]

    def plan_kpa(self):
        """The last plan (H, n_u) in kPa, or None before the first step."""
        return None if self.state.plan is None else self._to_kpa(self.state.plan)
