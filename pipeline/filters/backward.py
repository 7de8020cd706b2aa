"""Tracing a re-localized place back in time: offline, was the robot carried, or was the filter wrong?

A filter that re-localizes was either carried elsewhere (a kidnapping) or in the wrong place
until then, which the scans only now showed. Online the two look the same; offline the scans
before the re-localization tell them apart. A tracker started from the belief at the end of the
log and stepped back over the scans (the odometry taken in reverse, as a robot backing up)
follows the robot back to the start when it was never carried, and is lost (the filter's own
reference-free test) where it was.

Each scan the forward filter updated on is then scored at both trajectories (the sensor model's
log-likelihood at the pose, beams weighted as the updates weigh them), and the trajectory from
scan k on becomes the backward one where that explains the scans from k on better (the largest
gain, if positive): from the start when the tracker was never lost (a wrong place before, no
kidnapping), else from a scan between the one where it was lost and the re-localization (the
robot was carried in between). A tracker lost before it reached back to the re-localization
says nothing about it; the re-localized place itself is then tracked back, from a little after
the re-localization, and decides the rows before that by the same rule.

The other places held at the end that are about as likely as the estimate's are traced back the
same way (their odds were weighed only since they were split off), and one that fits the whole
log better by the margin of a switch becomes the trajectory.

The functions here are pure: arrays and an engine in, arrays (and a driven track, changed in
place) out; no files.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from pipeline.filters.driver import Localizer, Track
from pipeline.filters.mcl import HYPOTHESIS_SEPARATION, HYPOTHESIS_SWITCH, Mcl
from pipeline.geometry import compose, relative

F64 = NDArray[np.float64]


@dataclass
class BackwardTrack:
    """Where a tracker stepped back in time was at each row (NaN before ``first``, the earliest row
    it reached: where it found itself lost, or 0), with each row's covariance."""

    poses: F64
    covs: F64
    first: int
    lost: bool


def track_backward(
    tracker: Localizer, odom: F64, ranges: NDArray[np.floating], scans: NDArray[np.integer]
) -> BackwardTrack:
    """Step ``tracker`` (an engine holding the belief at the last scan, which does not re-localize)
    over the scans ``scans`` (indices into ``odom`` and ``ranges``) from the last to the first;
    stop at the first it finds itself lost at. Rows between updates carry the last update's pose
    by odometry, as :func:`pipeline.filters.driver.drive` does."""
    n = scans.shape[0]
    poses = np.full((n, 3), np.nan)
    covs = np.full((n, 3, 3), np.nan)
    last: tuple[F64, F64, F64] | None = None  # the last update's pose, covariance and odometry
    first, lost = 0, False
    for row in range(n - 1, -1, -1):
        i = int(scans[row])
        est = tracker.step(odom[i], ranges[i])
        if est.updated or last is None:
            last = (est.pose, est.cov, odom[i])
        poses[row] = compose(last[0], relative(last[2], odom[i]))
        covs[row] = last[1]
        if est.lost:
            first, lost = row + 1, True
            poses[row], covs[row] = np.nan, np.nan
            break
    return BackwardTrack(poses, covs, first, lost)


def best_retrace(forward: F64, backward: F64, *, first: int, lost: bool, upto: int,
                 joins: NDArray[np.bool_] | None = None) -> tuple[int, int, float] | None:
    """The rows ``start:stop`` the backward trajectory should replace the forward one at, and the
    log-likelihood it gains there: ``forward`` and ``backward`` are each row's score at the two
    trajectories (0 where a row is not scored), the backward one reaching back to ``first``;
    ``upto`` is the row where the forward filter re-localized (the last time).

    A tracker never lost (the log has no carry in it) replaces from ``first`` (the start) through
    the re-localization and on to the row where its gain is largest, or not at all: the forward
    filter, right again since it re-localized, keeps the rest (over hundreds of rows at one place
    the two tracks' own noise would outweigh the wrong start). It stops before the end only where
    the two trajectories are at one place (``joins``, per row, read at the row after the last one
    replaced; None: everywhere): a re-localization to a wrong place keeps no rows behind a seam.

    A tracker lost going back replaces from the row of the largest gain between ``first`` and
    ``upto``, the latest of equal ones (the robot was carried after the one and before the other),
    to the end. None when no replacement gains, or when the tracker was lost after ``upto``: it
    did not reach the re-localization it was to explain."""
    d = backward - forward
    if first >= d.size or (lost and first > upto):
        return None
    if not lost:
        # prefix[j]: rows first..first + j replaced; the replacement reaches past the re-localization,
        # and stops where the forward trajectory takes over at the same place, or at the end
        prefix = np.cumsum(d[first:])
        seam = np.ones(prefix.size, dtype=bool) if joins is None else np.append(joins[first + 1:], True)
        seam[: max(upto - first, 0)] = False
        j = int(np.flatnonzero(seam)[np.argmax(prefix[seam])])
        return (first, first + j + 1, float(prefix[j])) if prefix[j] > 0 else None
    gain = np.cumsum(d[::-1])[::-1]  # gain[k]: rows k.. replaced
    # Of rows equally good to start from (unscored rows between the last scored row before the
    # carry and the first after it add nothing), the latest: no row is replaced that no scan asked for.
    seg = gain[first : upto + 1]
    k = first + seg.size - 1 - int(np.argmax(seg[::-1]))
    return (k, d.size, float(gain[k])) if gain[k] > 0 else None


