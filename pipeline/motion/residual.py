"""How far an estimated motion lies from the odometry's, in units of the odometry model's noise.

The motion model's noise (alpha1..alpha4, table 5.6) is a guess made for a typical robot updated
every 25 cm or so; a log's own odometry may be far better (a corrected log's odometry is its
reference) or the log sparser (2-3 m between scans), where nav2's alphas spread the heading by a
radian a step and a few thousand particles no longer cover the posterior. A localized filter
sees the motion the scans put the robot through: the squared error of that motion against the
odometry's, divided by the variance the model gives it, averages 1 per degree of freedom when the
alphas are right, and less when they are too broad.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from pipeline.motion.odometry import PURE_ROTATION, odometry_variances

#: Variances below these (m^2, rad^2) are taken as these: a motion the model calls exact is
#: still measured by an estimate with a cell's and a degree's jitter.
MIN_VARIANCE_M2 = 1e-4
MIN_VARIANCE_RAD2 = 1e-4


def motion_residual_ratio(
    u: ArrayLike, start: ArrayLike, end: ArrayLike, alpha: ArrayLike, *, backwards: bool = True
) -> float:
    """The squared Mahalanobis distance, per degree of freedom, of the pose ``end`` from where
    the odometry control ``u`` (rot1, trans, rot2) takes the pose ``start``, under the odometry
    model's noise at ``alpha`` (alpha1..alpha4), to first order: along the motion (the translation's
    noise), across it and in heading (rot1's and rot2's noise, correlated through rot1). A pure
    rotation has no across term (two degrees of freedom, else three)."""
    uu = np.asarray(u, dtype=np.float64).reshape(3)
    rot1, trans, rot2 = (float(v) for v in uu)
    x0, y0, th0 = (float(v) for v in np.asarray(start, dtype=np.float64).reshape(3))
    x1, y1, th1 = (float(v) for v in np.asarray(end, dtype=np.float64).reshape(3))
    v1, vt, v2 = (float(v) for v in odometry_variances(uu, np.asarray(alpha, dtype=np.float64).reshape(4), backwards))
    v1, v2, vt = max(v1, MIN_VARIANCE_RAD2), max(v2, MIN_VARIANCE_RAD2), max(vt, MIN_VARIANCE_M2)
    t2 = trans * trans
    h = th0 + rot1
    c, s = math.cos(h), math.sin(h)
    ex, ey = x1 - (x0 + trans * c), y1 - (y0 + trans * s)
    along, across = c * ex + s * ey, -s * ex + c * ey
    turn = math.remainder(th1 - (th0 + rot1 + rot2), math.tau)
    if trans < PURE_ROTATION:
        # no bearing: the position's error is the translation's in any direction
        return ((along * along + across * across) / vt + turn * turn / (v1 + v2)) / 3.0
    # (across, turn) = (trans d1 + e, d1 + d2), d1 ~ N(0, v1), d2 ~ N(0, v2), e the estimate's
    # jitter across (MIN_VARIANCE_M2): the 2 x 2 covariance inverted by hand
    saa, sat, stt = t2 * v1 + MIN_VARIANCE_M2, trans * v1, v1 + v2
    det = saa * stt - sat * sat
    cross = (stt * across * across - 2.0 * sat * across * turn + saa * turn * turn) / det
    return (along * along / vt + cross) / 3.0
