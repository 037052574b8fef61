"""Training data in memory: Segments of tip samples with the commands between them, and Trajectories
(the segments of one or more bags with what they are).  No ROS imports, no torch.

How bags become Trajectories (the alignment rule, dropouts, the finite rule) is loading.py's; how they
are split into train / validation / test blocks, splits.py's.  With pressures a sample's x is [tip,
pressures] (n_x = n_tip + n_pressure; Trajectories.n_pressure says how many trailing values are
pressures).
"""
from __future__ import annotations

import hashlib
from dataclasses import dataclass, field

import numpy as np

from dkmpc_model.models.scaling import MinMaxScaler


class DatasetError(ValueError):
    """Bad or insufficient training data; the message names the bag, topic, or count at fault."""


@dataclass
class Segment:
    """A run of consecutive tracker samples with the commands in effect between them.

    x (T+1, n_x) tip positions; u (T, n_u) commands (u[k] acts between x[k] and x[k+1]);
    t (T+1,) sample stamps in s; bag: the bag it came from.
    """
    x: np.ndarray
    u: np.ndarray
    t: np.ndarray
    bag: str

    def __post_init__(self):
        self.x = np.asarray(self.x, dtype=np.float64)
        self.u = np.asarray(self.u, dtype=np.float64)
        self.t = np.asarray(self.t, dtype=np.float64)
        if self.x.ndim != 2 or self.u.ndim != 2 or self.t.ndim != 1:
            raise DatasetError(f'segment of {self.bag}: x must be (T+1, n_x), u (T, n_u), t (T+1,); '
                               f'got {self.x.shape}, {self.u.shape}, {self.t.shape}')
        if not (len(self.x) == len(self.t) == len(self.u) + 1):
            raise DatasetError(f'segment of {self.bag}: lengths disagree: x {len(self.x)}, '
                               f'u {len(self.u)}, t {len(self.t)} (need T+1, T, T+1)')

    @property
    def n_tuples(self) -> int:
        return len(self.u)

    def slice(self, a: int, b: int) -> 'Segment':
        """The tuples a..b-1 (samples a..b)."""
        return Segment(self.x[a:b + 1], self.u[a:b], self.t[a:b + 1], self.bag)


@dataclass
class Trajectories:
    """Segments from one or more bags, plus what they are (topics, feature names, sources)."""
    segments: list
    n_x: int
    n_u: int
    dt: float
    tip_topic: str = ''
    command_topic: str = ''
    x_names: list = field(default_factory=list)
    u_names: list = field(default_factory=list)
    sources: list = field(default_factory=list)     # one dict per bag: path, counts, dropouts, ...
    n_pressure: int = 0                              # trailing values of x that are measured pressures
    pressure_topic: str = ''

    @property
    def n_tuples(self) -> int:
        return int(sum(s.n_tuples for s in self.segments))

    @property
    def bags(self) -> list:
        return [s['path'] for s in self.sources]

    def tuples(self):
        """X (N, n_x), U (N, n_u), Xn (N, n_x): every (x_k, u_k, x_{k+1}) in time order."""
        if not self.segments:
            return (np.zeros((0, self.n_x)), np.zeros((0, self.n_u)), np.zeros((0, self.n_x)))
        X = np.concatenate([s.x[:-1] for s in self.segments])
        U = np.concatenate([s.u for s in self.segments])
        Xn = np.concatenate([s.x[1:] for s in self.segments])
        return X, U, Xn

    def fit_scalers(self, pad=0.0):
        """(x, u) MinMaxScaler of this data: x over every x_k and x_{k+1}, u over the commands."""
        X, U, Xn = self.tuples()
        return (MinMaxScaler.fit(np.concatenate([X, Xn]), pad, self.x_names),
                MinMaxScaler.fit(U, pad, self.u_names))

    def windows(self, m: int):
        """Xw (M, m+1, n_x), Uw (M, m, n_u): every run of m+1 samples inside one segment (stride 1).

        Empty arrays (M = 0) when no segment holds m tuples.
        """
        m = int(m)
        if m < 1:
            raise DatasetError(f'window length m must be >= 1, got {m}')
        xs, us = [], []
        for s in self.segments:
            if s.n_tuples < m:
                continue
            xw = np.lib.stride_tricks.sliding_window_view(s.x, m + 1, axis=0)   # (T+1-m, n_x, m+1)
            uw = np.lib.stride_tricks.sliding_window_view(s.u, m, axis=0)       # (T+1-m, n_u, m)
            xs.append(np.moveaxis(xw, -1, 1))
            us.append(np.moveaxis(uw, -1, 1))
        if not xs:
            return np.zeros((0, m + 1, self.n_x)), np.zeros((0, m, self.n_u))
        return np.ascontiguousarray(np.concatenate(xs)), np.ascontiguousarray(np.concatenate(us))

    def subset(self, segments) -> 'Trajectories':
        return Trajectories(list(segments), self.n_x, self.n_u, self.dt, self.tip_topic,
                            self.command_topic, list(self.x_names), list(self.u_names),
                            list(self.sources), self.n_pressure, self.pressure_topic)

    def fingerprint(self) -> str:
        """sha256 over the data (x, u, t of every segment): identifies the training set."""
        h = hashlib.sha256()
        for s in self.segments:
            for a in (s.x, s.u, s.t):
                h.update(np.ascontiguousarray(a).tobytes())
        return h.hexdigest()

    def summary(self) -> str:
        lines = [f'{self.n_tuples} tuples in {len(self.segments)} segments from {len(self.sources)} bag(s); '
                 f'n_x={self.n_x} ({self.tip_topic}'
                 + (f' + {self.n_pressure} pressures from {self.pressure_topic}' if self.n_pressure else '')
                 + f'), n_u={self.n_u} ({self.command_topic}), dt={self.dt * 1e3:.1f} ms']
        for src in self.sources:
            lines.append(f"  {src['path']}: {src['n_tip']} tip samples, {src['n_command']} commands, "
                         f"{src['n_tuples']} tuples, {src['dropouts']} dropouts, "
                         f"{src['duplicates']} repeated stamps, {src['out_of_order']} out of order")
        return '\n'.join(lines)