def _first_scan(bt: BackwardTrack, scans: NDArray[np.integer]) -> int | None:
    """The scan a backward track reached back to (None: none)."""
    return int(scans[bt.first]) if bt.first < scans.shape[0] else None


def scan_scores(mcl: Mcl, poses: F64, ranges: NDArray[np.floating], scans: NDArray[np.integer],
                rows: NDArray[np.integer]) -> F64:
    """Each row's scan log-likelihood at its pose (``Mcl.scan_log_likelihood``), 0 outside ``rows``;
    ``poses`` (N, 3), or (K, N, 3) for K trajectories scored at once (K rows out)."""
    many = np.asarray(poses, dtype=np.float64)
    many = many[None] if many.ndim == 2 else many
    out = np.zeros((many.shape[0], scans.shape[0]))
    for r in rows:  # one call a scan: the scan's beams are cast once for every trajectory
        out[:, r] = mcl.scan_log_likelihood(ranges[scans[r]], many[:, r])
    return out[0] if np.ndim(poses) == 2 else out


def replace_from(track: Track, bt: BackwardTrack, first: int) -> None:
    """The rows from ``first`` on take the backward track's poses and covariances."""
    replace_rows(track, bt.poses, bt.covs, range(first, len(track.estimates)))


def replace_rows(track: Track, poses: F64, covs: F64, rows: Iterable[int]) -> None:
    """The rows ``rows`` take the poses and covariances (each row's) of another trajectory."""
    for r in rows:
        track.poses[r] = poses[r]
        e = track.estimates[r]
        e.cov = covs[r].copy()
        if e.updated:
            e.pose = poses[r].copy()


#: A tracker from the re-localized place starts this many updates after the re-localization, once
#: the fresh set has settled there (as many as the loss test looks back over, twice).
SETTLE_UPDATES = 10


def retrace_backward(mcl: Mcl, track: Track, odom: F64, ranges: NDArray[np.floating], scans: NDArray[np.integer],
                     relocalized: list[int]) -> dict[str, Any]:
    """Offline, after re-localizations (at the scans ``relocalized``): the belief at the end tracked
    back over the log (:func:`track_backward`), and the trajectory (``track``, driven over
    ``scans``) replaced over the rows where the backward one explains the updates' scans better
    (:func:`best_retrace`). When that tracker is lost before it reaches back to the last
    re-localization (a hard stretch between it and the end), the re-localized place itself is
    tracked back, from SETTLE_UPDATES updates after it (a set drawn around the filter's pose and
    covariance there), and the rows before that replaced the same way. What was done (``from``:
    "end" or the scan the second tracker started at)."""
    last = int(np.searchsorted(scans, relocalized[-1]))  # the row of the last re-localization
    bt = track_backward(mcl.tracker(), odom, ranges, scans)
    out: dict[str, Any] = {"first_scan": _first_scan(bt, scans), "lost": bt.lost, "from_scan": None, "to_scan": None,
                           "scans": 0, "gain": None, "from": "end"}
    end = scans.shape[0]  # rows replaced up to (exclusive)
    if bt.lost and bt.first > last:
        rows = np.flatnonzero(track.updated())
        after = rows[rows > last]
        if after.shape[0] > SETTLE_UPDATES:
            end = int(after[SETTLE_UPDATES]) + 1
            t = mcl.tracker()
            sd = np.sqrt(np.clip(np.diag(track.estimates[end - 1].cov), (0.1**2, 0.1**2, 0.05**2), None))
            t.init_pose(track.poses[end - 1], (float(sd[0]), float(sd[1]), float(sd[2])))
            part = track_backward(t, odom, ranges, scans[:end])
            # the rows after it unreached (NaN): not scored, not replaced
            pad = scans.shape[0] - end
            bt = BackwardTrack(np.vstack([part.poses, np.full((pad, 3), np.nan)]),
                               np.vstack([part.covs, np.full((pad, 3, 3), np.nan)]), part.first, part.lost)
            out.update(first_scan=_first_scan(bt, scans), lost=bt.lost, **{"from": int(scans[end - 1])})
    rows = np.flatnonzero(track.updated() & np.isfinite(bt.poses).all(axis=1))
    forward, backward = scan_scores(mcl, np.stack([track.poses, bt.poses]), ranges, scans, rows)
    # where the two are at one place, within a hypothesis's separation (rows the backward tracker did
    # not reach: NaN, never)
    with np.errstate(invalid="ignore"):
        joins = np.hypot(*(track.poses[:, :2] - bt.poses[:, :2]).T) <= HYPOTHESIS_SEPARATION[0]
    best = best_retrace(forward, backward, first=bt.first, lost=bt.lost, upto=last, joins=joins)
    if best is None:
        return out
    k, stop, gain = best
    if bt.lost:
        k, gain = _carried_between(mcl, track, bt, ranges, scans, rows, k, gain)
    stop = min(stop, end)
    replace_rows(track, bt.poses, bt.covs, range(k, stop))
    out.update(from_scan=int(scans[k]), to_scan=int(scans[stop - 1]), scans=stop - k, gain=gain)
    return out


