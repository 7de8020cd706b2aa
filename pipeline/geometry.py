"""SE(2): composition, inversion, relative motion, angle wrapping, interpolation.

Poses are arrays whose last axis is (x, y, theta); every function broadcasts.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]


def wrap_angle(a: ArrayLike) -> FloatArray:
    """Wrap angles to [-pi, pi)."""
    a = np.asarray(a, dtype=np.float64)
    # Angles already in range are returned untouched, bit for bit.
    inside = (a >= -np.pi) & (a < np.pi)
    return np.where(inside, a, (a + np.pi) % (2.0 * np.pi) - np.pi)


def compose(a: ArrayLike, b: ArrayLike) -> FloatArray:
    """Pose a (+) b: b expressed in a's frame, returned in a's parent frame."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    c, s = np.cos(a[..., 2]), np.sin(a[..., 2])
    x = a[..., 0] + c * b[..., 0] - s * b[..., 1]
    y = a[..., 1] + s * b[..., 0] + c * b[..., 1]
    return np.stack([x, y, wrap_angle(a[..., 2] + b[..., 2])], axis=-1)


def invert(a: ArrayLike) -> FloatArray:
    """The inverse pose: compose(a, invert(a)) is the identity."""
    a = np.asarray(a, dtype=np.float64)
    c, s = np.cos(a[..., 2]), np.sin(a[..., 2])
    x = -c * a[..., 0] - s * a[..., 1]
    y = s * a[..., 0] - c * a[..., 1]
    return np.stack([x, y, wrap_angle(-a[..., 2])], axis=-1)


def relative(a: ArrayLike, b: ArrayLike) -> FloatArray:
    """Pose of b in a's frame: invert(a) (+) b."""
    return compose(invert(a), b)


def beam_endpoints(
    poses: ArrayLike, ranges: ArrayLike, angles: ArrayLike, mount: ArrayLike = (0.0, 0.0, 0.0)
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Laser poses (N, 3) of robot poses (N, 3) with the laser at ``mount``, and the endpoints'
    x and y (N, B) of ranges (N, B) along beam angles (B,) of the laser frame."""
    lp = compose(np.asarray(poses, dtype=np.float64), np.asarray(mount, dtype=np.float64))
    r = np.asarray(ranges, dtype=np.float64)
    th = lp[:, 2:3] + np.asarray(angles)[None, :]
    return lp, lp[:, 0:1] + r * np.cos(th), lp[:, 1:2] + r * np.sin(th)


def yaw_from_quaternion(x: ArrayLike, y: ArrayLike, z: ArrayLike, w: ArrayLike) -> FloatArray:
    """Heading (rotation about z) of a unit quaternion."""
    x, y, z, w = (np.asarray(v, dtype=np.float64) for v in (x, y, z, w))
    return np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def quaternion_from_yaw(theta: ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """The unit quaternion (x, y, z, w) of a rotation by theta about z."""
    half = 0.5 * np.asarray(theta, dtype=np.float64)
    zero = np.zeros_like(half)
    return zero, zero.copy(), np.sin(half), np.cos(half)


def interpolate_poses(
    t: ArrayLike, poses: ArrayLike, t_query: ArrayLike
) -> tuple[FloatArray, NDArray[np.bool_]]:
    """SE(2) interpolation of a pose trail at query times.

    Between two samples the motion is taken as the constant-twist path between them
    (the SE(2) geodesic), so a turning robot is interpolated on an arc, not a chord.
    Queries outside [t[0], t[-1]] are refused, not extrapolated: their rows are NaN and
    the returned mask is False there. ``t`` must be non-decreasing.
    """
    t = np.asarray(t, dtype=np.float64)
    poses = np.asarray(poses, dtype=np.float64)
    tq = np.asarray(t_query, dtype=np.float64)
    out = np.full((tq.shape[0], 3), np.nan)
    if t.shape[0] == 0:
        return out, np.zeros(tq.shape[0], dtype=bool)
    valid = (tq >= t[0]) & (tq <= t[-1])
    if not valid.any():
        return out, valid
    q = tq[valid]
    # The right-most sample at or before q, so an exact hit returns that sample itself.
    hi = np.clip(np.searchsorted(t, q, side="right"), 1, t.shape[0] - 1)
    lo = hi - 1
    exact_hi = q >= t[hi]
    span = t[hi] - t[lo]
    with np.errstate(invalid="ignore", divide="ignore"):
        s = np.where(span > 0, (q - t[lo]) / span, 0.0)
    s = np.where(exact_hi, 1.0, s)
    d = relative(poses[lo], poses[hi])
    between = compose(poses[lo], _scale_twist(d, s))
    # Exact hits return the sample itself, bit for bit.
    between = np.where((s == 0.0)[:, None], poses[lo], between)
    between = np.where((s == 1.0)[:, None], poses[hi], between)
    out[valid] = between
    return out, valid


def poses_at_rows(
    t: ArrayLike, poses: ArrayLike, t_query: ArrayLike, start: int = 0
) -> tuple[FloatArray, NDArray[np.bool_]]:
    """A pose trail at the stamps of rows ``start:start + len(t_query)`` of another table.

    When the trail's own rows ``start:start + len(t_query)`` carry exactly those stamps
    (both tables come from the same records: a log whose laser lines hold the reference),
    they are taken row for row, which stays right where stamps repeat; otherwise this is
    :func:`interpolate_poses`.
    """
    t = np.asarray(t, dtype=np.float64)
    tq = np.asarray(t_query, dtype=np.float64)
    n = tq.shape[0]
    if t.shape[0] >= start + n and np.array_equal(t[start : start + n], tq):
        return np.array(np.asarray(poses, dtype=np.float64)[start : start + n]), np.ones(n, dtype=bool)
    return interpolate_poses(t, poses, tq)


def _scale_twist(d: FloatArray, s: FloatArray) -> FloatArray:
    """exp(s * log(d)) in SE(2): a fraction s of the constant-twist motion d."""
    th = d[..., 2]
    # log: the twist (u, v, th) whose exponential is d.
    small = np.abs(th) < 1e-9
    half = 0.5 * th
    with np.errstate(invalid="ignore", divide="ignore"):
        a = np.where(small, 1.0, half / np.tan(np.where(small, 1.0, half)))
    u = a * d[..., 0] + half * d[..., 1]
    v = -half * d[..., 0] + a * d[..., 1]
    # exp of the scaled twist.
    sth = s * th
    with np.errstate(invalid="ignore", divide="ignore"):
        sin_c = np.where(np.abs(sth) < 1e-9, 1.0, np.sin(sth) / np.where(sth == 0, 1.0, sth))
        cos_c = np.where(np.abs(sth) < 1e-9, 0.5 * sth, (1 - np.cos(sth)) / np.where(sth == 0, 1.0, sth))
    su, sv = s * u, s * v
    x = sin_c * su - cos_c * sv
    y = cos_c * su + sin_c * sv
    return np.stack([x, y, sth], axis=-1)
