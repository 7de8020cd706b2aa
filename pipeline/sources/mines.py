"""The Mines ParisTech rover log (CoreSLAM / BreezySLAM's ``exp1.dat``).

One record a line, whitespace-separated: field 0 the time in microseconds, fields 2 and 3
the left and right wheel encoder counts, fields 24..705 the 682 ranges of a Hokuyo
URG-04LX in millimetres over 240 degrees (0 = no return), and one padding field. The
encoders become odometry by differential-drive kinematics; wheel radius, wheel separation
and counts per revolution default to that rover's and can be set.

The counts: the dataset's notes give wheel degrees = counts x 180 / 2000, and BreezySLAM's
kinematics (which produced its maps) double both the travel and the turn of the textbook's;
with the textbook's kinematics that is 2,000 counts a turn. Measured: placing the first 100
scans along the dead-reckoned path, 80 % of the endpoints fall in 810 cells of 5 cm with
2,000 counts a turn, 1,610 with 4,000 (the best of 1,000-4,000 and of 0.2-0.66 m wheel
separations is 2,000 counts and 0.30-0.36 m).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from pipeline.motion.encoders import differential_drive, ticks_to_angle
from pipeline.sources.base import LogInfo, ReadOptions, ReadReport, StreamInfo
from pipeline.sources.builder import BeamGeometry, LogBuilder
from pipeline.sources.textlog import iter_lines

N_BEAMS = 682
FIRST_RANGE = 24
WHEEL_RADIUS = 0.077
WHEEL_SEPARATION = 0.330
TICKS_PER_REVOLUTION = 2000.0
MAX_RANGE = 4.0
MIN_RANGE = 0.02  # the URG-04LX reports error codes below 20 mm
FIELD_OF_VIEW = math.radians(240.0)
LASER_OFFSET = 0.145  # ahead of the axle


class MinesLineError(ValueError):
    """A record that does not parse."""


def parse_line(line: str) -> tuple[float, float, float, np.ndarray] | None:
    """(t in s, left counts, right counts, ranges in m with inf for no return) or None."""
    tok = line.split()
    if not tok:
        return None
    if len(tok) < FIRST_RANGE + N_BEAMS:
        raise MinesLineError(
            f"expected at least {FIRST_RANGE + N_BEAMS} fields (time, encoders, 682 ranges), got {len(tok)}"
        )
    try:
        t = float(tok[0]) * 1e-6
        left, right = float(tok[2]), float(tok[3])
        mm = np.array(tok[FIRST_RANGE : FIRST_RANGE + N_BEAMS], dtype=np.float64)
    except ValueError as err:
        raise MinesLineError(f"expected numbers: {err}") from None
    ranges = np.where(mm == 0, np.inf, mm * 1e-3).astype(np.float32)
    return t, left, right, ranges


class MinesReader:
    """Reads a Mines rover log."""

    format = "mines"

    def __init__(self, path: Path) -> None:
        self.path = path

    def info(self, options: ReadOptions) -> LogInfo:
        n, t0, t1 = 0, None, None
        for _, line in iter_lines(self.path):
            tok = line.split(None, 1)
            if not tok:
                continue
            try:
                t = float(tok[0]) * 1e-6
            except ValueError:
                continue
            n += 1
            t0 = t if t0 is None else t0
            t1 = t
        streams = [
            StreamInfo(
                "records",
                "mines/record",
                n,
                "scans",
                "682 ranges per record; odometry from the wheel encoders",
            )
        ]
        return LogInfo(
            str(self.path),
            self.format,
            t0,
            t1,
            "log_start",
            streams,
            {"scans": "records", "odometry": "wheel encoders"},
        )

    def read(self, builder: LogBuilder, options: ReadOptions) -> ReadReport:
        radius = options.wheel_radius or WHEEL_RADIUS
        separation = options.wheel_separation or WHEEL_SEPARATION
        per_rev = options.ticks_per_revolution or TICKS_PER_REVOLUTION
        max_range = options.max_range or MAX_RANGE
        geom = BeamGeometry(-FIELD_OF_VIEW / 2, FIELD_OF_VIEW / (N_BEAMS - 1), N_BEAMS, MIN_RANGE, max_range)
        times, lefts, rights, scans, wheres = [], [], [], [], []
        for lineno, line in iter_lines(self.path):
            where = f"line {lineno}"
            try:
                rec = parse_line(line)
            except MinesLineError as err:
                builder.bad(where, str(err), kind="malformed line")
                continue
            if rec is None:
                continue
            t, left, right, ranges = rec
            times.append(t)
            lefts.append(left)
            rights.append(right)
            scans.append(ranges)
            wheres.append(where)
        if times:
            poses = differential_drive(
                ticks_to_angle(lefts, per_rev),
                ticks_to_angle(rights, per_rev),
                wheel_radius=radius,
                wheel_separation=separation,
            )
            for t, p, ranges, where in zip(times, poses, scans, wheres, strict=True):
                pose = (float(p[0]), float(p[1]), float(p[2]))
                before = builder.n_scans
                builder.add_scan(t, ranges, geom, where=where, odom=pose)
                if builder.n_scans > before:
                    builder.add_odometry(t, *pose, where=where)
        builder.mount = (LASER_OFFSET, 0.0, 0.0)
        builder.scan_frame = "laser"
        builder.reference_expected = False
        report = ReadReport(
            self.format, topics={"scans": "records", "odometry": "wheel encoders"}, time_base="log_start"
        )
        report.extra = {
            "wheel_radius": radius,
            "wheel_separation": separation,
            "ticks_per_revolution": per_rev,
            "no_return": "range 0 mm read as +inf",
        }
        return report
