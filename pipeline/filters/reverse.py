"""The log localized again from its end: offline, a second global localization checks the first.

A global localization decides on the scans it meets first. A corridor's doors, a start in the
middle of a symmetric stretch, or a map that shuts a door the log has open can settle it in the
wrong place for the whole log, and confidently: every later scan fits the wrong place well
enough, and no hypothesis near the truth is left to overtake it. Offline the log can be
localized once more from its other end: a fresh global start at the last scan, stepped back over
the scans (the odometry taken in reverse, as a robot backing up). That pass meets other scans
first and decides on them.

Where the two trajectories agree, each confirms the other, and the answer may pass from one to the
other there without a jump. Each stretch where they are not at one place (farther apart than AGREE_M
for at least MIN_UPDATES updates: at two places, as far apart as two hypotheses must be, or one
place tracked 0.5-1 m apart, where one pass's set went tight beside the truth with no hypothesis
far enough away to hold it) is decided on its own: each updated scan
in it is scored at both (the sensor model's log-likelihood at the pose, beams weighted as the
updates weigh them), and the reverse one replaces the forward one there if it explains the
stretch better by more than the margin an online switch waits for (HYPOTHESIS_SWITCH). Two twin rooms seen one after the other are two such stretches: the pass
from each end may be right in the room it starts in. A stretch within the margin is left as the
forward pass had it: a detour both agree around is decided by what lies on either side. Two
trajectories apart over the log that explain it about as well are a place the log does not
decide. A pass from the end that lost track itself is no answer (its trajectory jumps), but one
that explains the log better is a doubt.

Pure: arrays in, a verdict out.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from pipeline.filters.mcl import HYPOTHESIS_SEPARATION, HYPOTHESIS_SWITCH

F64 = NDArray[np.float64]

#: The two passes agree (median over the rows) when their positions are this close [m]: the
#: bench's test of a right place (bench/localization.py, RIGHT_M).
AGREE_M = 0.5
#: ... and at a row when within AGREE_M and AGREE_RAD (half a hypothesis's separation): a path
#: may pass from one trajectory to the other there (a mirror image meets the true path at its
#: axis, but facing another way).
AGREE_RAD = 0.25
#: At a row they are at two places when as far apart as two hypotheses must be
#: (HYPOTHESIS_SEPARATION: 1 m, or 0.5 rad of heading) ...
APART_M, APART_RAD = HYPOTHESIS_SEPARATION
#: ... and a stretch of such rows counts when it holds at least this many updates (a shorter one is
#: a wobble of either pass, not another place).
MIN_UPDATES = 10
#: A stretch where the two are one place tracked 0.5-1 m apart (never at two places) is taken only
#: if it gains this much per update [nats] as well as the switch's margin: two tracks of one place
#: along a corridor differ by 0.4-4 nats an update either way (standard deviation over a stretch,
#: Wean Hall), and their sums drift apart by chance. Measured (2026-12-25, seeds 0-2, every bench
#: log): wean-hall-3-reversed seed 0 gains 138 over 30 updates (4.6 an update) where its set sat
#: 0.95 m off; the two other stretches above the margin gain 0.46 and 0.5 an update (15.6 over 34,
#: 17.2 over 34), about as well explained (endpoints within 0.1 m 0.851 against 0.853), one moving
#: 0.58 m from the consensus.
NEAR_GAIN_PER_UPDATE = 1.0


@dataclass(frozen=True)
class Verdict:
    """What the pass from the end said of the forward one: the median distance of their positions
    [m], the scans' log-likelihood the reverse trajectory gains on the forward one over the log,
    whether it lost track, whether the two agree (median distance under AGREE_M); the stretches
    where they are not at one place (row ranges, end exclusive), those the reverse one replaces
    (``taken``) and what those taken by their scores gain (``taken_undecided``: those taken as the
    line of the place decided, in the forward pass's undecided global start); undecided: the two
    are at two places over the log and explain it about as well (within HYPOTHESIS_SWITCH; or the reverse
    one, lost itself, better)."""

    distance_m: float
    gain: float
    lost: bool
    agrees: bool
    stretches: list[tuple[int, int]] = field(default_factory=list)
    taken: list[tuple[int, int]] = field(default_factory=list)
    taken_gain: float = 0.0
    undecided: bool = False
    #: of ``taken``, those in the forward pass's undecided global start (taken whatever they score)
    taken_undecided: list[tuple[int, int]] = field(default_factory=list)
    #: the log's first rows taken from the reverse pass as no place yet in the forward one
    #: (:func:`unsettled_opening`)
    opening: int = 0

    def rows(self, n: int) -> NDArray[np.bool_]:
        """The rows (of ``n``) the reverse trajectory replaces."""
        out = np.zeros(n, dtype=bool)
        for a, b in self.taken:
            out[a:b] = True
        out[:self.opening] = True
        return out

    def as_dict(self, scans: NDArray[np.integer]) -> dict[str, Any]:
        """For meta.json: the stretches as scan ranges (first, last; ``scans``: each row's scan)."""
        def span(ab: tuple[int, int]) -> list[int]:
            return [int(scans[ab[0]]), int(scans[ab[1] - 1])]

        return {"distance_m": self.distance_m, "gain": self.gain, "lost": self.lost, "agrees": self.agrees,
                "stretches": [span(ab) for ab in self.stretches], "taken": [span(ab) for ab in self.taken],
                "taken_gain": self.taken_gain, "undecided": self.undecided,
                "taken_undecided": [span(ab) for ab in self.taken_undecided],
                "opening": [int(scans[0]), int(scans[self.opening - 1])] if self.opening else None}


def apart_near(forward: F64, reverse: F64) -> tuple[NDArray[np.bool_], NDArray[np.bool_]]:
    """Each row: are the two at two places (APART_M, APART_RAD), and are they close (AGREE_M, AGREE_RAD)."""
    d = np.hypot(forward[:, 0] - reverse[:, 0], forward[:, 1] - reverse[:, 1])
    h = np.abs(np.remainder(forward[:, 2] - reverse[:, 2] + np.pi, 2 * np.pi) - np.pi)
    with np.errstate(invalid="ignore"):
        apart = np.isfinite(d) & np.isfinite(h) & ((d > APART_M) | (h > APART_RAD))
        near = np.isfinite(d) & np.isfinite(h) & (d <= AGREE_M) & (h <= AGREE_RAD)
    return apart, near


def disagreeing_stretches(forward: F64, reverse: F64, updated: NDArray[np.bool_]) -> list[tuple[int, int]]:
    """The maximal runs of rows (start, end exclusive) where the two trajectories are not at one
    place (not within AGREE_M and AGREE_RAD; rows without a pose in either are not counted), of those
    holding at least MIN_UPDATES updates (``updated``), each widened to the rows where they are
    within AGREE_M and AGREE_RAD again. Those that reach two places (APART_M, APART_RAD) are another
    place's; the others are one place tracked 0.5-1 m apart, a tracking error of either pass (a
    set gone tight beside the truth, which no hypothesis is far enough away to hold)."""
    _, near = apart_near(forward, reverse)
    both = np.isfinite(forward).all(axis=1) & np.isfinite(reverse).all(axis=1)
    off = both & ~near
    edges = np.diff(np.concatenate([[0], off.astype(np.int8), [0]]))
    runs = zip(np.flatnonzero(edges == 1).tolist(), np.flatnonzero(edges == -1).tolist(), strict=True)
    out: list[tuple[int, int]] = []
    for a, b in runs:
        if int(updated[a:b].sum()) < MIN_UPDATES:
            continue
        # widened to the rows where the two are close again, so that a replacement does not jump
        while a > 0 and not near[a - 1]:
            a -= 1
        while b < near.shape[0] and not near[b]:
            b += 1
        if out and a <= out[-1][1]:
            a = out.pop()[0]
        out.append((a, b))
    return out


def compare_passes(forward: F64, reverse: F64, forward_scores: F64, reverse_scores: F64,
                   updated: NDArray[np.bool_], *, reverse_lost: bool,
                   forward_undecided: NDArray[np.bool_] | None = None,
                   reverse_undecided: NDArray[np.bool_] | None = None,
                   forward_spread: F64 | None = None, reverse_spread: F64 | None = None) -> Verdict:
    """The verdict on two trajectories of one log (``forward``, ``reverse``: (N, 3) poses per row)
    from each row's scan score at them (0 where a row is not scored) and the rows the forward
    filter updated on (``updated``). ``forward_undecided``, ``reverse_undecided``: the rows where
    each pass's pose was the heaviest of the places its global start still held (None: none).
    ``forward_spread``, ``reverse_spread``: each row's position standard deviation [m] in either
    pass, for the opening rows (:func:`unsettled_opening`; None: no opening taken)."""
    both = np.asarray(np.isfinite(forward).all(axis=1) & np.isfinite(reverse).all(axis=1), dtype=bool)
    if not both.any():
        return Verdict(float("nan"), 0.0, reverse_lost, agrees=False)
    d = np.hypot(forward[both, 0] - reverse[both, 0], forward[both, 1] - reverse[both, 1])
    distance = float(np.median(d))
    g = np.where(both, reverse_scores - forward_scores, 0.0)
    stretches = disagreeing_stretches(forward, reverse, updated)
    taken: list[tuple[int, int]] = []
    taken_gain = 0.0
    n = forward.shape[0]
    fwd_open = np.zeros(n, dtype=bool) if forward_undecided is None else np.asarray(forward_undecided, dtype=bool)
    rev_open = np.zeros(n, dtype=bool) if reverse_undecided is None else np.asarray(reverse_undecided, dtype=bool)
    apart, near = apart_near(forward, reverse)
    selections: list[tuple[int, int]] = []
    at_two_places = [bool(apart[a:b].any()) for a, b in stretches]
    for (a, b), two in zip(stretches, at_two_places, strict=True):
        gain = float(g[a:b].sum())
        selection = _only_a_selection(apart[a:b], fwd_open[a:b], rev_open[a:b])
        bar = HYPOTHESIS_SWITCH
        if not two:  # one place tracked apart: a drift of either pass must not pass for a gain
            bar = max(bar, NEAR_GAIN_PER_UPDATE * int((updated[a:b] & both[a:b]).sum()))
        if not reverse_lost and (gain > bar or selection):
            taken.append((a, b))
            if selection:
                selections.append((a, b))
            else:
                taken_gain += gain
    total = float(g.sum())
    agrees = distance < AGREE_M
    # a detour both passes agree around is decided by what lies on either side; two trajectories
    # apart over the log that explain it about as well are two answers
    undecided = any(at_two_places) and not agrees and (
        abs(total) <= HYPOTHESIS_SWITCH or (reverse_lost and total > HYPOTHESIS_SWITCH))
    opening = 0
    if forward_spread is not None and reverse_spread is not None:
        opening = unsettled_opening(forward_spread, reverse_spread, near, reverse_lost=reverse_lost)
    return Verdict(distance, total, reverse_lost, agrees, stretches, taken, taken_gain, undecided, selections, opening)


def _only_a_selection(apart: NDArray[np.bool_], forward_undecided: NDArray[np.bool_],
                      reverse_undecided: NDArray[np.bool_]) -> bool:
    """A stretch (its rows' masks) where every row the two passes are apart in is the forward
    pass's undecided global start, and none is the reverse pass's: there the forward pose was,
    scan by scan, the heaviest of the places the set held, and the reverse one is the line of
    the place both agree on after it. Scores cannot judge them: the heaviest of many places fits
    each scan best by being chosen so, and jumps from place to place on the way (a robot does
    not); the line is the answer."""
    return bool(apart.any()) and bool(forward_undecided[apart].all()) and not bool(reverse_undecided.any())


def unsettled_opening(forward_spread: F64, reverse_spread: F64, near: NDArray[np.bool_], *, reverse_lost: bool) -> int:
    """How many of the log's first rows the reverse pass's poses replace (0: none): those where the
    forward pass's particles still spread wider than two hypotheses' separation (``*_spread``: each
    row's position standard deviation [m]; its pose there is the mean of places, no place yet) while
    the pass from the end, tracking since the log's end, was narrower than that, up to the first row
    where the forward pass is that narrow, if the two are near each other there (``near``,
    :func:`apart_near`). A global start that decides on its first scan still holds the other places'
    particles for a scan or three: ACES seeds 0 and 2 (bench/localization.py, 2026-12-25) had their
    first 3 rows 1.2-3.4 m off, spread 3-22 m, which made their ATE 0.16 m against 0.06 for seed 1."""
    if reverse_lost or forward_spread.shape[0] == 0:
        return 0
    settled = np.flatnonzero(~(forward_spread > APART_M))  # a NaN spread is no evidence of width
    k = int(settled[0]) if settled.size else 0
    if k == 0 or not near[k] or not bool((reverse_spread[:k] <= APART_M).all()):
        return 0
    return k
