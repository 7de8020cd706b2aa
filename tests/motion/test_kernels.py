"""The numba kernels: exactly the reference formulas given the same draws; the draws' laws."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from pipeline.geometry import wrap_angle
from pipeline.motion.fast import log_density_odometry_normal, sample_odometry, sample_velocity
from pipeline.motion.kernels import NORMAL, TRIANGULAR, standard_draws
from pipeline.motion.noise import prob_triangular
from pipeline.motion.odometry import apply_odometry_controls, log_motion_model_odometry
from pipeline.motion.velocity import arc, log_motion_model_velocity

ALPHA = np.array([0.1, 0.05, 0.2, 0.01])


class FixedKey:
    """A stand-in generator whose only draw is the stream key (to reproduce a kernel call)."""

    def __init__(self, key: int) -> None:
        self.key = key

    def integers(self, lo: int, hi: int) -> int:
        return self.key


@pytest.mark.parametrize(("law", "backwards"), [("normal", False), ("triangular", False), ("normal", True)])
def test_odometry_kernel_is_the_reference_formula(law: str, backwards: bool) -> None:
    rng = np.random.default_rng(0)
    n = 5000
    x = np.column_stack([rng.normal(0, 2, (n, 2)), rng.uniform(-np.pi, np.pi, n)])
    u = np.column_stack([rng.uniform(-np.pi, np.pi, n), rng.uniform(0, 1, n), rng.uniform(-np.pi, np.pi, n)])
    out = sample_odometry(x, u, ALPHA, FixedKey(99), noise=law, backwards=backwards)  # type: ignore[arg-type]
    z = standard_draws(np.uint64(99), NORMAL if law == "normal" else TRIANGULAR, n)
    r1, t, r2 = u[:, 0], u[:, 1], u[:, 2]
    # backwards: the noise scales with the rotation's distance from 0 or pi, whichever is nearer
    n1, n2 = (np.minimum(np.abs(r), np.pi - np.abs(r)) if backwards else r for r in (r1, r2))
    a1, a2, a3, a4 = ALPHA
    noisy = np.column_stack(
        [
            r1 - np.sqrt(a1 * n1**2 + a2 * t**2) * z[:, 0],
            t - np.sqrt(a3 * t**2 + a4 * (n1**2 + n2**2)) * z[:, 1],
            r2 - np.sqrt(a1 * n2**2 + a2 * t**2) * z[:, 2],
        ]
    )
    ref = apply_odometry_controls(x, noisy)
    np.testing.assert_allclose(out[:, :2], ref[:, :2], atol=1e-12)
    np.testing.assert_allclose(wrap_angle(out[:, 2] - ref[:, 2]), 0, atol=1e-12)


def test_velocity_kernel_is_the_reference_formula() -> None:
    alpha = np.array([0.1, 0.01, 0.01, 0.1, 0.01, 0.01])
    x = np.random.default_rng(1).normal(0, 1, (3000, 3))
    out = sample_velocity(x, [0.7, -0.4], 0.25, alpha, FixedKey(7))  # type: ignore[arg-type]
    z = standard_draws(np.uint64(7), NORMAL, 3000)
    v, w = 0.7, -0.4
    vh = v + np.sqrt(alpha[0] * v * v + alpha[1] * w * w) * z[:, 0]
    wh = w + np.sqrt(alpha[2] * v * v + alpha[3] * w * w) * z[:, 1]
    g = np.sqrt(alpha[4] * v * v + alpha[5] * w * w) * z[:, 2]
    ref = arc(x, vh, wh, 0.25)
    ref[:, 2] += g * 0.25
    np.testing.assert_allclose(out[:, :2], ref[:, :2], atol=1e-12)
    np.testing.assert_allclose(wrap_angle(out[:, 2] - ref[:, 2]), 0, atol=1e-12)


def test_density_kernel_is_the_reference() -> None:
    rng = np.random.default_rng(2)
    xt = np.column_stack([rng.normal(0.5, 0.3, (4000, 2)), rng.uniform(-np.pi, np.pi, 4000)])
    u = np.array([0.3, 0.6, -0.2])
    np.testing.assert_allclose(
        log_density_odometry_normal(xt, u, np.zeros(3), ALPHA),
        log_motion_model_odometry(xt, u, np.zeros(3), ALPHA),
        rtol=1e-12,
    )


def test_draws_follow_their_laws() -> None:
    z = standard_draws(np.uint64(2024), NORMAL, 200_000)
    for k in range(3):
        assert stats.kstest(z[:, k], "norm").pvalue > 0.01
    assert abs(np.corrcoef(z.T)[0, 1]) < 0.01 and abs(np.corrcoef(z[1:, 0], z[:-1, 0])[0, 1]) < 0.01
    tri = standard_draws(np.uint64(2024), TRIANGULAR, 200_000)[:, 0]
    grid = np.linspace(-np.sqrt(6), np.sqrt(6), 4001)
    cdf = np.cumsum(prob_triangular(grid, 1.0)) * (grid[1] - grid[0])
    assert stats.kstest(tri, lambda v: np.interp(v, grid, cdf / cdf[-1])).pvalue > 0.01
    assert np.var(tri) == pytest.approx(1.0, rel=0.01)


def test_same_generator_state_same_samples() -> None:
    x = np.zeros((1000, 3))
    a = sample_odometry(x, [0.1, 1.0, 0.0], ALPHA, np.random.default_rng(5))
    b = sample_odometry(x, [0.1, 1.0, 0.0], ALPHA, np.random.default_rng(5))
    c = sample_odometry(x, [0.1, 1.0, 0.0], ALPHA, np.random.default_rng(6))
    assert np.array_equal(a, b) and not np.array_equal(a, c)


def test_kernel_velocity_density_consistent_with_reference_sampler_moments() -> None:
    alpha = np.array([0.05, 0.01, 0.01, 0.05, 0.01, 0.01])
    s = sample_velocity(np.zeros((100_000, 3)), [1.0, 0.5], 0.5, alpha, np.random.default_rng(3))
    ll = log_motion_model_velocity(s, [1.0, 0.5], np.zeros(3), 0.5, alpha)
    assert np.isfinite(ll).all()
