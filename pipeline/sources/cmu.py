"""The CMU 16-831 particle-filter lab log: ``O x y theta ts`` and
``L x y theta xl yl thetal r1..r180 ts``, lengths in centimetres.

Poses are odometry; the laser's offset is the robot pose to laser pose difference in the
``L`` lines. Beams run counter-clockwise from -90 deg in 1 deg steps; 8183 cm means no return.
"""

from __future__ import annotations

import math
from collections import Counter
from pathlib import Path

import numpy as np

from pipeline.geometry import relative, wrap_angle
from pipeline.sources.base import LogInfo, ReadOptions, ReadReport, StreamInfo
from pipeline.sources.builder import BeamGeometry, LogBuilder
from pipeline.sources.stamps import check_clock
from pipeline.sources.textlog import iter_lines

CM = 0.01
N_BEAMS = 180
MAX_RANGE = 81.83  # metres: the lab's 8183 cm "no return" reading


class CmuLineError(ValueError):
    """A line that does not parse; the reader adds file and line number."""


def parse_line(line: str) -> tuple[str, float, np.ndarray, np.ndarray | None] | None:
    """('O' or 'L', t, robot pose in SI, L: laser pose + ranges in metres) or None if blank."""
    tok = line.split()
    if not tok or tok[0].startswith("#"):
        return None
    kind = tok[0]
    try:
        if kind == "O":
            if len(tok) != 5:
                raise CmuLineError(f"O: expected 'O x y theta ts' (5 fields), got {len(tok)}")
            x, y, th, t = (float(v) for v in tok[1:5])
            return "O", t, np.array([x * CM, y * CM, th]), None
        if kind == "L":
            if len(tok) != 8 + N_BEAMS:
                raise CmuLineError(
                    f"L: expected 'L x y theta xl yl thetal' + {N_BEAMS} ranges + ts "
                    f"({8 + N_BEAMS} fields), got {len(tok)}"
                )
            v = np.array(tok[1:], dtype=np.float64)
    except ValueError as err:
        raise CmuLineError(f"{kind}: expected numbers, {err}") from None
    if kind != "L":
        raise CmuLineError(f"expected a line starting with O or L, found {kind[:40]!r}")
    pose = np.array([v[0] * CM, v[1] * CM, v[2]])
    laser = np.array([v[3] * CM, v[4] * CM, v[5]])
    ranges = (v[6 : 6 + N_BEAMS] * CM).astype(np.float32)
    return "L", float(v[-1]), pose, np.concatenate([laser, ranges])


class CmuReader:
    """Reads a CMU 16-831 log."""

    format = "cmu"

    def __init__(self, path: Path) -> None:
        self.path = path

    def info(self, options: ReadOptions) -> LogInfo:
        counts: Counter[str] = Counter()
        kinds: list[str] = []
        times: list[float] = []
        for _, line in iter_lines(self.path):
            try:
                rec = parse_line(line)
            except CmuLineError:
                continue
            if rec:
                counts[rec[0]] += 1
                kinds.append(rec[0])
                times.append(rec[1])
        clock = check_clock(kinds, times, streams=["O", "L"], anchor="L", tolerance=options.reorder_tolerance)
        if clock.times is not None:
            times = clock.times.tolist()
        streams = [
            StreamInfo("O", "cmu/odometry", counts["O"], "odometry", "O lines (and L line poses)"),
            StreamInfo("L", "cmu/laser", counts["L"], "scans", "L lines"),
        ]
        info = LogInfo(
            str(self.path),
            self.format,
            min(times) if times else None,
            max(times) if times else None,
            "log_start",
            streams,
            {"scans": "L", "odometry": "O"},
        )
        if clock.note:
            info.notes.append(clock.note)
        return info

    def read(self, builder: LogBuilder, options: ReadOptions) -> ReadReport:
        max_range = options.max_range or MAX_RANGE
        geom = BeamGeometry(-math.pi / 2, math.pi / 180, N_BEAMS, 0.0, max_range)
        offsets: list[np.ndarray] = []
        builder.reference_expected = False
        records: list[tuple[str, tuple[str, float, np.ndarray, np.ndarray | None]]] = []
        for lineno, line in iter_lines(self.path):
            where = f"line {lineno}"
            try:
                rec = parse_line(line)
            except CmuLineError as err:
                builder.bad(where, str(err), kind="malformed line")
                continue
            if rec is not None:
                records.append((where, rec))
        # The whole log's clock first: one that repeats, wraps or keeps going back cannot order
        # the records, and then they are timed by line order (pipeline.sources.stamps).
        clock = check_clock([r[0] for _, r in records], [r[1] for _, r in records], streams=["O", "L"],
                            anchor="L", tolerance=options.reorder_tolerance)
        for k, (where, (kind, t, pose, rest)) in enumerate(records):
            if clock.times is not None:
                t = float(clock.times[k])
            if kind == "O":
                builder.add_odometry(t, *pose, where=where)
                continue
            assert rest is not None
            before = builder.n_scans
            builder.add_scan(
                t,
                rest[3:].astype(np.float32),
                geom,
                where=where,
                odom=(float(pose[0]), float(pose[1]), float(pose[2])),
            )
            if builder.n_scans > before:
                builder.add_odometry(t, *pose, where=where)
                if len(offsets) < 1000:
                    offsets.append(relative(pose, rest[:3]))
        if offsets:
            arr = np.stack(offsets)
            builder.mount = (
                float(np.median(arr[:, 0])),
                float(np.median(arr[:, 1])),
                float(wrap_angle(np.median(arr[:, 2]))),
            )
        builder.scan_frame = "laser"
        report = ReadReport(
            self.format, topics={"scans": "L", "odometry": "O + L poses"}, time_base="log_start"
        )
        report.extra = {"units": "centimetres converted to metres"}
        report.stamps = clock.record
        if clock.note:
            report.notes.append(clock.note)
        return report
