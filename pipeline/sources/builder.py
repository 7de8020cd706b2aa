"""Accumulates the streams a reader finds into a :class:`~pipeline.types.LogData`.

Readers push records one at a time (so ingest streams: memory grows with the output,
not with the log); the builder checks each stream's time order, keeps count of what it
saw and skipped, and at the end interpolates odometry at the scan times.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from pipeline.errors import BadInputError
from pipeline.geometry import interpolate_poses, poses_at_rows, wrap_angle
from pipeline.types import GridMap, LogData, Poses, Scans, Twists

#: A record this much older than its stream's newest is an error; younger ones are reordered.
DEFAULT_REORDER_TOLERANCE = 1.0


@dataclass
class BeamGeometry:
    """How a scan's beams are laid out; every scan of a stream must share it."""

    angle_min: float
    angle_increment: float
    n_beams: int
    range_min: float
    range_max: float

    def angles(self) -> np.ndarray:
        return self.angle_min + self.angle_increment * np.arange(self.n_beams, dtype=np.float64)

    def matches(self, other: BeamGeometry) -> bool:
        return (
            self.n_beams == other.n_beams
            and abs(self.angle_min - other.angle_min) < 1e-6
            and abs(self.angle_increment - other.angle_increment) < 1e-7
            and abs(self.range_max - other.range_max) < 1e-6
            and abs(self.range_min - other.range_min) < 1e-6
        )


#: Where a record is: a ready string ("line 12"), or (message index, topic) for bags, which
#: is only made into text when something is wrong with it.
Where = str | tuple[int, str]


def where_text(where: Where) -> str:
    if isinstance(where, tuple):
        return f"message {where[0]} on {where[1]}"
    return where


@dataclass(frozen=True)
class ScanSummary:
    """What meta.json says about the scans, whether or not their ranges were kept."""

    count: int
    angles: np.ndarray
    range_min: float
    range_max: float
    mount: tuple[float, float, float]
    frame: str


class ScanSink(Protocol):
    """Takes finished scan rows while the log is still being read (see ``attach_sink``)."""

    def write(self, t: np.ndarray, ranges: np.ndarray, odom: np.ndarray, ref: np.ndarray | None) -> None: ...

    def close(self) -> None: ...

    def abort(self) -> None: ...


#: Scans handed to a sink at a time (at least), and how often to look for ready ones.
SINK_BATCH = 1024
SINK_CHECK_EVERY = 256
SINK_BLOCK_BYTES = 3 << 20


@dataclass
class _Stream:
    name: str
    t: list[float] = field(default_factory=list)
    cols: dict[str, list[float]] = field(default_factory=dict)
    newest: float = -np.inf
    reordered: int = 0

    def accept_time(self, t: float, tolerance: float) -> str | None:
        """None if t is acceptable, else why not."""
        if not np.isfinite(t):
            return f"time {t!r} is not a finite number"
        if t < self.newest:
            if self.newest - t > tolerance:
                return (
                    f"time goes backwards by {self.newest - t:.6g} s "
                    f"(from {self.newest:.6f} to {t:.6f}); expected non-decreasing stamps"
                )
            self.reordered += 1
        else:
            self.newest = t
        return None


