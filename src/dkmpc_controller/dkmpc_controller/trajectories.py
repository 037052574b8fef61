"""Reference trajectories: the paper's "O", "T", "H", "U" and "targets", faster figures, steps, a CSV.

    t, xyz = make_trajectory('O')                     # t (N,) s from 0, xyz (N, 3) m
    t, xyz = make_trajectory('H', size=0.04, duration=30.0, plane='xy')
    t, xyz = make_trajectory('path.csv')              # columns t,x,y,z (s, m), header row

Letters are drawn in a plane through `centre` ('xy' horizontal; 'xz', 'yz' vertical), inside a
square of side `size`, at constant speed along the stroke (`duration` s for the whole letter, or
`speed` m/s).  "targets" is five set-points on a square of side `size` (its four corners, then
the first one again), each held `dwell` s, as in the paper's moving-target experiment.
"circle" (diameter `size`) and "figure8" (a lemniscate `size` wide, half as tall) are drawn at
constant speed on the reachable bowl (z = 0.450 - r^2/0.6 m about the axis, offset by the centre's
x and y), so every point is one the arm can reach; "steps" is set-point steps of `size` between
the corners of a square on the bowl, each held `dwell` s (the first corner first: the arm settles
there), for overshoot, rise and settling times.

The defaults sit inside the simulator's workspace (DEFAULTS; the package README says how they
were measured with Simulator.static_tip).  No rclpy here.
"""
import csv
import os

import numpy as np

from dkmpc_common.arm_geometry import PLAUSIBLE_MAX_M, PLAUSIBLE_MIN_M, PlausibleVolume, bowl_z, read_as_millimetres

NAMES = ('O', 'T', 'H', 'U', 'targets', 'circle', 'figure8', 'steps')
CURVES = ('circle', 'figure8')

# Measured on chordata_sim defaults with Simulator.static_tip (README "Workspace"): the tip
# reaches radii up to about 85 mm from the axis, on a thin shell z = 0.438-0.450 m; within
# 30 mm of the axis every z in 0.4479-0.4494 m is reachable, so the letters (40 mm, corners at
# 28 mm) lie in the plane z = 0.4485 m; the targets' square (80 mm, corners at 57 mm, where
# z = 0.4424-0.4468 m) in the plane z = 0.4446 m.
DEFAULTS = {
    'centre': (0.0, 0.0, 0.4485),
    'targets_centre': (0.0, 0.0, 0.4446),
    'size': 0.04,
    'targets_size': 0.08,
    'plane': 'xy',
    'duration': 25.0,
    'dwell': 8.0,
    'dt': 0.05,
    'curve_size': 0.07,          # circle / figure8: +-35 mm
    'steps_size': 0.06,          # 60 mm set-point steps
    'steps_dwell': 3.0,
}


def on_bowl(xy):
    """(N, 2) m -> (N, 3) m on the reachable bowl (arm_geometry.bowl_z)."""
    xy = np.asarray(xy, dtype=float)
    return np.column_stack([xy, bowl_z(np.hypot(xy[:, 0], xy[:, 1]))])

# Strokes in the unit square [-0.5, 0.5]^2 (u to the right, v up), one continuous pen path each.
_LETTERS = {
    'T': [(-0.5, 0.5), (0.5, 0.5), (0.0, 0.5), (0.0, -0.5)],
    'H': [(-0.5, 0.5), (-0.5, -0.5), (-0.5, 0.0), (0.5, 0.0), (0.5, 0.5), (0.5, -0.5)],
}


def _u_letter(n_arc=40):
    r = 0.5
    arc = [(r * np.cos(a), -0.5 + r + r * np.sin(a)) for a in np.linspace(np.pi, 2 * np.pi, n_arc)]
    return [(-0.5, 0.5)] + arc + [(0.5, 0.5)]


def _o_letter(n=200):
    # Start at the top, counter-clockwise when seen with u right, v up: one full lap.
    a = np.linspace(0.0, 2 * np.pi, n) + np.pi / 2
    return list(zip(0.5 * np.cos(a), 0.5 * np.sin(a)))


