"""The check of the trajectory's place over the whole map (pipeline.filters.placement): its rule and
its warning by hand, and the real log where sampling settles in a wrong place (robotdata3 from its
scan 850). The symmetric maps' case is in test_symmetric.py."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from pipeline.filters.mcl import HYPOTHESIS_SWITCH
from pipeline.filters.placement import PlaceCheck


def _check(score: float, elsewhere: float | None) -> PlaceCheck:
    pose = None if elsewhere is None else np.array([3.0, 4.0, 1.5])
    return PlaceCheck(score, elsewhere, pose, None if pose is None else 6.5, None if pose is None else np.pi, 900)


def test_a_place_is_decided_when_nothing_elsewhere_comes_within_a_switch_s_margin() -> None:
    assert _check(100.0, 100.0 - HYPOTHESIS_SWITCH).decided
    assert not _check(100.0, 100.0 - HYPOTHESIS_SWITCH + 0.5).decided  # almost as well
    assert not _check(100.0, 150.0).decided  # better elsewhere
    assert _check(100.0, None).decided and _check(100.0, None).margin is None  # no other placement
    d = _check(100.0, 130.0).as_dict()
    assert d["margin"] == pytest.approx(-30.0) and not d["decided"] and d["points"] == 900
    assert d["elsewhere"]["heading_deg"] == pytest.approx(180.0) and d["elsewhere"]["x"] == 3.0


def test_an_undecided_place_is_a_warning_that_says_where_and_by_how_much() -> None:
    from pipeline.stages.filter import filter_warnings

    base = {"lost_at_scans": [], "switched_at_scans": [], "other_hypotheses": [], "collapse": {}}
    assert filter_warnings({**base, "place_check": _check(100.0, 80.0).as_dict()}) == []
    assert filter_warnings({**base, "place_check": None}) == []
    w = filter_warnings({**base, "place_check": _check(100.0, 130.0).as_dict()})
    assert len(w) == 1 and "moved 6.5 m and turned 180 deg" in w[0] and "(3.00, 4.00, 1.50)" in w[0], w
    assert "better (by +30.0" in w[0] and "(filter.place_check)" in w[0], w
    w = filter_warnings({**base, "place_check": _check(100.0, 95.0).as_dict()})
    assert "almost as well (by -5.0" in w[0], w


def test_robotdata3_from_850_settled_in_a_wrong_place_is_warned_of(tmp_path: Path) -> None:
    """robotdata3 from its scan 850 (the robot turns round in a corridor and drives 8 m along it):
    at seed 3 every pass settles 7.3 m from the consensus, confident, and no hypothesis near the
    truth is left (bench/localization.py at a6bd56d: 1 of 10 seeds right, 1 of the 9 wrong warned
    of). The whole trajectory fits the map better elsewhere by over a hundred nats: a warning."""
    from typer.testing import CliRunner

    from cli.main import app
    from pipeline.stages.scenarios import cmu_from_scan
    from tests.conftest import dataset, filter_json, late_error

    runner = CliRunner()
    log = cmu_from_scan(dataset("wean-hall/robotdata3.log"), 850, tmp_path / "robotdata3-from-850.log")
    run = tmp_path / "run"
    assert runner.invoke(app, ["ingest", str(log), "-o", str(run), "-q"]).exit_code == 0
    assert runner.invoke(app, ["map", "load", str(dataset("wean-hall/wean.dat")), str(run)]).exit_code == 0
    r, meta = filter_json(runner, run, 3)
    assert late_error(run, dataset("wean-hall-consensus/robotdata3.tum")) > 2.0  # the failure: 7.3 m
    place = meta["place_check"]
    assert not place["decided"] and place["margin"] < -HYPOTHESIS_SWITCH, place  # -120.6
    assert any("filter.place_check" in w for w in meta["warnings"]) and "(filter.place_check)" in r.stderr
