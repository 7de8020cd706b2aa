"""Noise laws: densities integrate to 1, samplers match densities (KS), variance is b2."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import integrate, stats

from pipeline.errors import BadConfigError
from pipeline.motion.noise import NOISE_LAWS, noise_law, prob_triangular


@pytest.mark.parametrize("name", sorted(NOISE_LAWS))
@pytest.mark.parametrize("b2", [1e-4, 0.3, 4.0])
def test_density_integrates_to_one_with_variance_b2(name: str, b2: float) -> None:
    law = NOISE_LAWS[name]
    lim = 12 * np.sqrt(b2)
    mass = integrate.quad(lambda a: float(law.prob(a, b2)), -lim, lim, points=[0.0], limit=200)[0]
    var = integrate.quad(lambda a: a * a * float(law.prob(a, b2)), -lim, lim, points=[0.0], limit=200)[0]
    assert mass == pytest.approx(1.0, abs=1e-6)
    assert var == pytest.approx(b2, rel=1e-5)


@pytest.mark.parametrize("name", sorted(NOISE_LAWS))
def test_sampler_matches_density_ks(name: str) -> None:
    law = NOISE_LAWS[name]
    b2 = 0.7
    x = law.sample(np.full(100_000, b2), np.random.default_rng(42))
    lim = np.sqrt(6 * b2) if name == "triangular" else 12 * np.sqrt(b2)

    def cdf(v: np.ndarray) -> np.ndarray:
        grid = np.linspace(-lim, lim, 20001)
        pdf = law.prob(grid, b2)
        c = np.concatenate([[0.0], np.cumsum((pdf[1:] + pdf[:-1]) / 2 * np.diff(grid))])
        return np.interp(v, grid, c / c[-1])

    assert stats.kstest(x, cdf).pvalue > 0.01
    assert np.var(x) == pytest.approx(b2, rel=0.02)


def test_triangular_by_hand() -> None:
    # b2 = 1/6: density 1 - |a| on [-1, 1].
    np.testing.assert_allclose(prob_triangular([0.0, 0.5, 1.0, 2.0], 1 / 6), [1.0, 0.5, 0.0, 0.0])


def test_zero_variance_is_a_point_mass() -> None:
    for law in NOISE_LAWS.values():
        assert (law.sample(np.zeros(5), np.random.default_rng(0)) == 0).all()
        d = law.prob(np.array([0.0, 0.1]), 0.0)
        assert d[0] == np.inf and d[1] == 0.0
        assert law.log_prob(np.array([0.1]), 0.0)[0] == -np.inf


def test_unknown_law_is_refused() -> None:
    with pytest.raises(
        BadConfigError, match="unknown noise law 'laplace'; expected one of normal, triangular"
    ):
        noise_law("laplace")