def letter_polyline(name):
    """The unit-square pen path of a letter, (K, 2)."""
    if name == 'O':
        return np.array(_o_letter())
    if name == 'U':
        return np.array(_u_letter())
    if name in _LETTERS:
        return np.array(_LETTERS[name], dtype=float)
    raise ValueError(f'unknown letter {name!r}; letters are O, T, H, U')


def _plane_axes(plane):
    axes = {'xy': (0, 1), 'xz': (0, 2), 'yz': (1, 2)}
    if plane not in axes:
        raise ValueError(f'plane {plane!r}: choose one of {", ".join(axes)}')
    return axes[plane]


def _embed(uv, centre, size, plane):
    i, j = _plane_axes(plane)
    xyz = np.tile(np.asarray(centre, dtype=float), (len(uv), 1))
    xyz[:, i] += size * uv[:, 0]
    xyz[:, j] += size * uv[:, 1]
    return xyz


def resample_constant_speed(points, duration, dt):
    """A polyline (K, d) -> (t, (N, d)) at constant speed over `duration` s, sampled every dt."""
    seg = np.linalg.norm(np.diff(points, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    n = max(2, int(round(duration / dt)) + 1)
    t = np.linspace(0.0, duration, n)
    si = t / duration * s[-1]
    out = np.stack([np.interp(si, s, points[:, k]) for k in range(points.shape[1])], axis=1)
    return t, out


def load_csv(path):
    """CSV with a header naming t,x,y,z (seconds, metres) -> (t, xyz); errors name file and row."""
    if not os.path.isfile(path):
        raise ValueError(f'trajectory file {path!r} does not exist')
    with open(path, newline='') as f:
        rows = list(csv.reader(f))
    if not rows:
        raise ValueError(f'{path}: empty file; expected a header t,x,y,z and rows')
    header = [h.strip().lower() for h in rows[0]]
    need = ['t', 'x', 'y', 'z']
    if not all(h in header for h in need):
        raise ValueError(f'{path}: header {rows[0]} must name the columns t,x,y,z')
    idx = [header.index(h) for h in need]
    data = []
    for n, row in enumerate(rows[1:], start=2):
        if not row or all(not c.strip() for c in row):
            continue
        try:
            data.append([float(row[i]) for i in idx])
        except (ValueError, IndexError):
            raise ValueError(f'{path}:{n}: expected numbers in columns t,x,y,z, got {row}') from None
    a = np.array(data, dtype=float)
    if len(a) == 0:
        raise ValueError(f'{path}: no data rows')
    if not np.all(np.isfinite(a)):
        raise ValueError(f'{path}: non-finite values')
    if np.any(np.diff(a[:, 0]) < 0):
        raise ValueError(f'{path}: column t must not decrease')
    return a[:, 0] - a[0, 0], a[:, 1:4]


def _curve(name, size, centre, n=800):
    """A dense closed polyline on the bowl: circle (diameter size) or figure8 (size wide)."""
    th = np.linspace(0.0, 2 * np.pi, n + 1)
    a = size / 2
    uv = np.column_stack([a * np.cos(th), a * np.sin(th)]) if name == 'circle' else \
        np.column_stack([a * np.sin(th), a * np.sin(th) * np.cos(th)])
    return on_bowl(uv + centre[:2])


def _steps(size, centre, dwell):
    d = DEFAULTS
    size = float(d['steps_size'] if size is None else size)
    dwell = float(d['steps_dwell'] if dwell is None else dwell)
    if dwell <= 0 or size <= 0:
        raise ValueError(f'steps: size ({size}) and dwell ({dwell}) must be > 0')
    corners = np.array([(-0.5, 0.5), (0.5, 0.5), (0.5, -0.5), (-0.5, -0.5), (-0.5, 0.5)]) * size
    pts = on_bowl(corners + centre[:2])
    t = np.ravel([[k * dwell, (k + 1) * dwell - 0.01] for k in range(len(pts))])
    return t, np.repeat(pts, 2, axis=0)


def make_trajectory(name, size=None, centre=None, plane=None, duration=None, speed=None,
                    dwell=None, dt=None):
    """A trajectory by name (NAMES) or CSV path -> (t (N,) s from 0, xyz (N, 3) m)."""
    d = DEFAULTS
    if centre is None:
        centre = d['targets_centre'] if name == 'targets' else d['centre']
    centre = np.asarray(centre, dtype=float)
    if centre.shape != (3,):
        raise ValueError(f'centre must be 3 numbers (m), got {centre.tolist()}')
    plane = plane or d['plane']
    dt = float(d['dt'] if dt is None else dt)
    if str(name).lower().endswith('.csv') or os.sep in str(name):
        return load_csv(str(name))
    if name == 'targets':
        size = float(d['targets_size'] if size is None else size)
        dwell = float(d['dwell'] if dwell is None else dwell)
        if dwell <= 0 or size <= 0:
            raise ValueError(f'targets: size ({size}) and dwell ({dwell}) must be > 0')
        corners = np.array([(-0.5, 0.5), (0.5, 0.5), (0.5, -0.5), (-0.5, -0.5), (-0.5, 0.5)])
        pts = _embed(corners, centre, size, plane)
        # step changes under interpolation by time: each set-point held until 10 ms before the next
        t = np.ravel([[k * dwell, (k + 1) * dwell - 0.01] for k in range(len(pts))])
        return t, np.repeat(pts, 2, axis=0)
    if name == 'steps':
        return _steps(size, centre, dwell)
    if name not in ('O', 'T', 'H', 'U') + CURVES:
        raise ValueError(f'unknown trajectory {name!r}: use one of {", ".join(NAMES)} or a .csv path')
    size = float(d['curve_size' if name in CURVES else 'size'] if size is None else size)
    if size <= 0:
        raise ValueError(f'size must be > 0 m, got {size}')
    if name in CURVES:
        xyz = _curve(name, size, centre)
    else:
        xyz = _embed(letter_polyline(name), centre, size, plane)
    length = float(np.sum(np.linalg.norm(np.diff(xyz, axis=0), axis=1)))
    if speed is not None:
        if speed <= 0:
            raise ValueError(f'speed must be > 0 m/s, got {speed}')
        duration = length / float(speed)
    duration = float(d['duration'] if duration is None else duration)
    if duration <= 0:
        raise ValueError(f'duration must be > 0 s, got {duration}')
    return resample_constant_speed(xyz, duration, dt)


def check_plausible(xyz, lo=PLAUSIBLE_MIN_M, hi=PLAUSIBLE_MAX_M, name='path'):
    """ValueError for the first point outside the box [lo, hi] m (a path in millimetres read as metres)."""
    box = PlausibleVolume(lo, hi)
    xyz, lo, hi = np.asarray(xyz, float), box.lo, box.hi
    bad = np.flatnonzero(box.outside(xyz))
    if bad.size:
        p = xyz[bad[0]]
        hint = ' (millimetres read as metres?)' if read_as_millimetres(p, box) else ''
        raise ValueError(f'{name}: point {bad[0]} at [{", ".join(f"{v:.4g}" for v in p)}] m is outside the plausible '
                         f'volume [{", ".join(f"{v:g}" for v in lo)}]..[{", ".join(f"{v:g}" for v in hi)}] m{hint}; '
                         f'{bad.size} of {len(xyz)} points are outside it')


def excursion(xyz, lo, hi):
    """The largest distance (m, per axis, >= 0) by which points leave the box [lo, hi]."""
    xyz, lo, hi = np.asarray(xyz, float), np.asarray(lo, float), np.asarray(hi, float)
    n = min(xyz.shape[1], lo.size)
    return np.max(np.maximum(np.maximum(lo[:n] - xyz[:, :n], xyz[:, :n] - hi[:n]), 0.0), axis=0)