class LogBuilder:
    """Collects odometry, scans, reference poses, velocity commands and a map from a reader."""

    def __init__(
        self,
        path: str | Path,
        *,
        skip_bad: bool = False,
        reorder_tolerance: float = DEFAULT_REORDER_TOLERANCE,
        progress: Callable[[int], None] | None = None,
    ) -> None:
        self.path = str(path)
        self.skip_bad = skip_bad
        self.reorder_tolerance = reorder_tolerance
        self._odom = _Stream("odometry", cols={"x": [], "y": [], "theta": [], "v": [], "w": []})
        self._ref = _Stream("reference", cols={"x": [], "y": [], "theta": []})
        self._est = _Stream("estimate", cols={"x": [], "y": [], "theta": []})
        self._twist = _Stream("cmd_vel", cols={"v": [], "w": []})
        self._scan = _Stream("scans", cols={"ox": [], "oy": [], "oth": []})
        # In memory, ranges go straight into one growing float32 block (no final stack);
        # streaming to a sink, they wait as small per-scan arrays until they are written.
        self._scan_buf: np.ndarray | None = None
        self._pending: list[np.ndarray] = []
        self._range_counts = np.zeros(4, dtype=np.int64)  # nan, inf, >= max, < min (streamed)
        self._scan_hint = 256
        self.geometry: BeamGeometry | None = None
        self.map: GridMap | None = None
        self.mount: tuple[float, float, float] = (0.0, 0.0, 0.0)
        self.scan_frame = "laser"
        self.skipped: list[dict[str, str]] = []
        self.skip_counts: dict[str, int] = {}
        self.notes: list[str] = []
        self.has_velocity = False
        self.mirror_beams = False
        self._sink: ScanSink | None = None
        #: Readers say whether reference poses will come; until they do, scans wait for them.
        self.reference_expected = True
        self._sink_with_ref = False
        self._emitted = 0
        self._emitted_t: list[np.ndarray] = []
        self._emitted_odom: list[np.ndarray] = []
        self._emitted_ref: list[np.ndarray] = []
        self._progress = progress
        self._ticks = 0
        self.summary: ScanSummary | None = None

    def reserve_scans(self, count: int) -> None:
        """The number of scans the log says it holds: the range block is allocated once."""
        self._scan_hint = max(1, count)

    def _store_ranges(self, ranges: np.ndarray) -> None:
        if self._sink is not None:
            self._pending.append(np.array(ranges, dtype=np.float32))
            return
        n = len(self._scan.t)
        buf = self._scan_buf
        if buf is None:
            buf = self._scan_buf = np.empty((self._scan_hint, ranges.shape[0]), dtype=np.float32)
        elif n == buf.shape[0]:
            grown = np.empty((2 * n, buf.shape[1]), dtype=np.float32)
            grown[:n] = buf
            buf = self._scan_buf = grown
        buf[n] = ranges

    def attach_sink(self, sink: ScanSink) -> None:
        """Hand scans to ``sink`` as soon as they are final, so the write overlaps the read.

        A scan is final once every stream it depends on has moved more than the reorder
        tolerance past it: nothing that can still arrive would change its odometry pose.
        ``finish`` checks that promise and rewrites from scratch if it was broken.
        """
        self._sink = sink

    def _emit_ready(self) -> None:
        s, tol = self._scan, self.reorder_tolerance
        n = len(s.t)
        if self._sink is None or self.geometry is None or n - self._emitted < SINK_BATCH:
            return
        if self._emitted == 0:
            self._sink_with_ref = self.reference_expected
        # Records still to come are no older than (their stream's newest - tol). A scan is
        # final when it lies before each pose stream's newest *settled* sample (one already
        # older than that), so that both samples it is interpolated between are settled.
        limit = s.newest - tol
        for stream in (self._odom, self._ref) if self._sink_with_ref else (self._odom,):
            times = np.asarray(stream.t)
            settled = times[times <= stream.newest - tol]
            limit = min(limit, float(settled.max()) if settled.size else -np.inf)
        t = np.asarray(s.t[self._emitted :])
        k = int(np.searchsorted(np.maximum.accumulate(t), limit, side="right"))
        if k < SINK_BATCH or (k < t.shape[0] and t[k:].min() < t[k - 1]):
            return
        rows = slice(self._emitted, self._emitted + k)
        odom, ref = self._scan_poses(t[:k], rows)
        self._write_rows(t[:k], self._pending[:k], odom, ref)
        del self._pending[:k]
        self._emitted += k
        self._emitted_t.append(t[:k])
        self._emitted_odom.append(odom)
        if ref is not None:
            self._emitted_ref.append(ref)

    def _write_rows(
        self, t: np.ndarray, ranges: list[np.ndarray], odom: np.ndarray, ref: np.ndarray | None
    ) -> None:
        """Stack and hand over rows in row groups of a few MB (large fresh blocks page-fault)."""
        assert self._sink is not None and self.geometry is not None
        g = self.geometry
        step = max(16, SINK_BLOCK_BYTES // (4 * max(1, g.n_beams)))
        for a in range(0, t.shape[0], step):
            b = min(a + step, t.shape[0])
            block = np.stack(ranges[a:b])
            finite = np.isfinite(block)
            self._range_counts += (
                int(np.isnan(block).sum()),
                int(np.isinf(block).sum()),
                int((finite & (block >= g.range_max)).sum()),
                int((finite & (block < g.range_min)).sum()),
            )
            self._sink.write(t[a:b], block, odom[a:b], ref[a:b] if ref is not None else None)

    def _scan_poses(self, t: np.ndarray, rows: slice) -> tuple[np.ndarray, np.ndarray | None]:
        """Odometry (explicit or interpolated) and reference at the scans ``rows``."""
        explicit = np.stack([np.asarray(self._scan.cols[k][rows]) for k in ("ox", "oy", "oth")], axis=-1)
        return self._resolve_odom(t, explicit, self._finish_poses(self._odom))[0], (
            self._reference_at(t, self._finish_poses(self._ref), rows.start) if self._sink_with_ref else None
        )

    @staticmethod
    def _resolve_odom(t: np.ndarray, explicit: np.ndarray, odom: Poses) -> tuple[np.ndarray, np.ndarray, int]:
        explicit[:, 2] = wrap_angle(explicit[:, 2])
        need = ~np.isfinite(explicit).all(axis=1)
        scan_odom = explicit.copy()
        refused = 0
        if need.any():
            interp, ok = interpolate_poses(odom.t, odom.xyt, t[need])
            scan_odom[need] = interp
            refused = int((~ok).sum())
        return scan_odom, need, refused

    @staticmethod
    def _reference_at(t: np.ndarray, reference: Poses, start: int = 0) -> np.ndarray:
        """The reference at the scans ``start:start + len(t)``: row for row when the reference
        has a pose at each of those scans' stamps in the same rows (a log whose laser lines
        carry the reference: right even where stamps repeat), else interpolated."""
        return poses_at_rows(reference.t, reference.xyt, t, start)[0]

    def _finish_sink(
        self, t: np.ndarray, odom: np.ndarray, order: np.ndarray | None, reference: Poses | None
    ) -> bool:
        """Write the rest to the sink; False (and the sink aborted) if the promise was broken."""
        sink = self._sink
        assert sink is not None
        k = self._emitted
        ref_all = self._reference_at(t, reference) if reference is not None else None
        same = (ref_all is not None) == self._sink_with_ref
        if same and k:
            same = (
                np.array_equal(np.concatenate(self._emitted_t), t[:k])
                and np.array_equal(np.concatenate(self._emitted_odom), odom[:k], equal_nan=True)
                and (
                    ref_all is None
                    or np.array_equal(np.concatenate(self._emitted_ref), ref_all[:k], equal_nan=True)
                )
            )
        if same and order is not None:
            # Sorting must have left the rows already written where they were.
            same = bool(np.array_equal(order[:k], np.arange(k)))
        if not same:
            sink.abort()
            self._sink = None
            return False
        tail = self._pending if order is None else [self._pending[i - k] for i in order[k:]]
        if t.shape[0] > k:
            self._write_rows(t[k:], tail, odom[k:], ref_all[k:] if ref_all is not None else None)
        self._pending = []
        self._sink = None
        sink.close()
        return True

    def tick(self, n: int | None = None) -> None:
        """Records read so far (one more, or ``n``); the progress callback hears every 1024th."""
        self._ticks = self._ticks + 1 if n is None else n
        if self._progress is not None and self._ticks % 1024 == 0:
            self._progress(self._ticks)

    @property
    def first_time(self) -> float | None:
        """The earliest stamp seen in any stream."""
        firsts = [s.t[0] for s in (self._odom, self._scan, self._ref, self._twist) if s.t]
        return min(firsts) if firsts else None

    # -- failure handling -------------------------------------------------------------
    def bad(self, where: Where, problem: str, *, kind: str = "bad record") -> None:
        """A bad record: raise, or (with skip_bad) remember it and go on."""
        if not self.skip_bad:
            raise BadInputError(self.path, where_text(where), problem)
        self.skip(where, problem, kind=kind)

    def skip(self, where: Where, reason: str, *, kind: str = "bad record") -> None:
        """Record a skipped item; every skip is listed in meta.json."""
        self.skip_counts[kind] = self.skip_counts.get(kind, 0) + 1
        if len(self.skipped) < 10_000:
            self.skipped.append({"where": where_text(where), "kind": kind, "reason": reason})

    def _check_time(self, stream: _Stream, t: float, where: Where) -> bool:
        why = stream.accept_time(t, self.reorder_tolerance)
        if why is None:
            return True
        self.bad(where, f"{stream.name}: {why}", kind=f"{stream.name} time")
        return False

    # -- records ----------------------------------------------------------------------
    def add_odometry(
        self,
        t: float,
        x: float,
        y: float,
        theta: float,
        v: float = np.nan,
        w: float = np.nan,
        *,
        where: Where,
    ) -> None:
        if not self._check_time(self._odom, t, where):
            return
        if not (np.isfinite(x) and np.isfinite(y) and np.isfinite(theta)):
            self.bad(where, f"odometry pose ({x}, {y}, {theta}) is not finite")
            return
        s = self._odom
        s.t.append(t)
        c = s.cols
        c["x"].append(x)
        c["y"].append(y)
        c["theta"].append(theta)
        c["v"].append(v)
        c["w"].append(w)
        if v == v or w == w:  # not NaN
            self.has_velocity = True

    def add_reference(self, t: float, x: float, y: float, theta: float, *, where: Where) -> None:
        self._add_pose(self._ref, t, x, y, theta, where)

    def add_estimate(self, t: float, x: float, y: float, theta: float, *, where: Where) -> None:
        """A pose of another localizer's estimate (``--estimate-topic``), kept as it came."""
        self._add_pose(self._est, t, x, y, theta, where)

    def _add_pose(self, s: _Stream, t: float, x: float, y: float, theta: float, where: Where) -> None:
        if not self._check_time(s, t, where):
            return
        s.t.append(t)
        s.cols["x"].append(x)
        s.cols["y"].append(y)
        s.cols["theta"].append(theta)

    def add_cmd_vel(self, t: float, v: float, w: float, *, where: Where) -> None:
        if not self._check_time(self._twist, t, where):
            return
        self._twist.t.append(t)
        self._twist.cols["v"].append(v)
        self._twist.cols["w"].append(w)

    def add_scan(
        self,
        t: float,
        ranges: np.ndarray,
        geometry: BeamGeometry,
        *,
        where: Where,
        odom: tuple[float, float, float] | None = None,
    ) -> None:
        """One scan; ``odom`` is the odometry pose at the scan when the log says it."""
        if self.geometry is None:
            if not 0.0 <= geometry.range_min < geometry.range_max:  # NaN too
                self.bad(
                    where,
                    f"scan range limits {geometry.range_min:g} .. {geometry.range_max:g} m: "
                    "expected 0 <= range_min < range_max",
                )
                return
            self.geometry = geometry
        elif geometry is not self.geometry and not self.geometry.matches(geometry):
            g = self.geometry
            self.bad(
                where,
                f"scan geometry changed: {geometry.n_beams} beams from {geometry.angle_min:.6g} "
                f"by {geometry.angle_increment:.6g} rad, expected {g.n_beams} from "
                f"{g.angle_min:.6g} by {g.angle_increment:.6g} as in the first scan",
            )
            return
        if ranges.shape[0] != geometry.n_beams:
            self.bad(where, f"scan has {ranges.shape[0]} ranges, expected {geometry.n_beams}")
            return
        s = self._scan
        if s.newest <= t < math.inf:  # in order: the common case, checked inline
            s.newest = t
        elif not self._check_time(s, t, where):
            return
        self._store_ranges(ranges)
        s.t.append(t)
        cols = s.cols
        if odom is None:
            cols["ox"].append(math.nan)
            cols["oy"].append(math.nan)
            cols["oth"].append(math.nan)
        else:
            cols["ox"].append(odom[0])
            cols["oy"].append(odom[1])
            cols["oth"].append(odom[2])
        if self._sink is not None and len(s.t) % SINK_CHECK_EVERY == 0:
            self._emit_ready()

    def set_map(self, grid: GridMap) -> None:
        self.map = grid

    @property
    def n_scans(self) -> int:
        return len(self._scan.t)

    @property
    def n_odometry(self) -> int:
        return len(self._odom.t)

    # -- result -----------------------------------------------------------------------
    def finish(self, *, time_base: str) -> tuple[LogData, dict[str, Any]]:
        """The collected log, and the counts that go into meta.json.

        Streaming to a sink, the ranges are not kept: the result's ``scans`` is None,
        ``self.summary`` describes them, and ``stats["streamed"]`` says whether the sink
        holds them all (if False, the caller must read the log again without a sink).
        """
        odom = self._finish_poses(self._odom, with_velocity=self.has_velocity)
        reference = self._finish_poses(self._ref) if self._ref.t else None
        cmd_vel = None
        if self._twist.t:
            by_time = np.argsort(np.asarray(self._twist.t), kind="stable")
            cmd_vel = Twists(
                np.asarray(self._twist.t)[by_time],
                np.asarray(self._twist.cols["v"])[by_time],
                np.asarray(self._twist.cols["w"])[by_time],
            )
        stats: dict[str, Any] = {}
        scans = None
        streaming = self._sink is not None
        if self._scan.t and self.geometry is not None:
            g = self.geometry
            t = np.asarray(self._scan.t)
            explicit = np.stack([np.asarray(self._scan.cols[k]) for k in ("ox", "oy", "oth")], axis=-1)
            order: np.ndarray | None = np.argsort(t, kind="stable") if self._scan.reordered else None
            if order is not None:
                t, explicit = t[order], explicit[order]
            scan_odom, need, refused = self._resolve_odom(t, explicit, odom)
            angles = -g.angles() if self.mirror_beams else g.angles()
            self.summary = ScanSummary(
                int(t.shape[0]), angles, g.range_min, g.range_max, self.mount, self.scan_frame
            )
            if streaming:
                stats["streamed"] = self._finish_sink(t, scan_odom, order, reference)
                nan, inf, at_max, below = (int(c) for c in self._range_counts)
            else:
                assert self._scan_buf is not None
                ranges = self._scan_buf[: t.shape[0]]
                if self._scan_buf.shape[0] > 1.25 * t.shape[0]:
                    ranges = ranges.copy()  # give back the unused reserve
                self._scan_buf = None
                if order is not None:
                    ranges = ranges[order]
                scans = Scans(
                    t,
                    ranges,
                    angles,
                    g.range_min,
                    g.range_max,
                    odom=scan_odom,
                    mount=self.mount,
                    frame=self.scan_frame,
                )
                finite = np.isfinite(ranges)
                nan, inf = int(np.isnan(ranges).sum()), int(np.isinf(ranges).sum())
                at_max = int((finite & (ranges >= g.range_max)).sum())
                below = int((finite & (ranges < g.range_min)).sum())
            stats["scans"] = {
                "count": int(t.shape[0]),
                "beams": g.n_beams,
                "odometry_from_log": int((~need).sum()),
                "odometry_interpolated": int(need.sum()) - refused,
                "odometry_extrapolation_refused": refused,
                "nan_ranges": nan,
                "inf_ranges": inf,
                "max_range_readings": at_max,
                "below_min_readings": below,
                "reordered": self._scan.reordered,
            }
        elif self._sink is not None:
            self._sink.abort()
            self._sink = None
        stats["odometry"] = {"count": len(odom), "reordered": self._odom.reordered}
        if reference is not None:
            stats["reference"] = {"count": len(reference), "reordered": self._ref.reordered}
        estimate = self._finish_poses(self._est) if self._est.t else None
        if estimate is not None:
            stats["estimate"] = {"count": len(estimate), "reordered": self._est.reordered}
        if cmd_vel is not None:
            stats["cmd_vel"] = {"count": len(cmd_vel), "reordered": self._twist.reordered}
        data = LogData(odom, scans, reference, cmd_vel, self.map, time_base=time_base, estimate=estimate)
        return data, stats

    @staticmethod
    def _finish_poses(s: _Stream, *, with_velocity: bool = False) -> Poses:
        if not s.t:
            return Poses.empty()
        t = np.asarray(s.t)
        order = np.argsort(t, kind="stable")
        cols = {k: np.asarray(v)[order] for k, v in s.cols.items()}
        return Poses(
            t[order],
            cols["x"],
            cols["y"],
            wrap_angle(cols["theta"]),
            cols["v"] if with_velocity else None,
            cols["w"] if with_velocity else None,
        )
