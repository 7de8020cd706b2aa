"""Issue 11, item 3 on the symmetric maps: with the defaults, a global localization keeps a pose
and its half-turn twin until the one distinguishing feature comes into view, then settles on the
right one (2 filter seeds per map)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from pipeline.filters.mcl import HYPOTHESIS_SWITCH, Mcl, MclConfig
from pipeline.filters.placement import check_place
from pipeline.geometry import wrap_angle
from pipeline.maps.draw import half_turn
from pipeline.maps.mapserver import load_map
from pipeline.stages.ingest import ingest
from pipeline.stages.scenarios import MOTION
from pipeline.stages.simulate import simulate
from pipeline.store import load_ingest

# The bench's hard logs (the feature comes into view at steps 205 and 214). On them the filter
# with position-only clusters and the book's reverse noise (MclConfig(cluster_angle=3.15,
# backwards=False), the code before d480e25) ended 6.8 m off on the twin rooms.
STEPS = 600


def _share(m: Mcl, pose: np.ndarray) -> float:
    """The weight within 0.5 m and 0.5 rad of ``pose``."""
    p, w = m.particles, np.exp(m.logw)
    near = (np.hypot(p[:, 0] - pose[0], p[:, 1] - pose[1]) <= 0.5) & (np.abs(wrap_angle(p[:, 2] - pose[2])) <= 0.5)
    return float(w[near].sum())


@pytest.fixture(scope="module", params=["twin-rooms", "corridor"])
def symmetric_log(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> tuple[str, object, object, int]:
    """The hard log as `bench/localization.py` has it (`bayeslog simulate NAME` with the hard logs'
    odometry noise, an MCAP file), ingested; its map, and the step the feature comes into view."""
    tmp = tmp_path_factory.mktemp(request.param)
    facts = simulate(request.param, tmp / "log.mcap", seed=0, steps=STEPS, overrides=MOTION)
    ingest(tmp / "log.mcap", tmp / "run")
    data = load_ingest(tmp / "run")
    assert data.reference is not None and facts["feature_in_view_at_step"] is not None
    return request.param, load_map(Path(facts["map_file"])), data, int(facts["feature_in_view_at_step"])


@pytest.mark.parametrize("seed", [0, 1])
def test_both_twins_are_kept_until_the_feature_decides(symmetric_log: tuple, seed: int) -> None:
    name, grid, log, feature_at = symmetric_log
    s, truth = log.scans, log.reference.xyt
    m = Mcl.build(grid, MclConfig(), angles=s.angles, range_max=s.range_max, range_min=s.range_min,
                  mount=s.mount, rng=np.random.default_rng(seed))
    m.init_global_beam(s.ranges[0])
    before: tuple[float, float] | None = None
    est = []
    for k in range(s.t.shape[0]):
        est.append(m.step(s.odom[k], s.ranges[k]).pose)
        if k == feature_at - 5:
            before = _share(m, truth[k]), _share(m, half_turn(grid, truth[k]))
    assert before is not None
    # Before the feature is in view the scans cannot tell the twins apart: neither is thrown away
    # (a filter that decides early is right in half the runs, as ours was on the twin rooms).
    assert min(before) >= 0.05, f"{name}: weight at the truth / its twin before the feature: {before}"
    err = np.hypot(*(np.asarray(est)[-20:, :2] - truth[-20:, :2]).T)
    assert np.all(err < 0.3), f"{name}: the last 20 poses are {err.max():.2f} m off"


def test_the_place_check_tells_the_twin_from_the_truth(symmetric_log: tuple) -> None:
    """The whole log moved rigidly over the map (pipeline.filters.placement): at the truth no other
    place fits its scans within a switch's margin; at the half-turn twin (a filter that settled on
    the wrong twin) the truth fits them better, and the check says where."""
    name, grid, log, _ = symmetric_log
    s, truth = log.scans, log.reference.xyt
    m = Mcl.build(grid, MclConfig(), angles=s.angles, range_max=s.range_max, range_min=s.range_min,
                  mount=s.mount, rng=np.random.default_rng(0))
    scans = np.arange(s.t.shape[0])
    rows = scans[::3]  # about the filter's update spacing
    right = check_place(m, truth, s.ranges, scans, rows)
    assert right.decided and right.margin is not None and right.margin >= HYPOTHESIS_SWITCH, f"{name}: {right}"
    wrong = check_place(m, half_turn(grid, truth), s.ranges, scans, rows)
    assert not wrong.decided and wrong.margin is not None and wrong.margin < -HYPOTHESIS_SWITCH, f"{name}: {wrong}"
    middle = truth[rows[rows.shape[0] // 2]]
    assert wrong.pose is not None and math.hypot(*(wrong.pose[:2] - middle[:2])) < 0.3
    # the twin's score is the truth's less what the feature's scans lose there
    assert wrong.elsewhere == pytest.approx(right.score, abs=5.0)
