"""Fixed-lag smoothing from the filter's genealogy: by hand on small sets, and on simulated logs."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

from cli.main import app
from pipeline.filters.smoothing import FixedLagSmoother, trace_back, weighted_pose_mean
from pipeline.geometry import interpolate_poses
from pipeline.stages.ingest import ingest
from pipeline.stages.simulate import OFFICE_MAP
from pipeline.store import load_ingest, read_tum

runner = CliRunner()


def test_the_circular_mean_of_headings_across_pi() -> None:
    p = np.array([[0.0, 0.0, math.pi - 0.1], [2.0, 4.0, -math.pi + 0.1]])
    m = weighted_pose_mean(p, np.array([0.5, 0.5]))
    np.testing.assert_allclose(m[:2], [1.0, 2.0])
    assert abs(abs(m[2]) - math.pi) < 1e-12


def test_trace_back_by_hand() -> None:
    # Set 0: three particles at x = 0, 1, 2. Set 1: two particles, both children of particle 2
    # (x = 2.1, 2.2), the first one with all the weight at the end. Set 2: children of set 1's
    # particles 0 and 0 and 1, the last weighted 0.
    poses = [np.array([[0.0, 0, 0], [1.0, 0, 0], [2.0, 0, 0]]), np.array([[2.1, 0, 0], [2.2, 0, 0]]),
             np.array([[3.0, 0, 0], [3.2, 0, 0], [9.0, 0, 0]])]
    ancestors = [None, np.array([2, 2]), np.array([0, 0, 1])]
    means = trace_back(np.array([0.5, 0.5, 0.0]), ancestors, poses)
    np.testing.assert_allclose([m[0] for m in means], [2.0, 2.1, 3.1])
    # a particle injected at random (-1) has no ancestor: its weight leaves the earlier sets
    means = trace_back(np.array([0.5, 0.25, 0.25]), [None, np.array([2, 2]), np.array([0, -1, 1])], poses)
    np.testing.assert_allclose([m[0] for m in means], [2.0, (0.5 * 2.1 + 0.25 * 2.2) / 0.75, 3.0 * 0.5 + 3.2 * 0.25 + 9.0 * 0.25])


def test_the_smoother_yields_every_update_once_in_order_and_restarts_on_a_broken_lineage() -> None:
    rng = np.random.default_rng(0)
    s = FixedLagSmoother(lag=3)
    got: list[int] = []
    for k in range(10):
        p = rng.normal(size=(5, 3))
        anc = None if k in (0, 6) else rng.integers(0, 5, 5)
        got += [u for u, _ in s.push(p, np.full(5, -math.log(5)), anc)]
        if k == 2:
            assert got == []  # no update has three later ones yet
    got += [u for u, _ in s.flush()]
    assert got == list(range(10))


@pytest.mark.parametrize("seed", [1, 3])
def test_the_smoothed_trajectory_is_closer_to_the_truth(seed: int, tmp_path: Path) -> None:
    """On the office map with the default noise, tracking from the reference: the smoothed poses
    (10 updates later) have a lower error than the filtered ones. Measured on seeds 1, 2, 3 at 600
    steps: RMSE 0.056 -> 0.047, 0.043 -> 0.041, 0.054 -> 0.046 m; medians 15-23 % lower."""
    log = tmp_path / "s.mcap"
    r = runner.invoke(app, ["simulate", str(OFFICE_MAP), "-o", str(log), "--seed", str(seed), "--steps", "400"])
    assert r.exit_code == 0, r.output
    run = tmp_path / "run"
    ingest(log, run)
    # at the configured motion noise: scaled to the log's (motion.noise_refit), the filtered poses
    # gain what the smoother did (seed 3: median 0.0374 -> 0.0346 m; smoothed 0.0328 -> 0.0360 m,
    # RMSE 0.041 m either way)
    r = runner.invoke(app, ["filter", str(run), "--init", "reference", "--set", "motion.noise_refit=false"])
    assert r.exit_code == 0, r.output
    ref = load_ingest(run).reference
    assert ref is not None
    errors = {}
    for name in ("trajectory", "smoothed"):
        t = pq.read_table(run / "filter" / f"{name}.parquet").to_pandas()
        at, _ = interpolate_poses(ref.t, ref.xyt, t.t.to_numpy())
        e = np.hypot(t.x - at[:, 0], t.y - at[:, 1])[30:]
        assert np.isfinite(e).all()
        errors[name] = float(np.median(e))
    assert errors["smoothed"] < 0.95 * errors["trajectory"], errors
    tum = read_tum(run / "filter" / "smoothed.tum")
    assert tum.t.shape[0] == len(t)


def test_smoothed_pairs_by_hand() -> None:
    # The hand example above. Lag 1: update 0's pair is traced from set 1's weights, update 1's
    # from set 2's. Lag 2: update 0's pair from set 2's, where set 2's particles 0 and 1 descend
    # from the same pair (set 0's 2, set 1's 0): merged, weight 0.75.
    poses = [np.array([[0.0, 0, 0], [1.0, 0, 0], [2.0, 0, 0]]), np.array([[2.1, 0, 0], [2.2, 0, 0]]),
             np.array([[3.0, 0, 0], [3.2, 0, 0], [9.0, 0, 0]])]
    ancestors = [None, np.array([2, 2]), np.array([0, 0, 1])]
    weights = [np.full(3, 1 / 3), np.array([0.9, 0.1]), np.array([0.5, 0.25, 0.25])]
    pairs = {}
    for lag in (1, 2):
        s = FixedLagSmoother(lag=lag, keep_pairs=True)
        for p, a, w in zip(poses, ancestors, weights, strict=True):
            s.push(p, np.log(w), a)
        s.flush()
        pairs[lag] = s.pairs
    first, second = pairs[1]
    assert (first.update, second.update) == (0, 1)
    np.testing.assert_allclose(first.before[:, 0], [2.0, 2.0])
    np.testing.assert_allclose(first.after[:, 0], [2.1, 2.2])
    np.testing.assert_allclose(first.weight, [0.9, 0.1])
    np.testing.assert_allclose(second.before[:, 0], [2.1, 2.1, 2.2])
    np.testing.assert_allclose(second.after[:, 0], [3.0, 3.2, 9.0])
    np.testing.assert_allclose(second.weight, [0.5, 0.25, 0.25])
    first = pairs[2][0]
    assert first.update == 0
    np.testing.assert_allclose(first.after[:, 0], [2.1, 2.2])
    np.testing.assert_allclose(first.weight, [0.75, 0.25])


def test_the_undecided_start_s_updates_take_the_smoother_s_pose_only_where_the_set_lag_updates_later_had_decided() -> None:
    from pipeline.filters.smoothing import decided_by_lag

    undecided = [True, True, True, True, False, False, False, True, False, False]
    # lag 2: updates 0-1 are smoothed by sets 2-3, still undecided; 2-3 by 4-5, decided; the
    # relocalization's update 7 by 9; update 9 (the last) by itself
    assert decided_by_lag(undecided, 2) == [2, 3, 7]
    assert decided_by_lag(undecided, 0) == []
    assert decided_by_lag([True, True], 5) == []  # never decided: the last set holds every place
