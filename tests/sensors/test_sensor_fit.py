"""Sensor-model fits on readings simulated with known parameters."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pipeline.sensors.fit import fit_beam_model, fit_likelihood_field
from pipeline.sensors.params import BeamParams
from pipeline.simulate import sample_beam_readings

TRUE = BeamParams(z_hit=0.7, z_short=0.12, z_max=0.08, z_rand=0.1, sigma_hit=0.15, lambda_short=0.8)


def test_em_recovers_known_parameters() -> None:
    rng = np.random.default_rng(0)
    z_exp = rng.uniform(0.5, 7.5, 120_000)
    z = sample_beam_readings(z_exp, 8.0, TRUE, rng)
    fit = fit_beam_model(z, z_exp, 8.0)
    p = fit.params
    for k in ("z_hit", "z_short", "z_max", "z_rand"):
        assert getattr(p, k) == pytest.approx(getattr(TRUE, k), abs=0.02), k
    assert p.sigma_hit == pytest.approx(TRUE.sigma_hit, rel=0.10)
    assert p.lambda_short == pytest.approx(TRUE.lambda_short, rel=0.10)
    assert fit.log_likelihood_after > fit.log_likelihood_before


def test_field_fit_recovers_sigma_and_weights() -> None:
    rng = np.random.default_rng(1)
    n, z_max = 50_000, 8.0
    hit = rng.uniform(size=n) < 0.9
    # |N(0, s)| distances for hits; for random endpoints a spread of distances up to 2 m.
    d = np.where(hit, np.abs(rng.normal(0, 0.1, n)), rng.uniform(0, 2.0, n))
    fit = fit_likelihood_field(d, z_max)
    # The field's random term is 1/z_max over range, not over distance: only sigma is exactly
    # identifiable; z_hit comes out near the hit share.
    assert fit.params.sigma_hit == pytest.approx(0.1 / math.sqrt(1.0), rel=0.1)
    assert 0.8 < fit.params.z_hit < 1.0
