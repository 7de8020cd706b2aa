"""Log clocks that cannot be trusted, and the time axis that replaces them.

Text logs carry a stamp per line, and some of those clocks are broken as a whole: stamps
printed with ``%g`` keep 6 significant digits (``1.01893e+09`` for hundreds of lines in a
row), 32-bit counters wrap (``4.29497e+09``), others go negative. Such a clock is told
from one bad record by what it does to the whole stream:

* **repeats**: a run of :data:`MIN_RUN` or more identical stamps in a row, or half of
  the steps zero (a clock rounded far coarser than the record rate);
* **wrapped**: any stamp at or above :data:`WRAP_STAMP` (2**32 = 4294967296 is the year
  2106 as seconds since the epoch: a counter that overflowed, not a time);
* **negative**: any stamp below zero (neither epoch nor log-start time can be);
* **backwards**: :data:`MAX_BACKWARDS` or more jumps back of more than the reorder
  tolerance (one bad record makes one such jump; a clock that keeps resetting makes many).

A stream with fewer than that stays the builder's business: small reorderings are sorted
and counted, a single jump back of more than the tolerance is an error (or, with
``--skip-bad``, a skipped record), as for every other log.

When the clock is degenerate, the records are timed by their line order instead: the
anchor stream (the scans) at its nominal rate, every other record spread evenly between
the anchors it lies between, so that streams interleaved in the log stay interleaved the
same way on the new axis. Pure numerics: arrays in, arrays out.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

#: Stamps at or above this are a wrapped 32-bit counter, not a time (2**32 s is 2106).
WRAP_STAMP = 4.2e9
#: This many identical stamps in a row: the clock is rounded too coarsely to order records.
MIN_RUN = 5
#: This many jumps back (beyond the tolerance): the clock, not a record, is broken.
MAX_BACKWARDS = 3
#: Steps between consecutive stamps longer than this (s) say nothing about the record rate.
MAX_GOOD_STEP = 5.0
#: At least this many good steps are needed to estimate the rate from the stamps.
MIN_GOOD_STEPS = 10
#: The rate assumed when no stamp says anything (Hz): a typical 2-D laser's.
DEFAULT_RATE = 10.0


@dataclass(frozen=True)
class StampCheck:
    """What one stream's stamps look like, in line order."""

    count: int
    repeats: int  # stamps equal to the one before
    longest_run: int  # most identical stamps in a row
    backwards: int  # jumps back by more than the tolerance
    negative: int
    wrapped: int
    not_finite: int
    problems: tuple[str, ...]  # why the clock is degenerate; empty if it is not

    @property
    def degenerate(self) -> bool:
        return bool(self.problems)

    def to_dict(self) -> dict[str, Any]:
        return {
            "count": self.count,
            "repeats": self.repeats,
            "longest_run": self.longest_run,
            "backwards": self.backwards,
            "negative": self.negative,
            "wrapped": self.wrapped,
            "not_finite": self.not_finite,
            "degenerate": list(self.problems),
        }

    def describe(self) -> str:
        """The problems in words, e.g. '404 of 406 stamps repeat the one before (up to 344 in a row)'."""
        words = []
        for p in self.problems:
            if p == "repeats":
                words.append(
                    f"{self.repeats} of {self.count} stamps repeat the one before "
                    f"(up to {self.longest_run} in a row)"
                )
            elif p == "wrapped":
                words.append(f"{self.wrapped} stamps at or above {WRAP_STAMP:.3g} s (a wrapped 32-bit clock)")
            elif p == "negative":
                words.append(f"{self.negative} negative stamps")
            elif p == "backwards":
                words.append(f"{self.backwards} jumps back in time")
        return ", ".join(words)


def _longest_run(t: NDArray[np.float64]) -> int:
    if t.shape[0] == 0:
        return 0
    change = np.flatnonzero(t[1:] != t[:-1])
    bounds = np.concatenate([[-1], change, [t.shape[0] - 1]])
    return int(np.diff(bounds).max())


def check_stamps(t: ArrayLike, *, tolerance: float = 1.0) -> StampCheck:
    """Whether a stream's stamps (in the order the log has them) come from a usable clock."""
    t = np.asarray(t, dtype=np.float64)
    finite = np.isfinite(t)
    f = t[finite]
    d = np.diff(f)
    repeats = int((d == 0).sum())
    longest = _longest_run(f)
    backwards = int((d < -tolerance).sum())
    negative = int((f < 0).sum())
    wrapped = int((f >= WRAP_STAMP).sum())
    problems = []
    if longest >= MIN_RUN or (d.shape[0] >= 2 * MIN_RUN and repeats >= 0.5 * d.shape[0]):
        problems.append("repeats")
    if wrapped:
        problems.append("wrapped")
    if negative:
        problems.append("negative")
    if backwards >= MAX_BACKWARDS:
        problems.append("backwards")
    return StampCheck(
        int(t.shape[0]), repeats, longest, backwards, negative, wrapped, int((~finite).sum()), tuple(problems)
    )


