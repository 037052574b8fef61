"""The lean control step: what KoopmanMPC.step computes, on matrices folded once and buffers made once.
No ROS imports.

With ``cost: tip`` everything a step computes after the encoder is affine in one stacked vector

    s = [the estimator's state | the tip | 1 | z_m | the inputs sent (kPa, oldest first) | the
         estimator's new state | u_prev | the references (m, rows [R_k, 1]) | the integral's shift | 1]

but for the clips (of the steady-state targets and of the plan) and the QP itself: the observer's
prediction and correction, the latency roll-out, the targets before their clip, the QP's linear term
(the terminal tail's included) and the cost's constant part.  So two products give them all: the
estimator's new state e_new = G1 s[:k1], written into s, then G2 s[k2:] (``_Shape``).  The matrices
are the arithmetic of the general path (the estimator's update, the target calculation, the condensed
linear term) written for a block of column vectors and applied to the identity (``LeanStep._update``,
``LeanStep._plan_terms``).  They depend on the step's shape (the delay, the samples since the previous
fresh pose, whether the observer has started): the usual shapes are made with the LeanStep, any other
when first met (1-3 ms, once), and kept.

The encoder of a deep model is one chain of contiguous arrays: the state's scaling folded into the
first layer, the MPC's coordinates (T) into the last, each bias an extra row of its layer (h = [x, 1]
@ [[W'], [b']]), every product written into a buffer made once (``DeepChain``).  Another model
encodes with its own ``state_encoder`` / ``encode``, then T.

What the lean step does not serve goes through KoopmanMPC's general path (its estimator's update,
the target calculation and the condensed linear term, one call each): ``cost: latent``, the sparse
OSQP backend, a tick whose state reaches past the inputs kept, and any part (solver, estimator) a test
replaced.  The general path is the reference the lean step is tested against: test_ctrl_lean.py
replays recorded closed loops through both and asserts the same commands, plans and costs to 1e-9.
"""
import math
import time

import numpy as np

from dkmpc_model.models.state import StateBuffer

from .estimator import IntegralEstimator, KalmanEstimator, LatentFilterEstimator, PlainEstimator
from .status import Status

SOLVED = Status('solved')
MAX_SHAPES = 64          # folded matrices kept (a shape is a delay and a count of samples; few occur)


class StepBuffer(StateBuffer):
    """The StateBuffer (its rules: dkmpc_model.models.state), mirrored in two arrays the lean step reads
    without building lists: ``tip_rows`` (history + 1, n_tip), newest first (padded as state() pads:
    with the oldest), and ``input_rows`` (maxlen, n_u), the inputs kPa oldest first, the newest last,
    the deque's entries right-aligned.  With L = maxlen and d = delay: inputs_before(d, n) is
    input_rows[L-d-n:L-d] reversed, inputs_after(d) is input_rows[L-d:], while d + n <= len(inputs)
    (the lean step asks for no more)."""

    def __init__(self, spec, u_init_kpa, keep_inputs=0):
        super().__init__(spec, u_init_kpa, keep_inputs)
        self.maxlen = self.inputs.maxlen
        # two of each, swapped on a push (the shift needs no temporary)
        self.tip_rows, self._tips2 = np.zeros((2, spec.history + 1, spec.n_tip))
        self.input_rows, self._inputs2 = np.empty((2, self.maxlen, len(self.inputs[0])))
        self.input_rows[:] = self.inputs[0]

    def push_tip(self, tip, fresh=True):
        if fresh or not self.tips:
            first = not self.tips
            super().push_tip(tip, fresh)
            if first:                        # it stands in for the earlier ones too
                self.tip_rows[:] = self.tips[0]
            else:
                new = self._tips2
                new[1:] = self.tip_rows[:-1]
                new[0] = self.tips[0]
                self._tips2, self.tip_rows = self.tip_rows, new

    def push_input(self, u_kpa):
        super().push_input(u_kpa)
        new = self._inputs2
        new[:-1] = self.input_rows[1:]
        new[-1] = self.inputs[-1]
        self._inputs2, self.input_rows = self.input_rows, new


