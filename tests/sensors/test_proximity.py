"""The discrete proximity model: rows sum to 1, the cases' dependencies by hand."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.errors import BadConfigError
from pipeline.sensors.proximity import ProximityModel


def test_rows_sum_to_one() -> None:
    m = ProximityModel.build(z_max=10.0, n_bins=50, c_u=0.01, c_d=0.8, sigma_bins=1.5, c_r=0.05)
    np.testing.assert_allclose(m.table.sum(axis=1), 1.0, atol=1e-12)
    assert (m.table > 0).all()


def test_cases_by_hand() -> None:
    n, cu, cd = 20, 0.02, 0.9
    m = ProximityModel.build(z_max=20.0, n_bins=n, c_u=cu, c_d=cd, sigma_bins=1e-3, c_r=0.0)
    o = 10
    row = m.table[o]
    # Before the obstacle only unexpected obstacles stop the beam: a geometric law.
    for i in range(o):
        assert row[i] == pytest.approx((1 - cu) ** i * cu)
    # At o (a sharp Gaussian): not stopped before, then stopped by either cause.
    assert row[o] == pytest.approx((1 - cu) ** o * (1 - (1 - cu) * (1 - cd)))
    # Beyond o, only beams that survived both; the last bin takes every beam still going.
    survive = (1 - cu) ** (o + 1) * (1 - cd)
    assert row[o + 1] == pytest.approx(survive * cu)
    assert row[-1] == pytest.approx(survive * (1 - cu) ** (n - o - 2))


def test_random_readings_and_lookup() -> None:
    m = ProximityModel.build(z_max=8.0, n_bins=80, c_r=0.1)
    assert m.table.min() >= 0.1 / 80
    assert m.bin_of([0.0, 0.05, 0.1, 7.99, 8.0, np.inf]).tolist() == [0, 0, 1, 79, 79, 79]
    z_exp = np.array([[2.0, 4.0], [4.0, 2.0]])
    ll = m.log_likelihood(np.array([2.0, 4.0]), z_exp)
    assert ll[0] > ll[1]
    assert ll[0] == pytest.approx(np.log(m.probability(2.0, 2.0)) + np.log(m.probability(4.0, 4.0)))


def test_bad_parameters() -> None:
    with pytest.raises(BadConfigError, match=r"proximity\.c_d = 1\.5"):
        ProximityModel.build(z_max=8.0, c_d=1.5)
