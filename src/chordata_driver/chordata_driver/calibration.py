"""Camera -> chordata_base from the arm at rest and single-channel moves (pure: numpy only).

chordata_base (see the simulator's README): origin at the base plate, z along the arm's axis at
rest pointing to the tip, x towards bellows 0 of the base segment.  Channel 3s + j is bellows j of
segment s, at `phase_s + 120 j` degrees about z; pressurising it alone bends the arm away from it,
so the tip moves towards azimuth `phase_s + 120 j + 180` deg, and by the arm's three-fold symmetry:
  - the three moves of one segment (same pressure) end on an equilateral triangle about the axis:
    its normal is the base axis (the triangle's orientation, counter-clockwise 0 -> 1 -> 2 about
    +z, gives the sign; the tip also comes closer to the base, a check);
  - the rest tip lies on the axis, arm_length_m from the origin;
  - the azimuth of each move about the axis fixes x (a circular mean over the channels moved).
Each move is measured against the rest just before it (hysteresis leaves a channel a little
pressurised after venting).  The result is `p_base = R p_camera + t` with the tracker's parameter
names: calibration.translation_m = t, calibration.rotation_xyzw = q(R).

Assumes the arm hangs along gravity (mount not tilted): gravity then keeps the symmetry.
"""
import math
from dataclasses import dataclass, field

import numpy as np

from chordata_driver.arm_protocol import Step, constant_runs, window_mean


@dataclass
class Move:
    channel: int
    rest_m: np.ndarray          # tip before the move, camera frame
    moved_m: np.ndarray         # tip at the end of the hold, camera frame


@dataclass
class CalibrationResult:
    translation_m: np.ndarray
    rotation_xyzw: np.ndarray
    rest_tip_camera_m: np.ndarray
    axis_camera: np.ndarray
    azimuth_residual_deg: dict = field(default_factory=dict)    # channel -> measured - expected
    centroid_off_axis_mm: dict = field(default_factory=dict)    # segment -> distance of its triangle's centre
    notes: list = field(default_factory=list)

    def apply(self, p_camera):
        return matrix_from_quat(self.rotation_xyzw) @ np.asarray(p_camera, float) + self.translation_m


def expected_azimuth_deg(channel, phases_deg=(0.0, 0.0, 0.0)):
    s, j = divmod(int(channel), 3)
    return (phases_deg[s] + 120.0 * j + 180.0) % 360.0


def wrap_deg(a):
    return (a + 180.0) % 360.0 - 180.0


