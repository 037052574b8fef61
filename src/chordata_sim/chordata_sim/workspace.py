"""The workspace of the tip with the default parameters, as measured (README "Workspace").

Static (steady state for constant pressures in 0-40 kPa): a thin bowl below the base.  Lateral
reach r = hypot(x, y) up to 120.5 mm opposite a bellows (the reachable set of a segment's
bending moments is a hexagon), at least 102.7 mm in every direction; z between 427 and 450 mm
and, at a given r, within a few mm of the bowl z(r) = 450 mm - r^2 / 600 mm (dkmpc_common.arm_geometry.bowl_z).
Dynamic (transients: the lightly damped arm overshoots): within 220 mm laterally and never
further than the backbone length (450 mm) from the base.
"""
import numpy as np

from dkmpc_common.arm_geometry import LENGTH_M, bowl_z

STATIC_LATERAL_MAX_M = 0.1205
STATIC_LATERAL_INSCRIBED_M = 0.1027
STATIC_Z_RANGE_M = (0.4272, 0.4500)
DYNAMIC_LATERAL_MAX_M = 0.22


def inside_static(tips, tol=1e-3):
    """Bool per tip (..., 3): inside the documented steady-state workspace (tol m)."""
    t = np.asarray(tips)
    r = np.hypot(t[..., 0], t[..., 1])
    z = t[..., 2]
    return ((r <= STATIC_LATERAL_MAX_M + tol) & (z >= STATIC_Z_RANGE_M[0] - tol)
            & (z <= STATIC_Z_RANGE_M[1] + 1e-12) & (np.abs(z - bowl_z(r)) <= 0.005 + tol))


def inside_dynamic(tips):
    t = np.asarray(tips)
    return (np.hypot(t[..., 0], t[..., 1]) <= DYNAMIC_LATERAL_MAX_M) & \
        (np.linalg.norm(t, axis=-1) <= LENGTH_M + 1e-12)
