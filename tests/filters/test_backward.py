"""Tracing a re-localized place back in time (pipeline.filters.backward): the split rule by hand,
and a real log whose global start was wrong until the filter found itself lost (the simulated
kidnapping is tests/filters/test_robust.py's)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from pipeline.filters.backward import best_retrace

runner = CliRunner()


def test_a_tracker_never_lost_replaces_from_the_start_through_the_re_localization_or_nothing() -> None:
    # rows 0-1 favour the forward trajectory (+3, +1), rows 2-4 the backward one (-2, -4, -1)
    forward = np.array([5.0, 4.0, 1.0, 0.0, 2.0])
    backward = np.array([2.0, 3.0, 3.0, 4.0, 3.0])
    assert best_retrace(forward, backward, first=0, lost=False, upto=3) == (0, 5, 3.0)  # -3 - 1 + 2 + 4 + 1
    # not lost: no kidnapping, so no split at row 2 although rows 2.. alone gain 7
    assert best_retrace(forward, backward + np.array([-9.0, 0, 0, 0, 0]), first=0, lost=False, upto=3) is None
    # the forward filter's start wrong until it re-localized at row 1 (the backward one gains +5, +4
    # there), both at one place since, the backward track a little worse (-1, -3, -8: its own noise):
    # the start is replaced through the row of the largest gain, not the whole log (-3) or nothing
    gains = np.array([5.0, 4.0, -1.0, -3.0, -8.0])
    assert best_retrace(np.zeros(5), gains, first=0, lost=False, upto=1) == (0, 2, 9.0)
    assert best_retrace(np.zeros(5), gains, first=0, lost=False, upto=3) == (0, 4, 5.0)  # through row 3 at least
    # the forward trajectory joins the backward one at no row after the re-localization (it went to
    # another place): the replacement runs to the end or not at all, by the whole log's gain
    apart = np.array([True, True, False, False, False])
    assert best_retrace(np.zeros(5), gains, first=0, lost=False, upto=1, joins=apart) is None  # 5 + 4 - 1 - 3 - 8
    assert best_retrace(np.zeros(5), gains + [0, 0, 0, 0, 6.0], first=0, lost=False, upto=1, joins=apart) == (0, 5, 3.0)
    # ... at one place again from row 3: stopping after row 2 is allowed again (9 - 1 = 8 > 9 - 1 - 3)
    assert best_retrace(np.zeros(5), gains, first=0, lost=False, upto=1,
                        joins=np.array([True, True, False, True, True])) == (0, 3, 8.0)
    # the start was right (-5, -4), and no later row makes up for it: nothing replaced
    assert best_retrace(np.zeros(5), np.array([-5.0, -4.0, 1.0, 3.0, 2.0]), first=0, lost=False, upto=1) is None


def test_a_tracker_lost_replaces_from_the_row_of_the_largest_gain() -> None:
    forward = np.array([5.0, 4.0, 1.0, 0.0, 2.0])
    backward = np.array([np.nan, 3.0, 3.0, 4.0, 3.0])  # it reached back to row 1
    backward[0] = 0.0  # rows it did not reach are not scored
    forward_unscored = forward.copy()
    forward_unscored[0] = 0.0
    # gains from row 1: -1 + 2 + 4 + 1 = 6; from 2: 7; from 3: 5; from 4: 1
    assert best_retrace(forward_unscored, backward, first=1, lost=True, upto=4) == (2, 5, 7.0)
    # the jump lies before the forward filter re-localized: at row 1 here
    assert best_retrace(forward_unscored, backward, first=1, lost=True, upto=1) == (1, 5, 6.0)
    assert best_retrace(backward, forward_unscored, first=1, lost=True, upto=4) is None  # nothing gains
    assert best_retrace(forward, backward, first=5, lost=True, upto=4) is None  # it reached no row
    # lost going back before it reached the re-localization (row 0): it says nothing of it
    assert best_retrace(forward_unscored, backward, first=1, lost=True, upto=0) is None


def test_a_row_no_scan_scored_at_the_carry_stays_the_forward_filters() -> None:
    # The robot is carried between rows 1 and 3; row 2 is no update (neither trajectory scored):
    # replacing from row 2 or from row 3 gains the same 9, and row 2 is left to the forward filter,
    # which last saw the robot there (the kidnapping log at simulator seed 3 had its row 300 moved
    # 10 m, to the place the robot reached only at row 301).
    forward = np.array([4.0, 4.0, 0.0, 1.0, 1.0])
    backward = np.array([1.0, 1.0, 0.0, 5.0, 6.0])
    assert best_retrace(forward, backward, first=0, lost=True, upto=4) == (3, 5, 9.0)


@pytest.mark.long
@pytest.mark.slow
def test_wean_hall_1_from_scan_520_is_traced_back_from_where_the_filter_found_itself_lost(tmp_path: Path) -> None:
    """robotdata1 from its 520th scan on (193 scans): the robot drives to the end of a corridor, turns
    round and drives back, and the global start decides for the corridor's mirror image (facing
    the other way, 3-9 m off); at scan 172 the filter is lost and re-localizes near the true place.
    Traced back from the end, the place found fits the scans all the way to the start (never lost)
    and explains them better up to and past the re-localization (bench/localization.py, 10 seeds, median error after the first 30 %:
    7 of 10 right at 0.44-0.48 m, one at 0.55 m, two at 2.6 and 3.8 m; before, 0 of 10, 3.1-6.0 m)."""
    import pyarrow.parquet as pq

    from tests.conftest import dataset, filter_json, late_error, wean_from

    run = wean_from(runner, tmp_path, 1, 520)
    consensus = dataset("wean-hall-consensus/robotdata1.tum")
    for seed in (2, 3):
        r, meta = filter_json(runner, run, seed, "--set", "filter.reverse_pass=false",
                               "--set", "filter.place_check=false", "--set", "filter.stretch_check=false")  # the backward trace's answer
        back = meta["retraced_back"]
        assert meta["lost_at_scans"] and back["lost"] is False and back["from_scan"] == 0, back
        # from the start through the re-localization (on to the row of the largest gain: 184 of 193 scans)
        assert back["to_scan"] >= meta["relocalized_at_scans"][-1] and back["gain"] > 100, back
        # no kidnapping: the loss is a note, and the trajectory one place's
        assert not any("lost track" in w for w in meta["warnings"]), meta["warnings"]
        assert any("traced back in time" in n for n in meta["notes"]) and "note: filter lost track" in r.stderr
        assert late_error(run, consensus) < 0.6, seed  # seeds 2, 3: 0.46, 0.47 m
        # the places made at the re-localization, about as likely over the 21 scans since, traced
        # back too: each fits the log back to scan 31-161 only (seeds 2, 3: 4 each, 97-310 nats
        # worse), so the place is decided
        traced = [o["traced_back"] for o in meta["other_hypotheses"] if "traced_back" in o]
        assert traced and all(t["lost"] and t["gain"] < -50 and not t["taken"] for t in traced), traced
        assert not any("not decided" in w for w in meta["warnings"]), meta["warnings"]
        tr, sm = (pq.read_table(run / "filter" / f).to_pandas() for f in ("trajectory.parquet", "smoothed.parquet"))
        assert np.nanmedian(np.hypot(tr.x - sm.x, tr.y - sm.y)) < 0.3, seed  # the smoothed one is retraced too
    filter_json(runner, run, 2, "--set", "filter.retrace=false")
    assert late_error(run, consensus) > 1.5  # online: 1.91 m (seed 3: 1.82; the mirror image, then lost)


def test_a_place_traced_back_that_does_not_fit_the_log_is_decided_against() -> None:
    from pipeline.stages.filter import filter_notes, filter_warnings

    def meta(traced: dict[str, object] | None) -> dict[str, object]:
        other = {"x": 1.0, "y": 2.0, "theta": 0.0, "log_odds": -3.0}
        return {"other_hypotheses": [{**other, **({"traced_back": traced} if traced else {})}]}

    assert "not decided" in filter_warnings(meta(None))[0]  # weighed only since it was split off
    assert "not decided" in filter_warnings(meta({"lost": False, "gain": -5.0, "taken": False}))[0]
    assert filter_warnings(meta({"lost": False, "gain": -20.0, "taken": False})) == []  # worse by the margin
    assert filter_warnings(meta({"lost": True, "gain": 3.0, "taken": False})) == []  # does not fit it all
    taken = meta({"lost": False, "gain": 42.0, "taken": True})
    assert filter_warnings(taken) == []
    assert "explains its scans better (by 42.0)" in filter_notes(taken)[0]



@pytest.mark.long
@pytest.mark.slow
def test_wean_hall_1_from_scan_100_the_re_localized_place_is_traced_back_when_the_end_s_tracker_is_lost(
        tmp_path: Path) -> None:
    """robotdata1 from its 100th scan on: the global start settles wrong, the filter is lost at scan 28
    and re-localizes at the right place. Traced back from the end, the tracker is lost at scans 133-146
    (robotdata1's hard stretch near its scan 240), before it reaches the re-localization, and so said
    nothing of it: at 2ade2ff the first 28 scans stayed at the wrong place and 6 of 10 seeds (all right
    after the first 30 %) were warned of the loss (bench/localization.py). Traced back from the
    re-localized place itself (SETTLE_UPDATES updates after it, scan 50 at seed 4), it reaches the start
    never lost and explains those scans 444 nats better: the start is right, and the loss a note
    (10 seeds: 0 of 10 warned, beam agreement 0.829 -> 0.853)."""
    import pyarrow.parquet as pq

    from pipeline.geometry import interpolate_poses
    from pipeline.store import read_tum
    from tests.conftest import dataset, filter_json, late_error, wean_from

    run = wean_from(runner, tmp_path, 1, 100)
    consensus = dataset("wean-hall-consensus/robotdata1.tum")
    r, meta = filter_json(runner, run, 4)
    back = meta["retraced_back"]
    assert meta["lost_at_scans"] == [28] and back["first_scan"] == 0 and back["lost"] is False, back
    assert isinstance(back["from"], int) and 28 < back["from"] < 100, back  # the re-localized place's tracker
    assert back["from_scan"] == 0 and back["to_scan"] == back["from"] and back["gain"] > 100, back
    assert not any("lost track" in w for w in meta["warnings"]), meta["warnings"]
    assert any(f"traced back in time from scan {back['from']}" in n for n in meta["notes"]), meta["notes"]
    assert "warning: filter lost track" not in r.stderr and "note: filter lost track at scan 28" in r.stderr
    # the first 28 scans: at the place the consensus has there (consensus poses from robotdata1's scan 100)
    t = pq.read_table(run / "filter" / "trajectory.parquet")
    tt = t.column("t").to_numpy()[:28]
    c = read_tum(consensus)
    at, ok = interpolate_poses(c.t, c.xyt, tt)
    err = np.hypot(t.column("x").to_numpy()[:28] - at[:, 0], t.column("y").to_numpy()[:28] - at[:, 1])[ok]
    assert err.size > 20 and float(np.median(err)) < 0.5, err
    assert late_error(run, consensus) < 0.5
