"""The check of the trajectory's place over the whole map (pipeline.filters.placement, and the stage's
settle_place): its rule and its warnings by hand, and real logs where sampling settles in a wrong
place (robotdata1 from its scan 520, robotdata3 from 850). The symmetric maps' case is in
test_symmetric.py."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from pipeline.filters.mcl import HYPOTHESIS_SWITCH
from pipeline.filters.placement import PlaceCheck, place_evidence
from pipeline.stages.filter import RETRACK_MARGIN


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
    # tracked again there, the other place explains the log within a switch's margin of ours
    # (of those tracked again, the one that explains it best is named: not the lost one, nor the worse)
    tracked = {**_check(100.0, 70.0).as_dict(), "decided": False, "moved": [], "tracked": [
        {"from": [3.0, 4.0, 1.5], "at_scan": 40, "gain": -12.0, "lost": False, "taken": False},
        {"from": [5.0, 6.0, 0.5], "at_scan": 40, "gain": 4.2, "lost": False, "taken": False},
        {"from": [7.0, 8.0, 0.0], "at_scan": 40, "gain": 30.0, "lost": True, "taken": False}]}
    w = filter_warnings({**base, "place_check": tracked})
    assert len(w) == 1 and "moved to (5.00, 6.00, 0.50), the log explains the scans about as well as at ours (by +4.2)" \
        in w[0], w
    # with the beam model's say (scripted values): of the places that kept track with evidence of at
    # least -1 (about as good as ours), the one of most evidence is named, with both gains
    for t, (b, e) in zip(tracked["tracked"], [(50.0, -0.7), (-300.0, -0.8), (0.0, 3.0)], strict=True):
        t.update(beam_gain=b, evidence=e)
    tracked["tracked"][0]["gain"] = 12.0
    w = filter_warnings({**base, "place_check": tracked})
    assert len(w) == 1 and "moved to (3.00, 4.00, 1.50)" in w[0] and "(by +12.0; by the beam model +50.0, evidence -0.7)" \
        in w[0], w
    # moved: the forward pass's loss is not the trajectory's, and the move is a note
    from pipeline.stages.filter import filter_notes

    move = {"from": [3.0, 4.0, 1.5], "at_scan": 40, "gain": 60.0, "lost": False, "taken": True}
    moved = {**_check(100.0, 20.0).as_dict(), "moved": [move], "tracked": []}
    assert filter_warnings({**base, "lost_at_scans": [12], "place_check": moved}) == []
    n = filter_notes({**base, "place_check": moved})
    assert len(n) == 1 and "(3.00, 4.00, 1.50) at scan 40" in n[0] and "by 60.0" in n[0], n


def test_a_move_away_from_the_place_both_passes_agreed_on_is_a_warning() -> None:
    """The forward pass and the pass from the end, two global localizations from either end of the
    log, agreed on a place; the place check moved the whole trajectory elsewhere: the scans alone do
    not decide, and the user hears so. A move when the two passes disagreed (what the check is for:
    a place neither pass came near) stays a note."""
    from pipeline.stages.filter import filter_notes, filter_warnings

    base = {"lost_at_scans": [], "switched_at_scans": [], "other_hypotheses": [], "collapse": {}}
    move = {"from": [39.95, 40.65, -1.24], "at_scan": 254, "moved_m": 7.04, "gain": 39.2, "lost": False, "taken": True}
    moved = {**_check(100.0, 40.0).as_dict(), "moved": [move], "tracked": []}
    agreed = {"agrees": True, "undecided": False, "taken": [], "scans": [0, 590], "distance_m": 0.38, "gain": -106.9,
              "lost": False}
    w = filter_warnings({**base, "place_check": moved, "reverse_pass": agreed})
    assert len(w) == 1 and "agreed on one place" in w[0] and "moved the whole trajectory 7.0 m" in w[0], w
    assert "from scan 254 (better by +39.2)" in w[0] and "(filter.place_check)" in w[0], w
    assert filter_warnings({**base, "place_check": moved, "reverse_pass": {**agreed, "agrees": False}}) == []
    assert filter_warnings({**base, "place_check": moved, "reverse_pass": None}) == []  # no pass from the end
    assert len(filter_notes({**base, "place_check": moved, "reverse_pass": agreed})) == 1  # the move's note stays


def test_a_place_left_untried_after_the_last_move_is_not_decided(monkeypatch: pytest.MonkeyPatch) -> None:
    # settle_place's loop by hand: each check finds a placement 16 nats behind ours (within
    # RETRACK_MARGIN, so near), each tracking-again takes it. After MAX_MOVES moves a near placement
    # is still untried: the place is not decided, although the rigid margin (16) alone would say it is
    # (robotdata3 from 850 seed 0 at 3b9c905: two moves, 5.7 m off, unwarned).
    import pipeline.stages.filter as stage

    class _Track:
        poses = np.zeros((3, 3))

        def updated(self) -> np.ndarray:
            return np.ones(3, dtype=bool)

    scans = type("S", (), {"ranges": np.zeros((3, 1))})()
    near = np.array([3.0, 4.0, 1.5])
    check = PlaceCheck(100.0, 84.0, near, 6.5, np.pi, 900, frame=np.zeros(3), frame_row=1, others=((near, 84.0),))
    assert check.decided and check.margin is not None and HYPOTHESIS_SWITCH < check.margin < RETRACK_MARGIN
    calls: list[int] = []

    def retracked(*args: object, **kwargs: object) -> list[dict[str, object]]:
        calls.append(1)
        return [{"from": list(near), "at_scan": 1, "gain": 30.0, "lost": False, "taken": True}]

    monkeypatch.setattr(stage, "check_place", lambda *a, **k: check)
    monkeypatch.setattr(stage, "localize_at_placements", retracked)
    monkeypatch.setattr(stage, "beam_judge", lambda mcl: object())
    got = stage.settle_place(None, _Track(), scans, np.arange(3), seed=0, smoother_lag=0)  # type: ignore[arg-type]
    assert len(got["moved"]) == stage.MAX_MOVES == len(calls) and got["decided"] is False
    # nothing near after a move: the check's own margin decides, as before
    far = PlaceCheck(100.0, 100.0 - RETRACK_MARGIN - 1, near, 6.5, np.pi, 900, frame=np.zeros(3), frame_row=1,
                     others=((near, 100.0 - RETRACK_MARGIN - 1),))
    monkeypatch.setattr(stage, "check_place", lambda *a, **k: far)
    got = stage.settle_place(None, _Track(), scans, np.arange(3), seed=0, smoother_lag=0)  # type: ignore[arg-type]
    assert got["moved"] == [] and got["decided"] is True


def test_a_place_tracked_again_counts_its_best_track_that_kept_track(monkeypatch: pytest.MonkeyPatch) -> None:
    # best_track by hand: the tracks' scores are scripted (their poses' first x); of those that did
    # not lose track the best counts, and only when every one lost does a lost one
    import pipeline.stages.filter as stage

    runs: list[tuple[float, bool]] = []

    def tracked(*args: object, stream: list[int], **kwargs: object) -> tuple[np.ndarray, np.ndarray, bool]:
        score, lost = runs[len(tracked.streams)]  # type: ignore[attr-defined]
        tracked.streams.append(stream)  # type: ignore[attr-defined]
        return np.full((2, 3), score), np.zeros((2, 3, 3)), lost

    monkeypatch.setattr(stage, "track_both_ways", tracked)
    monkeypatch.setattr(stage, "scan_scores", lambda mcl, poses, *a: poses[..., 0] / 2)  # (tracks, rows)
    assert stage.TRACKS_PER_PLACE == 2
    for script, want in (([(5.0, False), (9.0, False)], (9.0, False)), ([(5.0, False), (9.0, True)], (5.0, False)),
                         ([(5.0, True), (3.0, True)], (5.0, True))):
        runs[:] = script
        tracked.streams = []  # type: ignore[attr-defined]
        log = type("S", (), {"ranges": np.zeros((2, 1))})()
        got = stage.best_track(None, log, np.arange(2), 0, np.zeros(3), np.arange(2),  # type: ignore[arg-type]
                               stream=[7, 2], smoother_lag=0, judge=None)  # type: ignore[arg-type]
        assert (got.score, got.lost) == want and got.poses[0, 0] == want[0]
        assert got.scores == [v for v, _ in script]  # every track's score, lost or not
        assert got.beam_scores == got.scores and got.beam == got.score  # the judge scored the same tracks
        assert tracked.streams[0] == [7, 2] and tracked.streams[1] != [7, 2]  # type: ignore[attr-defined]


def test_the_evidence_of_a_place_counts_each_sensor_model_in_its_own_noise() -> None:
    # by hand: gains over the larger of the tracks' spread and HYPOTHESIS_SWITCH (10)
    assert place_evidence(20.0, -400.0, 5.0, 100.0) == pytest.approx(20 / 10 - 400 / 100)
    assert place_evidence(177.0, -176.0, 6.0, 32.0) == pytest.approx(17.7 - 5.5)
    assert place_evidence(15.0, 0.0, 0.0, 0.0) == pytest.approx(1.5)  # a field gain of 1.5 switches alone
    assert place_evidence(-30.0, 600.0, 60.0, 200.0) == pytest.approx(-0.5 + 3.0)


_PLACE = np.array([3.0, 4.0, 1.5])
_CHECK = PlaceCheck(100.0, 95.0, _PLACE, 5.0, np.pi, 900, frame=np.zeros(3), frame_row=1, others=((_PLACE, 95.0),))
_LOG = type("S", (), {"ranges": np.zeros((4, 1))})()


def _tracked_again(monkeypatch: pytest.MonkeyPatch, ours: tuple[float, bool, list[float], float, list[float]],
                   theirs: tuple[float, bool, list[float], float, list[float]]) -> tuple[list[dict[str, object]], object]:
    """localize_at_placements by hand, on 4 rows, ours at x = 0 and one placement (x = 3): each place's
    best track scripted as (field score, lost, its tracks' field scores, beam score, its tracks' beam
    scores). The verdicts, and the track (its poses' x says whose)."""
    import pipeline.stages.filter as stage
    from pipeline.filters.driver import Estimate, Track

    n = 4
    track = Track(np.zeros((n, 3)), [Estimate(np.zeros(3), np.eye(3), 1, 1.0, 0.0, False, True) for _ in range(n)])

    def best(mcl: object, s: object, scans: object, row: int, pose: np.ndarray, *a: object,
             **k: object) -> stage.PlaceTrack:
        score, lost, scores, beam, beams = theirs if pose[0] == 3.0 else ours
        return stage.PlaceTrack(score, np.tile(pose, (n, 1)), np.full((n, 3, 3), 0.5), lost, scores, beam, beams)

    monkeypatch.setattr(stage, "best_track", best)
    got = stage.localize_at_placements(None, track, _LOG, np.arange(n), _CHECK, [_PLACE],  # type: ignore[arg-type]
                                       stream=[0, 2], smoother_lag=0, judge=object())  # type: ignore[arg-type]
    return got, track


@pytest.mark.parametrize(("ours_lost", "taken"), [(True, True), (False, False)])
def test_a_placement_whose_track_lost_is_taken_only_when_ours_tracked_again_lost_too(
        monkeypatch: pytest.MonkeyPatch, ours_lost: bool, taken: bool) -> None:
    # ours tracked again scores 100, the placement's track 130 (+30, beyond a switch's margin) but lost
    # track. Lost alone is no answer when ours kept track; when ours lost it too, the log loses every
    # tracker (robotdata1 from 520 seed 1: a cluttered room at the end; the placement was right, ours
    # 3-9 m off), and the scores decide.
    got, track = _tracked_again(monkeypatch, (100.0, ours_lost, [100.0, 95.0], 0.0, [0.0, 0.0]),
                                (130.0, True, [130.0, 120.0], 0.0, [0.0, 0.0]))
    assert len(got) == 1 and got[0]["gain"] == pytest.approx(30.0) and got[0]["lost"] is True
    assert got[0]["evidence"] == pytest.approx(3.0)  # +30 over the placement's tracks' spread of 10
    assert got[0]["ours_lost"] is ours_lost and got[0]["taken"] is taken
    assert (track.poses[:, 0] == (3.0 if taken else 0.0)).all()  # type: ignore[attr-defined]


@pytest.mark.parametrize(("beam_gain", "taken"), [(-400.0, False), (-50.0, True), (0.0, True)])
def test_a_move_the_field_wants_and_the_beam_model_refutes_is_not_taken(
        monkeypatch: pytest.MonkeyPatch, beam_gain: float, taken: bool) -> None:
    # the placement's track gains +20 on ours by the field (2 switches' margins: its tracks 4 apart,
    # ours 2), and beam_gain by the beam model, whose tracks of one place lie 100 apart. -400 is 4 of
    # the beam model's noise against 2 of the field's: not taken, and the place is then decided for
    # ours (below -1); -50 leaves +1.5, taken (robotdata3 from 650: field +14 to +22, beam -748 to
    # -873, the wrong place each time).
    import pipeline.stages.filter as stage

    ours = (100.0, False, [100.0, 98.0], 0.0, [0.0, -30.0])
    theirs = (120.0, False, [120.0, 116.0], beam_gain, [beam_gain, beam_gain - 100.0])
    got, track = _tracked_again(monkeypatch, ours, theirs)
    assert got[0]["gain"] == pytest.approx(20.0) and got[0]["beam_gain"] == pytest.approx(beam_gain)
    assert got[0]["evidence"] == pytest.approx(2.0 + beam_gain / 100.0)
    assert got[0]["taken"] is taken and (track.poses[:, 0] == (3.0 if taken else 0.0)).all()  # type: ignore[attr-defined]
    if not taken:  # settle_place reads the verdict: refuted by -2 is decided for ours, no warning
        monkeypatch.setattr(stage, "check_place", lambda *a, **k: _CHECK)
        monkeypatch.setattr(stage, "beam_judge", lambda mcl: object())
        settled = stage.settle_place(None, track, _LOG, np.arange(4), seed=0, smoother_lag=0)  # type: ignore[arg-type]
        assert settled["moved"] == [] and settled["decided"] is True


def _cut_run(tmp_path: Path, log: str, first: int) -> Path:
    """The CMU log from its scan ``first`` on, ingested, on the Wean Hall map."""
    from typer.testing import CliRunner

    from cli.main import app
    from pipeline.stages.scenarios import cmu_from_scan
    from tests.conftest import dataset

    runner = CliRunner()
    cut = cmu_from_scan(dataset(f"wean-hall/{log}.log"), first, tmp_path / f"{log}-from-{first}.log")
    run = tmp_path / "run"
    assert runner.invoke(app, ["ingest", str(cut), "-o", str(run), "-q"]).exit_code == 0
    assert runner.invoke(app, ["map", "load", str(dataset("wean-hall/wean.dat")), str(run)]).exit_code == 0
    return run


@pytest.mark.long
@pytest.mark.slow
def test_robotdata1_from_520_settled_in_a_wrong_place_is_moved_to_the_right_one(tmp_path: Path) -> None:
    """robotdata1 from its scan 520 at seed 0: every pass settles 3.8 m from the consensus
    (bench/localization.py at a6bd56d: 7 of 10 right, this one among the wrong). The whole
    trajectory fits the map 181 nats better 4.1 m away; tracked again from there both ways, the
    log is right, and that place in turn is decided."""
    from typer.testing import CliRunner

    from tests.conftest import dataset, filter_json, late_error

    run = _cut_run(tmp_path, "robotdata1", 520)
    r, meta = filter_json(CliRunner(), run, 0)
    place = meta["place_check"]
    assert len(place["moved"]) == 1 and place["moved"][0]["gain"] > 100, place  # +175
    assert place["decided"] and place["margin"] > HYPOTHESIS_SWITCH, place  # +126
    assert late_error(run, dataset("wean-hall-consensus/robotdata1.tum")) < 0.5  # 0.39 m
    assert not meta["warnings"] and not meta["diverged"], meta["warnings"]
    assert any("filter.place_check" in n for n in meta["notes"]) and "(filter.place_check)" in r.stderr


@pytest.mark.long
@pytest.mark.slow
def test_robotdata3_from_850_settled_in_a_wrong_place_is_moved_to_the_right_one(tmp_path: Path) -> None:
    """robotdata3 from its scan 850 (the robot turns round in a corridor and drives 8 m along it):
    without the place check most seeds settle 5-7 m from the consensus, confident, and no hypothesis
    near the truth is left (bench/localization.py at a6bd56d: 1 of 10 seeds right, 1 of the 9 wrong
    warned of). The whole trajectory fits the map far better elsewhere; tracking the best three
    placements again (MAX_TRACKED), the truth among them explains the log best: one move, and then no
    placement within RETRACK_MARGIN: right, and decided. Seed 8 (seed 3 until b3b74b6, whose draws
    no longer need the move; bench at b3b74b6: seed 8 moved by +131.2, margin +58.0, 0.21 m)."""
    from typer.testing import CliRunner

    from tests.conftest import dataset, filter_json, late_error

    run = _cut_run(tmp_path, "robotdata3", 850)
    r, meta = filter_json(CliRunner(), run, 8)
    place = meta["place_check"]
    assert [m["gain"] > 5 * HYPOTHESIS_SWITCH for m in place["moved"]] == [True], place  # +131.2
    assert place["decided"] and place["margin"] > RETRACK_MARGIN and place["tracked"] == [], place  # +58.0
    assert late_error(run, dataset("wean-hall-consensus/robotdata3.tum")) < 0.5  # 0.21 m
    assert not meta["warnings"], meta["warnings"]
    assert sum("filter.place_check" in n for n in meta["notes"]) == 1 and "(filter.place_check)" in r.stderr


def test_a_stretch_moved_off_its_place_is_found_and_put_back() -> None:
    """stretch_alternatives by hand on a simulated office log: the true trajectory has no stretch
    that fits the map better elsewhere; with updates 100-199 moved 1.5 m sideways (a slip to a
    neighbouring place), the stretches inside them fit their scans better back at the truth, by
    far more than a switch's margin, and no stretch away from them is moved."""
    from pipeline.filters.mcl import Mcl, MclConfig
    from pipeline.filters.placement import STRETCH_UPDATES, stretch_alternatives
    from pipeline.maps.mapserver import load_map
    from pipeline.simulate import simulate_scenario
    from pipeline.stages.simulate import OFFICE_MAP

    grid = load_map(OFFICE_MAP)
    sim = simulate_scenario(grid, np.random.default_rng(3), steps=300)
    s, truth = sim.log.scans, sim.log.reference
    assert truth is not None
    mcl = Mcl.build(grid, MclConfig(), angles=s.angles, range_max=s.range_max, mount=s.mount,
                    rng=np.random.default_rng(0))
    rows = np.arange(truth.xyt.shape[0])
    scans = np.arange(truth.xyt.shape[0])
    assert stretch_alternatives(mcl, truth.xyt, s.ranges, scans, rows) == []
    slipped = truth.xyt.copy()
    slipped[100:200, 0] += 1.5
    found = stretch_alternatives(mcl, slipped, s.ranges, scans, rows)
    # every stretch moved overlaps the slip (one half in it fits its scans better moved, too: the
    # tracking from there decides); each of those inside it goes back to the truth
    assert found and all(a.last >= 100 and a.first < 200 for a in found), [(a.first, a.last) for a in found]
    inside = [a for a in found if a.first >= 100 and a.last < 200]
    assert len(inside) == 100 // (STRETCH_UPDATES // 2) - 1 and min(a.gain for a in inside) > HYPOTHESIS_SWITCH
    for a in inside:
        assert np.hypot(*(a.pose[:2] - truth.xyt[a.row, :2])) < 0.15, (a.row, a.pose, truth.xyt[a.row])
    assert sorted(found, key=lambda b: -b.gain) == found


@pytest.mark.parametrize(("lost", "rejoined", "taken"), [(False, True, True), (True, True, False), (False, False, False)])
def test_a_stretch_tracked_again_is_taken_only_if_it_kept_track_and_rejoined_ours(
        monkeypatch: pytest.MonkeyPatch, lost: bool, rejoined: bool, taken: bool) -> None:
    # settle_stretches by hand: one stretch moved 2 m; tracked again from there, rows 10-29 are 2 m
    # off ours and each explains its scan better by 1 (+20 over the stretch, beyond the switch's 10).
    # Taken when the track kept track and came back to ours; a track apart over the whole log is
    # another place for the log (the place check's question), and a lost one no answer.
    import pipeline.stages.filter as stage
    from pipeline.filters.driver import Estimate, Track
    from pipeline.filters.placement import StretchAlternative

    n = 40
    ours = np.column_stack([np.arange(n) * 0.2, np.zeros(n), np.zeros(n)])
    track = Track(ours.copy(), [Estimate(ours[r].copy(), np.eye(3), 1, 1.0, 0.0, False, True) for r in range(n)])
    other = ours.copy()
    other[10:30, 1] += 2.0

    def tracked(*args: object, **kwargs: object) -> tuple[np.ndarray, np.ndarray, bool, bool]:
        covs = np.full((n, 3, 3), np.nan)
        covs[5:35] = 0.5 * np.eye(3)
        return other, covs, lost, rejoined

    monkeypatch.setattr(stage, "stretch_alternatives",
                        lambda *a, **k: [StretchAlternative(10, 29, 20, other[20], 40.0)])
    monkeypatch.setattr(stage, "track_until_rejoined", tracked)
    monkeypatch.setattr(stage, "scan_scores", lambda mcl, poses, *a: (poses[..., 1] > 1.0).astype(float))
    log = type("S", (), {"ranges": np.zeros((n, 1))})()
    got, moved = stage.settle_stretches(None, track, log, np.arange(n), seed=0)  # type: ignore[arg-type]
    assert len(got["tried"]) == 1 and got["tried"][0]["gain"] == pytest.approx(20.0)
    if taken:
        assert got["taken"] == [[10, 29]] and moved.sum() == 20 and track.poses[15, 1] == 2.0
        assert track.estimates[15].cov[0, 0] == 0.5 and track.estimates[5].cov[0, 0] == 1.0
        notes = stage.filter_notes({"stretch_check": got})
        assert len(notes) == 1 and "scans 10-29 fitted the map better 2.0 m from where they were" in notes[0], notes
        assert "elsewhere at scans 10-29" in notes[0] and "(by 20.0)" in notes[0] and "(filter.stretch_check)" in notes[0]
    else:
        assert got["taken"] == [] and not moved.any() and (track.poses == ours).all()


@pytest.mark.long
@pytest.mark.slow
def test_robotdata3_from_650_a_place_the_field_prefers_and_the_beam_model_refutes_is_not_taken(tmp_path: Path) -> None:
    """robotdata3 from its scan 650 at seed 2 (bench/localization.py, 2026-12-25: before the beam
    model had a say, one of the four wrong runs of ten, two of them warned of): the forward pass
    and the pass from the end agree on the consensus's place; the place check tracks the log
    again from a placement 11.3 m along the corridor, which the configured field prefers by +21.6
    (its beams reach the cluttered room through the corridor's wall) and the beam model puts 748
    behind. Not taken: the run stays right, and the place counts as decided."""
    from typer.testing import CliRunner

    from tests.conftest import dataset, filter_json, late_error

    run = _cut_run(tmp_path, "robotdata3", 650)
    _, meta = filter_json(CliRunner(), run, 2)
    assert meta["reverse_pass"]["agrees"], meta["reverse_pass"]
    place = meta["place_check"]
    far = [t for t in place["tracked"] if t["moved_m"] > 5 and t["gain"] > HYPOTHESIS_SWITCH]
    assert place["moved"] == [] and far, place
    assert all(t["beam_gain"] < -10 * HYPOTHESIS_SWITCH and t["evidence"] < -1 and not t["taken"] for t in far), far
    assert place["decided"] is True
    assert late_error(run, dataset("wean-hall-consensus/robotdata3.tum")) < 0.5
    assert not any("filter.place_check" in w for w in meta["warnings"]), meta["warnings"]
