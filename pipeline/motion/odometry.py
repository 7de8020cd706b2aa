"""The odometry motion model (Probabilistic Robotics, tables 5.5 and 5.6).

A control is the relative motion between two odometry poses, decomposed into a first
rotation ``rot1``, a translation ``trans`` and a second rotation ``rot2``. Noise parameters
``alpha = (alpha1, alpha2, alpha3, alpha4)`` follow the book's convention, which is also
nav2_amcl's and ROS 1 amcl's (``odom_alpha1..4``): variances

    rot1:  alpha1 rot1^2 + alpha2 trans^2
    trans: alpha3 trans^2 + alpha4 (rot1^2 + rot2^2)
    rot2:  alpha1 rot2^2 + alpha2 trans^2

so alphas fitted here can be pasted into an amcl configuration and back.

Direction of the noise: the sampler scales the variances by the odometry reading (the
book's table 5.6), the density by the hypothesised true motion (table 5.5).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pipeline.errors import BadConfigError
from pipeline.geometry import wrap_angle
from pipeline.motion.noise import NoiseLaw, noise_law

F64 = NDArray[np.float64]

#: Below this translation (m) the heading of the motion is noise, not information: rot1 is
#: taken as 0 and the whole turn goes into rot2. 1 cm, as amcl and nav2_amcl do.
PURE_ROTATION = 0.01

#: A differential robot moves along arcs: over one step its motion's bearing is half its turn
#: (rot1 = rot2). A step whose bearing is further than this from that (rad), forwards or in
#: reverse, went sideways: not wheel odometry (pose differences from a scan matcher, a corrected
#: log's jitter, a base frame off the turning centre).
SIDEWAYS_STEP = math.radians(30.0)


def check_alpha(alpha: ArrayLike, n: int) -> F64:
    """``alpha`` as n non-negative finite floats, or a :class:`BadConfigError` naming the bad one."""
    a = np.asarray(alpha, dtype=np.float64).reshape(-1)
    if a.shape[0] != n:
        raise BadConfigError(f"alpha: expected {n} values, got {a.shape[0]}")
    for i, v in enumerate(a):
        if not np.isfinite(v) or v < 0:
            raise BadConfigError(f"alpha{i + 1} = {v}: must be a finite number >= 0")
    return a


def odometry_controls(prev: ArrayLike, cur: ArrayLike) -> F64:
    """(rot1, trans, rot2) of the motion from pose ``prev`` to pose ``cur`` (broadcasts)."""
    p, c = np.asarray(prev, dtype=np.float64), np.asarray(cur, dtype=np.float64)
    dx, dy = c[..., 0] - p[..., 0], c[..., 1] - p[..., 1]
    trans = np.hypot(dx, dy)
    rot1 = np.where(trans < PURE_ROTATION, 0.0, wrap_angle(np.arctan2(dy, dx) - p[..., 2]))
    rot2 = wrap_angle(c[..., 2] - p[..., 2] - rot1)
    return np.stack([rot1, trans, rot2], axis=-1)


def sideways_step(u: ArrayLike) -> bool:
    """Whether the control ``u`` (rot1, trans, rot2) moves sideways for a differential robot
    (:data:`SIDEWAYS_STEP`). Table 5.6 reads such a step as two large turns around a short
    drive, and its heading noise (alpha1 x rot1^2) as if the robot had turned them: a 15 cm step
    55 degrees off the heading, turning 7.5 degrees in all, spreads the heading by 33 degrees."""
    rot1, trans, rot2 = (float(v) for v in np.asarray(u, dtype=np.float64).reshape(3))
    if trans < PURE_ROTATION:
        return False
    turn = math.remainder(rot1 + rot2, math.tau)  # wrapped to [-pi, pi]
    off = abs(math.remainder(rot1 - 0.5 * turn, math.tau))
    return min(off, math.pi - off) > SIDEWAYS_STEP


def _rotation_for_noise(rot: F64, backwards: bool) -> F64:
    """With ``backwards``, a rotation near pi (driving in reverse) is noise-wise near 0, as in
    nav2's corrected differential model."""
    if not backwards:
        return rot
    r = np.abs(rot)
    return np.minimum(r, np.pi - r)


def odometry_variances(u: F64, alpha: F64, backwards: bool) -> tuple[F64, F64, F64]:
    """The variances of rot1, trans and rot2 the model gives the controls ``u`` (..., 3) at ``alpha``."""
    rot1 = _rotation_for_noise(u[..., 0], backwards)
    trans = u[..., 1]
    rot2 = _rotation_for_noise(u[..., 2], backwards)
    a1, a2, a3, a4 = alpha
    t2 = trans * trans
    return (
        a1 * rot1 * rot1 + a2 * t2,
        a3 * t2 + a4 * (rot1 * rot1 + rot2 * rot2),
        a1 * rot2 * rot2 + a2 * t2,
    )


def apply_odometry_controls(x: ArrayLike, u: ArrayLike) -> F64:
    """The pose reached from ``x`` by the motion ``u`` (no noise; exact)."""
    x, u = np.asarray(x, dtype=np.float64), np.asarray(u, dtype=np.float64)
    heading = x[..., 2] + u[..., 0]
    return np.stack(
        [
            x[..., 0] + u[..., 1] * np.cos(heading),
            x[..., 1] + u[..., 1] * np.sin(heading),
            wrap_angle(heading + u[..., 2]),
        ],
        axis=-1,
    )


