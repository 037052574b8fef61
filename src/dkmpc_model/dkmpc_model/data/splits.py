"""Train / validation / test splits of Trajectories by contiguous time blocks (numpy only)."""
from __future__ import annotations

import numpy as np

from .dataset import DatasetError, Segment, Trajectories


def _split_counts(fractions, n_blocks):
    f = np.asarray(fractions, dtype=np.float64)
    if f.shape != (3,) or not np.isfinite(f).all() or (f < 0).any() or f.sum() <= 0:
        raise DatasetError(f'fractions must be three non-negative numbers (train, val, test), got {fractions}')
    if abs(f.sum() - 1.0) > 1e-6:
        raise DatasetError(f'fractions must sum to 1, got {fractions} (sum {f.sum():g})')
    counts = np.floor(f * n_blocks).astype(int)
    counts[(f > 0) & (counts == 0)] = 1
    while counts.sum() < n_blocks:
        counts[int(np.argmax(f * n_blocks - counts))] += 1
    while counts.sum() > n_blocks:
        i = int(np.argmax(np.where(counts > 1, counts - f * n_blocks, -np.inf)))
        counts[i] -= 1
    return counts


def split_blocks(trajs: Trajectories, fractions=(0.7, 0.15, 0.15), seed=0, n_blocks=20, guard=1):
    """Train / val / test Trajectories from contiguous time blocks, assigned at random (seeded).

    The tuples, in time order, are cut into ``n_blocks`` blocks of (nearly) equal size; a seeded
    permutation gives round(fraction * n_blocks) blocks to each split (at least one to each
    non-zero fraction).  Where consecutive tuples fall in different splits the segment is cut and
    the first ``guard`` tuple(s) after the cut are dropped, so no sample is in two splits and no
    window crosses a split.  Raises DatasetError when the data are too few for the blocks.
    """
    n_blocks = int(n_blocks)
    if n_blocks < 1:
        raise DatasetError(f'n_blocks must be >= 1, got {n_blocks}')
    counts = _split_counts(fractions, n_blocks)
    if n_blocks < int((counts > 0).sum()):
        raise DatasetError(f'{n_blocks} block(s) cannot feed {int((counts > 0).sum())} splits')
    N = trajs.n_tuples
    need = n_blocks * (2 + int(guard))
    if N < need:
        raise DatasetError(f'too few samples for the split: {N} tuples, need at least {need} '
                           f'({n_blocks} blocks of >= {2 + int(guard)}); record more data or pass a '
                           'smaller n_blocks')
    rng = np.random.default_rng(seed)
    owner = np.repeat(np.arange(3), counts)[rng.permutation(n_blocks)]    # block -> split
    edges = np.round(np.linspace(0, N, n_blocks + 1)).astype(int)
    parts: tuple[list[Segment], ...] = ([], [], [])       # train, validation, test
    g0 = 0
    for seg in trajs.segments:
        g = g0 + np.arange(seg.n_tuples)
        split_of = owner[np.searchsorted(edges, g, side='right') - 1]
        a = 0
        while a < seg.n_tuples:
            b = a
            while b < seg.n_tuples and split_of[b] == split_of[a]:
                b += 1
            start = a + (guard if a > 0 else 0)        # after a cut, skip the guard tuples
            if start < b:
                parts[split_of[a]].append(seg.slice(start, b))
            a = b
        g0 += seg.n_tuples
    return tuple(trajs.subset(p) for p in parts)