def nominal_rate(t: ArrayLike) -> tuple[float, str]:
    """The stream's record rate (Hz) from its good steps, and how it was found.

    Good steps are those between consecutive finite stamps below :data:`WRAP_STAMP` (a
    clock with a wrong sign still ticks at its rate) that move forward by at most
    :data:`MAX_GOOD_STEP`; their median is the period. With
    fewer than :data:`MIN_GOOD_STEPS` of them, or fewer than a quarter of all steps, the
    stamps say nothing and :data:`DEFAULT_RATE` is used.
    """
    t = np.asarray(t, dtype=np.float64)
    if t.shape[0] < 2:
        return DEFAULT_RATE, "the default: fewer than 2 stamps"
    plausible = np.isfinite(t) & (t < WRAP_STAMP)
    d = np.diff(t)
    good = plausible[1:] & plausible[:-1] & (d > 0) & (d <= MAX_GOOD_STEP)
    n = int(good.sum())
    if n < MIN_GOOD_STEPS or n < 0.25 * d.shape[0]:
        return DEFAULT_RATE, f"the default: only {n} of {d.shape[0]} steps between stamps are usable"
    period = float(np.median(d[good]))
    return 1.0 / period, f"the median of {n} usable steps between stamps, {period:.6g} s"


def line_order_times(anchors: ArrayLike, n: int, *, rate: float, start: float = 0.0) -> NDArray[np.float64]:
    """Times for ``n`` records in line order, ``anchors`` (increasing record indices) at ``rate``.

    Anchor k is at ``k / rate`` after the first anchor; a record between two anchors is
    spread evenly between their times, records before the first or after the last as if
    one more anchor stood just outside the log. The first record is at ``start``; the
    times strictly increase.
    """
    if not rate > 0:
        raise ValueError(f"rate {rate}: expected > 0")
    p = np.asarray(anchors, dtype=np.float64)
    k = np.arange(n, dtype=np.float64)
    if p.shape[0] == 0:
        times = k / rate
    else:
        if (np.diff(p) <= 0).any() or p[0] < 0 or p[-1] >= n:
            raise ValueError("anchors must be increasing record indices in [0, n)")
        m = p.shape[0]
        xp = np.concatenate([[-1.0], p, [float(n)]])
        fp = np.arange(-1, m + 1, dtype=np.float64) / rate
        times = np.interp(k, xp, fp)
    if n:
        times = times - times[0] + start
    return times


def _pair_with_anchors(times: NDArray[np.float64], kinds: NDArray[Any], stamps: NDArray[np.float64], kind: str,
                       is_anchor: NDArray[np.bool_]) -> bool:
    """If every record of ``kind`` stands next to its own anchor record (one each, all on the same
    side: right after it, or right before it) with that anchor's stamp, it is that record's moment
    (a TRUEPOS written with each scan): give it the anchor's time in ``times`` (in place). True if so."""
    mine = np.flatnonzero(kinds == kind)
    anchors = np.flatnonzero(is_anchor)
    if mine.shape[0] == 0 or mine.shape[0] != anchors.shape[0]:
        return False
    for side in (1, -1):
        if (mine - anchors == side).all() and np.array_equal(stamps[mine], stamps[anchors]):
            times[mine] = times[anchors]
            return True
    return False


@dataclass(frozen=True)
class ClockCheck:
    """A whole log's clock: each stream's check and, if one is degenerate, the records' new times."""

    checks: dict[str, StampCheck]
    times: NDArray[np.float64] | None  # a time per record in line order; None: the stamps stand
    record: dict[str, Any]  # what meta.json says of the clock
    note: str = ""  # what the user is told, when the stamps were replaced


def check_clock(kinds: ArrayLike, stamps: ArrayLike, *, streams: list[str], anchor: str | None,
                tolerance: float, what: str = "records") -> ClockCheck:
    """Check each of ``streams`` (the kinds used) in a log's records (``kinds``, ``stamps``: one per
    record, in line order); if any stream's clock is degenerate, time every record by line order,
    the ``anchor`` stream (the scans) at its nominal rate and the others spread evenly between."""
    kinds = np.asarray(kinds, dtype=object)
    stamps = np.asarray(stamps, dtype=np.float64)
    checks = {k: check_stamps(stamps[kinds == k], tolerance=tolerance) for k in streams}
    record: dict[str, Any] = {"clock": "ok", "streams": {k: c.to_dict() for k, c in checks.items()}}
    bad = {k: c for k, c in checks.items() if c.degenerate}
    if not bad:
        return ClockCheck(checks, None, record)
    base = anchor if anchor in streams else streams[0]
    is_anchor = kinds == base
    rate, how = nominal_rate(stamps[is_anchor])
    first = float(stamps[0]) if stamps.shape[0] else 0.0
    start = first if math.isfinite(first) and 0 <= first < WRAP_STAMP else 0.0
    times = line_order_times(np.flatnonzero(is_anchor), int(stamps.shape[0]), rate=rate, start=start)
    paired = [k for k in streams if k != base and _pair_with_anchors(times, kinds, stamps, k, is_anchor)]
    record.update({"clock": "degenerate", "fallback": "line order", "anchor": base, "rate_hz": rate,
                   "rate_from": how, "start": start, "retimed": int(times.shape[0])})
    if paired:
        record["paired_with_anchor"] = paired
    problems = "; ".join(f"{k}: {c.describe()}" for k, c in bad.items())
    others = ", the others spread evenly between them" if len(streams) > 1 else ""
    if paired:
        others += f" ({', '.join(paired)}: one a {base} record, with its stamp, so at its time)"
    note = (
        f"stamps: {problems}; the log's clock cannot order its records, so its "
        f"{times.shape[0]} timed {what} ({', '.join(streams)}) are timed by line order: "
        f"{base} at {rate:.4g} Hz ({how}){others}, from {start:.6f} s"
    )
    record["note"] = note
    return ClockCheck(checks, times, record, note)
