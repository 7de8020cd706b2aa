"""Odometry from wheel encoders: differential-drive kinematics.

Left and right wheel angles (rad, cumulative) become a pose trail: each step moves the robot
on the arc whose length is the mean of the two wheels' travel and whose turn is their
difference over the wheel separation, integrated exactly (an arc, not a chord).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pipeline.errors import BadConfigError
from pipeline.motion.deadreckoning import integrate_velocity

F64 = NDArray[np.float64]


def ticks_to_angle(ticks: ArrayLike, ticks_per_revolution: float) -> F64:
    """Encoder counts to wheel angle in radians."""
    if not ticks_per_revolution > 0:
        raise BadConfigError(f"ticks per revolution = {ticks_per_revolution}: must be > 0")
    return np.asarray(ticks, dtype=np.float64) * (2.0 * np.pi / ticks_per_revolution)


def differential_drive(
    left: ArrayLike,
    right: ArrayLike,
    *,
    wheel_radius: float,
    wheel_separation: float,
    start: ArrayLike = (0.0, 0.0, 0.0),
) -> F64:
    """Poses (N, 3) from cumulative left/right wheel angles (N,) in radians."""
    if not wheel_radius > 0:
        raise BadConfigError(f"wheel radius = {wheel_radius}: must be > 0 m")
    if not wheel_separation > 0:
        raise BadConfigError(f"wheel separation = {wheel_separation}: must be > 0 m")
    left, right = np.asarray(left, dtype=np.float64), np.asarray(right, dtype=np.float64)
    dl = wheel_radius * np.diff(left)
    dr = wheel_radius * np.diff(right)
    ds = 0.5 * (dl + dr)
    dth = (dr - dl) / wheel_separation
    # One "second" per step: integrate_velocity's exact arc with v = ds, w = dth.
    return integrate_velocity(start, ds, dth, np.ones_like(ds))
