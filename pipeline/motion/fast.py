"""Fast paths of the motion models: the numba kernels of :mod:`pipeline.motion.kernels`.

They follow the same laws as the numpy reference functions in :mod:`pipeline.motion.odometry`
and :mod:`pipeline.motion.velocity` (tested exactly given the same draws, and statistically),
with noise from a counter-based stream keyed by one integer drawn from the caller's
generator: reproducible for a seed, whatever the number of cores.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pipeline.motion.noise import NoiseLaw, noise_law
from pipeline.motion.odometry import PURE_ROTATION, check_alpha
from pipeline.motion.velocity import _check_dt

F64 = NDArray[np.float64]


def _law_code(law: NoiseLaw) -> int:
    from pipeline.motion.kernels import NORMAL, TRIANGULAR

    return {"normal": NORMAL, "triangular": TRIANGULAR}[law.name]


def draw_key(rng: np.random.Generator) -> np.uint64:
    """The stream key of one kernel call, drawn from the caller's generator."""
    return np.uint64(rng.integers(0, 2**63 - 1))


def sample_odometry(
    x: ArrayLike,
    u: ArrayLike,
    alpha: ArrayLike,
    rng: np.random.Generator,
    *,
    noise: str | NoiseLaw = "normal",
    backwards: bool = False,
) -> F64:
    """Table 5.6 for every particle in x (N, 3); u is one control (3,) or one per particle.
    ``backwards``: reverse driving gets forward-sized rotation noise (as
    :func:`pipeline.motion.odometry.sample_motion_model_odometry`)."""
    from pipeline.motion.kernels import odometry_sample

    law = noise_law(noise)
    a = check_alpha(alpha, 4)
    x = np.ascontiguousarray(x, dtype=np.float64)
    uu = np.ascontiguousarray(np.asarray(u, dtype=np.float64).reshape(-1, 3))
    out = np.empty_like(x)
    odometry_sample(x, uu, a, draw_key(rng), _law_code(law), backwards, out)
    return out


def sample_omni(
    x: ArrayLike, u: ArrayLike, alpha: ArrayLike, rng: np.random.Generator, *, noise: str | NoiseLaw = "normal"
) -> F64:
    """nav2's omni model (:func:`pipeline.motion.omni.sample_motion_model_omni`) for every
    particle in x (N, 3); u is one control (3,) or one per particle; alpha1..alpha5."""
    from pipeline.motion.kernels import omni_sample

    law = noise_law(noise)
    a = check_alpha(alpha, 5)
    x = np.ascontiguousarray(x, dtype=np.float64)
    uu = np.ascontiguousarray(np.asarray(u, dtype=np.float64).reshape(-1, 3))
    out = np.empty_like(x)
    omni_sample(x, uu, a, draw_key(rng), _law_code(law), out)
    return out


def sample_velocity(
    x: ArrayLike,
    u: ArrayLike,
    dt: float,
    alpha: ArrayLike,
    rng: np.random.Generator,
    *,
    noise: str | NoiseLaw = "normal",
) -> F64:
    """Table 5.3 for every particle in x (N, 3), one control u = (v, w) over dt."""
    from pipeline.motion.kernels import velocity_sample

    law = noise_law(noise)
    a = check_alpha(alpha, 6)
    d = float(_check_dt(dt))
    x = np.ascontiguousarray(x, dtype=np.float64)
    out = np.empty_like(x)
    velocity_sample(x, np.asarray(u, dtype=np.float64).reshape(2), d, a, draw_key(rng), _law_code(law), out)
    return out


def log_density_odometry_normal(x_t: ArrayLike, u: ArrayLike, x_prev: ArrayLike, alpha: ArrayLike) -> F64:
    """log p(x_t | u, x_prev) for N pose pairs, normal noise."""
    from pipeline.motion.kernels import odometry_log_density_normal

    a = check_alpha(alpha, 4)
    xt = np.ascontiguousarray(x_t, dtype=np.float64).reshape(-1, 3)
    xp = np.ascontiguousarray(np.broadcast_to(np.asarray(x_prev, dtype=np.float64), xt.shape))
    out = np.empty(xt.shape[0])
    odometry_log_density_normal(xt, np.asarray(u, dtype=np.float64).reshape(3), xp, a, PURE_ROTATION, out)
    return out
