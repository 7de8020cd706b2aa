"""The alpha fit: recovery on data simulated the way the density assumes; real motion pairs."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.motion.fit import fit_all_noise_laws, fit_odometry_alphas, motions_to_controls
from pipeline.motion.noise import sample_normal
from pipeline.motion.odometry import apply_odometry_controls
from tests.conftest import dataset

TRUE_ALPHA = np.array([0.05, 0.01, 0.02, 0.005])


def simulate(n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """True motions, and odometry readings = true + noise scaled by the true motion."""
    true = np.column_stack([rng.uniform(-0.6, 0.6, n), rng.uniform(0.05, 1.0, n), rng.uniform(-0.6, 0.6, n)])
    a1, a2, a3, a4 = TRUE_ALPHA
    r1, t, r2 = true[:, 0], true[:, 1], true[:, 2]
    u = true + np.column_stack(
        [
            sample_normal(a1 * r1**2 + a2 * t**2, rng),
            sample_normal(a3 * t**2 + a4 * (r1**2 + r2**2), rng),
            sample_normal(a1 * r2**2 + a2 * t**2, rng),
        ]
    )
    true_pose = apply_odometry_controls(np.zeros((n, 3)), true)
    return u, true_pose


def test_fit_recovers_known_alphas_within_10_percent() -> None:
    u, truth = simulate(4000, np.random.default_rng(11))
    fit = fit_odometry_alphas(u, truth)
    np.testing.assert_allclose(fit.alpha, TRUE_ALPHA, rtol=0.10)
    assert fit.n_motions == 4000


def test_normal_data_prefers_the_normal_law() -> None:
    u, truth = simulate(1500, np.random.default_rng(2))
    fits = fit_all_noise_laws(u, truth)
    assert fits[0].noise == "normal" and fits[0].log_likelihood > fits[1].log_likelihood
    assert all(np.isfinite(f.log_likelihood) for f in fits)


def test_real_motion_pairs_fit_to_finite_positive_alphas() -> None:
    odom = np.loadtxt(dataset("mit-csail/odom_motions.dat"))
    ref = np.loadtxt(dataset("mit-csail/scanmatched_motions.dat"))
    assert odom.shape == ref.shape == (2000, 3)
    from pipeline.motion.fit import MIN_VARIANCE
    from pipeline.motion.odometry import log_motion_model_odometry

    u = motions_to_controls(odom)
    fits = {f.noise: f for f in fit_all_noise_laws(u, ref)}
    for fit in fits.values():
        assert all(np.isfinite(a) and a > 0 for a in fit.alpha)
        direct = log_motion_model_odometry(
            ref, u, np.zeros_like(ref), fit.alpha, noise=fit.noise, backwards=True, min_variance=MIN_VARIANCE
        ).sum()
        assert (
            fit.log_likelihood == pytest.approx(direct, rel=1e-9) or fit.log_likelihood == direct == -np.inf
        )
    # The normal law explains every pair; the triangular one, bounded, cannot explain the
    # pairs where the scan matcher saw motion that odometry did not (and says how many).
    assert np.isfinite(fits["normal"].log_likelihood) and fits["normal"].unexplained == 0
    tri = fits["triangular"]
    assert np.isfinite(tri.log_likelihood) or tri.unexplained > 0


def test_too_few_pairs_is_refused() -> None:
    from pipeline.errors import BadInputError

    with pytest.raises(BadInputError, match="at least 8"):
        fit_odometry_alphas(np.zeros((3, 3)), np.zeros((3, 3)))


def _simulated_pairs(seed: int, alpha: tuple[float, float, float, float], *, reverse: bool) -> tuple[np.ndarray, np.ndarray]:
    """(odometry controls, true motions) between the scans of a log `bayeslog simulate` would
    write on the office map (the real simulator; few beams, as only the motion is fitted)."""
    from pipeline.geometry import relative
    from pipeline.maps.mapserver import load_map_server
    from pipeline.motion.odometry import odometry_controls
    from pipeline.simulate import reverse_segments, simulate_scenario
    from pipeline.stages.simulate import OFFICE_MAP

    steps = 1500
    sim = simulate_scenario(load_map_server(OFFICE_MAP), np.random.default_rng(seed), steps=steps, alpha=alpha,
                            n_beams=8, reverse=reverse_segments(steps) if reverse else ())
    s, ref = sim.log.scans, sim.log.reference
    assert s is not None and s.odom is not None and ref is not None
    truth = np.column_stack([ref.x, ref.y, ref.theta])
    return odometry_controls(s.odom[:-1], s.odom[1:]), relative(truth[:-1], truth[1:])


@pytest.mark.parametrize("seed", [0, 1])
def test_reverse_driving_is_fitted_as_nav2_folds_it(seed: int) -> None:
    """Issue 12's case: nav2's default noise (0.2 each), backing out every 150 steps, and turns in
    place whose translation noise flips a step's direction. nav2's folded model recovers every
    alpha within 25 %; the book's reads each flipped step as a half turn of rotation noise."""
    truth_alpha = (0.2, 0.2, 0.2, 0.2)
    u, truth = _simulated_pairs(seed, truth_alpha, reverse=True)
    folded = fit_odometry_alphas(u, truth)
    np.testing.assert_allclose(folded.alpha, truth_alpha, rtol=0.25)
    book = fit_odometry_alphas(u, truth, backwards=False)
    assert max(book.alpha) > 10 * max(truth_alpha)  # measured: alpha2 59-119


