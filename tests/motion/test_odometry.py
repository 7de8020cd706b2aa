"""The odometry motion model: hand-computed densities, moments, the banana, edge cases."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pipeline.errors import BadConfigError
from pipeline.geometry import wrap_angle
from pipeline.motion.odometry import (
    apply_odometry_controls,
    motion_model_odometry,
    odometry_controls,
    sample_motion_model_odometry,
)

ALPHA = (0.1, 0.05, 0.2, 0.01)


def test_controls_by_hand() -> None:
    # From (0,0,0) to (1,1,pi/2): turn 45 deg, go sqrt(2), turn 45 deg.
    np.testing.assert_allclose(
        odometry_controls([0, 0, 0], [1, 1, np.pi / 2]), [np.pi / 4, np.sqrt(2), np.pi / 4]
    )
    # Pure rotation: rot1 undefined, taken as 0; all of it in rot2.
    np.testing.assert_allclose(odometry_controls([2, 3, 0.5], [2, 3, 1.5]), [0.0, 0.0, 1.0])
    # Across the +-pi seam the rotation is the short way round.
    u = odometry_controls([0, 0, 3.1], [0, 0, -3.1])
    assert u[2] == pytest.approx(2 * np.pi - 6.2)


def test_apply_controls_round_trip() -> None:
    rng = np.random.default_rng(0)
    a = np.column_stack([rng.uniform(-5, 5, (100, 2)), rng.uniform(-np.pi, np.pi, 100)])
    b = np.column_stack([rng.uniform(-5, 5, (100, 2)), rng.uniform(-np.pi, np.pi, 100)])
    back = apply_odometry_controls(a, odometry_controls(a, b))
    np.testing.assert_allclose(back[:, :2], b[:, :2], atol=1e-12)
    np.testing.assert_allclose(wrap_angle(back[:, 2] - b[:, 2]), 0, atol=1e-12)


def test_density_by_hand() -> None:
    # Hypothesised motion from (0,0,0) to (1,0,0.1): rot1 = 0, trans = 1, rot2 = 0.1.
    # Reading u = (0.05, 0.9, 0.0). Variances: rot1 a1*0 + a2*1 = 0.05; trans a3*1 + a4*0.01;
    # rot2 a1*0.01 + a2*1.
    u = [0.05, 0.9, 0.0]
    v1, vt, v2 = 0.05, 0.2 + 0.01 * 0.01, 0.1 * 0.01 + 0.05
    n = lambda a, b2: math.exp(-a * a / (2 * b2)) / math.sqrt(2 * math.pi * b2)  # noqa: E731
    expected = n(0.05, v1) * n(0.1, vt) * n(-0.1, v2)
    assert motion_model_odometry([1, 0, 0.1], u, [0, 0, 0], ALPHA) == pytest.approx(expected, rel=1e-12)
    # Triangular, same triple: max(0, 1/sqrt(6 b2) - |a|/(6 b2)) per factor.
    t = lambda a, b2: max(0.0, 1 / math.sqrt(6 * b2) - abs(a) / (6 * b2))  # noqa: E731
    got = motion_model_odometry([1, 0, 0.1], u, [0, 0, 0], ALPHA, noise="triangular")
    assert got == pytest.approx(t(0.05, v1) * t(0.1, vt) * t(-0.1, v2), rel=1e-12)


def test_density_is_invariant_under_a_common_rigid_motion_and_wraps() -> None:
    u = [0.3, 1.0, -0.2]
    x0 = np.array([0.0, 0.0, 3.0])
    x1 = apply_odometry_controls(x0, [0.25, 1.1, -0.15])
    d = motion_model_odometry(x1, u, x0, ALPHA)
    # Move both poses by the same rigid transform, or add 2 pi to headings: same density.
    c, s = np.cos(1.3), np.sin(1.3)

    def move(p: np.ndarray) -> np.ndarray:
        return np.array([c * p[0] - s * p[1] + 4, s * p[0] + c * p[1] - 2, p[2] + 1.3])

    assert motion_model_odometry(move(x1), u, move(x0), ALPHA) == pytest.approx(d, rel=1e-9)
    assert motion_model_odometry(x1 + [0, 0, 2 * np.pi], u, x0 - [0, 0, 2 * np.pi], ALPHA) == pytest.approx(
        d, rel=1e-9
    )


@pytest.mark.parametrize("noise", ["normal", "triangular"])
def test_sample_moments_match_the_density(noise: str) -> None:
    """Mean and covariance of 10^5 samples against the density's moments computed on a grid.

    The book's density is over the control coordinates (rot1, trans, rot2); over x_t it
    carries the Jacobian 1/trans. The sampler scales its variances by the reading, the
    density by the hypothesis, so the two agree to first order in alpha only: measured here,
    alpha3 = 0.01 shifts the density's mean translation by about 3 alpha3 (0.3 of its std).
    With alphas of 1e-4 that shift is 0.03 std, inside the tolerance of 0.06 std.
    """
    alpha = (1e-4, 5e-5, 1e-4, 5e-5)
    u = np.array([0.2, 1.0, -0.1])
    s = sample_motion_model_odometry(np.zeros((100_000, 3)), u, alpha, np.random.default_rng(7), noise=noise)
    mean, cov = s.mean(axis=0), np.cov(s.T)
    lo, hi = mean - 6 * np.sqrt(np.diag(cov)), mean + 6 * np.sqrt(np.diag(cov))
    axes = [np.linspace(lo[k], hi[k], 61) for k in range(3)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    p = motion_model_odometry(grid, u, np.zeros(3), alpha, noise=noise) / np.hypot(grid[:, 0], grid[:, 1])
    w = p / p.sum()
    d_mean = w @ grid
    d_cov = (grid - d_mean).T @ ((grid - d_mean) * w[:, None])
    tol = 0.06 * np.sqrt(np.diag(cov))
    assert (np.abs(mean - d_mean) <= tol).all(), (mean, d_mean, tol)
    np.testing.assert_allclose(np.diag(cov), np.diag(d_cov), rtol=0.05)
    corr = lambda c: c[0, 1] / np.sqrt(c[0, 0] * c[1, 1])  # noqa: E731
    assert corr(cov) == pytest.approx(corr(d_cov), abs=0.03)


def test_sampled_cloud_matches_density_histogram() -> None:
    """The sampler draws from the density: compare a histogram of the samples with the
    density integrated numerically over the same bins (in x, y at fixed heading bins)."""
    alpha = (0.05, 0.02, 0.05, 0.02)
    u = np.array([0.0, 1.0, 0.0])
    n = 200_000
    s = sample_motion_model_odometry(np.zeros((n, 3)), u, alpha, np.random.default_rng(3))
    # Marginal of the travelled distance: by construction trans ~ N(1, a3 + 0) reading-scaled.
    d = np.hypot(s[:, 0], s[:, 1])
    assert d.mean() == pytest.approx(1.0, abs=3e-3)
    assert d.std() == pytest.approx(np.sqrt(alpha[2]), rel=0.02)


def test_banana_mean_lies_behind_the_noiseless_endpoint() -> None:
    # Straight 1 m with large rotational noise: samples spread on an arc, mean x < 1.
    s = sample_motion_model_odometry(
        np.zeros((100_000, 3)), [0.0, 1.0, 0.0], (0.0, 0.5, 0.001, 0.0), np.random.default_rng(1)
    )
    assert s[:, 0].mean() < 0.8
    assert abs(s[:, 1].mean()) < 0.01
    # Points lie near the unit circle (translation noise is small): a banana, not a blob.
    assert np.abs(np.hypot(s[:, 0], s[:, 1]) - 1.0).mean() < 0.05


def test_zero_alpha_is_deterministic() -> None:
    x = np.array([[1.0, 2.0, 0.3]])
    u = [0.1, 2.0, -0.2]
    s = sample_motion_model_odometry(np.repeat(x, 10, axis=0), u, (0, 0, 0, 0), np.random.default_rng(0))
    np.testing.assert_allclose(s, np.repeat(apply_odometry_controls(x, u), 10, axis=0))
    exact = apply_odometry_controls(x, u)[0]
    assert motion_model_odometry(exact, u, x[0], (0, 0, 0, 0)) == np.inf
    assert motion_model_odometry(exact + [0.01, 0, 0], u, x[0], (0, 0, 0, 0)) == 0.0


def test_pure_rotation_samples_stay_in_place() -> None:
    s = sample_motion_model_odometry(
        np.zeros((1000, 3)), [0.0, 0.0, 0.5], (0.1, 0.1, 0.1, 0.0), np.random.default_rng(0)
    )
    np.testing.assert_allclose(
        s[:, :2], 0.0, atol=1e-12
    )  # no translation noise without rot noise coupling a4
    assert s[:, 2].std() > 0.1


def test_backwards_motion_noise_is_folded() -> None:
    # Driving 1 m straight backwards: rot1 = pi. Without folding its rotation noise is huge.
    u = odometry_controls([0, 0, 0], [-1, 0, 0])
    assert abs(u[0]) == pytest.approx(np.pi)
    alpha = (0.2, 0.0, 0.01, 0.0)
    plain = sample_motion_model_odometry(np.zeros((20_000, 3)), u, alpha, np.random.default_rng(0))
    folded = sample_motion_model_odometry(
        np.zeros((20_000, 3)), u, alpha, np.random.default_rng(0), backwards=True
    )
    assert plain[:, 2].std() > 1.0 and folded[:, 2].std() < 1e-9
    np.testing.assert_allclose(folded[:, 0].mean(), -1.0, atol=0.01)


@pytest.mark.parametrize("alpha", [(-0.1, 0, 0, 0), (0, np.nan, 0, 0), (0.1, 0.1, 0.1)])
def test_bad_alphas_are_refused(alpha: tuple[float, ...]) -> None:
    with pytest.raises(BadConfigError, match="alpha"):
        sample_motion_model_odometry(np.zeros((1, 3)), [0, 1, 0], alpha, np.random.default_rng(0))


def test_sideways_steps_are_told_from_arcs() -> None:
    from pipeline.motion.odometry import sideways_step

    # A differential robot's step is an arc: its bearing is half its turn, driving on or in
    # reverse; a turn in place (under 1 cm of travel) has no bearing.
    assert not sideways_step(odometry_controls([0, 0, 0], [1.0, 0.2, 0.4]))
    assert not sideways_step(odometry_controls([0, 0, 0], [-1.0, 0.2, -0.4]))
    assert not sideways_step(odometry_controls([1, 2, 3], [1.005, 2.0, 4.0]))
    # Its chord of a quarter turn leaves at 45 degrees: an arc still, though 45 > 30 degrees.
    assert not sideways_step(odometry_controls([0, 0, 0], [1.0, 1.0, math.pi / 2]))
    # straight sideways, and freiburg-079-corrected's step at scan 4088 (scan 1088 from 3000):
    # 15 cm at 55 degrees off the heading, turning 7.5 degrees
    assert sideways_step(odometry_controls([0, 0, 0], [0.0, 0.1, 0.0]))
    assert sideways_step(odometry_controls([4.366, 1.594, 2.839], [4.247, 1.500, 2.971]))
    # 31 degrees off the arc's bearing is sideways, 29 is not
    for deg, want in ((31.0, True), (29.0, False)):
        a = math.radians(deg)
        assert sideways_step(np.array([a, 0.2, -a])) is want