def affine_of(f, n):
    """(a, s) with f(v) = a + s * v elementwise for v (n,), or None where f is not (a min-max scaler is)."""
    a = np.asarray(f(np.zeros(n)), dtype=float)
    s = np.asarray(f(np.ones(n)), dtype=float) - a
    v = np.random.default_rng(0).uniform(-3.0, 3.0, n)
    if a.shape != (n,) or not np.allclose(f(v), a + s * v, rtol=1e-12, atol=1e-12):
        return None
    return a, s


class DeepChain:
    """A deep model's encoder for one state, in the MPC's coordinates: T phi(x) into a given buffer.

    Fill ``x`` (n_x,) (a view of the input buffer, whose last entry is a constant 1), call
    ``encode(out)``.  The scaler x_n = a + s x is folded into the first layer, T into the last, the
    biases into an extra row of each layer; ReLU in place leaves each buffer's trailing 1 as it is."""

    def __init__(self, layers, scaler, T):
        a, s = scaler
        Ws = [np.asarray(W, float) for W, _ in layers]
        bs = [np.asarray(b, float) for _, b in layers]
        bs[0] = bs[0] + Ws[0] @ a
        Ws[0] = Ws[0] * s
        Ws[-1], bs[-1] = T @ Ws[-1], T @ bs[-1]
        self.layers = [np.ascontiguousarray(np.vstack([W.T, b])) for W, b in zip(Ws, bs)]   # (in + 1, out)
        self.bufs = [np.ones(W.shape[0]) for W in self.layers]        # each layer's input, 1 last
        self.x = self.bufs[0][:-1]
        self.n_z = self.layers[-1].shape[1]
        # (input, weights, output without its 1, output) of each hidden layer
        self._hidden = [(self.bufs[i], self.layers[i], self.bufs[i + 1][:-1], self.bufs[i + 1])
                        for i in range(len(self.layers) - 1)]
        self._last = (self.bufs[-1], self.layers[-1])

    @classmethod
    def of(cls, model, T):
        """The chain of a deep model (ReLU MLP, min-max scaler), or None for any other model."""
        if getattr(model, 'kind', None) != 'deep' or not hasattr(model, 'arrays'):
            return None
        if (getattr(model, 'metadata', None) or {}).get('activation', 'relu') != 'relu':
            return None
        arrays = model.arrays()
        layers, i = [], 0
        while f'enc_W{i}' in arrays:
            layers.append((arrays[f'enc_W{i}'], arrays[f'enc_b{i}']))
            i += 1
        scaler = affine_of(model.normalize_x, int(model.n_x))
        if not layers or scaler is None:
            return None
        chain = cls(layers, scaler, T)
        # the fold checked once against the model's own encoder (a format it does not know: not used)
        x = np.asarray(model.denormalize_x(np.random.default_rng(1).uniform(-1, 1, int(model.n_x))), float)
        chain.x[:] = x
        z = np.empty(chain.n_z)
        chain.encode(z)
        ref = T @ np.asarray(model.encode(x), float)
        return chain if np.allclose(z, ref, rtol=1e-9, atol=1e-9 * max(1.0, float(np.max(np.abs(ref))))) else None

    def encode(self, out):
        for h, W, o, o1 in self._hidden:
            np.dot(h, W, out=o)
            np.maximum(o1, 0.0, out=o1)
        h, W = self._last
        np.dot(h, W, out=out)


class _Layout:
    """Named slices of a stacked vector."""

    def __init__(self, parts):
        self.sl, o = {}, 0
        for name, n in parts:
            self.sl[name] = slice(o, o + n)
            o += n
        self.n = o