def _carried_between(mcl: Mcl, track: Track, bt: BackwardTrack, ranges: NDArray[np.floating],
                     scans: NDArray[np.integer], scored: NDArray[np.integer], k: int, gain: float) -> tuple[int, float]:
    """The row the replacement starts at, refined over the rows no update scored between the last
    scored row before ``k`` and ``k`` (the robot was carried somewhere among them): their own scans
    at both trajectories decide (ties: the forward filter's). ``k`` and ``gain`` as refined."""
    before = scored[scored < k]
    gap = np.arange(max(int(before[-1]) + 1 if before.size else 0, bt.first), k)
    if gap.size == 0:
        return k, gain
    forward, backward = scan_scores(mcl, np.stack([track.poses, bt.poses]), ranges, scans, gap)
    g = np.cumsum((backward - forward)[gap][::-1])[::-1]  # g[j]: rows gap[j]..k-1 replaced too
    j = int(np.argmax(g))
    return (int(gap[j]), gain + float(g[j])) if g[j] > 0 else (k, gain)


def trace_alternatives(mcl: Mcl, track: Track, odom: F64, ranges: NDArray[np.floating], scans: NDArray[np.integer],
                       *, min_log_odds: float) -> list[dict[str, Any]]:
    """Offline: each other place about as likely at the end as the estimate's (log odds at least
    ``min_log_odds``; likeliest first), tracked back over the log from its own particles until its
    agreement drops (``confirm_loss`` off: a place that does not fit a stretch of the log is not the
    log's answer, and a wandering tracker costs seconds), and the updated scans scored at its
    trajectory and at the filter's. Its odds were weighed only since it was split off (a
    re-localization may have made it 20 scans before the end): the whole log weighs it here. If
    one was never lost and explains the scans better by more than HYPOTHESIS_SWITCH, the one that
    gains most becomes the trajectory (``track`` is changed; ``taken``). What each gave, in that order."""
    others = [h for h in sorted(mcl.others, key=lambda h: -h.log_odds) if h.log_odds >= min_log_odds]
    updated = track.updated()
    ours = scan_scores(mcl, track.poses, ranges, scans, np.flatnonzero(updated)) if others else np.zeros(0)
    out: list[dict[str, Any]] = []
    best: tuple[float, int, BackwardTrack] | None = None
    for h in others:
        bt = track_backward(mcl.tracker((h.particles, h.logw), confirm_loss=False), odom, ranges, scans)
        rows = np.flatnonzero(updated & np.isfinite(bt.poses).all(axis=1))
        gain = float((scan_scores(mcl, bt.poses, ranges, scans, rows) - ours)[rows].sum())
        out.append({"lost": bt.lost, "first_scan": _first_scan(bt, scans), "gain": gain, "taken": False})
        if not bt.lost and gain > HYPOTHESIS_SWITCH and (best is None or gain > best[0]):
            best = (gain, len(out) - 1, bt)
    if best is not None:
        _, k, bt = best
        out[k]["taken"] = True
        replace_from(track, bt, 0)
    return out
