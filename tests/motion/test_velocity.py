"""The velocity motion model: exact arcs, the w -> 0 limit, the book's circle, moments."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pipeline.errors import BadConfigError
from pipeline.geometry import wrap_angle
from pipeline.motion.velocity import (
    arc,
    motion_model_velocity,
    sample_motion_model_velocity,
    velocity_controls,
)

ALPHA6 = (0.1, 0.01, 0.01, 0.1, 0.01, 0.01)


def test_arc_by_hand() -> None:
    # v = pi/2, w = pi/2 for 1 s from the origin: a quarter circle of radius 1 to (1, 1, pi/2).
    np.testing.assert_allclose(arc([0, 0, 0], np.pi / 2, np.pi / 2, 1.0), [1, 1, np.pi / 2], atol=1e-12)
    # The book's formulas: x' = x - v/w sin th + v/w sin(th + w dt), ...
    x, v, w, dt = np.array([1.0, -2.0, 0.7]), 0.8, -0.4, 1.5
    r = v / w
    book = [
        x[0] - r * math.sin(x[2]) + r * math.sin(x[2] + w * dt),
        x[1] + r * math.cos(x[2]) - r * math.cos(x[2] + w * dt),
        x[2] + w * dt,
    ]
    np.testing.assert_allclose(arc(x, v, w, dt), book, atol=1e-12)


def test_straight_motion_is_the_limit() -> None:
    x = np.array([0.5, 0.5, 0.3])
    straight = arc(x, 1.0, 0.0, 2.0)
    np.testing.assert_allclose(straight, [0.5 + 2 * math.cos(0.3), 0.5 + 2 * math.sin(0.3), 0.3], atol=1e-15)
    for w in (1e-3, 1e-6, 1e-9, -1e-9):
        np.testing.assert_allclose(arc(x, 1.0, w, 2.0), straight, atol=3 * abs(w) + 1e-15)


def test_controls_invert_the_arc() -> None:
    rng = np.random.default_rng(0)
    x = np.column_stack([rng.uniform(-3, 3, (500, 2)), rng.uniform(-np.pi, np.pi, 500)])
    v = rng.uniform(-1.5, 1.5, 500)
    w = np.concatenate([rng.uniform(-1.5, 1.5, 490), np.zeros(5), [1e-12, -1e-12, 1e-8, -1e-8, 0.0]])
    dt = 0.5
    end = arc(x, v, w, dt)
    end[:, 2] += 0.02  # a final turn: gamma = 0.04 rad/s
    hat = velocity_controls(x, end, dt)
    np.testing.assert_allclose(hat[:, 0], v, atol=1e-9)
    np.testing.assert_allclose(hat[:, 1], w, atol=1e-9)
    np.testing.assert_allclose(hat[:, 2], 0.04, atol=1e-9)


def test_controls_agree_with_the_books_circle() -> None:
    # Table 5.1 for a left turn forward, where its formulas are well defined.
    xp, yp, tp = 0.0, 0.0, 0.2
    x1 = arc([xp, yp, tp], 1.0, 0.5, 1.0)
    xq, yq = x1[0], x1[1]
    mu = (
        0.5
        * ((xp - xq) * math.cos(tp) + (yp - yq) * math.sin(tp))
        / ((yp - yq) * math.cos(tp) - (xp - xq) * math.sin(tp))
    )
    xs, ys = (xp + xq) / 2 + mu * (yp - yq), (yp + yq) / 2 + mu * (xq - xp)
    rs = math.hypot(xp - xs, yp - ys)
    dth = math.atan2(yq - ys, xq - xs) - math.atan2(yp - ys, xp - xs)
    hat = velocity_controls([xp, yp, tp], x1, 1.0)
    assert hat[0] == pytest.approx(dth * rs) and hat[1] == pytest.approx(dth)


def test_density_by_hand_and_continuity_near_straight() -> None:
    x0 = np.array([0.0, 0.0, 0.0])
    end = np.array([1.0, 0.05, 0.02])
    u, dt = np.array([1.0, 0.05]), 1.0
    hat = velocity_controls(x0, end, dt)
    n = lambda a, b2: math.exp(-a * a / (2 * b2)) / math.sqrt(2 * math.pi * b2)  # noqa: E731
    v2, w2 = 1.0, 0.0025
    a = ALPHA6
    expected = (
        n(1.0 - hat[0], a[0] * v2 + a[1] * w2)
        * n(0.05 - hat[1], a[2] * v2 + a[3] * w2)
        * n(hat[2], a[4] * v2 + a[5] * w2)
    )
    assert motion_model_velocity(end, u, x0, dt, ALPHA6) == pytest.approx(expected, rel=1e-12)
    # Continuous through the straight line: end points just left and right of the x axis.
    d = [motion_model_velocity([1.0, y, 0.0], [1.0, 0.0], x0, dt, ALPHA6) for y in (-1e-7, 0.0, 1e-7)]
    assert (
        np.isfinite(d).all()
        and d[0] == pytest.approx(d[1], rel=1e-6)
        and d[2] == pytest.approx(d[1], rel=1e-6)
    )


def test_sample_moments_match_the_controls() -> None:
    n = 100_000
    u, dt = np.array([1.0, 0.5]), 0.5
    s = sample_motion_model_velocity(np.zeros((n, 3)), u, dt, ALPHA6, np.random.default_rng(4))
    hat = velocity_controls(np.zeros(3), s, dt)
    a = ALPHA6
    np.testing.assert_allclose(hat.mean(axis=0), [1.0, 0.5, 0.0], atol=0.01)
    np.testing.assert_allclose(
        hat.var(axis=0), [a[0] + a[1] * 0.25, a[2] + a[3] * 0.25, a[4] + a[5] * 0.25], rtol=0.03
    )


@pytest.mark.parametrize("noise", ["normal", "triangular"])
def test_sampler_is_the_density(noise: str) -> None:
    """The density evaluated at samples, integrated against a histogram in control space, gives 1."""
    n = 200_000
    u, dt = np.array([0.5, -0.3]), 1.0
    s = sample_motion_model_velocity(np.zeros((n, 3)), u, dt, ALPHA6, np.random.default_rng(9), noise=noise)
    hat = velocity_controls(np.zeros(3), s, dt)
    # The density factors over (v_hat, w_hat, gamma_hat): the sampled v_hat histogram is its first factor.
    from pipeline.motion.noise import NOISE_LAWS

    law = NOISE_LAWS[noise]
    b2 = ALPHA6[0] * 0.25 + ALPHA6[1] * 0.09
    counts, edges = np.histogram(hat[:, 0], bins=60, range=(0.5 - 4 * math.sqrt(b2), 0.5 + 4 * math.sqrt(b2)))
    centres = 0.5 * (edges[1:] + edges[:-1])
    expected = law.prob(0.5 - centres, b2) * np.diff(edges) * n
    ok = expected > 200
    assert np.abs(counts[ok] - expected[ok]).max() < 5 * np.sqrt(expected[ok]).max()


def test_bad_dt_and_alpha() -> None:
    with pytest.raises(BadConfigError, match=r"dt = 0\.0: must be a finite time > 0 s"):
        sample_motion_model_velocity(np.zeros((1, 3)), [1, 0], 0.0, ALPHA6, np.random.default_rng(0))
    with pytest.raises(BadConfigError, match=r"alpha5 = -1\.0"):
        motion_model_velocity(np.zeros(3), [1, 0], np.zeros(3), 1.0, (0, 0, 0, 0, -1, 0))


def test_wraparound() -> None:
    x0 = np.array([0.0, 0.0, 3.1])
    end = arc(x0, 0.5, 0.3, 1.0)
    d1 = motion_model_velocity(end, [0.5, 0.3], x0, 1.0, ALPHA6)
    d2 = motion_model_velocity(end - [0, 0, 2 * np.pi], [0.5, 0.3], x0 + [0, 0, 2 * np.pi], 1.0, ALPHA6)
    assert d1 == pytest.approx(d2, rel=1e-9)
    assert abs(wrap_angle(end[2] - 3.4)) < 1e-12
