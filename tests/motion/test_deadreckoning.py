"""Dead reckoning: exact for odometry controls, exact arcs for velocity controls."""

from __future__ import annotations

import numpy as np

from pipeline.geometry import wrap_angle
from pipeline.motion.deadreckoning import integrate_odometry, integrate_velocity
from pipeline.motion.odometry import odometry_controls
from pipeline.motion.velocity import arc, velocity_controls


def test_odometry_controls_reproduce_the_trail() -> None:
    rng = np.random.default_rng(0)
    trail = np.cumsum(rng.normal(0, 0.3, (200, 3)), axis=0)
    trail[:, 2] = wrap_angle(trail[:, 2])
    u = odometry_controls(trail[:-1], trail[1:])
    back = integrate_odometry(trail[0], u)
    np.testing.assert_allclose(back[:, :2], trail[:, :2], atol=1e-9)
    np.testing.assert_allclose(wrap_angle(back[:, 2] - trail[:, 2]), 0, atol=1e-9)


def test_velocity_circle_closes() -> None:
    # 100 steps of (v, w) = (1, 2 pi / 10) for 0.1 s: exactly one full circle, back at the start.
    n = 100
    poses = integrate_velocity([1.0, 2.0, 0.5], np.ones(n), np.full(n, 2 * np.pi / 10), np.full(n, 0.1))
    np.testing.assert_allclose(poses[-1], [1.0, 2.0, 0.5], atol=1e-9)
    np.testing.assert_allclose(poses[1], arc([1.0, 2.0, 0.5], 1.0, 2 * np.pi / 10, 0.1), atol=1e-12)


def test_velocity_controls_with_gamma_reproduce_any_trail() -> None:
    rng = np.random.default_rng(1)
    trail = np.cumsum(rng.normal(0, 0.2, (100, 3)), axis=0)
    dt = rng.uniform(0.05, 0.2, 99)
    c = velocity_controls(trail[:-1], trail[1:], dt)
    back = integrate_velocity(trail[0], c[:, 0], c[:, 1], dt, c[:, 2])
    np.testing.assert_allclose(back[:, :2], trail[:, :2], atol=1e-9)
    np.testing.assert_allclose(wrap_angle(back[:, 2] - trail[:, 2]), 0, atol=1e-9)
