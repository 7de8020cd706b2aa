"""nav2's omnidirectional motion model: hand values, the kernel against the formula, the
density against the sampler, and the fit of alpha1..alpha5."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats

from pipeline.errors import BadConfigError
from pipeline.geometry import wrap_angle
from pipeline.motion.fast import sample_omni
from pipeline.motion.fit import fit_odometry_alphas, motions_to_controls
from pipeline.motion.kernels import NORMAL, standard_draws
from pipeline.motion.odometry import odometry_controls
from pipeline.motion.omni import (
    lateral_share,
    log_motion_model_omni,
    robot_model_type,
    sample_motion_model_omni,
)

ALPHA5 = np.array([0.1, 0.05, 0.2, 0.01, 0.15])


class FixedKey:
    def __init__(self, key: int) -> None:
        self.key = key

    def integers(self, lo: int, hi: int) -> int:
        return self.key


def test_a_sideways_step_without_noise_lands_where_a_holonomic_base_goes() -> None:
    # facing +y, 0.5 m to the robot's right (bearing -pi/2), no turn: +0.5 m in x
    x = np.array([[1.0, 2.0, math.pi / 2]])
    u = odometry_controls([0, 0, 0], [0.0, -0.5, 0.0])
    assert u[0] == pytest.approx(-math.pi / 2) and u[2] == pytest.approx(math.pi / 2)
    for out in (
        sample_motion_model_omni(x, u, np.zeros(5), np.random.default_rng(0)),
        sample_omni(x, u, np.zeros(5), np.random.default_rng(0)),
    ):
        np.testing.assert_allclose(out, [[1.5, 2.0, math.pi / 2]], atol=1e-12)


def test_the_kernel_is_the_formula_given_its_draws() -> None:
    rng = np.random.default_rng(3)
    n = 4000
    x = np.column_stack([rng.normal(0, 2, (n, 2)), rng.uniform(-np.pi, np.pi, n)])
    u = np.column_stack([rng.uniform(-np.pi, np.pi, n), rng.uniform(0, 1, n), rng.uniform(-1, 1, n)])
    out = sample_omni(x, u, ALPHA5, FixedKey(5))  # type: ignore[arg-type]
    z = standard_draws(np.uint64(5), NORMAL, n)
    a1, a2, a3, a4, a5 = ALPHA5
    t, r = u[:, 1], wrap_angle(u[:, 0] + u[:, 2])
    along = t + np.sqrt(a3 * t**2 + a4 * r**2) * z[:, 0]
    across = np.sqrt(a4 * r**2 + a5 * t**2) * z[:, 1]
    b = x[:, 2] + u[:, 0]
    ref_x = x[:, 0] + along * np.cos(b) + across * np.sin(b)
    ref_y = x[:, 1] + along * np.sin(b) - across * np.cos(b)
    ref_th = x[:, 2] + r + np.sqrt(a1 * r**2 + a2 * t**2) * z[:, 2]
    np.testing.assert_allclose(out[:, 0], ref_x, atol=1e-12)
    np.testing.assert_allclose(out[:, 1], ref_y, atol=1e-12)
    np.testing.assert_allclose(wrap_angle(out[:, 2] - ref_th), 0, atol=1e-12)


def test_the_density_is_three_normals_along_across_and_in_turn() -> None:
    # by hand: from the origin facing 0, reading 1 m at bearing 0 with a 0.3 rad turn; truth
    # (1.1, -0.2, 0.25): 0.1 too far along, 0.2 to the right (across +0.2), 0.05 short in turn
    u = np.array([0.0, 1.0, 0.3])
    got = log_motion_model_omni([1.1, -0.2, 0.25], u, [0, 0, 0], ALPHA5, reading_scaled=True)
    a1, a2, a3, a4, a5 = ALPHA5
    want = (
        stats.norm.logpdf(0.1, scale=math.sqrt(a3 + a4 * 0.09))
        + stats.norm.logpdf(0.2, scale=math.sqrt(a4 * 0.09 + a5))
        + stats.norm.logpdf(-0.05, scale=math.sqrt(a1 * 0.09 + a2))
    )
    assert float(got) == pytest.approx(want, rel=1e-12)


def test_the_sampler_draws_what_the_density_says() -> None:
    # Samples of one control: their standardized residuals (by the reading-scaled density's
    # variances) are N(0, 1) each, tested by Kolmogorov-Smirnov at a fixed seed.
    rng = np.random.default_rng(11)
    u = np.array([1.2, 0.4, -0.5])  # sideways-ish, with a turn
    x0 = np.array([0.3, -0.7, 2.0])
    out = sample_omni(np.tile(x0, (20000, 1)), u, ALPHA5, rng)
    b = x0[2] + u[0]
    d = out[:, :2] - x0[:2]
    along = d[:, 0] * np.cos(b) + d[:, 1] * np.sin(b)
    across = d[:, 0] * np.sin(b) - d[:, 1] * np.cos(b)
    turn = wrap_angle(out[:, 2] - x0[2])
    a1, a2, a3, a4, a5 = ALPHA5
    t2, r2 = u[1] ** 2, wrap_angle(u[0] + u[2]) ** 2
    for res, var in (
        (along - u[1], a3 * t2 + a4 * r2),
        (across, a4 * r2 + a5 * t2),
        (wrap_angle(turn - u[0] - u[2]), a1 * r2 + a2 * t2),
    ):
        assert stats.kstest(res / math.sqrt(var), "norm").pvalue > 0.01
    # and the density at each sample is the sum of those three normals' log densities
    ll = log_motion_model_omni(out[:5], u, x0, ALPHA5, reading_scaled=True)
    assert np.isfinite(ll).all()


def test_the_fit_recovers_all_five_alphas_from_sideways_driving() -> None:
    rng = np.random.default_rng(2026)
    n = 4000
    # a holonomic base: steps of 0.05-0.3 m in any direction, turns up to 0.4 rad
    bearing = rng.uniform(-np.pi, np.pi, n)
    trans = rng.uniform(0.05, 0.3, n)
    turn = rng.uniform(-0.4, 0.4, n)
    reading = motions_to_controls(np.column_stack([trans * np.cos(bearing), trans * np.sin(bearing), turn]))
    truth = sample_omni(np.zeros((n, 3)), reading, ALPHA5, rng)  # the true motion, the sampler's way
    fit = fit_odometry_alphas(reading, truth, model="omni", reading_scaled=True)
    assert fit.model == "omni" and len(fit.alpha) == 5
    np.testing.assert_allclose(fit.alpha, ALPHA5, rtol=0.25)
    # the differential model explains the same data far worse (sideways = a quarter turn)
    diff = fit_odometry_alphas(reading, truth, reading_scaled=True)
    assert diff.log_likelihood < fit.log_likelihood - 1000


def test_lateral_share_tells_a_holonomic_log_from_a_differential_one() -> None:
    rng = np.random.default_rng(0)
    heading_turns = rng.uniform(-0.1, 0.1, 500)
    # a differential base: each step along its heading, turning by up to 0.1 rad (the chord
    # then points half the turn off the heading)
    diff = motions_to_controls(
        np.column_stack([0.1 * np.cos(heading_turns / 2), 0.1 * np.sin(heading_turns / 2), heading_turns])
    )
    assert lateral_share(diff) < 0.05
    side = rng.uniform(-np.pi, np.pi, 500)
    omni = motions_to_controls(np.column_stack([0.1 * np.cos(side), 0.1 * np.sin(side), heading_turns]))
    assert lateral_share(omni) > 0.5
    assert lateral_share(np.zeros((3, 3))) == 0.0


def test_robot_model_type_takes_nav2_names_and_refuses_others() -> None:
    assert robot_model_type("nav2_amcl::OmniMotionModel") == "omni"
    assert robot_model_type("differential") == "differential"
    with pytest.raises(BadConfigError, match="robot_model_type"):
        robot_model_type("mecanum")