def sample_motion_model_odometry(
    x: ArrayLike,
    u: ArrayLike,
    alpha: ArrayLike,
    rng: np.random.Generator,
    *,
    noise: str | NoiseLaw = "normal",
    backwards: bool = False,
) -> F64:
    """Table 5.6: a sample of the pose after control ``u`` from each pose in ``x`` (N, 3)."""
    law = noise_law(noise)
    a = check_alpha(alpha, 4)
    x = np.asarray(x, dtype=np.float64)
    u = np.broadcast_to(np.asarray(u, dtype=np.float64), x.shape)
    v1, vt, v2 = odometry_variances(u, a, backwards)
    noisy = np.stack(
        [
            u[..., 0] - law.sample(v1, rng),
            u[..., 1] - law.sample(vt, rng),
            u[..., 2] - law.sample(v2, rng),
        ],
        axis=-1,
    )
    return apply_odometry_controls(x, noisy)


def signed_controls(u: ArrayLike) -> F64:
    """Controls with the translation signed: a motion whose first rotation points more than
    pi/2 away from the heading is driven in reverse, (rot1 - pi, -trans, rot2 + pi), the same
    pose reached. A robot backing out and one whose odometry noise flips a small step's
    direction are then a small residual apart, not a half turn."""
    c = np.array(u, dtype=np.float64)
    back = np.abs(c[..., 0]) > np.pi / 2
    c[..., 0] = np.where(back, wrap_angle(c[..., 0] - np.pi), c[..., 0])
    c[..., 1] = np.where(back, -c[..., 1], c[..., 1])
    c[..., 2] = np.where(back, wrap_angle(c[..., 2] + np.pi), c[..., 2])
    return c


def folded_controls(u: F64, hat: F64) -> tuple[F64, F64, NDArray[np.bool_]]:
    """The reading ``u`` and the hypothesis ``hat`` signed (:func:`signed_controls`), and where
    either is a pure rotation (translation below PURE_ROTATION: rot1 is 0 by convention, or the
    direction of a step that the noise alone made): there only the whole turn, rot1 + rot2, can
    be compared."""
    us, hs = signed_controls(u), signed_controls(hat)
    short = (np.abs(us[..., 1]) < PURE_ROTATION) | (np.abs(hs[..., 1]) < PURE_ROTATION)
    return us, hs, np.asarray(short)


def log_motion_model_odometry(
    x_t: ArrayLike,
    u: ArrayLike,
    x_prev: ArrayLike,
    alpha: ArrayLike,
    *,
    noise: str | NoiseLaw = "normal",
    backwards: bool = False,
    min_variance: float = 0.0,
    reading_scaled: bool = False,
) -> F64:
    """log p(x_t | u, x_prev): table 5.5 in log space, all three factors, angles wrapped.

    ``reading_scaled``: the variances scale with the odometry reading ``u``, not with the true
    motion: the density of what the sampler (table 5.6, the filter's motion update) draws, whose
    noise is sized by the reading. The two agree while the noise is small beside the motion.

    ``min_variance`` is added to every variance: the book's model gives a motion of zero
    a zero variance (a point mass), which data with finite precision cannot meet.

    With ``backwards`` (nav2's corrected differential model) the controls are compared signed
    (:func:`signed_controls`): reverse driving, and noise that flips a short step's direction,
    are not read as a half turn of rotation noise.
    """
    law = noise_law(noise)
    a = check_alpha(alpha, 4)
    u = np.asarray(u, dtype=np.float64)
    hat = odometry_controls(x_prev, x_t)
    short = None
    if backwards:
        u, hat, short = folded_controls(np.broadcast_to(u, hat.shape), hat)
    # the variances square the translation: its sign does not matter there
    v1, vt, v2 = (v + min_variance for v in odometry_variances(u if reading_scaled else hat, a, backwards))
    rotation = sum_log_factors(
        law.log_prob(wrap_angle(u[..., 0] - hat[..., 0]), v1),
        law.log_prob(wrap_angle(u[..., 2] - hat[..., 2]), v2),
    )
    if short is not None and short.any():
        # the whole turn carries both rotations' noise (exactly so for the normal law)
        turn = law.log_prob(wrap_angle(u[..., 0] + u[..., 2] - hat[..., 0] - hat[..., 2]), v1 + v2)
        rotation = np.where(short, turn, rotation)
    return sum_log_factors(rotation, law.log_prob(u[..., 1] - hat[..., 1], vt))


def sum_log_factors(*logs: F64) -> F64:
    """The log of a product of densities; any factor 0 makes it 0 (not inf * 0 = NaN)."""
    total = np.sum(np.stack(np.broadcast_arrays(*logs)), axis=0) if len(logs) > 1 else logs[0]
    zero = np.any(np.stack([np.isneginf(v) for v in np.broadcast_arrays(*logs)]), axis=0)
    with np.errstate(invalid="ignore"):
        return np.where(zero, -np.inf, total)


def motion_model_odometry(
    x_t: ArrayLike,
    u: ArrayLike,
    x_prev: ArrayLike,
    alpha: ArrayLike,
    *,
    noise: str | NoiseLaw = "normal",
    backwards: bool = False,
) -> F64:
    """p(x_t | u, x_prev) = p1 p2 p3 (table 5.5)."""
    return np.exp(log_motion_model_odometry(x_t, u, x_prev, alpha, noise=noise, backwards=backwards))


