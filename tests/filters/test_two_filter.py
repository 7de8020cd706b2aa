"""Two-filter smoothing: the forward pass and the pass from the end fused where they are one place."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from pipeline.filters.two_filter import FUSE_GATE, fuse_passes


def _one(f: list[float], pf: list[float], r: list[float], pr: list[float]):  # type: ignore[no-untyped-def]
    return fuse_passes(np.array([f]), np.diag(pf)[None], np.array([r]), np.diag(pr)[None])


def test_two_estimates_fuse_by_their_information_and_keep_a_covariance_any_correlation_allows() -> None:
    # by hand, x alone: variances 0.01 and 0.04, poses 0 and 0.1: x = 0 + 0.01 / 0.05 x 0.1 = 0.02.
    # b = 0.8, a = 0.2: 0.8^2 0.01 = 0.0064 from the forward pass, 0.2^2 0.04 = 0.0016 from the reverse
    # one, g = sqrt(0.0064 / 0.0016) = 2: (1 + 1/2) 0.0064 + (1 + 2) 0.0016 = 0.0144 (independent: 0.008)
    got = _one([0.0, 0.0, 0.0], [0.01, 0.01, 0.01], [0.1, 0.0, 0.0], [0.04, 0.04, 0.04])
    assert got.fused.tolist() == [True]
    assert got.poses[0] == pytest.approx([0.02, 0.0, 0.0])
    assert got.covs[0, 0, 0] == pytest.approx(0.0144)
    # two equal estimates: the same pose and the same covariance, not half of it
    same = _one([1.0, 2.0, 0.3], [0.02, 0.03, 0.01], [1.0, 2.0, 0.3], [0.02, 0.03, 0.01])
    assert same.poses[0] == pytest.approx([1.0, 2.0, 0.3])
    assert np.allclose(same.covs[0], np.diag([0.02, 0.03, 0.01]))
    # headings either side of pi fuse near pi, not near 0
    wrap = _one([0.0, 0.0, 3.1], [0.01, 0.01, 0.01], [0.0, 0.0, -3.1], [0.01, 0.01, 0.01])
    assert abs(abs(wrap.poses[0, 2]) - np.pi) < 1e-9


def test_rows_that_are_not_one_place_keep_the_forward_pose() -> None:
    f, v = [0.0, 0.0, 0.0], [0.01, 0.01, 0.01]
    cases = {  # the forward variances, the reverse pose and its variances
        "0.6 m apart": (v, [0.6, 0.0, 0.0], v),
        "0.3 rad apart": (v, [0.0, 0.0, 0.3], v),
        # within 0.5 m, but 0.3 m where both say 1 cm: beyond the gate
        "implausible": ([1e-4] * 3, [0.3, 0.0, 0.0], [1e-4] * 3),
        "reverse spread over places": (v, [0.1, 0.0, 0.0], [0.8, 0.8, 0.1]),
        "no pose": (v, [np.nan, 0.0, 0.0], v),
        "collapsed": ([0.0] * 3, [0.0, 0.0, 0.0], [0.0] * 3),
    }
    for name, (pf, r, pr) in cases.items():
        got = _one(f, pf, r, pr)
        assert got.fused.tolist() == [False], name
        assert np.array_equal(got.poses[0], np.array(f)), name
    # the gate is the chi-square 99 % point of 3 degrees of freedom
    from scipy.stats import chi2

    assert chi2.ppf(0.99, 3) == pytest.approx(FUSE_GATE, abs=1e-3)


def test_the_fused_covariance_stays_consistent_when_the_passes_are_correlated() -> None:
    """20,000 rows, two estimates of each truth with covariances P and 2P and correlation rho: the
    fused error's NEES (mean, 3-D) is at most 3 whatever rho (the bound is exact at rho = 1:
    (2/3 + 4 sqrt(2) / 9) P = 1.295 P), and with rho = 0 the fused error is the independent
    fusion's, 2/3 P."""
    rng = np.random.default_rng(7)
    n = 20_000
    p = np.diag([0.004, 0.004, 0.001])
    for rho in (0.0, 0.5, 0.9):
        common = rng.multivariate_normal(np.zeros(3), p, n)
        ef = common
        er = np.sqrt(2.0) * (rho * common + np.sqrt(1 - rho**2) * rng.multivariate_normal(np.zeros(3), p, n))
        truth = np.zeros((n, 3))
        got = fuse_passes(truth + ef, np.repeat(p[None], n, 0), truth + er, np.repeat(2 * p[None], n, 0))
        assert got.fused.mean() > 0.98, rho
        e = got.poses[got.fused]
        nees = np.einsum("ni,nij,nj->n", e, np.linalg.inv(got.covs[got.fused]), e).mean()
        assert nees <= 3.0 * 1.03, (rho, nees)
        if rho == 0.0:
            assert np.var(e[:, 0]) == pytest.approx(2 / 3 * 0.004, rel=0.05)
            assert nees > 1.3  # the bound is not vacuous: 3 x (2/3) / 1.295 = 1.54


def test_a_simulated_log_s_fused_trajectory_is_nearer_the_truth(tmp_path: Path) -> None:
    """A global start on a simulated office log, filter.two_filter on and off: the rows where the
    passes are one place are fused, and the trajectory is nearer the truth (one seed here; over
    logs and seeds: bench/localization.py, the README)."""
    from typer.testing import CliRunner

    from cli.main import app
    from tests.conftest import simulated_run

    runner = CliRunner()
    run = simulated_run(tmp_path, seed=5, steps=120)
    for seed in (0,):
        ate = {}
        for on in (True, False):
            r = runner.invoke(app, ["filter", str(run), "--init", "global", "--seed", str(seed), "--json",
                                    "--set", f"filter.two_filter={str(on).lower()}"])
            assert r.exit_code == 0, r.output
            meta = json.loads(r.stdout)
            assert (meta["reverse_pass"].get("fused_scans", 0) > 80) is on, meta["reverse_pass"]
            ev = runner.invoke(app, ["evaluate", str(run), "--json"])
            assert ev.exit_code == 0, ev.output
            ate[on] = json.loads(ev.stdout)["ate"]["rmse"]
        assert ate[True] < ate[False], (seed, ate)
