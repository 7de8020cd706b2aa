"""The omnidirectional odometry model: nav2_amcl's ``OmniMotionModel`` (``robot_model_type``).

A holonomic base (mecanum or omni wheels) moves sideways as readily as forwards, so the
differential model's decomposition into rot1, trans, rot2 calls a sideways step a quarter
turn of rotation noise. Here the reading's motion is a translation ``trans`` along a bearing
(the direction of travel in the robot frame, the controls' ``rot1``) and a turn ``rot``
(rot1 + rot2), and the noise is three independent terms, with variances

    trans along the bearing:   alpha3 trans^2 + alpha4 rot^2
    strafe across the bearing: alpha4 rot^2 + alpha5 trans^2
    rot:                       alpha1 rot^2 + alpha2 trans^2

nav2's names and meaning, so alpha1..alpha5 paste into an amcl configuration and back. The
bearing is taken from the reading, so a robot driving backwards (bearing pi) is no special case.
The controls are the same (rot1, trans, rot2) as the differential model's.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pipeline.geometry import wrap_angle
from pipeline.motion.noise import NoiseLaw, noise_law
from pipeline.motion.odometry import PURE_ROTATION, check_alpha, odometry_controls, sum_log_factors

F64 = NDArray[np.float64]

#: nav2's ``robot_model_type`` values and ours.
ROBOT_MODEL_TYPES = {
    "differential": "differential",
    "omni": "omni",
    "nav2_amcl::DifferentialMotionModel": "differential",
    "nav2_amcl::OmniMotionModel": "omni",
}
NAV2_ROBOT_MODEL_TYPE = {"differential": "nav2_amcl::DifferentialMotionModel", "omni": "nav2_amcl::OmniMotionModel"}

#: A step is sideways when its direction is this far off its mean heading (rad).
SIDEWAYS = math.radians(30)
#: A log that drives sideways for more than this share of its translation is taken for a
#: holonomic base (``robot_model_type = "auto"``).
LATERAL_SHARE_OMNI = 0.2


def omni_variances(u: F64, alpha: F64) -> tuple[F64, F64, F64]:
    """(trans, strafe, rot) variances of the motion ``u`` (rot1, trans, rot2)."""
    a1, a2, a3, a4, a5 = alpha
    t2 = u[..., 1] * u[..., 1]
    rot = wrap_angle(u[..., 0] + u[..., 2])
    r2 = rot * rot
    return a3 * t2 + a4 * r2, a4 * r2 + a5 * t2, a1 * r2 + a2 * t2


def sample_motion_model_omni(
    x: ArrayLike, u: ArrayLike, alpha: ArrayLike, rng: np.random.Generator, *, noise: str | NoiseLaw = "normal"
) -> F64:
    """A sample of the pose after control ``u`` from each pose in ``x`` (N, 3), nav2's omni model."""
    law = noise_law(noise)
    a = check_alpha(alpha, 5)
    x = np.asarray(x, dtype=np.float64)
    u = np.broadcast_to(np.asarray(u, dtype=np.float64), x.shape)
    vt, vs, vr = omni_variances(u, a)
    trans = u[..., 1] + law.sample(vt, rng)
    strafe = law.sample(vs, rng)
    rot = wrap_angle(u[..., 0] + u[..., 2]) + law.sample(vr, rng)
    b = x[..., 2] + u[..., 0]
    c, s = np.cos(b), np.sin(b)
    return np.stack(
        [x[..., 0] + trans * c + strafe * s, x[..., 1] + trans * s - strafe * c, wrap_angle(x[..., 2] + rot)],
        axis=-1,
    )


