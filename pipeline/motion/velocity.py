"""The velocity motion model (Probabilistic Robotics, tables 5.1 and 5.3).

A control is a forward speed ``v`` and a turn rate ``w`` held for ``dt``; the robot moves on
a circular arc (a straight line when w = 0) and then turns by a final rotation ``gamma dt``.
Noise parameters ``alpha = (alpha1..alpha6)`` give the variances

    v: alpha1 v^2 + alpha2 w^2      w: alpha3 v^2 + alpha4 w^2      gamma: alpha5 v^2 + alpha6 w^2

Straight motion is the limit of the arc, not a special case: every formula is written with
sin(x)/x terms that are exact and smooth through w = 0.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pipeline.errors import BadConfigError
from pipeline.geometry import wrap_angle
from pipeline.motion.noise import NoiseLaw, noise_law
from pipeline.motion.odometry import check_alpha, sum_log_factors

F64 = NDArray[np.float64]


def _sinc(x: F64) -> F64:
    """sin(x) / x, 1 at 0."""
    return np.sinc(x / np.pi)


def _check_dt(dt: ArrayLike) -> F64:
    d = np.asarray(dt, dtype=np.float64)
    bad = ~(d > 0) | ~np.isfinite(d)
    if bad.any():
        raise BadConfigError(f"dt = {d.reshape(-1)[np.argmax(bad.reshape(-1))]}: must be a finite time > 0 s")
    return d


def arc(x: ArrayLike, v: ArrayLike, w: ArrayLike, dt: ArrayLike) -> F64:
    """The pose reached from ``x`` driving at (v, w) for dt: an exact arc (a line if w = 0)."""
    x = np.asarray(x, dtype=np.float64)
    v, w, dt = (np.asarray(a, dtype=np.float64) for a in (v, w, dt))
    half = 0.5 * w * dt
    s = v * dt * _sinc(half)  # chord length (signed)
    mid = x[..., 2] + half  # the chord points along the heading at mid-arc
    return np.stack([x[..., 0] + s * np.cos(mid), x[..., 1] + s * np.sin(mid), x[..., 2] + 2 * half], axis=-1)


def sample_motion_model_velocity(
    x: ArrayLike,
    u: ArrayLike,
    dt: ArrayLike,
    alpha: ArrayLike,
    rng: np.random.Generator,
    *,
    noise: str | NoiseLaw = "normal",
) -> F64:
    """Table 5.3: a sample of the pose after driving at u = (v, w) for dt from each pose in x."""
    law = noise_law(noise)
    a = check_alpha(alpha, 6)
    d = _check_dt(dt)
    x = np.asarray(x, dtype=np.float64)
    u = np.asarray(u, dtype=np.float64)
    v = np.broadcast_to(u[..., 0], x.shape[:-1])
    w = np.broadcast_to(u[..., 1], x.shape[:-1])
    v2, w2 = v * v, w * w
    v_hat = v + law.sample(a[0] * v2 + a[1] * w2, rng)
    w_hat = w + law.sample(a[2] * v2 + a[3] * w2, rng)
    gamma_hat = law.sample(a[4] * v2 + a[5] * w2, rng)
    out = arc(x, v_hat, w_hat, d)
    out[..., 2] = wrap_angle(out[..., 2] + gamma_hat * d)
    return out


def velocity_controls(x_prev: ArrayLike, x_t: ArrayLike, dt: ArrayLike) -> F64:
    """(v_hat, w_hat, gamma_hat): the arc from x_prev through x_t's position, and the final turn.

    Table 5.1's circle (centre from mu, radius r*, angle delta-theta), computed in the robot
    frame of x_prev so that straight motion needs no special case: the circle tangent to
    the heading and through the end point turns by twice the end point's bearing, and the
    arc length is the chord over sinc of half that turn. The signed arc length gives v_hat
    its sign (forward or reverse), which the book's |r*| formula loses.
    """
    p, q = np.asarray(x_prev, dtype=np.float64), np.asarray(x_t, dtype=np.float64)
    d = _check_dt(dt)
    c, s = np.cos(p[..., 2]), np.sin(p[..., 2])
    dx, dy = q[..., 0] - p[..., 0], q[..., 1] - p[..., 1]
    fx, fy = c * dx + s * dy, -s * dx + c * dy  # end point in the robot frame
    turn = wrap_angle(2.0 * np.arctan2(fy, fx))
    half = 0.5 * turn
    length = (fx * np.cos(half) + fy * np.sin(half)) / _sinc(half)
    w_hat = turn / d
    gamma_hat = wrap_angle(q[..., 2] - p[..., 2] - turn) / d
    return np.stack([length / d, w_hat, gamma_hat], axis=-1)


def log_motion_model_velocity(
    x_t: ArrayLike,
    u: ArrayLike,
    x_prev: ArrayLike,
    dt: ArrayLike,
    alpha: ArrayLike,
    *,
    noise: str | NoiseLaw = "normal",
) -> F64:
    """log p(x_t | u, x_prev) of table 5.1 (variances scaled by the control u, as the book)."""
    law = noise_law(noise)
    a = check_alpha(alpha, 6)
    u = np.asarray(u, dtype=np.float64)
    hat = velocity_controls(x_prev, x_t, dt)
    v, w = u[..., 0], u[..., 1]
    v2, w2 = v * v, w * w
    return sum_log_factors(
        law.log_prob(v - hat[..., 0], a[0] * v2 + a[1] * w2),
        law.log_prob(w - hat[..., 1], a[2] * v2 + a[3] * w2),
        law.log_prob(hat[..., 2], a[4] * v2 + a[5] * w2),
    )


def motion_model_velocity(
    x_t: ArrayLike,
    u: ArrayLike,
    x_prev: ArrayLike,
    dt: ArrayLike,
    alpha: ArrayLike,
    *,
    noise: str | NoiseLaw = "normal",
) -> F64:
    """p(x_t | u, x_prev) = p(v - v_hat) p(w - w_hat) p(gamma_hat) (table 5.1)."""
    return np.exp(log_motion_model_velocity(x_t, u, x_prev, dt, alpha, noise=noise))
