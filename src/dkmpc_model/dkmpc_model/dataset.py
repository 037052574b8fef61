"""Training data from rosbag2 bags: tip samples and pressure commands aligned into (x_k, u_k, x_{k+1}).

No ROS imports, no torch.  See the README section "Data collection" for the full rule set.

The alignment rule (which command and which pressure state go with a tip sample, when a gap is
a dropout, how old a pressure state may be) lives in dkmpc_model.alignment, shared with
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

import hashlib
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from dkmpc_model import alignment
from dkmpc_model import message_fields as mf
from dkmpc_model.scaling import MinMaxScaler
from dkmpc_ros import conversions as rc
from dkmpc_ros import topics

ALIGN_RULES = alignment.ALIGN_RULES
# the types whose every float field is the data (tip point.x/y/z, the channels' pressures_kpa)
STANDARD_TYPES = {'tip': mf.TIP_TYPE, 'command': mf.COMMAND_TYPE}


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


# ---------------------------------------------------------------------------------------------
def _read_topics(path: Path, topics: dict, fields: dict, expect_types: dict | None = None):
    """Read the messages of ``topics`` {key: topic name} from one bag.

    expect_types {key: msgtype}: a topic of another type is refused unless its fields are named.
    Returns {key: (stamps_ns (n,), values (n, d), names, from_log_time)}.
    """
    from rosbags.highlevel import AnyReader

    from dkmpc_model.bag_io import typestore

    if not path.exists():
        raise DatasetError(f'bag {path} does not exist')
    if path.is_file() and path.suffix in ('.mcap', '.db3'):
        path = path.parent
    try:
        default_ts = typestore()
    except Exception:     # noqa: BLE001 - without dkmpc_msgs installed the bag's own definitions do
        default_ts = None
    try:
        reader = AnyReader([path], default_typestore=default_ts)
        reader.open()
    except Exception as err:
        raise DatasetError(f'cannot read bag {path}: {err}') from err
    try:
        have = {c.topic: c.msgtype for c in reader.connections}
        for key, topic in topics.items():
            if topic not in have:
                listing = ', '.join(f'{t} ({ty})' for t, ty in sorted(have.items())) or 'none'
                raise DatasetError(f"bag {path} has no topic '{topic}' (the {key} topic); "
                                   f'its topics: {listing}')
        out = {}
        for key, topic in topics.items():
            conns = [c for c in reader.connections if c.topic == topic]
            stamps, rows, paths, from_log = [], [], None, False
            try:
                for conn, log_ns, raw in reader.messages(connections=conns):
                    msg = reader.deserialize(raw, conn.msgtype)
                    if paths is None:
                        if fields.get(key) is None:
                            _check_type(msg, (expect_types or {}).get(key), key, path, topic, conn.msgtype)
                        paths = _field_paths(msg, fields.get(key), path, topic, conn.msgtype)
                    st = rc.stamp_ns(msg)
                    if st is None:
                        st, from_log = int(log_ns), True
                    try:
                        rows.append(mf.extract(msg, paths))
                    except ValueError as err:
                        raise DatasetError(f"bag {path}, topic '{topic}', message {len(rows)}: {err}") from err
                    stamps.append(st)
            except DatasetError:
                raise
            except Exception as err:
                raise DatasetError(f"cannot read topic '{topic}' of bag {path}: {err}") from err
            d = sum(1 if n is None else n for _, n in paths) if paths else 0
            vals = np.array(rows, dtype=np.float64).reshape(len(rows), d)
            out[key] = (np.array(stamps, dtype=np.int64), vals,
                        mf.feature_names(paths) if paths else [], from_log)
        return out
    finally:
        reader.close()


def _check_type(msg, expected, key, bag, topic, msgtype):
    """Refuse a topic whose type is not the expected one when its fields were not named.

    Every float field of another type would silently become data (a PressureState as the
    command gives n_u = 18: measured pressures and setpoints)."""
    if expected is None or msgtype == expected:
        return
    found = mf.float_field_paths(msg)
    shown = ', '.join(p if n is None else f'{p}[{n}]' for p, n in found)
    raise DatasetError(f"bag {bag}: the {key} topic '{topic}' is {msgtype}, not {expected}; all its "
                       f'float fields ({shown}: {len(mf.feature_names(found))} values) would be used: '
                       f'give the {key} topic of type {expected}, or name the fields to use with '
                       f'--{key}-fields FIELD[,FIELD...]')


def _field_paths(msg, wanted, bag, topic, msgtype):
    available = mf.float_field_paths(msg)
    if wanted is None:
        if not available:
            raise DatasetError(f"bag {bag}, topic '{topic}' ({msgtype}) has no float fields to use")
        return available
    by_path = dict(available)
    paths = []
    for w in wanted:
        if w not in by_path:
            raise DatasetError(f"bag {bag}, topic '{topic}' ({msgtype}) has no float field '{w}'; "
                               f"it has: {', '.join(p for p, _ in available)}")
        paths.append((w, by_path[w]))
    return paths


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
        data = _read_topics(path, topics, fields, expect_types)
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


def field_list(text: str) -> list:
    """'a,b.c' -> ['a', 'b.c'] (the --tip-fields / --command-fields argument)."""
    fields = [f.strip() for f in text.split(',') if f.strip()]
    if not fields:
        raise ValueError(f'no field names in {text!r}')
    return fields


def add_topic_options(parser):
    """The bag topic options of train and score: topics and, for other message types, fields."""
    parser.add_argument('--tip-topic', default=topics.resolved(topics.TIP), help='tip topic (default %(default)s)')
    parser.add_argument('--command-topic', default=topics.resolved(topics.PRESSURE_CMD),
                        help='command topic (default %(default)s)')
    parser.add_argument('--tip-fields', type=field_list, metavar='FIELD[,FIELD...]',
                        help=f'float fields of the tip messages to use, e.g. point.x,point.y (default: '
                        f'every float field; required unless the tip topic is {mf.TIP_TYPE})')
    parser.add_argument('--command-fields', type=field_list, metavar='FIELD[,FIELD...]',
                        help=f'float fields of the command messages to use, e.g. pressures_kpa (default: '
                        f'every float field; required unless the command topic is {mf.COMMAND_TYPE})')


def load_from_args(args) -> Trajectories:
    """load_bags with the options of add_topic_options; other message types need named fields."""
    return load_bags(args.bags, tip_topic=args.tip_topic, command_topic=args.command_topic,
                     tip_fields=args.tip_fields, command_fields=args.command_fields,
                     expect_types=STANDARD_TYPES, pressure_topic=getattr(args, 'pressure_topic', None) or None)


# ---------------------------------------------------------------------------------------------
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