def log_motion_model_omni(
    x_t: ArrayLike,
    u: ArrayLike,
    x_prev: ArrayLike,
    alpha: ArrayLike,
    *,
    noise: str | NoiseLaw = "normal",
    min_variance: float = 0.0,
    reading_scaled: bool = False,
) -> F64:
    """log p(x_t | u, x_prev) of the omni model: the true displacement resolved along and
    across the reading's bearing (a rotation: no Jacobian), and the true turn, against the
    reading. ``reading_scaled``: the variances scale with the reading (what the sampler
    draws), else with the true motion (as the book's table 5.5). ``min_variance`` is added to
    every variance (a motion of zero has none)."""
    law = noise_law(noise)
    a = check_alpha(alpha, 5)
    xt, xp = np.asarray(x_t, dtype=np.float64), np.asarray(x_prev, dtype=np.float64)
    u = np.broadcast_to(np.asarray(u, dtype=np.float64), np.broadcast_shapes(xt.shape, xp.shape))
    dx, dy = xt[..., 0] - xp[..., 0], xt[..., 1] - xp[..., 1]
    b = xp[..., 2] + u[..., 0]
    c, s = np.cos(b), np.sin(b)
    along, across = dx * c + dy * s, dx * s - dy * c
    turn = wrap_angle(xt[..., 2] - xp[..., 2])
    if reading_scaled:
        sized = u
    else:
        trans = np.hypot(dx, dy)
        sized = np.stack([np.zeros_like(turn), trans, turn], axis=-1)
    vt, vs, vr = (v + min_variance for v in omni_variances(sized, a))
    return sum_log_factors(
        law.log_prob(along - u[..., 1], vt),
        law.log_prob(across, vs),
        law.log_prob(wrap_angle(turn - u[..., 0] - u[..., 2]), vr),
    )


def lateral_share(u: ArrayLike) -> float:
    """The share of the odometry's translation driven sideways: in steps whose direction is more
    than :data:`SIDEWAYS` off the step's mean heading (rot1 against half the turn: a
    differential base's arc is a chord along it), forwards or backwards alike. A differential
    base: the jitter of its odometry (a corrected log's, up to a few percent); a holonomic one
    driven sideways: far more. 0 for a log that never moves."""
    c = np.asarray(u, dtype=np.float64).reshape(-1, 3)
    c = c[np.isfinite(c).all(axis=1) & (c[:, 1] >= PURE_ROTATION)]
    total = float(c[:, 1].sum())
    if total <= 0:
        return 0.0
    off = np.abs(wrap_angle(0.5 * (c[:, 0] - c[:, 2])))
    off = np.minimum(off, np.pi - off)
    return float(c[off > SIDEWAYS, 1].sum() / total)


def odometry_steps(odom: ArrayLike, *, min_step: float = 0.05) -> F64:
    """Controls between successive odometry poses at least ``min_step`` m apart (a log at
    a high rate moves millimetres a message, whose direction is quantization)."""
    o = np.asarray(odom, dtype=np.float64).reshape(-1, 3)
    o = o[np.isfinite(o).all(axis=1)]
    keys = [0] if o.shape[0] else []
    for i in range(1, o.shape[0]):
        if math.hypot(o[i, 0] - o[keys[-1], 0], o[i, 1] - o[keys[-1], 1]) >= min_step:
            keys.append(i)
    k = o[keys]
    return odometry_controls(k[:-1], k[1:]) if k.shape[0] > 1 else np.zeros((0, 3))


def robot_model_for(setting: str, controls: ArrayLike) -> tuple[str, float]:
    """The model for ``setting`` (``auto`` or one of :data:`ROBOT_MODEL_TYPES`) and the
    controls' :func:`lateral_share`: ``auto`` takes ``omni`` above :data:`LATERAL_SHARE_OMNI`."""
    share = lateral_share(controls)
    if setting == "auto":
        return ("omni" if share > LATERAL_SHARE_OMNI else "differential"), share
    return robot_model_type(setting), share


def choose_robot_model(setting: str, odom: ArrayLike) -> tuple[str, float]:
    """:func:`robot_model_for` the steps of at least 5 cm of a trail of odometry poses (N, 3)."""
    return robot_model_for(setting, odometry_steps(odom))


def robot_model_type(name: str) -> str:
    """``differential`` or ``omni`` for one of :data:`ROBOT_MODEL_TYPES` (nav2's names too)."""
    from pipeline.errors import BadConfigError

    if name not in ROBOT_MODEL_TYPES:
        raise BadConfigError(
            f"motion robot_model_type = {name!r}: expected auto, {', '.join(ROBOT_MODEL_TYPES)}"
        )
    return ROBOT_MODEL_TYPES[name]