def test_a_step_the_noise_turned_around_is_a_small_residual() -> None:
    """By hand: the truth drives 4 cm forward, the odometry read 3 cm backwards (rot1 = pi). Folded,
    that is a 7 cm translation residual; the book's model sees a half-turn rot1 residual."""
    from pipeline.motion.odometry import log_motion_model_odometry, signed_controls

    np.testing.assert_allclose(signed_controls([np.pi, 0.03, -np.pi]), [0.0, -0.03, 0.0], atol=1e-12)
    np.testing.assert_allclose(signed_controls([0.1, 0.03, 0.2]), [0.1, 0.03, 0.2])
    alpha = np.array([0.2, 0.2, 0.2, 0.2])
    truth = np.array([0.04, 0.0, 0.0])
    u = np.array([np.pi, 0.03, -np.pi])  # what odometry_controls gives for a 3 cm step back
    folded = log_motion_model_odometry(truth, u, np.zeros(3), alpha, backwards=True, min_variance=1e-10)
    # rot1 and rot2: residual 0, variance alpha2 t^2 + 1e-10; trans: residual -0.07, variance alpha3 t^2
    v_rot, v_t = 0.2 * 0.04**2 + 1e-10, 0.2 * 0.04**2 + 1e-10
    by_hand = 2 * (-0.5 * np.log(2 * np.pi * v_rot)) - 0.5 * np.log(2 * np.pi * v_t) - 0.07**2 / (2 * v_t)
    assert float(folded) == pytest.approx(by_hand, rel=1e-9)
    book = log_motion_model_odometry(truth, u, np.zeros(3), alpha, backwards=False, min_variance=1e-10)
    assert float(book) < by_hand - 1000


def test_the_reading_scaled_fit_recovers_the_samplers_alphas() -> None:
    """What the filter's sampler draws (table 5.6: noise sized by the reading) is fitted back by
    the reading-scaled density within 10 %; the book's direction (sized by the true motion) is
    far off on the same draws, which is why calibration weighs its samples to the book's."""
    from pipeline.motion.fast import sample_odometry

    rng = np.random.default_rng(0)
    alpha = (0.1, 0.05, 0.1, 0.02)
    us, truths = [], []
    for _ in range(400):
        u = np.array([rng.normal(0, 0.1), rng.uniform(0.03, 0.1), rng.normal(0, 0.1)])
        truths.append(sample_odometry(np.zeros((50, 3)), u, alpha, rng, backwards=True))
        us.append(np.broadcast_to(u, (50, 3)))
    u_all, t_all = np.concatenate(us), np.concatenate(truths)
    np.testing.assert_allclose(fit_odometry_alphas(u_all, t_all, reading_scaled=True).alpha, alpha, rtol=0.10)
    book = fit_odometry_alphas(u_all, t_all).alpha
    assert abs(book[3] / alpha[3] - 1) > 1.0  # measured: 0.17 against 0.02


def test_a_weight_counts_as_that_many_copies() -> None:
    u, truth = simulate(300, np.random.default_rng(5))
    w = np.random.default_rng(6).integers(0, 4, 300)
    by_weight = fit_odometry_alphas(u, truth, weights=w.astype(float))
    copies = fit_odometry_alphas(np.repeat(u, w, axis=0), np.repeat(truth, w, axis=0))
    np.testing.assert_allclose(by_weight.alpha, copies.alpha, rtol=1e-3)
    assert by_weight.log_likelihood == pytest.approx(copies.log_likelihood, rel=1e-6)
    with pytest.raises(Exception, match="weights"):
        fit_odometry_alphas(u, truth, weights=-np.ones(300))
