"""Open-loop prediction error of a model on recorded trajectories (numpy only).

For every start k of every segment with k + N samples after it, the model is rolled forward in
the lifted space from the *true* state x_k with the recorded commands u_k..u_{k+N-1}
(KoopmanModel.rollout) and its predictions x_hat_{k+1..k+N} are compared with the recorded tip.
All figures use the same starts, so `samples` is the number of (start, N-step window) pairs.

- ``one_step_rmse_mm``: sqrt(mean |x_hat_{k+1} - x_{k+1}|^2), Euclidean tip error, mm;
- ``n_step_rmse_mm`` / ``n_step_mean_mm``: RMSE / mean of |x_hat_{k+N} - x_{k+N}|, mm;
- ``rmse_by_step_mm``: the RMSE at each horizon j = 1..N;
- ``persistence_*``: the same for the trivial predictor x_hat_{k+j} = x_k.
For a model with history, past inputs or pressures, loaded segments ([tip, pressures]) are
stacked first (history.stack_state) and the errors are those of the current tip, the first n_tip values.
"""
from __future__ import annotations

from collections.abc import Iterable
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

if TYPE_CHECKING:
    from dkmpc_model.data.dataset import Segment, Trajectories


class ScoringError(ValueError):
    pass


class Predictor(Protocol):
    """What score() uses of a model (KoopmanModel, or a stand-in in the tests)."""

    @property
    def model_id(self) -> str: ...
    @property
    def kind(self) -> str: ...
    @property
    def n_x(self) -> int: ...
    @property
    def n_u(self) -> int: ...

    def rollout(self, x0: np.ndarray, U_kpa: np.ndarray) -> np.ndarray:
        """States (M, N, n_x) from x0 (M, n_x) under the inputs U_kpa (M, N, n_u)."""
        ...


def windows(segments: Iterable[Segment], steps: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Stack every N-step window: X0 (M, n_x), U (M, N, n_u), X_true (M, N, n_x)."""
    X0, U, Xt = [], [], []
    for seg in segments:
        x, u = np.asarray(seg.x, dtype=np.float64), np.asarray(seg.u, dtype=np.float64)
        T = len(u)
        n = T - steps + 1
        if n <= 0:
            continue
        idx = np.arange(n)[:, None] + np.arange(steps)[None, :]     # (n, N)
        X0.append(x[:n])
        U.append(u[idx])
        Xt.append(x[idx + 1])
    if not X0:
        raise ScoringError(f'no segment is longer than {steps} steps: nothing to score')
    return np.concatenate(X0), np.concatenate(U), np.concatenate(Xt)


def _rmse_mm(err: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.sum(err ** 2, axis=-1))) * 1e3)


def score(model: Predictor, segments: Trajectories | Iterable[Segment], steps: int = 10,
          chunk: int = 4096) -> dict[str, Any]:
    """The prediction-error figures (dict, JSON-ready) of `model` on `segments`."""
    if steps < 1:
        raise ScoringError(f'steps must be >= 1, got {steps}')
    segs: list[Segment] = list(segments.segments if hasattr(segments, 'segments') else segments)
    from dkmpc_model.models.state import StateSpec, stack_state
    spec = StateSpec.of(model)
    n_tip = spec.n_tip
    if not spec.plain and segs and np.shape(segs[0].x)[1] == spec.raw_width:
        segs = [s for s in (stack_state(seg, spec) for seg in segs) if s is not None]
    X0, U, Xt = windows(segs, steps)
    if X0.shape[1] != model.n_x or U.shape[2] != model.n_u:
        raise ScoringError(f'the data has n_x = {X0.shape[1]}, n_u = {U.shape[2]}; the model '
                           f'{model.model_id} has n_x = {model.n_x}, n_u = {model.n_u}')
    pred = np.empty_like(Xt)
    for s in range(0, len(X0), chunk):
        pred[s:s + chunk] = model.rollout(X0[s:s + chunk], U[s:s + chunk])
    err = pred[..., :n_tip] - Xt[..., :n_tip]
    pers = X0[:, None, :n_tip] - Xt[..., :n_tip]
    norm_n = np.linalg.norm(err[:, -1], axis=-1)
    return {
        'model_id': model.model_id,
        'kind': model.kind,
        'samples': int(len(X0)),
        'steps': int(steps),
        'one_step_rmse_mm': _rmse_mm(err[:, 0]),
        'n_step_rmse_mm': _rmse_mm(err[:, -1]),
        'n_step_mean_mm': float(np.mean(norm_n) * 1e3),
        'n_step_max_mm': float(np.max(norm_n) * 1e3),
        'rmse_by_step_mm': [_rmse_mm(err[:, j]) for j in range(steps)],
        'persistence_one_step_rmse_mm': _rmse_mm(pers[:, 0]),
        'persistence_n_step_rmse_mm': _rmse_mm(pers[:, -1]),
        'persistence_n_step_mean_mm': float(np.mean(np.linalg.norm(pers[:, -1], axis=-1)) * 1e3),
    }


def format_table(result: dict[str, Any]) -> str:
    """A short text table of a score() result."""
    n = result['steps']
    lines = [f"model {result['model_id']} ({result['kind']}), {result['samples']} windows of {n} steps",
             f"{'':22s}{'model':>10s}{'persistence':>13s}",
             f"{'1-step RMSE [mm]':22s}{result['one_step_rmse_mm']:10.3f}"
             f"{result['persistence_one_step_rmse_mm']:13.3f}",
             f"{f'{n}-step RMSE [mm]':22s}{result['n_step_rmse_mm']:10.3f}"
             f"{result['persistence_n_step_rmse_mm']:13.3f}",
             f"{f'{n}-step mean [mm]':22s}{result['n_step_mean_mm']:10.3f}"
             f"{result['persistence_n_step_mean_mm']:13.3f}"]
    return '\n'.join(lines)
