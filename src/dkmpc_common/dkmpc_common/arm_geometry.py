"""Where the Chordata arm's tip can be, in chordata_base metres (no rclpy): the one home of the facts
the tracker, the reference node and the simulator's tests share.

- The plausibility box: a tip outside it is a unit or calibration mistake, never the arm.  The
  tracker publishes no such tip; the reference node refuses such a path.
- The millimetre rule: when a point outside the box is a point in millimetres read as metres.
- The bowl: the surface the tip rests on for constant pressures (chordata_sim README "Workspace").
"""
import numpy as np

LENGTH_M = 0.45                      # the backbone: the arm hangs from the origin along +z

# The bellows lengthen the arm and it can bend up sideways: the box leaves room for both.
PLAUSIBLE_MIN_M = (-0.6, -0.6, -0.3)
PLAUSIBLE_MAX_M = (0.6, 0.6, 0.8)

# No tracker measures this far (MicronTracker: about 2 m) and no path goes there: a point beyond
# it that is plausible once divided by 1000 was written in millimetres where metres were expected.
MM_AS_M_MIN_M = 10.0

BOWL_CURVATURE_M = 0.6               # bowl_z(r) = 450 mm - r^2 / 600 mm


def fmt_vector(v):
    """A point as messages write it: [x, y, z], 4 significant digits."""
    return '[' + ', '.join(f'{x + 0.0:.4g}' for x in v) + ']'         # + 0.0: no '-0'


def bowl_z(r_m):
    """The bowl's centre surface: z (m) of the resting tip at lateral distance r = hypot(x, y) (m)."""
    return LENGTH_M - np.asarray(r_m) ** 2 / BOWL_CURVATURE_M


class PlausibleVolume:
    """The box in chordata_base (metres, per axis min..max) where a real tip can be; `what` names
    the parameters that set it, in the messages (`plausible` -> plausible.min_m, plausible.max_m)."""

    def __init__(self, min_m=PLAUSIBLE_MIN_M, max_m=PLAUSIBLE_MAX_M, what='plausible'):
        lo, hi = (np.asarray(v, dtype=float).reshape(-1) for v in (min_m, max_m))
        if lo.size != 3 or hi.size != 3 or not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
            raise ValueError(f'{what}.min_m and {what}.max_m need 3 finite values in metres each')
        if np.any(lo >= hi):
            raise ValueError(f'{what}.min_m {lo.tolist()} must be below {what}.max_m {hi.tolist()} on every axis')
        self.lo, self.hi, self.what = lo, hi, what

    def contains(self, p):
        return bool(np.all(p >= self.lo) and np.all(p <= self.hi))

    def outside(self, points):
        """Bool per point (N, 3): outside the box."""
        p = np.asarray(points, dtype=float)
        return np.any((p < self.lo) | (p > self.hi), axis=-1)

    def describe(self):
        return f'{self.what}.min_m {fmt_vector(self.lo)} .. {self.what}.max_m {fmt_vector(self.hi)}'


def read_as_millimetres(read_m, box: PlausibleVolume, to_base=None) -> bool:
    """Is a point read as metres (3,) one in millimetres?  Yes when it is further than any tracker
    measures and the same numbers divided by 1000 are in the box; `to_base` maps the divided point
    into chordata_base first (a camera point: the calibration)."""
    p = np.asarray(read_m, dtype=float)
    if not float(np.linalg.norm(p)) > MM_AS_M_MIN_M:
        return False
    q = p / 1000.0
    return box.contains(q if to_base is None else to_base(q))
