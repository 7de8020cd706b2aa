"""Where a stage's time went, for its meta.json: ``timings = {"phases_s": {phase: s}, "total_s": s}``.

Every stage times its real steps with one :class:`PhaseTimer`::

    timer = PhaseTimer()
    with timer.phase("read"):
        ...
    ...
    timer.lap("summary")                      # the time since "read" ended
    timer.work("measurement", "gather", n)   # what the phase did, for bench/pipeline_run.py
    meta["timings"] = timer.timings(read_s=...)

Phases are wall-clock seconds (``time.perf_counter``), summed when a phase is entered more than
once (a calibrate round's ``localize``); they never overlap, so their sum is at most ``total_s``
(the timer's life until :meth:`PhaseTimer.timings`); the rest is bookkeeping between phases.
``work`` says, for the phases bound by one kernel, how many of its operations the phase did:
``gather`` (a lookup of a float in a map-sized array), ``rng`` (a random draw) or ``ray`` (a ray
marched through the map); ``bench/pipeline_run.py`` sets each beside the kernel's rate on the machine.
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Iterator
from typing import Any

#: The kernels a phase's work can be counted in (see the module's doc).
KERNELS = ("gather", "rng", "ray")


class PhaseTimer:
    """Seconds per phase of one stage, from its creation (the stage's start)."""

    def __init__(self) -> None:
        self.start = time.perf_counter()
        self._last = self.start  # the end of the last phase or lap
        self.phases: dict[str, float] = {}
        self.ops: dict[str, dict[str, Any]] = {}

    @contextlib.contextmanager
    def phase(self, name: str) -> Iterator[None]:
        """Time the block as ``name`` (added to what ``name`` already had)."""
        t0 = time.perf_counter()
        try:
            yield
        finally:
            self._last = time.perf_counter()
            self.add(name, self._last - t0)

    def lap(self, name: str) -> None:
        """The seconds since the last phase or lap ended (or the timer was made) go to ``name``: a
        stretch of straight-line code timed without a block."""
        now = time.perf_counter()
        self.add(name, now - self._last)
        self._last = now

    def add(self, name: str, seconds: float) -> None:
        """``seconds`` more for phase ``name`` (a phase timed elsewhere: the filter engine's)."""
        self.phases[name] = self.phases.get(name, 0.0) + float(seconds)

    def work(self, name: str, kernel: str, n: int) -> None:
        """Phase ``name`` did ``n`` more operations of ``kernel`` (one of :data:`KERNELS`)."""
        if kernel not in KERNELS:
            raise ValueError(f"kernel {kernel!r}: expected one of {', '.join(KERNELS)}")
        entry = self.ops.setdefault(name, {"kernel": kernel, "n": 0})
        if entry["kernel"] != kernel:
            raise ValueError(f"phase {name!r} counts {entry['kernel']}, not {kernel}")
        entry["n"] += int(n)

    def extend(self, timings: dict[str, Any]) -> dict[str, Any]:
        """``timings`` (another timer's entry) with this timer's phases and work after its own and
        this timer's life added to its total: a stage that ``run`` carries on past the stage
        function (the motion fit after the sampling)."""
        out = {**timings, "phases_s": {**timings.get("phases_s", {}), **self.phases}}
        if self.ops:
            out["work"] = {**timings.get("work", {}), **{k: dict(v) for k, v in self.ops.items()}}
        out["total_s"] = float(timings.get("total_s", 0.0)) + self.elapsed()
        return out

    def elapsed(self) -> float:
        """Seconds since the timer was made."""
        return time.perf_counter() - self.start

    def timings(self, **extra: Any) -> dict[str, Any]:
        """The meta.json entry: ``phases_s``, ``extra`` (a stage's older keys: ingest's read_s),
        ``work`` when counted, and ``total_s`` (now)."""
        out: dict[str, Any] = {"phases_s": dict(self.phases), **extra}
        if self.ops:
            out["work"] = {k: dict(v) for k, v in self.ops.items()}
        out["total_s"] = self.elapsed()
        return out
