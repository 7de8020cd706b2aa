"""The estimate's motion against the odometry's, in units of the model's noise (motion.residual),
and the filter's motion noise scaled by it (motion.noise_refit)."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.filters.mcl import NOISE_FLOOR, NOISE_Q, NOISE_QUANTILE, Mcl, MclConfig
from pipeline.maps.mapserver import load_map
from pipeline.motion.fast import sample_odometry
from pipeline.motion.residual import motion_residual_ratio
from pipeline.simulate import simulate_log
from pipeline.stages.simulate import OFFICE_MAP


def test_known_residuals_by_hand() -> None:
    # 10 cm too far along a 1 m drive whose translation variance is 0.01: 1 of 3 degrees of freedom
    assert motion_residual_ratio((0.0, 1.0, 0.0), (0, 0, 0), (1.1, 0, 0), (0, 0, 0.01, 0)) == pytest.approx(1 / 3)
    # 5 cm across with rot1, rot2 variances 0.0025 (alpha2 x 1 m^2): (across, turn) covariance
    # [[0.0025 + 1e-4, 0.0025], [0.0025, 0.005]], det 6.75e-6: 0.005 x 0.05^2 / det = 1.85185
    got = motion_residual_ratio((0.0, 1.0, 0.0), (0, 0, 0), (1.0, 0.05, 0.0), (0, 0.0025, 0.01, 0))
    assert got == pytest.approx(1.85185185 / 3)
    # the same error seen from a start turned and moved: the frame is the motion's
    a = np.pi / 3
    start = (2.0, -1.0, a)
    end = (2.0 + np.cos(a + 0.2) - 0.05 * np.sin(a + 0.2), -1.0 + np.sin(a + 0.2) + 0.05 * np.cos(a + 0.2), a + 0.2)
    assert motion_residual_ratio((0.2, 1.0, 0.0), start, end, (0, 0.0025, 0.01, 0)) == pytest.approx(got, rel=1e-9)
    # a turn in place 0.1 rad off: no bearing, the whole turn is rot2's, variance 0.2 x 0.5^2, and
    # rot1's none but the floor (1e-4)
    assert motion_residual_ratio((0.0, 0.0, 0.5), (0, 0, 0), (0, 0, 0.6), (0.2, 0, 0, 0)) == pytest.approx(
        0.01 / (0.05 + 1e-4) / 3)
    # reverse driving folds a rotation near pi as the sampler does: rot1 = pi is no turn's noise
    back = motion_residual_ratio((np.pi, 0.5, -np.pi), (0, 0, 0), (-0.5, 0.0, 0.0), (0.2, 0.2, 0.05, 0.05))
    assert back == pytest.approx(0.0, abs=1e-12)


@pytest.mark.parametrize("scale", [1.0, 0.1])
def test_motions_drawn_from_the_model_average_the_scale_of_their_noise(scale: float) -> None:
    """Motions sampled by the filter's own kernel at alpha x scale, measured against alpha: the
    ratio's mean is the scale and its NOISE_QUANTILE quantile the chi-square's (3 degrees of freedom, over 3), to
    first order (alphas small enough that the linearization holds: within 5 % over 20,000)."""
    alpha = np.array([0.01, 0.01, 0.01, 0.01])
    u = np.array([0.2, 1.0, -0.1])
    start = np.array([1.0, 2.0, 0.3])
    ends = sample_odometry(np.tile(start, (20_000, 1)), u, alpha * scale, np.random.default_rng(3), backwards=False)
    r = np.array([motion_residual_ratio(u, start, e, alpha, backwards=False) for e in ends])
    assert np.mean(r) == pytest.approx(scale, rel=0.05)
    assert np.quantile(r, NOISE_QUANTILE) / NOISE_Q == pytest.approx(scale, rel=0.05)


def _track(odometry_alpha: tuple[float, float, float, float], *, noise_refit: bool = True) -> Mcl:
    g = load_map(OFFICE_MAP)
    log = simulate_log(g, np.random.default_rng(7), steps=150, alpha=odometry_alpha)
    s, ref = log.scans, log.reference
    assert s is not None and ref is not None
    mcl = Mcl.build(g, MclConfig(max_particles=2000, min_particles=500, noise_refit=noise_refit), angles=s.angles,
                    range_max=s.range_max, mount=s.mount, rng=np.random.default_rng(0))
    mcl.init_pose(ref.xyt[0], (0.05, 0.05, 0.05))
    for o, r in zip(s.odom, s.ranges, strict=True):
        mcl.step(o, r)
    return mcl


def test_the_filter_scales_its_motion_noise_to_the_odometry_it_sees() -> None:
    # odometry 100x sharper than the defaults (0.2, 0.2, 0.05, 0.05) in variance: once the window
    # has NOISE_MIN updates the noise drops, never below the floor (measured: a median of 0.51 from
    # update 40, 0.76 for odometry 10x sharper: the estimate's own jitter, and its pull toward the
    # odometry, are then what it sees)
    sharp = _track((0.002, 0.002, 0.0005, 0.0005))
    k = np.array(sharp.noise_scales)
    assert (k[:20] == 1.0).all() and k.min() >= NOISE_FLOOR
    assert np.median(k[40:]) < 0.6, np.median(k[40:])
    # odometry as noisy as the defaults say: the residuals fill the model's spread, no scaling
    worn = _track((0.2, 0.2, 0.05, 0.05))
    assert min(worn.noise_scales) == 1.0
    # off: as configured throughout
    assert set(_track((0.002, 0.002, 0.0005, 0.0005), noise_refit=False).noise_scales) == {1.0}