def quat_from_matrix(R):
    """(x, y, z, w) of a rotation matrix (Shepperd), w >= 0."""
    R = np.asarray(R, float)
    tr = np.trace(R)
    if tr > 0:
        s = 2.0 * math.sqrt(tr + 1.0)
        q = [(R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s, 0.25 * s]
    else:
        i = int(np.argmax(np.diag(R)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * math.sqrt(1.0 + R[i, i] - R[j, j] - R[k, k])
        q = [0.0, 0.0, 0.0, (R[k, j] - R[j, k]) / s]
        q[i] = 0.25 * s
        q[j] = (R[j, i] + R[i, j]) / s
        q[k] = (R[k, i] + R[i, k]) / s
    q = np.array(q)
    q /= np.linalg.norm(q)
    return -q if q[3] < 0 else q


def matrix_from_quat(q):
    x, y, z, w = np.asarray(q, float) / np.linalg.norm(q)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def estimate(moves, arm_length_m=0.45, phases_deg=(0.0, 0.0, 0.0), min_move_mm=3.0):
    """[Move] -> CalibrationResult; ValueError saying what is missing or inconsistent."""
    moves = [m for m in moves]
    if not moves:
        raise ValueError('calibration: no single-channel move was recorded')
    d = {m.channel: np.asarray(m.moved_m, float) - np.asarray(m.rest_m, float) for m in moves}
    small = [c for c, v in d.items() if np.linalg.norm(v) * 1e3 < min_move_mm]
    if small:
        raise ValueError(f'calibration: channel(s) {small} moved the tip less than {min_move_mm:g} mm '
                         '(valves off, tube off, or pressure too low?)')
    normals, weights, segments = [], [], []
    for s in range(3):
        chans = [3 * s + j for j in range(3)]
        if all(c in d for c in chans):
            n = np.cross(d[chans[1]] - d[chans[0]], d[chans[2]] - d[chans[0]])
            normals.append(n / np.linalg.norm(n))
            weights.append(np.linalg.norm(n))
            segments.append(s)
    if not normals:
        raise ValueError('calibration: the base axis needs the three channels of one segment '
                         '(e.g. channels [0, 1, 2]); got ' + str(sorted(d)))
    ez = np.average(normals, axis=0, weights=weights)
    ez /= np.linalg.norm(ez)
    approach = np.mean([v @ ez for v in d.values()])
    if approach >= 0:
        raise ValueError('calibration: with the channels in the expected order the tip moved away from the '
                         'base when it bent: channel order mirrored (tubes swapped?) - run '
                         '`ros2 run chordata_driver check` first')
    rest = np.asarray(moves[0].rest_m, float)   # the rest before any move: no hysteresis left yet
    origin = rest - arm_length_m * ez
    # x: circular mean of (measured - expected) azimuths, weighted by the lateral move
    e1 = np.cross(ez, [1.0, 0.0, 0.0])
    if np.linalg.norm(e1) < 0.1:
        e1 = np.cross(ez, [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(ez, e1)
    offsets, lat = {}, {}
    for c, v in d.items():
        u = v - (v @ ez) * ez
        lat[c] = np.linalg.norm(u)
        offsets[c] = math.degrees(math.atan2(u @ e2, u @ e1)) - expected_azimuth_deg(c, phases_deg)
    vec = sum(lat[c] * np.array([math.cos(math.radians(a)), math.sin(math.radians(a))]) for c, a in offsets.items())
    alpha = math.atan2(vec[1], vec[0])
    ex = math.cos(alpha) * e1 + math.sin(alpha) * e2
    ey = np.cross(ez, ex)
    B = np.column_stack([ex, ey, ez])          # base axes in camera coordinates
    R = B.T                                    # camera -> base
    t = -R @ origin
    res = CalibrationResult(t, quat_from_matrix(R), rest, ez)
    res.azimuth_residual_deg = {c: round(wrap_deg(a - math.degrees(alpha)), 3) for c, a in offsets.items()}
    for s in segments:
        tips = np.array([np.asarray([m for m in moves if m.channel == 3 * s + j][0].moved_m) for j in range(3)])
        cen = tips.mean(axis=0) - rest
        res.centroid_off_axis_mm[s] = round(float(np.linalg.norm(cen - (cen @ ez) * ez)) * 1e3, 3)
    bad = {c: r for c, r in res.azimuth_residual_deg.items() if abs(r) > 10.0}
    if bad:
        res.notes.append(f'channel(s) {sorted(bad)} moved {bad} deg off their expected direction: tubes swapped '
                         'or a bellows phase wrong? (run the check)')
    return res


def plan(channels=(0, 1, 2), kpa=15.0, ramp_s=1.0, hold_s=4.0, rest_s=5.0):
    """The moves: each channel in turn, from rest, ramped (no ringing) and held, then vented."""
    return [Step(int(c), float(kpa), hold_s, rest_s, ramp_s) for c in channels]


def moves_from_recording(recording, average_s=1.5, min_run_s=None):
    """The rest-then-single-channel pairs of a recording (live or from a bag) -> [Move]: each move's
    tip is the mean over the last average_s of its hold, its rest the mean over the last average_s
    of the rest before it.  Runs shorter than min_run_s (ramp steps) are skipped."""
    min_run_s = average_s if min_run_s is None else min_run_s
    t, p = recording.tip_arrays()
    runs = [r for r in constant_runs(recording.commands) if r.t1 - r.t0 >= min_run_s]
    moves, last_rest = [], None
    for r in runs:
        if r.rest:
            last_rest, _ = window_mean(t, p, r.t1 - average_s, r.t1)
        elif r.single is not None and last_rest is not None:
            moved, _ = window_mean(t, p, r.t1 - average_s, r.t1)
            if moved is not None:
                moves.append(Move(r.single, last_rest, moved))
            last_rest = None
    return moves


def params_yaml(res: CalibrationResult, node_name='tracker', source=''):
    """The tracker's params file with the result (load it after config/tracker.yaml)."""
    fmt = lambda v: '[' + ', '.join(f'{x:.9g}' for x in v) + ']'
    lines = [f'# written by ros2 run chordata_driver calibrate{(" from " + source) if source else ""}',
             '# p_base = R(rotation_xyzw) p_camera + translation_m',
             f'# rest tip in the camera frame: {fmt(res.rest_tip_camera_m)} m; base axis there: {fmt(res.axis_camera)}',
             f'# azimuth residual per channel (deg): {res.azimuth_residual_deg}',
             f'# centre of each segment triangle off the axis (mm): {res.centroid_off_axis_mm}']
    lines += [f'# NOTE: {n}' for n in res.notes]
    # keyed /**/NAME: it reaches the tracker in any namespace (a plain 'tracker:' does not reach /arm2/tracker)
    lines += [f'/**/{node_name}:', '  ros__parameters:', '    calibration:',
              f'      translation_m: {fmt(res.translation_m)}',
              f'      rotation_xyzw: {fmt(res.rotation_xyzw)}', '']
    return '\n'.join(lines)
