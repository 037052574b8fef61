"""Quaternions and the rigid transform camera -> chordata_base (no rclpy): the tracker's geometry."""
import numpy as np

from dkmpc_common.arm_geometry import fmt_vector


def quat_normalized(q, what='quaternion'):
    q = np.asarray(q, dtype=float).reshape(-1)
    if q.size != 4 or not np.all(np.isfinite(q)):
        raise ValueError(f'{what}: need 4 finite values (x, y, z, w), got {q.tolist()}')
    n = np.linalg.norm(q)
    if n < 1e-9:
        raise ValueError(f'{what}: zero quaternion')
    return q / n


def unit_quaternion(q, name, tol=1e-3):
    """A quaternion parameter: refused when zero or when its norm is off 1 by more than tol (a typo,
    not rounding), normalised silently within tol; the error names the parameter and the norm."""
    q = np.asarray(q, dtype=float).reshape(-1)
    if q.size != 4 or not np.all(np.isfinite(q)):
        raise ValueError(f'{name} needs 4 finite values [x, y, z, w], got {q.tolist()}')
    n = float(np.linalg.norm(q))
    if n < 1e-9:
        raise ValueError(f'{name} {q.tolist()} is a zero quaternion (norm 0), not a rotation; '
                         'give a unit quaternion [x, y, z, w] (no rotation: [0.0, 0.0, 0.0, 1.0])')
    if abs(n - 1.0) > tol:
        raise ValueError(f'{name} {q.tolist()} has norm {n:.6g}, not 1: normalise it '
                         f'({fmt_vector(q / n)})')
    return q / n


def quat_to_matrix(q):
    x, y, z, w = quat_normalized(q)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def quat_multiply(a, b):
    """Hamilton product a * b, both (x, y, z, w)."""
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return np.array([aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw,
                     aw * bw - ax * bx - ay * by - az * bz])


class RigidTransform:
    """p_target = R(q) p_source + t; metres."""

    def __init__(self, translation_m, rotation_xyzw, what='calibration'):
        t = np.asarray(translation_m, dtype=float).reshape(-1)
        if t.size != 3 or not np.all(np.isfinite(t)):
            raise ValueError(f'{what}.translation_m needs 3 finite values in metres, got {t.tolist()}')
        self.t = t
        self.q = unit_quaternion(rotation_xyzw, f'{what}.rotation_xyzw')
        self.R = quat_to_matrix(self.q)

    def apply(self, p):
        return self.R @ np.asarray(p, dtype=float) + self.t

    def rotate_quat(self, q):
        return quat_multiply(self.q, quat_normalized(q))