class _Shape:
    """One step shape's folded matrices and their buffer.

    One vector s = [e | x | 1 | z_m | inputs before | inputs after | e_new | u_prev | R | shift | 1]
    (the inputs oldest first, as StepBuffer.input_rows holds them: one copy; R as rows [R_k, 1])
    holds both products' inputs: the estimator's update e_new = G1 s[:before's end] (written into s),
    then out = G2 s[k:] (k: z_m, or the inputs after for the observer, whose plan starts from e_new) =
    [the QP's linear term before the targets' terms | My / ts and the targets' common part c (M: the
    targets are [R_k, 1] M) | P rhs (the clipped target's residual) | the cost's tip errors and its
    tail's C [e_H; -u_s] (less C Lu u_s) for a zero plan]."""

    def __init__(self, lay, G1, G2, out, n1, k2):
        self.lay = lay
        sl = lay.sl
        self.s = np.zeros(lay.n)
        self.s[sl['one1']] = 1.0
        self.s[sl['one2']] = 1.0
        self.G1 = np.ascontiguousarray(G1) if G1.shape[0] else None
        self.G2 = np.ascontiguousarray(G2)
        self.s1, self.s2 = self.s[:n1], self.s[k2:]
        self.e, self.x, self.zm, self.e_new, self.up, self.shift = (
            self.s[sl[k]] for k in ('e', 'x', 'zm', 'e_new', 'up', 'shift'))
        nt = len(self.x)
        self.R1 = self.s[sl['R']].reshape(-1, nt + 1)        # rows [R_k, 1]
        self.R1[:, nt] = 1.0
        self.R = self.R1[:, :nt]
        self.inp = self.s[sl['before'].start:sl['after'].stop]
        self.n_rows = (sl['after'].stop - sl['before'].start) // len(self.up)   # input rows, oldest first
        self.out = np.empty(out.n)
        self.f_lin, self.prhs = self.out[out.sl['f']], self.out[out.sl['prhs']]
        self.e0t = self.out[out.sl['e0'].start:out.sl['tail'].stop]      # the cost's [tip errors | tail] at U = 0
        self.M = self.out[out.sl['My'].start:out.sl['c'].stop].reshape(nt + 1, -1)


