"""The mixture proposal's parts: Gaussian densities of poses, the local mode search, the
Laplace covariance, and the balance heuristic's weights, against closed forms."""

from __future__ import annotations

import numpy as np
from scipy.stats import multivariate_normal

from pipeline.filters.proposal import (
    balance_log_weights,
    gaussian_log_density,
    laplace_covariance,
    local_mode,
)

COV = np.array([[0.04, 0.01, 0.0], [0.01, 0.09, 0.005], [0.0, 0.005, 0.01]])


def _quadratic(mean: np.ndarray, precision: np.ndarray):  # type: ignore[no-untyped-def]
    def score(p: np.ndarray) -> np.ndarray:
        d = p - mean
        return -0.5 * np.einsum("ni,ij,nj->n", d, precision, d)
    return score


def test_gaussian_log_density_is_scipy_s_and_wraps_the_heading() -> None:
    mean = np.array([1.0, -2.0, 3.1])
    x = np.array([[1.1, -2.2, 3.0], [0.8, -1.9, -3.1]])  # the second: 0.08 rad past pi from the mean
    got = gaussian_log_density(x, mean, COV)
    unwrapped = x.copy()
    unwrapped[1, 2] += 2 * np.pi
    want = multivariate_normal(mean, COV).logpdf(unwrapped)
    np.testing.assert_allclose(got, want, rtol=1e-12)


def test_local_mode_climbs_to_a_quadratic_s_peak() -> None:
    peak = np.array([0.7, -0.4, 0.2])
    precision = np.linalg.inv(COV)
    mode, value = local_mode(_quadratic(peak, precision), np.zeros(3), np.array([0.2, 0.2, 0.1]),
                             min_step=1 / 64, iterations=200)
    np.testing.assert_allclose(mode, peak, atol=0.01)
    assert value > -0.01


def test_laplace_covariance_of_a_quadratic_is_its_inverse_precision_and_none_at_a_trough() -> None:
    peak = np.array([0.7, -0.4, 0.2])
    precision = np.linalg.inv(COV)
    got = laplace_covariance(_quadratic(peak, precision), peak, np.array([0.05, 0.05, 0.02]))
    assert got is not None
    np.testing.assert_allclose(got, COV, rtol=1e-8, atol=1e-12)  # central differences are exact on a quadratic
    assert laplace_covariance(_quadratic(peak, -precision), peak, np.array([0.05, 0.05, 0.02])) is None


def test_the_balance_heuristic_gives_the_posterior_s_mean_and_more_effective_samples() -> None:
    # Prior N(0, I) on (x, y, theta), a likelihood N(m, s^2 I) far in the prior's tail: the
    # posterior is N(m / (1 + s^2), s^2 / (1 + s^2) I). Prior samples alone leave a handful
    # effective; with the Laplace proposal the mixed set estimates the mean within its error.
    rng = np.random.default_rng(3)
    n, s = 4000, 0.05
    m = np.array([2.0, -1.0, 0.5])
    prior_cov = np.eye(3)
    like_prec = np.eye(3) / s**2
    post_mean = m / (1 + s**2)
    post_cov = np.eye(3) * s**2 / (1 + s**2)

    def log_like(p: np.ndarray) -> np.ndarray:
        d = p - m
        return -0.5 * np.einsum("ni,ij,nj->n", d, like_prec, d)

    prior = rng.standard_normal((n, 3))
    w0 = log_like(prior)
    w0 = np.exp(w0 - w0.max())
    ess_prior = w0.sum() ** 2 / (w0 * w0).sum()
    lap = post_cov * 1.5**2
    draw = post_mean + rng.standard_normal((n, 3)) @ np.linalg.cholesky(lap).T
    x = np.vstack([prior, draw])
    log_g = gaussian_log_density(x, np.zeros(3), prior_cov)
    log_q = gaussian_log_density(x, post_mean, lap)
    lw = balance_log_weights(log_g + log_like(x), log_g, log_q, n_prior=n, n_proposal=n,
                             prior_log_weights=np.full(n, -np.log(n)))
    w = np.exp(lw - lw.max())
    w /= w.sum()
    ess = 1 / (w * w).sum()
    mean = w @ x
    assert ess_prior < 20 and ess > 1000, (ess_prior, ess)
    np.testing.assert_allclose(mean, post_mean, atol=4 * s / np.sqrt(1000))
    cov = (x - mean).T @ ((x - mean) * w[:, None])
    np.testing.assert_allclose(np.diag(cov), np.diag(post_cov), rtol=0.15)


