"""The jump check (the stage's settle_jumps): a trajectory that jumps against its odometry is
tracked across the jump from either side, and the side whose track explains the scans about the jump
better by more than a switch's margin, and never lost track, replaces the rows there. By hand: the
tracks and scores are scripted, the rule is the stage's."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

N = 40


def _ours() -> np.ndarray:
    """Driving +x at 0.2 m a row; from row 30 on the trajectory is 2 m sideways (a jump at row 30)."""
    ours = np.column_stack([np.arange(N) * 0.2, np.zeros(N), np.zeros(N)])
    ours[30:, 1] += 2.0
    return ours


def _settle(monkeypatch: pytest.MonkeyPatch, *, lost: bool, per_row: float) -> tuple[dict[str, Any], np.ndarray, Any]:
    """settle_jumps on _ours(): the track from the pose before the jump carries it on at y = 0 to the
    end (each of rows 30-39 scored ``per_row`` better there than ours); the one from the pose after
    it carries it back at y = 2 (scored worse by 1 a row there) and lost track if ``lost``."""
    import pipeline.stages.filter as stage
    from pipeline.filters.driver import Estimate, Track

    ours = _ours()
    track = Track(ours.copy(), [Estimate(ours[r].copy(), np.eye(3), 1, 1.0, 0.0, False, True) for r in range(N)])
    before = ours.copy()
    before[30:, 1] = 0.0
    after = ours.copy()
    after[20:30, 1] = 2.0
    calls: list[int] = []

    def tracked(mcl: object, s: object, scans: object, row: int, pose: np.ndarray, *a: object,
                **k: object) -> tuple[np.ndarray, np.ndarray, bool, bool]:
        calls.append(row)
        covs = np.full((N, 3, 3), np.nan)
        if row == 29:
            covs[19:] = 0.5 * np.eye(3)
            return before, covs, lost, False
        covs[20:31] = 0.5 * np.eye(3)
        return after, covs, lost, True

    def scores(mcl: object, poses: np.ndarray, *a: object) -> np.ndarray:
        # ours: 0 a row; the before-track's y = 0 from row 30: per_row; the after-track's y = 2 before row 30: -1
        rows = np.arange(N)
        return np.where((poses[..., 1] == 0) & (rows >= 30), per_row, np.where((poses[..., 1] == 2) & (rows < 30), -1.0, 0.0))

    monkeypatch.setattr(stage, "track_until_rejoined", tracked)
    monkeypatch.setattr(stage, "scan_scores", scores)
    log = type("S", (), {"ranges": np.zeros((N, 1)), "odom": np.column_stack([np.arange(N) * 0.2, np.zeros(N), np.zeros(N)])})()
    got, moved = stage.settle_jumps(None, track, log, np.arange(N), seed=0,  # type: ignore[arg-type]
                                    skip=np.zeros(N, dtype=bool), spread=np.zeros(N))
    assert calls == [29, 30]  # the pose on either side, once each
    return got, moved, track


def test_a_jump_is_put_back_where_the_track_from_before_it_explains_the_scans_after(
        monkeypatch: pytest.MonkeyPatch) -> None:
    import pipeline.stages.filter as stage

    got, moved, track = _settle(monkeypatch, lost=False, per_row=2.0)  # +20 over rows 30-39, beyond the switch's 10
    assert got["jumps"] == 1 and len(got["tried"]) == 1
    t = got["tried"][0]
    assert t["scan"] == 30 and t["jump_m"] == pytest.approx(2.0) and t["taken"] == "before"
    before, after = t["sides"]
    assert before["apart"] == [30, 39] and before["gain"] == pytest.approx(20.0)
    assert after["apart"] == [20, 29] and after["gain"] == pytest.approx(-10.0)
    assert moved.sum() == 10 and moved[30:].all() and (track.poses[30:, 1] == 0).all()
    assert track.estimates[35].cov[0, 0] == 0.5 and track.estimates[25].cov[0, 0] == 1.0 and (track.poses[:30, 1] == 0).all()
    notes = stage.filter_notes({"jump_check": got})
    assert notes == ["the trajectory jumped 2.0 m at scan 30: tracked across it from the pose before it, the robot was "
                     "elsewhere at scans 30-39, and that track explains those scans better (by 20.0): the trajectory "
                     "is that one there (filter.jump_check)"], notes


@pytest.mark.parametrize(("lost", "per_row"), [(True, 2.0), (False, 0.9)])
def test_a_jump_is_kept_when_the_track_across_lost_track_or_gains_less_than_a_switch(
        monkeypatch: pytest.MonkeyPatch, lost: bool, per_row: float) -> None:
    # lost: the robot was carried (the place it left does not explain the scans after); +9: within the margin
    import pipeline.stages.filter as stage

    got, moved, track = _settle(monkeypatch, lost=lost, per_row=per_row)
    assert got["tried"][0]["taken"] is None and not moved.any() and (track.poses == _ours()).all()
    assert stage.filter_notes({"jump_check": got}) == []


def test_every_excursion_of_a_log_that_jumps_often_is_tracked_across_once(monkeypatch: pytest.MonkeyPatch) -> None:
    # Six 10-row excursions 2 m sideways (12 jumps: out and back). The track across the jump out
    # rejoins ours where ours comes back, so the jump back is gone once that track is taken: each
    # excursion is tried once, and all six are put back (a 3-jump budget left a 13.6 m excursion of
    # a log with 7 jumps, Intel scaled 3x, untried; the scaled log in bench/README).
    import pipeline.stages.filter as stage
    from pipeline.filters.driver import Estimate, Track

    n = 140
    truth = np.column_stack([np.arange(n) * 0.2, np.zeros(n), np.zeros(n)])
    ours = truth.copy()
    for first in range(20, 140, 20):
        ours[first:first + 10, 1] = 2.0
    track = Track(ours.copy(), [Estimate(ours[r].copy(), np.eye(3), 1, 1.0, 0.0, False, True) for r in range(n)])

    def tracked(mcl: object, s: object, scans: object, row: int, pose: np.ndarray, *a: object,
                **k: object) -> tuple[np.ndarray, np.ndarray, bool, bool]:
        covs = np.full((n, 3, 3), np.nan)
        covs[max(row - 10, 0):min(row + 12, n)] = 0.5 * np.eye(3)
        return truth, covs, False, True

    def scores(mcl: object, poses: np.ndarray, *a: object) -> np.ndarray:
        return np.where(poses[..., 1] == 0, 0.0, -2.0)  # ours 20 behind over an excursion

    monkeypatch.setattr(stage, "track_until_rejoined", tracked)
    monkeypatch.setattr(stage, "scan_scores", scores)
    log = type("S", (), {"ranges": np.zeros((n, 1)), "odom": truth.copy()})()
    got, moved = stage.settle_jumps(None, track, log, np.arange(n), seed=0,  # type: ignore[arg-type]
                                    skip=np.zeros(n, dtype=bool), spread=np.zeros(n))
    assert got["jumps"] == 12
    assert [t["scan"] for t in got["tried"]] == list(range(20, 140, 20))
    assert [t["taken"] for t in got["tried"]] == ["before"] * 6
    assert moved.sum() == 60 and (track.poses[:, 1] == 0).all()
