"""Sensor-model fits on readings simulated with known parameters."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.sensors.fit import fit_beam_model, fit_likelihood_field
from pipeline.sensors.params import BeamParams, FieldParams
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
    n = 50_000
    hit = rng.uniform(size=n) < 0.9
    # |N(0, s)| distances for hits, uniform over the 2 m cap for unexplained endpoints: the
    # field's density exactly, so every parameter comes back. Distances beyond the cap (inf:
    # no wall near) count as at the cap.
    d = np.where(hit, np.abs(rng.normal(0, 0.1, n)), rng.uniform(0, 2.0, n))
    fit = fit_likelihood_field(d, max_dist=2.0)
    assert fit.params.sigma_hit == pytest.approx(0.1, rel=0.03)
    assert fit.params.z_hit == pytest.approx(0.9, abs=0.01)
    assert fit.params.max_dist == 2.0
    far = fit_likelihood_field(np.r_[d, np.full(1000, np.inf)], max_dist=2.0)
    assert far.params.z_hit < fit.params.z_hit
    # Distances between cell centres: most hits are exactly 0, and sigma would go to 0.
    cells = np.round(np.abs(rng.normal(0, 0.02, 3000)) / 0.05) * 0.05
    floored = fit_likelihood_field(cells, max_dist=2.0, min_sigma=0.05)
    assert 0.05 <= floored.params.sigma_hit < 0.06


def test_field_fit_on_its_sigma_floor_maximises_z_hit_there() -> None:
    # The filter's refits see distances between cell centres (10 cm cells: 0, 0.1, 0.14 ...),
    # and sigma wants to go below its floor: the fit ends on it, and z_hit is then the 1-D
    # maximum of the likelihood at that sigma (a fine grid of z_hit finds nothing higher).
    rng = np.random.default_rng(4)
    hit = rng.uniform(size=4000) < 0.85
    d = np.where(hit, np.round(np.abs(rng.normal(0, 0.04, 4000)) / 0.1) * 0.1, rng.uniform(0, 2.0, 4000))
    fit = fit_likelihood_field(d, max_dist=2.0, min_sigma=0.1)
    assert fit.params.sigma_hit == pytest.approx(0.1, abs=1e-12)
    grid = np.linspace(0.5, 0.999, 4000)
    ll = [float(FieldParams(z_hit=z, z_rand=1 - z, sigma_hit=0.1).log_density(d).sum()) for z in grid]
    assert fit.log_likelihood >= max(ll) - 1e-9
    assert fit.params.z_hit == pytest.approx(grid[int(np.argmax(ll))], abs=2e-4)
    assert fit.log_likelihood == pytest.approx(float(fit.params.log_density(d).sum()), rel=1e-12)


def test_a_parameter_left_on_its_floor_is_said() -> None:
    # Unexpected objects anywhere in front of the wall, evenly (no pile-up near the laser): the
    # truncated exponential's best rate is 0, and the fit stops at its floor. That is a bound,
    # not an estimate, and the fit says so; a fit that estimates everything says nothing.
    rng = np.random.default_rng(3)
    n = 60_000
    z_exp = rng.uniform(1.0, 7.0, n)
    kind = rng.uniform(size=n)
    z = np.where(kind < 0.8, rng.normal(z_exp, 0.1), np.where(kind < 0.95, rng.uniform(0, z_exp), rng.uniform(0, 8.0, n)))
    flat = fit_beam_model(np.clip(z, 0, 8.0), z_exp, 8.0)
    assert flat.params.lambda_short == pytest.approx(1e-4)
    assert len(flat.at_bounds) == 1 and "lambda_short sits on its floor" in flat.at_bounds[0]
    peaked = fit_beam_model(sample_beam_readings(z_exp, 8.0, TRUE, rng), z_exp, 8.0)
    assert peaked.at_bounds == []
