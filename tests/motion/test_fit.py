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
            ref, u, np.zeros_like(ref), fit.alpha, noise=fit.noise, min_variance=MIN_VARIANCE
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