class LeanStep:
    """The lean step for one tuning (built with it, KoopmanMPC._build; swapped in with it)."""

    def __init__(self, mpc, cfg, problem, condensed, estimator, targets):
        self.p, self.c = problem, condensed      # no reference to the mpc: it holds this, not the other way
        self.est, self.targets = estimator, targets
        H, nz, nu, nt = problem.horizon, problem.n_z, problem.n_u, mpc.n_tip
        self.H, self.nz, self.nu, self.nt = H, nz, nu, nt
        if isinstance(estimator, KalmanEstimator):
            self.mode, self.n_e = 'kalman', estimator.Aa.shape[0]
        elif isinstance(estimator, LatentFilterEstimator):
            self.mode, self.n_e = 'latent', 2 * nz
        elif isinstance(estimator, IntegralEstimator):
            self.mode, self.n_e = 'integral', 0
        elif isinstance(estimator, PlainEstimator):
            self.mode, self.n_e = 'none', 0
        else:
            raise TypeError(f'no lean step for the estimator {type(estimator).__name__}')
        model = mpc.model
        self.u_aff = affine_of(model.normalize_u, nu)
        self.u_inv = mpc._u_inv
        if self.u_aff is None or self.u_inv is None:
            raise TypeError('no lean step: the input scaling is not elementwise affine')
        # the encoder's input: the state (n_x,) then a constant 1
        self.chain = mpc._chain
        self.x_in = self.chain.x if self.chain is not None else np.empty(mpc.n_x)
        spec = mpc.spec
        self.n_tips = spec.tip_width
        self.p_slot = slice(self.n_tips, self.n_tips + spec.n_pressure)
        self.i_slot = slice(self.n_tips + spec.n_pressure, mpc.n_x)
        self.K = spec.input_history
        self.ts, self.y_off = mpc.tip_scale, mpc.tip_mid / mpc.tip_scale + mpc.cy     # y = tip / ts - y_off
        # the terminal tail (condense.py; kalman): the last reference is the target's whole latent z_s,
        # whose part Lu u_s,H-1 from the clipped target is added per step (in f: Kt u_s,H-1)
        self.tail = condensed.P is not None
        n_tail = nz + nu if self.tail else 0
        if self.tail:
            if targets is None:
                raise TypeError('no lean step: a terminal tail without a target calculation')
            lam, V = np.linalg.eigh(condensed.P)
            self.C = np.sqrt(np.maximum(lam, 0.0))[:, None] * V.T            # P = C' C
            GL = condensed.Gamma[-nz:]
            Ct = self.C[:, :nz] @ GL
            Ct[:, -nu:] += self.C[:, nz:]
            # C [e_H; u_H-1 - u_s] = Ct U + (from G2) - Kc u_s,H-1; f's part Kt u_s,H-1; one product: K
            Kc = self.C[:, :nz] @ targets.Lu + self.C[:, nz:]
            Kt = condensed.F_zr[:, -nz:] @ targets.Lu - condensed.F_us
            self.K_last = np.ascontiguousarray(np.vstack([Kt, Kc]))
            self.k_last = np.empty(H * nu + n_tail)
            self.ft, self.tt = self.k_last[:H * nu], self.k_last[H * nu:]
        # the cost on the plan: r = [tip errors | u - u_ref | u_k - u_(k-1) | C (tail)], J = r' (w * r)
        # (condense.cost; with a tail the last tip errors weigh 0 and the tail weighs the last latent)
        tip_rows = (np.arange(H)[:, None] * nz + np.arange(nt)[None, :]).reshape(-1)
        self.Gt = np.ascontiguousarray(np.vstack([condensed.Gamma[tip_rows]] + ([Ct] if self.tail else [])))
        # the condensed maps on the references' nonzero entries (the tips; with a tail the last latent),
        # for _plan_terms: products over H n_z rows of mostly zeros made the shapes slow to build
        c = condensed
        self.F_tip, self.F_last, self.F_psi = c.F_zr[:, tip_rows], c.F_zr[:, -nz:], c.F_zr @ c.Psi
        self.Phi_tip, self.Psi_tip, self.Phi_last, self.Psi_last = c.Phi[tip_rows], c.Psi[tip_rows], c.Phi[-nz:], c.Psi[-nz:]
        n_e = H * nt + n_tail                  # r = [tip errors | tail | u - u_ref | u_k - u_(k-1)]
        self.r = np.empty(n_e + 2 * H * nu)
        self.w = np.concatenate([condensed.Qb[tip_rows], np.ones(n_tail), condensed.Rb, condensed.Sb])
        self.wr = np.empty_like(self.r)
        self.r_e, self.r_t = self.r[:n_e], self.r[H * nt:n_e]
        self.r_u, self.r_d = self.r[n_e:n_e + H * nu], self.r[n_e + H * nu:]
        self.r_d0, self.r_d1 = self.r_d[:nu], self.r_d[nu:]
        self.m2Rb = -2.0 * condensed.Rb
        self.f = np.empty(H * nu)
        self.lb, self.ub = condensed.lb, condensed.ub
        self.warm_start = bool(cfg.warm_start)
        self.u_lo_kpa, self.u_hi_kpa = np.full(nu, float(cfg.u_min_kpa)), np.full(nu, float(cfg.u_max_kpa))
        if targets is not None:
            # u_s,k = c + R_k (My / ts): the targets' reference part, per step of the horizon
            self.t_lo, self.t_hi = targets._lo_ok, targets._hi_ok
            self.MyTs = np.ascontiguousarray(targets.MyT / self.ts)
            self.Us = np.empty((H, nu))
            self.PKu = np.ascontiguousarray(targets.P @ targets.Ku)
            self.pr = np.empty(targets.P.shape[0])
        # the usual shapes made now: at the usual delay d (1 from stamps: the tracker's latency; fixed:
        # delay_steps) a fresh pose one sample after the last, a dropped frame (its pose again at d + 1),
        # the fresh pose after it (two samples); any other when first met (1-3 ms, once)
        self.shapes = {}
        d = int(cfg.delay_steps) if cfg.delay_source == 'fixed' else 1
        for delay, n_before, fresh in ((d, 1, True), (d + 1, 1, False), (d, 2, True)):
            self.shape(delay, n_before, fresh=fresh, first=False)

    # -- the shapes ------------------------------------------------------------------------------
    def key(self, delay, n_before, fresh, first):
        """What the folded matrices depend on, per estimator: (delay, input rows before, fresh, first)."""
        if self.mode == 'kalman':
            if first:
                return (delay, 0, False, True)
            return (delay, n_before, True, False) if fresh else (delay, 0, False, False)
        if self.mode == 'latent':
            return (delay, 1, not first, False)
        return (delay, 0, False, False)

    def shape(self, delay, n_before, fresh, first):
        k = self.key(delay, n_before, fresh, first)
        sh = self.shapes.get(k)
        if sh is None:
            if len(self.shapes) >= MAX_SHAPES:
                self.shapes.clear()
            sh = self.shapes[k] = self._make(*k)
        return sh

    def _make(self, delay, n_before, fresh, first):
        H, nz, nu, nt, ne = self.H, self.nz, self.nu, self.nt, self.n_e
        n_p = self.targets.P.shape[0] if self.targets is not None else 0
        lay = _Layout([('e', ne), ('x', nt), ('one1', 1), ('zm', nz), ('before', n_before * nu),
                       ('after', delay * nu), ('e_new', ne), ('up', nu), ('R', H * (nt + 1)),
                       ('shift', nt if self.mode == 'integral' else 0), ('one2', 1)])
        n_t = nu if self.targets is not None else 0
        out = _Layout([('f', H * nu), ('My', nt * n_t), ('c', n_t), ('prhs', n_p), ('e0', H * nt),
                       ('tail', nz + nu if self.tail else 0)])
        eye = np.eye(lay.n)           # the folds applied to every unit vector: the matrices' columns
        g = {name: eye[sl] for name, sl in lay.sl.items()}
        n1 = lay.sl['before'].stop
        k2 = lay.sl['after' if self.mode == 'kalman' else 'zm'].start     # the observer's plan starts at e_new
        G1 = self._update(g, delay, n_before, fresh, first)[:, :n1]
        G2 = self._plan_terms(g, delay)
        assert not np.any(G2[:, :k2]), 'the second product reads nothing before its slice'
        return _Shape(lay, G1, G2[:, k2:], out, n1, k2)

    def _inputs(self, g, name, one):
        """The inputs 'before' or 'after' of the stacked vectors, normalised (one: the product's
        constant row), oldest first."""
        (a_u, s_u), nu, v = self.u_aff, self.nu, g[name]
        return [a_u[:, None] * one + s_u[:, None] * v[i * nu:(i + 1) * nu] for i in range(len(v) // nu)]

    def _update(self, g, delay, n_before, fresh, first):
        """The estimator's new state on the stacked vectors g (columns): its update() for a block."""
        est, nz = self.est, self.nz
        before = self._inputs(g, 'before', g['one1'])
        zm = g['zm']
        if self.mode == 'kalman':
            if first:
                return np.vstack([zm, np.zeros((est.n_d, zm.shape[1]))])
            if not fresh:
                return g['e']
            ym = g['x'] / self.ts - self.y_off[:, None] * g['one1']
            xa = g['e']
            for u in before:
                xa = est.Aa @ xa + est.Ba @ u
            return xa + est.gain(len(before)) @ (np.vstack([zm, ym]) - est.Ca @ xa)
        if self.mode == 'latent':
            d, z_prev = g['e'][:nz], g['e'][nz:]
            if fresh:                                   # here: the filter has a previous latent
                d = (1 - est.gain) * d + est.gain * (zm - (self.p.A @ z_prev + self.p.B @ before[-1]))
            return np.vstack([d, zm])
        return g['e']

    def _plan_terms(self, g, delay):
        """From the estimator's new state, the references and the inputs (columns g): the rows of out, in
        _make's order (f, My, c, prhs, e0, tail).
        The arithmetic of the general path's estimate (the roll-out), lifted_targets and the condensed
        linear term, for a block."""
        est, c, tg = self.est, self.c, self.targets
        H, nz, nt = self.H, self.nz, self.nt
        A, B = self.p.A, self.p.B
        after = self._inputs(g, 'after', g['one2'])
        one, zm, up, e_new = g['one2'], g['zm'], g['up'], g['e_new']
        d = d_lat = tip_offset = None
        if self.mode == 'kalman':
            z, d = e_new[:nz], e_new[nz:]
            d_lat, tip_offset = est.Bd @ d, est.Cd @ d
        elif self.mode == 'latent':
            z, d_lat = zm, e_new[:nz]
        else:
            z = zm
        z0 = z
        for u in after:                                 # the latency roll-out
            z0 = A @ z0 + B @ u
            if d_lat is not None:
                z0 = z0 + d_lat
        R = g['R'].reshape(H, nt + 1, -1)[:, :nt]
        if self.mode == 'integral':
            R = R + g['shift'][None]
        Y = R / self.ts - self.y_off[None, :, None] * one[None]
        # the references Zr (H, n_z): the tips (less the tip offset) and zeros, the last with a tail the
        # target's latent z_L (targets.latent, but for its part from the clipped target, Lu u_s,H-1);
        # zr = Zr - Psi d_lat, and the linear term F_zr zr on Zr's nonzero entries alone
        Yt = Y if tip_offset is None else Y - tip_offset[None]
        head = H - 1 if self.tail else H              # the rows of Zr that are tips
        k = one.shape[1]
        if self.tail:
            zL = tg.Lz @ z + tg.Ly @ Y[-1]
            if tg.n_d:
                zL = zL + tg.Ld @ d
            tips = np.vstack([Yt[:head].reshape(head * nt, k), zL[:nt]])
        else:
            tips = Yt.reshape(H * nt, k)
        f = c.F_z0 @ z0 + self.F_tip[:, :head * nt] @ tips[:head * nt] + c.F_up @ up
        e_tip = self.Phi_tip @ z0 - tips             # (Phi z0 - zr) on the tip rows
        if self.tail:
            f = f + self.F_last @ zL
            e_last = self.Phi_last @ z0 - zL
        if d_lat is not None:
            f = f - self.F_psi @ d_lat
            e_tip = e_tip + self.Psi_tip @ d_lat
            if self.tail:
                e_last = e_last + self.Psi_last @ d_lat
        rows = [f]
        if tg is not None:
            rows.append(self.MyTs.reshape(-1, 1) * one)
            cu = tg.Nz @ z + tg.Nuu @ up - (self.y_off @ tg.MyT)[:, None] * one
            if tg.n_d:
                cu = cu + tg.Md @ d
            rows.append(cu)
            rhs = np.vstack([np.zeros((nz, one.shape[1])), Y[-1]])
            if tg.n_d:
                rhs[:nz] += tg.Bd @ d
                rhs[nz:] -= tg.Cd @ d
            rows.append(tg.P @ rhs)
        rows.append(e_tip)
        if self.tail:
            rows.append(self.C[:, :nz] @ e_last)
        return np.vstack(rows)

    # -- the step --------------------------------------------------------------------------------
    def usable(self, mpc, n_before, delay):
        """Whether this tick fits: the parts it was built from still in use, its inputs in the buffer."""
        return (mpc.estimator is self.est and mpc.condensed is self.c and mpc.targets is self.targets
                and getattr(mpc.solver, 'solve_f', None) is not None
                and delay + max(n_before, self.K) <= len(mpc.buffer.inputs))

    def step(self, mpc, x, R, r_now, delay, fresh, n_new, pressure, reach, u_prev, info, t0):
        """One planning step (a finite tip, the inputs checked by KoopmanMPC.step) -> (U, u_kpa, status).
        n_new: the model steps since the previous fresh pose, as KoopmanMPC.estimate takes it."""
        est, buf = self.est, mpc.buffer
        mpc._stale = 0 if fresh else mpc._stale + 1
        mode = self.mode
        if mode == 'kalman':
            first = est.x is None
        elif mode == 'latent':
            first = est.z_prev is None
        else:
            first = False
        sh = self.shape(delay, n_new, fresh, first)
        # the state and the encoder (encode)
        buf.push_tip(x, fresh)
        xin = self.x_in
        xin[:self.n_tips] = buf.tip_rows.reshape(-1)
        if pressure is not None:
            xin[self.p_slot] = pressure
        if self.K:
            L = buf.maxlen - delay                     # inputs_before(delay, K): newest first
            xin[self.i_slot] = buf.input_rows[L - self.K:L][::-1].reshape(-1)
        if self.chain is not None:
            self.chain.encode(sh.zm)
        else:
            np.dot(mpc.T, np.asarray(mpc._encode(xin.copy()), dtype=float), out=sh.zm)
        t1 = time.perf_counter()
        # the estimator, the latency roll-out, the targets and the QP's vectors: two products (estimate)
        if sh.n_rows:
            sh.inp[:] = buf.input_rows[buf.maxlen - sh.n_rows:].reshape(-1)
        if sh.G1 is not None:
            if mode == 'kalman':
                if not first:
                    sh.e[:] = est.x
                sh.x[:] = x
            elif not first:
                sh.e[:self.nz] = est.d
                sh.e[self.nz:] = est.z_prev
            np.dot(sh.G1, sh.s1, out=sh.e_new)
            if mode == 'kalman':
                est.x = sh.e_new.copy()
            else:
                est.d, est.z_prev = sh.e_new[:self.nz].copy(), sh.e_new[self.nz:].copy()
        elif mode == 'integral':
            est.integrate(r_now - x, reach)
            sh.shift[:] = est.integral
        sh.up[:] = u_prev
        sh.R[:] = R
        np.dot(sh.G2, sh.s2, out=sh.out)
        t2 = time.perf_counter()
        # the targets: clipped, checked, their term in the linear term (target)
        f = self.f
        if self.targets is not None:
            Us = np.dot(sh.R1, sh.M, out=self.Us)
            last = Us[-1]
            inside = np.count_nonzero((last >= self.t_lo) & (last <= self.t_hi)) == self.nu
            Us = Us.reshape(-1)
            np.maximum(Us, self.lb, out=Us)
            np.minimum(Us, self.ub, out=Us)
            np.multiply(Us, self.m2Rb, out=f)
            f += sh.f_lin
            if self.tail:
                np.dot(self.K_last, last, out=self.k_last)
                f += self.ft
            tg = self.targets
            if inside or not tg.exact:
                info.target_reachable = tg.exact
            else:               # targets.residual, from the folded P rhs
                pr = np.dot(self.PKu, last, out=self.pr)
                np.subtract(sh.prhs, pr, out=pr)
                info.target_reachable = math.sqrt(pr.dot(pr)) <= tg.tolerance
        else:
            Us = None
            f[:] = sh.f_lin
        t3 = time.perf_counter()
        # the QP (qp)
        warm = mpc._shifted_plan()
        res = mpc.solver.solve_f(f, warm if self.warm_start else None)
        if res.ok:
            u = np.maximum(res.U.reshape(-1), self.lb)
            np.minimum(u, self.ub, out=u)
            U, status = u.reshape(self.H, self.nu), SOLVED
            cost = self._cost(u, sh, Us, u_prev)
        else:
            U, status, cost = np.minimum(np.maximum(warm, mpc.lo), mpc.hi), Status('fallback', res.status), math.nan
        a, s = self.u_inv
        u_kpa = np.multiply(U[0], s)
        u_kpa += a
        np.maximum(u_kpa, self.u_lo_kpa, out=u_kpa)
        np.minimum(u_kpa, self.u_hi_kpa, out=u_kpa)
        info.iterations, info.solve_time_s, info.cost = res.iterations, res.solve_time_s, cost
        info.encode_time_s, info.estimate_time_s, info.target_time_s = t1 - t0, t2 - t1, t3 - t2
        info.qp_time_s = time.perf_counter() - t3
        return U, u_kpa, status

    def _cost(self, U, sh, Us, u_prev):
        """condense.cost of the plan U (flat): the tip errors (the cost's only state terms with cost tip),
        the inputs against their targets, the input rates and the tail, weighed."""
        nu = self.nu
        np.dot(self.Gt, U, out=self.r_e)
        self.r_e += sh.e0t
        if self.tail:
            self.r_t -= self.tt                  # Kc u_s,H-1, made with f's part (step)
        if Us is None:
            self.r_u[:] = U
        else:
            np.subtract(U, Us, out=self.r_u)
        np.subtract(U[nu:], U[:-nu], out=self.r_d1)
        np.subtract(U[:nu], u_prev, out=self.r_d0)
        np.multiply(self.r, self.w, out=self.wr)
        return float(np.dot(self.wr, self.r))