def test_on_a_log_with_a_metre_between_scans_the_mixture_keeps_more_particles_effective() -> None:
    # A corrected log keeps about one scan a metre (ACES): the motion noise spreads the set over
    # tens of centimetres, the scan narrows it to a few. The motion model's samples alone leave a
    # handful of effective particles; with the mixture proposal many more, and the track is at
    # least as close to the truth. 3 seeds of the filter on one simulated log.
    from pipeline.filters.mcl import Mcl, MclConfig
    from pipeline.maps.mapserver import load_map
    from pipeline.simulate import simulate_log
    from pipeline.stages.simulate import OFFICE_MAP

    grid = load_map(OFFICE_MAP)
    log = simulate_log(grid, np.random.default_rng(5), steps=60, dt=2.5, alpha=(0.05, 0.01, 0.02, 0.002))
    s, ref = log.scans, log.reference
    assert s is not None and ref is not None
    truth = np.column_stack([ref.x, ref.y, ref.theta])
    out = {}
    for share in (0.0, 0.01):
        ess, err = [], []
        for seed in range(3):
            cfg = MclConfig(max_particles=2000, min_particles=2000, proposal_ess=share)
            mcl = Mcl.build(grid, cfg, angles=s.angles, range_max=s.range_max, mount=s.mount,
                            rng=np.random.default_rng(seed))
            mcl.init_pose(truth[0])
            for i in range(s.t.shape[0]):
                est = mcl.step(s.odom[i], s.ranges[i])
                if i > 0 and est.updated:
                    ess.append(est.ess)
                    err.append(float(np.hypot(*(est.pose[:2] - truth[i, :2]))))
        out[share] = (float(np.median(ess)), float(np.sqrt(np.mean(np.square(err)))))
    (ess0, rmse0), (ess1, rmse1) = out[0.0], out[0.01]
    assert ess1 > 5 * ess0, out
    assert rmse1 <= 1.1 * rmse0 and rmse1 < 0.2, out  # measured: ESS 20 -> 559, RMSE 0.140 and 0.141 m


def test_proposal_ess_default_is_the_config_default() -> None:
    from pipeline.config import SECTIONS
    from pipeline.filters.mcl import PROPOSAL_ESS, MclConfig

    assert SECTIONS["filter"]["proposal_ess"].default == PROPOSAL_ESS == MclConfig().proposal_ess


def test_a_proposal_draw_descends_from_the_nearest_predicted_particle_in_the_belief_s_deviations() -> None:
    import numpy as np

    from pipeline.filters.mcl import nearest_particle

    particles = np.array([[0.0, 0.0, -np.pi + 0.01], [0.0, 0.0, 0.5], [1.0, 0.0, 0.0], [0.0, 0.3, 0.0]])
    draws = np.array([[0.0, 0.0, np.pi - 0.01],  # across the wrap: 0.02 rad from particle 0
                      [0.6, 0.0, 0.0],           # 0.6 sd of x from particle 2, 1 sd of y from 3
                      [0.4, 0.0, 0.0]])
    scale = np.array([1.0, 0.1, 0.2])  # x is broad, y sharp: 0.3 m of y counts 3 sd
    assert nearest_particle(particles, draws, scale).tolist() == [0, 2, 2]
