"""Bags into training data: tip samples and pressure commands aligned into (x_k, u_k, x_{k+1}).

No ROS imports, no torch.  See the README section "Data collection" for the full rule set.

The alignment rule (which command and which pressure state go with a tip sample, when a gap is
a dropout, how old a pressure state may be) lives in alignment.py, shared with
collect_sim and the controller: x_k the tip at sample k, u_k the last command stamped strictly
before t_{k+1} (``align='at_sample'``: the older rule, last command stamped <= t_k, for
comparison), x_{k+1} the next sample.

Here: tip samples are sorted by stamp (messages can arrive out of order); a repeated stamp keeps
the first sample received.  The pairs across a dropout (``gap_factor`` times the bag's median
period, or ``max_gap`` s), without a command, or (with ``pressure_topic``) without a paired
pressure state (counted as ``no_pressure``) are dropped, never interpolated.  Segments are the
maximal runs of kept pairs; they never span a dropout or a bag boundary.  With pressures a
sample's x is [tip, pressures] (n_x = n_tip + n_pressure; Trajectories.n_pressure says how many
trailing values are pressures).
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from dkmpc_common import topics

from . import alignment
from . import message_fields as mf
from .bag_reading import read_topics
from .dataset import DatasetError, Segment, Trajectories

# the types whose every float field is the data (tip point.x/y/z, the channels' pressures_kpa)
STANDARD_TYPES = {'tip': mf.TIP_TYPE, 'command': mf.COMMAND_TYPE}


def _check_finite(vals, stamps, bag, topic, on_nan):
    bad = ~np.isfinite(vals).all(axis=1)
    nbad = int(bad.sum())
    if nbad == 0:
        return np.ones(len(vals), dtype=bool)
    if on_nan == 'drop':
        return ~bad
    idx = np.flatnonzero(bad)
    where = ', '.join(f'#{i} (stamp {stamps[i] / 1e9:.3f} s)' for i in idx[:5])
    raise DatasetError(f"bag {bag}, topic '{topic}': {nbad} of {len(vals)} messages hold NaN or inf "
                       f"(first at {where}{', ...' if nbad > 5 else ''}); pass on_nan='drop' to treat "
                       'them as dropouts')


def align_samples(tip_ns, X, cmd_ns, U, bag='', gap_factor=alignment.GAP_FACTOR, align='before_next',
                  max_gap=None, pressure=None):
    """Segments from sample stamps/values and command stamps/values of one bag (alignment.py's rule).

    pressure: optional (stamps_ns, P (n, n_p), max_age_s or None): each sample gets the last
    pressure stamped at or before it, at most max_age_s older (default gap_factor periods).
    Returns (segments, info) where info counts dropouts, repeated stamps, out-of-order samples.
    """
    try:
        alignment.check_rule(align)
    except ValueError as err:
        raise DatasetError(str(err)) from None
    tip_ns = np.asarray(tip_ns, dtype=np.int64)
    cmd_ns = np.asarray(cmd_ns, dtype=np.int64)
    X = np.asarray(X, dtype=np.float64).reshape(len(tip_ns), -1)
    U = np.asarray(U, dtype=np.float64).reshape(len(cmd_ns), -1)
    info = {'out_of_order': int(np.sum(np.diff(tip_ns) < 0)), 'duplicates': 0, 'dropouts': 0,
            'no_command': 0}
    if pressure is not None:
        info['no_pressure'] = 0
    order = np.argsort(tip_ns, kind='stable')
    tip_ns, X = tip_ns[order], X[order]
    keep = np.ones(len(tip_ns), dtype=bool)
    keep[1:] = np.diff(tip_ns) != 0
    info['duplicates'] = int((~keep).sum())
    tip_ns, X = tip_ns[keep], X[keep]
    corder = np.argsort(cmd_ns, kind='stable')
    cmd_ns, U = cmd_ns[corder], U[corder]
    if len(tip_ns) < 2:
        return [], dict(info, period=math.nan)
    period = float(np.median(np.diff(tip_ns)))
    gap_ok = alignment.joined(np.diff(tip_ns), alignment.gap_limit_ns(period, gap_factor, max_gap))
    info['dropouts'] = int((~gap_ok).sum())
    cidx = alignment.command_indices(cmd_ns, tip_ns[:-1], tip_ns[1:], align)
    has_cmd = cidx >= 0
    info['no_command'] = int((gap_ok & ~has_cmd).sum())
    valid = gap_ok & has_cmd
    if pressure is not None:
        p_ns, P, max_age = pressure
        p_ns = np.asarray(p_ns, dtype=np.int64)
        P = np.asarray(P, dtype=np.float64).reshape(len(p_ns), -1)
        porder = np.argsort(p_ns, kind='stable')
        p_ns, P = p_ns[porder], P[porder]
        pidx = alignment.pressure_indices(p_ns, tip_ns, alignment.gap_limit_ns(period, gap_factor, max_age))
        has_p = pidx >= 0
        X = np.hstack([X, np.where(has_p[:, None], P[np.maximum(pidx, 0)], np.nan)])
        p_ok = has_p[:-1] & has_p[1:]
        info['no_pressure'] = int((valid & ~p_ok).sum())
        valid = valid & p_ok
    segments = []
    k, n = 0, len(valid)
    while k < n:
        if not valid[k]:
            k += 1
            continue
        a = k
        while k < n and valid[k]:
            k += 1
        segments.append(Segment(X[a:k + 1], U[cidx[a:k]], tip_ns[a:k + 1] / 1e9, str(bag)))
    info['period'] = period / 1e9
    return segments, info


def load_bags(paths, tip_topic=topics.resolved(topics.TIP), command_topic=topics.resolved(topics.PRESSURE_CMD), *,
              tip_fields=None, command_fields=None, gap_factor=alignment.GAP_FACTOR, max_gap=None,
              align='before_next', on_nan='raise', min_tuples=1, expect_types=None,
              pressure_topic=None, pressure_fields=None, pressure_max_age=None) -> Trajectories:
    """Load one or more bags (folders, or a str) into Trajectories, by the module's alignment rule.

    tip_fields / command_fields: dotted float fields to use (default: every float field but the
    header, e.g. point.x/y/z of a PointStamped, or pressures_kpa of a PressureCommand), so n_x
    and n_u come from the data.  gap_factor: a sample gap above this times the median period is
    a dropout (or max_gap in s).  on_nan: 'raise' (default) or 'drop' (treat as dropouts).
    expect_types: {'tip': msgtype, 'command': msgtype} (STANDARD_TYPES for train and score): a
    topic of another type whose fields are not named is refused (default: any type).
    pressure_topic: also pair each sample with the measured pressures (module doc; fields
    ``pressures_kpa`` of a PressureState unless pressure_fields names others); a bag without the
    topic is refused, naming bag and topic.
    Raises DatasetError naming the bag and topic for every problem.
    """
    if isinstance(paths, (str, Path)):
        paths = [paths]
    paths = [Path(p) for p in paths]
    if not paths:
        raise DatasetError('no bags given')
    if on_nan not in ('raise', 'drop'):
        raise DatasetError(f"on_nan must be 'raise' or 'drop', got {on_nan!r}")
    segments, sources, periods = [], [], []
    dims: tuple[int, int, list[str], list[str]] | None = None    # n_x, n_u and their names, from the first bag
    fields = {'tip': tip_fields, 'command': command_fields}
    topics = {'tip': tip_topic, 'command': command_topic}
    if pressure_topic:
        topics['pressure'] = pressure_topic
        fields['pressure'] = list(pressure_fields or ['pressures_kpa'])
    p_names, n_p = [], 0
    for path in paths:
        data = read_topics(path, topics, fields, expect_types)
        tip_ns, X, x_names, tip_log = data['tip']
        cmd_ns, U, u_names, cmd_log = data['command']
        if len(tip_ns) < 2:
            raise DatasetError(f"bag {path}: topic '{tip_topic}' has {len(tip_ns)} message(s); "
                               'at least 2 samples are needed')
        if len(cmd_ns) == 0:
            raise DatasetError(f"bag {path}: topic '{command_topic}' has no messages")
        ok = _check_finite(X, tip_ns, path, tip_topic, on_nan)
        tip_ns, X = tip_ns[ok], X[ok]
        okc = _check_finite(U, cmd_ns, path, command_topic, on_nan)
        cmd_ns, U = cmd_ns[okc], U[okc]
        if dims is None:
            dims = (X.shape[1], U.shape[1], x_names, u_names)
        elif (X.shape[1], U.shape[1]) != dims[:2]:
            raise DatasetError(f'bag {path} has n_x={X.shape[1]}, n_u={U.shape[1]}; the bags before it '
                               f'had n_x={dims[0]}, n_u={dims[1]}')
        pressure = None
        if pressure_topic:
            p_ns, P, p_names, _ = data['pressure']
            okp = _check_finite(P, p_ns, path, pressure_topic, on_nan)
            if not okp.any():
                raise DatasetError(f"bag {path}: topic '{pressure_topic}' (the pressure topic) has no messages")
            if n_p and P.shape[1] != n_p:
                raise DatasetError(f'bag {path} has {P.shape[1]} pressures on {pressure_topic}; the bags '
                                   f'before it had {n_p}')
            n_p = P.shape[1]
            pressure = (p_ns[okp], P[okp], pressure_max_age)
        segs, info = align_samples(tip_ns, X, cmd_ns, U, bag=str(path), gap_factor=gap_factor,
                                   align=align, max_gap=max_gap, pressure=pressure)
        if not math.isnan(info['period']):
            periods.append(np.diff(np.sort(np.unique(tip_ns))) / 1e9)
        segments.extend(segs)
        sources.append(dict(path=str(path), n_tip=int(len(tip_ns)), n_command=int(len(cmd_ns)),
                            n_tuples=int(sum(s.n_tuples for s in segs)), nan_dropped=int((~ok).sum()
                            + (~okc).sum()), stamps_from_log_time=[t for t, f in
                            ((tip_topic, tip_log), (command_topic, cmd_log)) if f], **info))
    assert dims is not None             # paths is not empty: the first bag set dims or raised
    trajs = Trajectories(segments, dims[0] + n_p, dims[1],
                         float(np.median(np.concatenate(periods))) if periods else math.nan,
                         tip_topic, command_topic, list(dims[2]) + list(p_names), list(dims[3]), sources,
                         n_p, pressure_topic or '')
    if trajs.n_tuples < min_tuples:
        raise DatasetError(f'{trajs.n_tuples} usable tuples in {", ".join(map(str, paths))} '
                           f'(fewer than {min_tuples}):\n{trajs.summary()}')
    return trajs
