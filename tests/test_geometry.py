"""SE(2) algebra and interpolation: identities, hand-computed values, refusal to extrapolate."""

from __future__ import annotations

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from pipeline.geometry import compose, interpolate_poses, invert, relative, wrap_angle, yaw_from_quaternion

finite = st.floats(-100, 100, allow_nan=False)
angle = st.floats(-10, 10, allow_nan=False)


@given(finite, finite, angle, finite, finite, angle)
def test_relative_inverts_compose(x1: float, y1: float, t1: float, x2: float, y2: float, t2: float) -> None:
    a, b = np.array([x1, y1, t1]), np.array([x2, y2, t2])
    back = relative(a, compose(a, b))
    np.testing.assert_allclose(back[:2], b[:2], atol=1e-9)
    assert abs(wrap_angle(back[2] - b[2])) < 1e-9
    np.testing.assert_allclose(compose(a, invert(a)), [0, 0, 0], atol=1e-9)


def test_compose_by_hand() -> None:
    # Robot at (1, 2) facing +y; a point 1 m ahead and 0.5 m left is at (0.5, 3).
    np.testing.assert_allclose(compose([1, 2, np.pi / 2], [1, 0.5, 0]), [0.5, 3, np.pi / 2], atol=1e-12)


def test_wrap_angle_range() -> None:
    a = wrap_angle(np.array([np.pi, -np.pi, 3 * np.pi, 7.0, -7.0]))
    assert np.all((a >= -np.pi) & (a < np.pi))
    np.testing.assert_allclose(a[3], 7.0 - 2 * np.pi)


def test_interpolation_follows_the_arc() -> None:
    # A quarter circle of radius 1 from (0, 0) to (1, 1): halfway is at 45 degrees on the arc.
    t = np.array([0.0, 1.0])
    p = np.array([[0.0, 0.0, 0.0], [1.0, 1.0, np.pi / 2]])
    out, ok = interpolate_poses(t, p, [0.5])
    assert ok.all()
    np.testing.assert_allclose(out[0], [np.sin(np.pi / 4), 1 - np.cos(np.pi / 4), np.pi / 4], atol=1e-12)


def test_interpolation_exact_hits_and_refusal() -> None:
    t = np.array([0.0, 1.0, 2.0])
    p = np.array([[0.0, 0.0, 3.0], [1.0, 0.0, 3.1], [2.0, 0.0, -3.1]])
    out, ok = interpolate_poses(t, p, [-0.1, 0.0, 1.0, 2.0, 2.1])
    assert ok.tolist() == [False, True, True, True, False]
    assert np.isnan(out[0]).all() and np.isnan(out[4]).all()
    np.testing.assert_array_equal(out[1:4], p)
    # Across the +-pi seam the heading turns the short way.
    mid, _ = interpolate_poses(t, p, [1.5])
    assert abs(wrap_angle(mid[0, 2] - np.pi)) < 0.05


def test_yaw_from_quaternion() -> None:
    np.testing.assert_allclose(yaw_from_quaternion(0, 0, np.sin(0.35), np.cos(0.35)), 0.7)


def test_beam_endpoints_by_hand() -> None:
    from pipeline.geometry import beam_endpoints

    # Robot at (1, 2) facing +y, laser 0.25 m ahead; beams straight ahead and to the left.
    lp, ex, ey = beam_endpoints([[1.0, 2.0, np.pi / 2]], [[1.0, 2.0]], [0.0, np.pi / 2], (0.25, 0.0, 0.0))
    assert np.allclose(lp, [[1.0, 2.25, np.pi / 2]])
    assert np.allclose(ex, [[1.0, -1.0]]) and np.allclose(ey, [[3.25, 2.25]])
