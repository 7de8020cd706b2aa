"""The pass from the end of the log (pipeline.filters.reverse): the verdict's rule by hand."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from pipeline.filters.reverse import (
    APART_M,
    APART_RAD,
    Verdict,
    compare_passes,
    disagreeing_stretches,
    unsettled_opening,
)


def _line(n: int, dy: float = 0.0) -> np.ndarray:
    """n poses along x, shifted sideways by dy."""
    return np.column_stack([np.arange(n, dtype=float), np.full(n, dy), np.zeros(n)])


def _apart(n: int, rows: slice, dy: float = 3.0) -> np.ndarray:
    """``_line(n)`` moved sideways by ``dy`` at ``rows``."""
    r = _line(n)
    r[rows, 1] += dy
    return r


EVERY = np.ones(30, dtype=bool)


def test_passes_that_agree_confirm_each_other_whatever_the_scores() -> None:
    v = compare_passes(_line(30), _line(30, 0.3), np.zeros(30), np.full(30, 5.0), EVERY, reverse_lost=False)
    assert v.distance_m == pytest.approx(0.3) and v.gain == pytest.approx(150.0)
    assert v.agrees and not v.stretches and not v.taken and not v.undecided
    assert not v.rows(30).any()


def test_a_stretch_at_another_place_explained_better_by_more_than_the_margin_is_replaced() -> None:
    f, r = _line(30), _apart(30, slice(10, 20))
    r[9, 1] = r[20, 1] = 0.8  # within a hypothesis's separation, not yet back on the forward path
    fs, rs = np.zeros(30), np.zeros(30)
    rs[9:21] = 0.875  # +10.5 over the stretch, beyond the switch's 10
    rs[:9] = -50.0  # where the two agree the scores do not count for the stretch
    v = compare_passes(f, r, fs, rs, EVERY, reverse_lost=False)
    assert v.stretches == [(9, 21)] and v.taken == [(9, 21)] and v.taken_gain == pytest.approx(10.5)
    assert v.rows(30).tolist() == [False] * 9 + [True] * 12 + [False] * 9
    assert v.gain == pytest.approx(-439.5) and v.agrees and not v.undecided
    rs[9:21] = 0.75  # +9: within the margin, the forward pass's stays
    assert not compare_passes(f, r, fs, rs, EVERY, reverse_lost=False).taken
    few = EVERY.copy()
    few[10:13] = False  # 7 updates at the other place: a wobble, not a stretch
    rs[9:21] = 5.0
    assert not compare_passes(f, r, fs, rs, few, reverse_lost=False).stretches


def test_each_stretch_is_decided_on_its_own() -> None:
    # two twin rooms: the reverse pass is right in the first (it gains 40), the forward one in the
    # second (the reverse loses 60 there); over the whole log the reverse pass loses 20
    r = _apart(30, slice(2, 12))
    r[18:28, 1] -= 3.0
    fs, rs = np.zeros(30), np.zeros(30)
    rs[2:12], rs[18:28] = 4.0, -6.0
    v = compare_passes(_line(30), r, fs, rs, EVERY, reverse_lost=False)
    assert v.stretches == [(2, 12), (18, 28)] and v.taken == [(2, 12)] and v.gain == pytest.approx(-20.0)
    assert not v.undecided


def test_one_place_tracked_apart_is_decided_by_the_scans_as_another_place_is() -> None:
    # the reverse pass 0.7 m beside the forward one at rows 8-19 (12 updates): nearer than two
    # places (APART_M), farther than one (0.5 m): wean-hall-3-reversed seed 0's rows 209-282, a
    # set gone tight 0.4-0.95 m from where the pass from the end explains the scans by 138 nats
    f, r = _line(30), _apart(30, slice(8, 20), dy=0.7)
    fs, rs = np.zeros(30), np.zeros(30)
    rs[8:20] = 1.25  # +15 over the stretch: beyond the switch's 10, and 1.25 an update
    v = compare_passes(f, r, fs, rs, EVERY, reverse_lost=False)
    assert v.stretches == [(8, 20)] and v.taken == [(8, 20)] and v.taken_gain == pytest.approx(15.0)
    rs[8:20] = 0.75  # +9: within the margin, the forward pass's stays
    v = compare_passes(f, r, fs, rs, EVERY, reverse_lost=False)
    assert v.stretches == [(8, 20)] and not v.taken and not v.undecided
    rs[8:20] = 0.95  # +11.4: beyond the switch, but 0.95 an update (NEAR_GAIN_PER_UPDATE): a drift, not a gain
    assert not compare_passes(f, r, fs, rs, EVERY, reverse_lost=False).taken
    far = _apart(30, slice(8, 20))  # the same scores at two places: the switch's margin alone
    assert compare_passes(f, far, fs, rs, EVERY, reverse_lost=False).taken == [(8, 20)]
    # 0.7 m apart over the whole log, explained as well: one place either pass may track, not two answers
    v = compare_passes(f, _line(30, 0.7), fs, np.full(30, 0.1), EVERY, reverse_lost=False)
    assert not v.agrees and v.stretches == [(0, 30)] and not v.taken and not v.undecided
    few = EVERY.copy()
    few[8:11] = False  # 9 updates beside it: a wobble
    assert not compare_passes(f, r, fs, np.full(30, 5.0), few, reverse_lost=False).stretches
    assert not compare_passes(f, _apart(30, slice(8, 20), dy=0.45), fs, np.full(30, 5.0), EVERY,
                              reverse_lost=False).stretches  # within 0.5 m: one place, agreed


def test_a_path_rejoins_the_other_only_facing_the_same_way() -> None:
    r = _apart(30, slice(5, 20))
    r[3:5, 2] = r[20:22, 2] = np.pi  # close by, but facing the other way: not a place to pass over
    r[3:5, 1] = r[20:22, 1] = 0.1
    assert disagreeing_stretches(_line(30), r, EVERY) == [(3, 22)]
    r = _line(30)
    r[5:15, 2] = APART_RAD + 0.05  # in place, turned: another place
    assert disagreeing_stretches(_line(30), r, EVERY) == [(5, 15)]


def test_two_trajectories_apart_that_explain_the_log_as_well_are_undecided() -> None:
    f, r = _line(30), _line(30, 3.0)
    v = compare_passes(f, r, np.zeros(30), np.full(30, 0.3), EVERY, reverse_lost=False)
    assert v.stretches == [(0, 30)] and not v.taken and v.undecided and v.gain == pytest.approx(9.0)
    v = compare_passes(f, r, np.zeros(30), np.full(30, -0.3), EVERY, reverse_lost=False)
    assert not v.taken and v.undecided  # the forward one 9 better: still within the margin
    v = compare_passes(f, r, np.zeros(30), np.full(30, -0.5), EVERY, reverse_lost=False)
    assert not v.agrees and not v.taken and not v.undecided  # 15 worse: decided for the forward one


def test_a_reverse_pass_that_lost_track_is_a_doubt_not_an_answer() -> None:
    v = compare_passes(_line(30), _line(30, 3.0), np.zeros(30), np.full(30, 5.0), EVERY, reverse_lost=True)
    assert not v.taken and v.undecided and v.lost and v.gain == pytest.approx(150.0)


def test_rows_without_a_pose_in_either_pass_are_left_out() -> None:
    f, r = _line(30), _line(30, 2 * APART_M)
    f[0] = np.nan  # a row before the first update
    rs = np.ones(30)
    rs[0] = 100.0
    v = compare_passes(f, r, np.zeros(30), rs, EVERY, reverse_lost=False)
    # widened over the row without a forward pose, which scores nothing
    assert v.stretches == [(0, 30)] and v.taken_gain == pytest.approx(29.0) and v.gain == pytest.approx(29.0)
    nothing = compare_passes(np.full((3, 3), np.nan), _line(3), np.zeros(3), np.zeros(3), EVERY[:3], reverse_lost=False)
    assert np.isnan(nothing.distance_m) and not (nothing.agrees or nothing.taken or nothing.undecided)


def test_the_opening_rows_where_the_forward_set_spread_over_places_are_the_reverse_pass_s() -> None:
    # by hand: the forward spread 9.6, 6.8, 3.1 m, then 0.5 (ACES seed 0's first rows); the reverse
    # pass 0.1 m throughout, near at row 3: its first 3 rows replace the forward ones
    fwd = np.array([9.6, 6.8, 3.1, 0.5, 0.2])
    rev = np.full(5, 0.1)
    near = np.ones(5, dtype=bool)
    assert unsettled_opening(fwd, rev, near, reverse_lost=False) == 3
    assert unsettled_opening(fwd, rev, near, reverse_lost=True) == 0  # a lost reverse pass is no answer
    assert unsettled_opening(fwd, rev, np.array([1, 1, 1, 0, 1], dtype=bool), reverse_lost=False) == 0  # apart there
    assert unsettled_opening(fwd, np.array([0.1, 2.0, 0.1, 0.1, 0.1]), near, reverse_lost=False) == 0  # wide too
    assert unsettled_opening(np.array([0.5, 9.0, 0.2]), rev[:3], near[:3], reverse_lost=False) == 0  # settled at once
    assert unsettled_opening(np.full(3, 5.0), rev[:3], near[:3], reverse_lost=False) == 0  # never settles
    assert unsettled_opening(np.array([APART_M, 0.2]), rev[:2], near[:2], reverse_lost=False) == 0  # at the bound: settled
    v = Verdict(0.1, 0.0, False, True, opening=2)
    assert v.rows(4).tolist() == [True, True, False, False]
    assert v.as_dict(np.array([10, 11, 12, 13]))["opening"] == [10, 11]
    assert Verdict(0.1, 0.0, False, True).as_dict(np.arange(4))["opening"] is None
    # compare_passes gives it its verdict, the two passes near where the forward set settles
    f = np.zeros((5, 3))
    scores, every = np.zeros(5), np.ones(5, dtype=bool)
    v = compare_passes(f, f.copy(), scores, scores, every, reverse_lost=False, forward_spread=fwd, reverse_spread=rev)
    assert v.opening == 3 and v.rows(5).tolist() == [True, True, True, False, False]
    assert compare_passes(f, f.copy(), scores, scores, every, reverse_lost=False).opening == 0  # no spreads given


@pytest.mark.long
@pytest.mark.slow
def test_robotdata1_played_backwards_is_localized_from_its_end_where_its_start_misled(tmp_path: Path) -> None:
    """robotdata1 played backwards (its last scan first, every metre driven in reverse): from its
    start, at seed 1, the global localization settles 18 m off and stays there (bench/localization.py
    at ccc492b, 10 seeds: 7 of 10 right); localized again from its end, which is robotdata1's own
    start, the log is right, and explains the scans better by hundreds of nats (10 of 10 right)."""
    from typer.testing import CliRunner

    from cli.main import app
    from pipeline.stages.scenarios import cmu_reversed, poses_reversed
    from pipeline.store import read_tum, write_tum
    from pipeline.types import Poses
    from tests.conftest import dataset, filter_json, late_error

    runner = CliRunner()
    log, mirror = cmu_reversed(dataset("wean-hall/robotdata1.log"), tmp_path / "robotdata1-reversed.log")
    run = tmp_path / "run"
    assert runner.invoke(app, ["ingest", str(log), "-o", str(run), "-q"]).exit_code == 0
    assert runner.invoke(app, ["map", "load", str(dataset("wean-hall/wean.dat")), str(run)]).exit_code == 0
    c = read_tum(dataset("wean-hall-consensus/robotdata1.tum"))
    keep = c.t >= c.t[0] + 0.3 * (c.t[-1] - c.t[0])  # the consensus's own convergence left out
    consensus = tmp_path / "consensus.tum"
    write_tum(consensus, poses_reversed(Poses(c.t[keep], c.x[keep], c.y[keep], c.theta[keep]), mirror))
    r, meta = filter_json(runner, run, 1)
    rev = meta["reverse_pass"]
    assert rev["taken"] and not rev["lost"] and rev["distance_m"] > 10 and rev["taken_gain"] > 200, rev  # 18.5 m, +562
    assert late_error(run, consensus) < 0.2  # 0.04 m
    assert any("filter.reverse_pass" in n for n in meta["notes"]) and "(filter.reverse_pass)" in r.stderr
    assert not meta["warnings"], meta["warnings"]
    assert not meta["diverged"]


def test_what_the_pass_from_the_end_decided_is_said_and_replaces_the_forward_pass_s_warnings() -> None:
    from pipeline.stages.filter import divergence, filter_notes, filter_warnings

    base = {"lost_at_scans": [40, 300], "relocalized_at_scans": [40, 300], "switched_at_scans": [120],
            "retraced": {"scans": 0}, "other_hypotheses": [{"x": 1.0, "y": 2.0, "theta": 0.0, "log_odds": -3.0}],
            "collapse": {}}
    rev = {"distance_m": 6.2, "gain": 80.0, "lost": False, "agrees": False, "stretches": [[0, 150], [280, 399]],
           "taken": [[0, 150]], "taken_gain": 95.5, "undecided": False, "scans": [0, 399]}
    w = filter_warnings({**base, "reverse_pass": rev})
    # the loss at 40 and the switch at 120 lie in the replaced stretch; 300 and the end do not
    assert any("lost track at scan 300;" in x for x in w) and not any("120" in x for x in w), w
    assert any("not decided" in x and "log odds -3.0" in x for x in w), w
    n = filter_notes({**base, "reverse_pass": rev})
    assert any("elsewhere at scans 0-150" in x and "by 95.5" in x and "filter.reverse_pass" in x for x in n), n
    # the end replaced too: the places kept at the forward pass's end are not the trajectory's
    end = {**rev, "taken": [[0, 150], [280, 399]]}
    w = filter_warnings({**base, "reverse_pass": end})
    assert not any("lost track" in x or "not decided" in x or "changed its mind" in x for x in w), w
    # two answers: said with the distance and the gain
    both = {**rev, "taken": [], "taken_gain": 0.0, "gain": 4.5, "undecided": True}
    w = filter_warnings({**base, "lost_at_scans": [], "switched_at_scans": [], "other_hypotheses": [],
                         "reverse_pass": both})
    assert len(w) == 1 and "median 6.2 m" in w[0] and "+4.5" in w[0] and "filter.reverse_pass" in w[0], w
    # --fail-on-divergence names a loss even when no warning is left of it
    assert divergence({**base, "lost_at_scans": [40], "reverse_pass": end}) == "filter lost track at scan 40"


def test_an_undecided_global_start_takes_the_line_of_the_place_decided_whatever_the_scores() -> None:
    # The forward pass's global start held every place until row 12, its pose the heaviest of them,
    # 3 m off at rows 0-9 (that place fitting those scans best, as the heaviest of many does); from
    # row 10 on both passes follow one line. The reverse pass's pose there is that line's.
    f, r = _apart(30, slice(0, 10)), _line(30)
    fs, rs = np.zeros(30), np.zeros(30)
    fs[0:10] = 2.0  # the forward pass "explains" them better by 20
    undecided = np.zeros(30, dtype=bool)
    undecided[:12] = True
    v = compare_passes(f, r, fs, rs, EVERY, reverse_lost=False, forward_undecided=undecided,
                       reverse_undecided=np.zeros(30, dtype=bool))
    assert v.stretches == [(0, 10)] and v.taken == [(0, 10)] and v.taken_undecided == [(0, 10)]
    assert v.taken_gain == 0.0  # what the scored stretches gained: none was
    # by the scores alone the forward pass's stays
    assert not compare_passes(f, r, fs, rs, EVERY, reverse_lost=False).taken
    # a stretch the forward pass had decided on (a track, not a pick) is still judged by its scores
    decided_part = undecided.copy()
    decided_part[5:] = False
    assert not compare_passes(f, r, fs, rs, EVERY, reverse_lost=False, forward_undecided=decided_part,
                              reverse_undecided=np.zeros(30, dtype=bool)).taken
    # nor is it taken where the reverse pass was itself undecided, or lost
    assert not compare_passes(f, r, fs, rs, EVERY, reverse_lost=False, forward_undecided=undecided,
                              reverse_undecided=undecided).taken
    assert not compare_passes(f, r, fs, rs, EVERY, reverse_lost=True, forward_undecided=undecided,
                              reverse_undecided=np.zeros(30, dtype=bool)).taken


@pytest.mark.long
@pytest.mark.slow
def test_robotdata3_from_1050_s_undecided_start_is_the_line_of_the_place_it_decided_on(tmp_path: Path) -> None:
    """robotdata3 from its scan 1050 at seed 0: the global start holds every place for its first
    40-odd scans, its pose then the heaviest of them, 6.5-12.9 m from the consensus at scans 0-39
    (bench/localization.py, before the pass from the end took such a start's line). The pass from the end, on the decided place's line
    there, is within 0.34-0.41 m of it, and is taken although the heaviest places "explain" those
    scans better."""
    import pyarrow.parquet as pq
    from typer.testing import CliRunner

    from pipeline.geometry import interpolate_poses
    from pipeline.store import read_tum
    from tests.conftest import dataset, filter_json
    from tests.filters.test_placement import _cut_run

    run = _cut_run(tmp_path, "robotdata3", 1050)
    r, meta = filter_json(CliRunner(), run, 0)
    rev = meta["reverse_pass"]
    assert rev["taken_undecided"] and rev["taken_undecided"][0][0] == 0, rev
    assert "the global start had not decided" in r.stderr and not meta["warnings"], meta["warnings"]
    t = pq.read_table(run / "filter" / "trajectory.parquet")
    c = read_tum(dataset("wean-hall-consensus/robotdata3.tum"))
    at, ok = interpolate_poses(c.t, c.xyt, t.column("t").to_numpy()[:40])
    e = np.hypot(t.column("x").to_numpy()[:40] - at[:, 0], t.column("y").to_numpy()[:40] - at[:, 1])
    assert ok.all() and e.max() < 1.0, e.max()  # 0.42 m; 12.9 m before
