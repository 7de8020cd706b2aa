"""CARMEN text logs (``.clf``, ``.log``, ``.gfs.log``, gzipped or not): reader and writer.

Supported messages: ``ODOM``, ``FLASER``/``RLASER`` (with a single timestamp, or the newer
``ipc_timestamp ipc_hostname logger_timestamp`` tail), ``ROBOTLASER1``/``ROBOTLASER2``,
``RAWLASER1..4``, ``TRUEPOS`` (reference poses), ``ROBOTVELOCITY`` (velocity commands),
``PARAM`` (laser offsets, maximum range) and
``#`` comments. Other upper-case message kinds (``SYNC``, ``NEFF``, ``SONAR`` ...) are counted
per kind and reported as not read; a line of such a kind (or a ``PARAM``) whose fields are a
laser line's is warned of: its scan is lost to a damaged keyword. Lines of a used stream that
repeat an earlier line of the same kind exactly are the same record twice: dropped and counted.
Units are already SI.

GMapping's output logs (a ``NEFF`` line per scan) hold corrected poses in their laser lines
and echo those poses, with unreliable stamps, as ``ODOM`` lines: for them the laser poses are
both the odometry and the reference, and the ``ODOM`` lines are counted as not used. A few
``NEFF`` lines in a raw log do not make it one (see :data:`GMAPPING_NEFF_SHARE`).
"""

from __future__ import annotations

import math
import re
from collections import Counter
from collections.abc import Iterable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from pipeline.errors import AmbiguousTopicError, BadInputError
from pipeline.geometry import compose, relative, wrap_angle
from pipeline.sources.base import LogInfo, ReadOptions, ReadReport, StreamInfo
from pipeline.sources.builder import BeamGeometry, LogBuilder
from pipeline.sources.stamps import StampCheck, check_clock
from pipeline.sources.textlog import iter_lines
from pipeline.store import atomic_path
from pipeline.types import LogData

#: Laser messages in the order they are preferred as "the scans".
LASER_KINDS = (
    "ROBOTLASER1",
    "FLASER",
    "RAWLASER1",
    "ROBOTLASER2",
    "RLASER",
    "RAWLASER2",
    "RAWLASER3",
    "RAWLASER4",
)
FLASER_DEFAULT_MAX_RANGE = 80.0  # SICK LMS 2xx: readings at 81.83 / 81.91 m mean "no return"
_KIND = re.compile(r"^[A-Z][A-Z0-9_]*$")
#: Messages that carry a timestamp (and so take part in the log's clock).
TIMED_KINDS = frozenset(("ODOM", "TRUEPOS", "ROBOTVELOCITY", *LASER_KINDS))
#: Messages the reader reads; lines of any other kind are counted as kinds not read.
READ_KINDS = frozenset(("PARAM", *TIMED_KINDS))
#: GMapping writes one NEFF line per scan it processed (910 for 910 FLASER lines in
#: intel.gfs.log, as many as the FLASER lines in each radish-corrected log), a raw log none.
#: A log is GMapping output when its NEFF lines number at least this share of its laser
#: lines: half still takes a cut or edited GMapping log for one, while a raw log would need
#: a NEFF line beside every other scan; one damaged keyword cannot turn its raw odometry
#: into reference poses.
GMAPPING_NEFF_SHARE = 0.5
#: The layouts a line of another kind is tried as, to tell a laser line with a damaged keyword.
_LAYOUTS = ("FLASER", "ROBOTLASER1", "RAWLASER1")


@dataclass(frozen=True)
class Odom:
    t: float
    x: float
    y: float
    theta: float
    tv: float
    rv: float
    accel: float


@dataclass(frozen=True)
class Laser:
    kind: str
    t: float
    ranges: np.ndarray
    angle_min: float
    angle_increment: float
    max_range: float | None
    laser_pose: tuple[float, float, float] | None
    robot_pose: tuple[float, float, float] | None


@dataclass(frozen=True)
class TruePos:
    t: float
    true_pose: tuple[float, float, float]
    odom_pose: tuple[float, float, float]


@dataclass(frozen=True)
class Velocity:
    """A velocity command (``ROBOTVELOCITY tv rv``): what the robot was told to do."""

    t: float
    tv: float
    rv: float


@dataclass(frozen=True)
class Param:
    name: str
    value: str


@dataclass(frozen=True)
class Other:
    kind: str


Record = Odom | Laser | TruePos | Velocity | Param | Other


class CarmenLineError(ValueError):
    """A line that does not parse; the reader adds file and line number."""


def _floats(tokens: list[str], what: str) -> list[float]:
    try:
        return [float(x) for x in tokens]
    except ValueError as err:
        raise CarmenLineError(f"{what}: expected numbers, {err}") from None


def _flaser_geometry(n: int) -> tuple[float, float]:
    """FLASER lines do not state their angles: 180 deg, -90 deg first, counter-clockwise."""
    # n of 0 or 1 has no spacing to speak of (and used to divide by zero): the whole field.
    increment = math.pi / (n - 1) if n % 2 == 1 and n > 1 else math.pi / max(n, 1)
    return -math.pi / 2, increment


def _timestamp(tail: list[str], kind: str) -> float:
    """The ipc timestamp: the first field of the tail (``ts`` or ``ts host logger_ts``)."""
    if not tail:
        raise CarmenLineError(f"{kind}: expected a timestamp after the poses, found none")
    if len(tail) not in (1, 3):
        raise CarmenLineError(
            f"{kind}: expected 'timestamp' or 'timestamp host logger_timestamp' at the end, "
            f"found {len(tail)} fields"
        )
    return _floats(tail[:1], kind)[0]


def parse_line(line: str) -> Record | None:
    """One CARMEN line as a record; None for a blank line or a comment."""
    tokens = line.split()
    if not tokens or tokens[0].startswith("#"):
        return None
    kind = tokens[0]
    if kind == "ODOM":
        if len(tokens) < 8:
            raise CarmenLineError(
                f"ODOM: expected 'ODOM x y theta tv rv accel timestamp ...', got {len(tokens)} fields"
            )
        v = _floats(tokens[1:7], kind)
        t = _timestamp(tokens[7:], kind)
        return Odom(t, v[0], v[1], v[2], v[3], v[4], v[5])
    if kind in ("FLASER", "RLASER"):
        n = _count(tokens, 1, kind)
        if len(tokens) < 2 + n + 6:
            raise CarmenLineError(
                f"{kind}: expected {n} ranges and 6 pose values, got {len(tokens) - 2} fields"
            )
        ranges = np.asarray(_floats(tokens[2 : 2 + n], kind), dtype=np.float32)
        p = _floats(tokens[2 + n : 8 + n], kind)
        t = _timestamp(tokens[8 + n :], kind)
        if n < 2:  # the line states no angles: fewer than two readings span no known field of view
            raise CarmenLineError(f"{kind}: expected at least 2 readings over 180 degrees, got {n}")
        a0, da = _flaser_geometry(n)
        return Laser(kind, t, ranges, a0, da, None, (p[0], p[1], p[2]), (p[3], p[4], p[5]))
    if kind in ("ROBOTLASER1", "ROBOTLASER2", "RAWLASER1", "RAWLASER2", "RAWLASER3", "RAWLASER4"):
        if len(tokens) < 9:
            raise CarmenLineError(f"{kind}: expected the laser's parameters, got {len(tokens)} fields")
        head = _floats(tokens[1:8], kind)  # type start fov resolution max accuracy remission_mode
        n = _count(tokens, 8, kind)
        i = 9 + n
        if len(tokens) <= i:
            raise CarmenLineError(f"{kind}: expected {n} ranges and a remission count")
        ranges = np.asarray(_floats(tokens[9:i], kind), dtype=np.float32)
        n_rem = _count(tokens, i, kind)
        i += 1 + n_rem
        laser_pose = robot_pose = None
        if kind.startswith("ROBOT"):
            if len(tokens) < i + 11:
                raise CarmenLineError(
                    f"{kind}: expected laser pose, robot pose and 5 velocity/safety fields "
                    f"after the remissions, got {max(0, len(tokens) - i)} fields"
                )
            p = _floats(tokens[i : i + 11], kind)
            laser_pose, robot_pose = (p[0], p[1], p[2]), (p[3], p[4], p[5])
            i += 11
        elif len(tokens) < i:
            raise CarmenLineError(f"{kind}: expected {n_rem} remission values")
        t = _timestamp(tokens[i:], kind)
        return Laser(kind, t, ranges, head[1], head[3], head[4], laser_pose, robot_pose)
    if kind == "TRUEPOS":
        if len(tokens) < 8:
            raise CarmenLineError(
                f"TRUEPOS: expected 6 pose values and a timestamp, got {len(tokens)} fields"
            )
        p = _floats(tokens[1:7], kind)
        return TruePos(_timestamp(tokens[7:], kind), (p[0], p[1], p[2]), (p[3], p[4], p[5]))
    if kind == "ROBOTVELOCITY":
        if len(tokens) < 4:
            raise CarmenLineError(
                f"ROBOTVELOCITY: expected 'ROBOTVELOCITY tv rv timestamp ...', got {len(tokens)} fields"
            )
        v = _floats(tokens[1:3], kind)
        return Velocity(_timestamp(tokens[3:], kind), v[0], v[1])
    if kind == "PARAM":
        if len(tokens) < 3:
            raise CarmenLineError("PARAM: expected 'PARAM name value'")
        return Param(tokens[1], tokens[2])
    if _KIND.match(kind):
        return Other(kind)
    raise CarmenLineError(f"expected a CARMEN message name (ODOM, FLASER, ...), found {kind[:40]!r}")


def laser_layout(line: str) -> str | None:
    """The laser message whose fields a line of another kind has (``SYNC 361 r1 .. ts``), or None."""
    tokens = line.split()
    if len(tokens) < 10:  # the shortest laser line with a range: FLASER 1 r x y th x y th ts
        return None
    rest = " ".join(tokens[1:])
    for kind in _LAYOUTS:
        try:
            rec = parse_line(f"{kind} {rest}")
        except CarmenLineError:
            continue
        if isinstance(rec, Laser) and rec.ranges.shape[0] > 0:
            return kind
    return None


def _count(tokens: list[str], i: int, kind: str) -> int:
    try:
        n = int(tokens[i])
    except (IndexError, ValueError):
        raise CarmenLineError(f"{kind}: expected a reading count in field {i + 1}") from None
    if n < 0 or n > 100_000:
        raise CarmenLineError(f"{kind}: reading count {n} is out of range 0..100000")
    return n


# -- writer ---------------------------------------------------------------------------


def _num(v: float) -> str:
    return repr(float(v))


def _ranges_text(r: np.ndarray) -> str:
    # Shortest text that reads back as the same float32.
    return " ".join(np.format_float_positional(v, unique=True, trim="-") for v in r)


def format_odom(o: Odom) -> str:
    vals = " ".join(_num(v) for v in (o.x, o.y, o.theta, o.tv, o.rv, o.accel))
    return f"ODOM {vals} {o.t:.6f} bayeslog {o.t:.6f}"


def format_robotlaser(las: Laser) -> str:
    n = las.ranges.shape[0]
    fov = las.angle_increment * (n - 1)
    mx = las.max_range if las.max_range is not None else FLASER_DEFAULT_MAX_RANGE
    lp = las.laser_pose or (0.0, 0.0, 0.0)
    rp = las.robot_pose or (0.0, 0.0, 0.0)
    head = f"{las.kind} 0 {las.angle_min:.9g} {fov:.9g} {las.angle_increment:.9g} {mx:.9g} 0.01 0 {n}"
    poses = " ".join(_num(v) for v in (*lp, *rp))
    return f"{head} {_ranges_text(las.ranges)} 0 {poses} 0 0 0 0 0 {las.t:.6f} bayeslog {las.t:.6f}"


def format_velocity(v: Velocity) -> str:
    return f"ROBOTVELOCITY {_num(v.tv)} {_num(v.rv)} {v.t:.6f} bayeslog {v.t:.6f}"


def format_truepos(tp: TruePos) -> str:
    poses = " ".join(_num(v) for v in (*tp.true_pose, *tp.odom_pose))
    return f"TRUEPOS {poses} {tp.t:.6f} bayeslog {tp.t:.6f}"


def write_carmen(data: LogData, path: Path) -> None:
    """Write a log as CARMEN text: ODOM, ROBOTLASER1 (it states its beam geometry), TRUEPOS."""
    lines: list[tuple[float, int, str]] = []
    o = data.odometry
    v = o.v if o.v is not None else np.full(len(o), np.nan)
    w = o.w if o.w is not None else np.full(len(o), np.nan)
    # Odometry rows that a laser line carries (same time, same pose) are not written twice.
    carried: set[tuple[float, ...]] = set()
    if data.scans is not None:
        carried = {(float(t), *map(float, p)) for t, p in zip(data.scans.t, data.scans.odom, strict=True)}
    for i in range(len(o)):
        if (float(o.t[i]), float(o.x[i]), float(o.y[i]), float(o.theta[i])) in carried:
            continue
        lines.append((o.t[i], 0, format_odom(Odom(o.t[i], o.x[i], o.y[i], o.theta[i], v[i], w[i], 0.0))))
    params = []
    if data.scans is not None:
        s = data.scans
        mount = np.asarray(s.mount)
        params = [
            f"PARAM robot_frontlaser_offset {mount[0]:.9g} bayeslog 0",
            f"PARAM robot_frontlaser_side_offset {mount[1]:.9g} bayeslog 0",
            f"PARAM robot_frontlaser_angular_offset {mount[2]:.9g} bayeslog 0",
            f"PARAM robot_front_laser_max {s.range_max:.9g} bayeslog 0",
        ]
        laser_poses = compose(s.odom, mount)
        inc = float(s.angles[1] - s.angles[0]) if s.n_beams > 1 else 0.0
        for i in range(len(s)):
            las = Laser(
                "ROBOTLASER1",
                float(s.t[i]),
                s.ranges[i],
                float(s.angles[0]),
                inc,
                s.range_max,
                tuple(laser_poses[i]),
                tuple(s.odom[i]),
            )
            lines.append((s.t[i], 1, format_robotlaser(las)))
    if data.reference is not None:
        r = data.reference
        for i in range(len(r)):
            p = (float(r.x[i]), float(r.y[i]), float(r.theta[i]))
            lines.append((r.t[i], 2, format_truepos(TruePos(float(r.t[i]), p, p))))
    if data.cmd_vel is not None:
        c = data.cmd_vel
        for i in range(len(c)):
            lines.append((c.t[i], 3, format_velocity(Velocity(float(c.t[i]), float(c.v[i]), float(c.w[i])))))
    lines.sort(key=lambda e: (e[0], e[1]))
    with atomic_path(path) as tmp, open(tmp, "w", encoding="ascii") as f:
        f.write("# CARMEN log written by bayeslog\n")
        f.write("# message formats defined: PARAM ODOM ROBOTLASER1 TRUEPOS ROBOTVELOCITY\n")
        for param in params:
            f.write(param + "\n")
        for _, _, text in lines:
            f.write(text + "\n")


# -- reader ---------------------------------------------------------------------------


class CarmenReader:
    """Reads a CARMEN log in one pass (after a quick pass that counts message kinds)."""

    format = "carmen"

    def __init__(self, path: Path) -> None:
        self.path = path

    def _kinds(self) -> tuple[Counter[str], _Clock]:
        """Message counts, and every timed line's kind, number and stamp (read cheaply)."""
        counts: Counter[str] = Counter()
        clock = _Clock()
        for lineno, line in iter_lines(self.path, on_truncation=[]):
            head = line.split(None, 1)
            if head and not head[0].startswith("#"):
                kind = head[0]
                counts[kind] += 1
                if kind in TIMED_KINDS:
                    clock.add(kind, lineno, line)
        return counts, clock

    def _choose_laser(self, counts: Counter[str], options: ReadOptions) -> tuple[str | None, str]:
        if options.scan_topic is not None:
            if counts.get(options.scan_topic, 0) == 0:
                present = [k for k in LASER_KINDS if counts.get(k)]
                raise BadInputError(
                    self.path,
                    f"--scan-topic {options.scan_topic}",
                    f"no such laser messages in the log; it has {', '.join(present) or 'none'}",
                )
            return options.scan_topic, "chosen with --scan-topic"
        present = [k for k in LASER_KINDS if counts.get(k)]
        if not present:
            return None, "no laser messages"
        if present[0].startswith("RAWLASER") and len(present) > 1:
            raise AmbiguousTopicError(self.path, "scan", present, "--scan-topic")
        why = "the front laser" if present[0] in ("ROBOTLASER1", "FLASER") else "the first laser"
        if len(present) > 1:
            why += f" (preferred over {', '.join(present[1:])})"
        return present[0], why

    def info(self, options: ReadOptions) -> LogInfo:
        counts, clock = self._kinds()
        laser, why = self._choose_laser(counts, options)
        gfs, neff_warning = _gmapping(counts, laser)
        timing = clock.timing(_used_kinds(counts, laser, gfs), laser, options.reorder_tolerance)
        unread = _Unread()
        t_min, t_max = math.inf, -math.inf
        for lineno, line in iter_lines(self.path, on_truncation=[]):
            try:
                rec = parse_line(line)
            except CarmenLineError:
                continue
            if isinstance(rec, Param | Other):
                unread.check_layout(rec, lineno, line)
            if gfs and isinstance(rec, Odom):
                continue
            t = getattr(rec, "t", None)
            if t is not None and t > 0:
                t_min, t_max = min(t_min, t), max(t_max, t)
        streams = []
        roles: dict[str, str] = {}
        for kind, n in sorted(counts.items()):
            role, reason = None, ""
            if kind == laser:
                role, reason = "scans", why
            elif kind == "ODOM":
                if gfs:
                    reason = "not used: GMapping output echoes corrected poses as ODOM"
                else:
                    role, reason = "odometry", "ODOM lines"
            elif kind == "TRUEPOS":
                role, reason = "reference", "TRUEPOS lines"
            elif kind == "ROBOTVELOCITY":
                role, reason = "cmd_vel", "velocity commands"
            elif kind in LASER_KINDS:
                reason = "not used: another laser"
            elif kind != "PARAM":
                reason = "not used"
            streams.append(StreamInfo(kind, "carmen/" + kind, n, role, reason))
            if role:
                roles[role] = kind
        if laser and "odometry" not in roles:
            roles["odometry"] = f"{laser} poses"
        if gfs:
            roles["reference"] = f"{laser} poses (GMapping-corrected)"
        info = LogInfo(
            str(self.path),
            self.format,
            t_min if t_min < math.inf else None,
            t_max if t_max > -math.inf else None,
            "epoch" if t_min < math.inf and t_min > 1e8 else "log_start",
            streams,
            roles,
        )
        if gfs:
            info.notes.append("GMapping output: laser poses are corrected; no raw odometry")
        if timing.note:
            info.notes.append(timing.note)
        repeats = _repeat_note(timing)
        info.notes += [n for n in (repeats, neff_warning, *unread.warnings()) if n]
        return info

    def read(self, builder: LogBuilder, options: ReadOptions) -> ReadReport:
        counts, clock = self._kinds()
        laser, why = self._choose_laser(counts, options)
        gfs, neff_warning = _gmapping(counts, laser)
        used = _used_kinds(counts, laser, gfs)
        timing = clock.timing(used, laser, options.reorder_tolerance)
        dropped = {line: (kind, first) for kind, lines in timing.dropped.items() for line, first in lines.items()}
        retime = timing.times
        laser_as_reference = gfs or options.reference_from_laser
        builder.reference_expected = laser_as_reference or counts.get("TRUEPOS", 0) > 0
        params: dict[str, str] = {}
        # the PARAM that gives the scans' range limit (FLASER and RLASER lines state none)
        range_param = None
        if not options.max_range and laser in ("FLASER", "RLASER"):
            range_param = "robot_rear_laser_max" if laser == "RLASER" else "robot_front_laser_max"
        unread = _Unread()
        unused = unread.counts
        mounts: list[np.ndarray] = []
        truncation: list[str] = []
        first_t: float | None = None
        for lineno, line in iter_lines(self.path, on_truncation=truncation if options.skip_bad else None):
            where = f"line {lineno}"
            dup = dropped.get(lineno)
            if dup is not None:
                kind, first = dup
                builder.skip(where, f"the same {kind} record as line {first}", kind=f"duplicate {kind} line")
                continue
            try:
                rec = parse_line(line)
            except CarmenLineError as err:
                builder.bad(where, str(err), kind="malformed line")
                continue
            if rec is None:
                continue
            if retime is not None and isinstance(rec, Odom | Laser | TruePos | Velocity):
                t_line = retime.get(lineno)
                if t_line is not None:
                    rec = replace(rec, t=t_line)
            if isinstance(rec, Param):
                if unread.check_layout(rec, lineno, line):
                    continue  # a laser line whose keyword was damaged: counted, not a parameter
                if rec.name == range_param and not _positive_number(rec.value):
                    builder.bad(
                        where,
                        f"PARAM {rec.name}: expected the laser's maximum range in metres (> 0), "
                        f"got {rec.value[:40]!r}",
                        kind="malformed line",
                    )
                    continue
                params[rec.name] = rec.value
            elif isinstance(rec, Odom):
                if gfs:
                    unused["ODOM"] += 1
                    continue
                builder.add_odometry(rec.t, rec.x, rec.y, rec.theta, rec.tv, rec.rv, where=where)
                first_t = rec.t if first_t is None else first_t
            elif isinstance(rec, Laser):
                if rec.kind != laser:
                    unused[rec.kind] += 1
                    continue
                first_t = rec.t if first_t is None else first_t
                self._add_laser(builder, rec, params, options, where, laser_as_reference, mounts)
            elif isinstance(rec, TruePos):
                builder.add_reference(rec.t, *rec.true_pose, where=where)
            elif isinstance(rec, Velocity):
                builder.add_cmd_vel(rec.t, rec.tv, rec.rv, where=where)
            else:
                unused[rec.kind] += 1
                unread.check_layout(rec, lineno, line)
        for problem in truncation:
            builder.skip("end of file", problem, kind="truncated")
        builder.mount = self._mount(laser, params, mounts)
        builder.scan_frame = laser or "laser"
        report = ReadReport(self.format)
        report.topics = {
            "scans": laser or "",
            "odometry": "ODOM" if counts.get("ODOM") and not gfs else f"{laser} poses",
        }
        if counts.get("TRUEPOS"):
            report.topics["reference"] = "TRUEPOS"
        elif laser_as_reference and laser:
            report.topics["reference"] = f"{laser} poses"
            # Each reference pose is a scan's own: evaluate pairs them by scan, not by stamp.
            report.reference_per_scan = True
        if counts.get("ROBOTVELOCITY"):
            report.topics["cmd_vel"] = "ROBOTVELOCITY"
        report.time_base = "epoch" if first_t is not None and first_t > 1e8 else "log_start"
        report.extra = {
            "dialect": "gmapping" if gfs else "carmen",
            "scan_choice": why,
            "params": params,
            "lines": dict(counts),
            "not_used": dict(unused),
            "laser_like": unread.record(),
        }
        if gfs:
            report.notes.append(
                "GMapping output: laser poses are corrected and serve as both odometry and "
                "reference; its ODOM lines echo those poses with unreliable stamps and are not used"
            )
        report.stamps = timing.record
        if timing.note:
            report.notes.append(timing.note)
        report.notes += [n for n in (_repeat_note(timing), *unread.notes(laser, gfs)) if n]
        report.warnings += [w for w in (neff_warning, *unread.warnings()) if w]
        return report

    def _add_laser(
        self,
        builder: LogBuilder,
        rec: Laser,
        params: dict[str, str],
        options: ReadOptions,
        where: str,
        laser_as_reference: bool,
        mounts: list[np.ndarray],
    ) -> None:
        max_range = options.max_range or rec.max_range
        if max_range is None:
            key = "robot_rear_laser_max" if rec.kind == "RLASER" else "robot_front_laser_max"
            max_range = float(params[key]) if key in params else FLASER_DEFAULT_MAX_RANGE
        geom = BeamGeometry(rec.angle_min, rec.angle_increment, rec.ranges.shape[0], 0.0, max_range)
        odom = rec.robot_pose
        if rec.kind.startswith("ROBOT") and rec.laser_pose and rec.robot_pose and len(mounts) < 1000:
            mounts.append(relative(np.asarray(rec.robot_pose), np.asarray(rec.laser_pose)))
        before = builder.n_scans
        builder.add_scan(rec.t, rec.ranges, geom, where=where, odom=odom)
        if builder.n_scans == before or odom is None:
            return
        builder.add_odometry(rec.t, *odom, where=where)
        if laser_as_reference:
            builder.add_reference(rec.t, *odom, where=where)

    @staticmethod
    def _mount(
        laser: str | None, params: dict[str, str], mounts: Iterable[np.ndarray]
    ) -> tuple[float, float, float]:
        m = list(mounts)
        if m:
            arr = np.stack(m)
            return (
                float(np.median(arr[:, 0])),
                float(np.median(arr[:, 1])),
                float(wrap_angle(np.median(arr[:, 2]))),
            )
        side = "rear" if laser in ("RLASER", "ROBOTLASER2") else "front"

        def p(name: str, default: float) -> float:
            try:
                return float(params.get(f"robot_{side}laser_{name}", default))
            except ValueError:
                return default

        return (
            p("offset", 0.0),
            p("side_offset", 0.0),
            p("angular_offset", math.pi if side == "rear" else 0.0),
        )


def _positive_number(text: str) -> bool:
    try:
        value = float(text)
    except ValueError:
        return False
    return 0 < value < math.inf


# -- the log's clock --------------------------------------------------------------------


def _quick_stamp(line: str) -> float:
    """A line's ipc timestamp without parsing it: the tail is ``ts`` or ``ts host logger_ts``."""
    tail = line.rsplit(None, 3)
    try:
        if len(tail) == 4:
            try:
                float(tail[2])
            except ValueError:  # a host name: the three-field tail
                return float(tail[1])
        return float(tail[-1])
    except ValueError:
        return math.nan


def _used_kinds(counts: Counter[str], laser: str | None, gfs: bool) -> list[str]:
    """The timed messages whose stamps end up in the run (GMapping's ODOM echo does not)."""
    used = [laser] if laser else []
    if counts.get("ODOM") and not gfs:
        used.append("ODOM")
    used += [k for k in ("TRUEPOS", "ROBOTVELOCITY") if counts.get(k)]
    return used


def _gmapping(counts: Counter[str], laser: str | None) -> tuple[bool, str]:
    """Whether the log is GMapping output, and a warning when NEFF lines say so too faintly."""
    neff = counts.get("NEFF", 0)
    scans = counts.get(laser, 0) if laser else 0
    if neff == 0:
        return False, ""
    if scans and neff >= GMAPPING_NEFF_SHARE * scans:
        return True, ""
    these = "the NEFF line is" if neff == 1 else "the NEFF lines are"
    return False, (
        f"{_plural(neff, 'NEFF line')} beside {scans} {laser or 'laser'} lines: GMapping output has one per "
        f"scan (it is recognized from {GMAPPING_NEFF_SHARE:.0%} of the scans' count), so this is read as a raw "
        f"log (laser poses are odometry, not reference) and {these} not read"
    )


def _plural(n: int, word: str) -> str:
    return f"{n} {word}" if n == 1 else f"{n} {word}s"


def _repeat_note(timing: _Timing) -> str:
    """Per used stream: exact duplicate lines dropped, stamps repeated with other content kept."""
    parts = []
    for kind, check in timing.checks.items():
        said = []
        if timing.dropped.get(kind):
            n = len(timing.dropped[kind])
            said.append(f"{_plural(n, 'exact duplicate line')} dropped (the same record twice)")
        if timing.alike.get(kind):
            n = timing.alike[kind]
            said.append(f"{_plural(n, 'line')} equal to an earlier one kept (its stamps cannot tell a record "
                        "written twice from a reading that repeated)")
        if check.repeats and not check.degenerate:  # a degenerate clock's note says it already
            said.append(f"{_plural(check.repeats, 'stamp')} equal to the one before with other content (kept)")
        if said:
            parts.append(f"{kind}: {', '.join(said)}")
    return f"duplicates and repeated stamps: {'; '.join(parts)}" if parts else ""


@dataclass
class _Unread:
    """Lines that are not read, per kind, and those among them laid out as laser lines."""

    counts: Counter[str] = field(default_factory=Counter)
    laser_like: dict[str, list[int]] = field(default_factory=dict)
    layouts: dict[str, str] = field(default_factory=dict)

    def check_layout(self, rec: Param | Other, lineno: int, line: str) -> bool:
        """True (and counted) if the line's fields are a laser line's."""
        kind = "PARAM" if isinstance(rec, Param) else rec.kind
        layout = laser_layout(line)
        if layout is None:
            return False
        if isinstance(rec, Param):
            self.counts["PARAM"] += 1
        self.laser_like.setdefault(kind, []).append(lineno)
        self.layouts.setdefault(kind, layout)
        return True

    def record(self) -> dict[str, Any]:
        return {
            k: {"count": len(v), "layout": self.layouts[k], "lines": v[:20]} for k, v in self.laser_like.items()
        }

    def notes(self, laser: str | None, gfs: bool) -> list[str]:
        """How many lines were not read, of kinds not read and of read kinds."""
        other = [(k, n) for k, n in self.counts.most_common() if k not in READ_KINDS]
        known = [(k, n) for k, n in self.counts.most_common() if k in READ_KINDS]
        notes = []
        if other:
            listed = ", ".join(f"{k} {n}" for k, n in other)
            notes.append(f"{_plural(sum(n for _, n in other), 'line')} of kinds we do not read: {listed}")
        if known:

            def why(kind: str) -> str:
                if kind == "ODOM" and gfs:
                    return "GMapping's echo of its laser poses"
                if kind == "PARAM":
                    return "a laser line's fields, not a parameter"
                return f"another laser; the scans are {laser}"

            listed = ", ".join(f"{k} {n} ({why(k)})" for k, n in known)
            notes.append(f"{_plural(sum(n for _, n in known), 'line')} not used: {listed}")
        return notes

    def warnings(self) -> list[str]:
        out = []
        for kind, lines in self.laser_like.items():
            n, layout = len(lines), self.layouts[kind]
            at = ", ".join(map(str, lines[:5])) + (f" and {n - 5} more" if n > 5 else "")
            if n == 1:
                said = f"(line {at}) is laid out as a {layout} line: its scan is not read; a damaged keyword?"
            else:
                said = f"(lines {at}) are laid out as {layout} lines: their scans are not read; damaged keywords?"
            out.append(f"{_plural(n, kind + ' line')} {said}")
        return out


@dataclass
class _Timing:
    """What the clock check found: per-stream checks, and new times by line if it failed."""

    checks: dict[str, StampCheck]
    times: dict[int, float] | None = None
    record: dict[str, Any] = field(default_factory=dict)
    note: str = ""
    #: Per stream, the lines that repeat an earlier one exactly, to drop: line -> the first.
    dropped: dict[str, dict[int, int]] = field(default_factory=dict)
    #: Per stream of a degenerate clock, lines equal to an earlier one, kept (see ``timing``).
    alike: dict[str, int] = field(default_factory=dict)


@dataclass
class _Clock:
    """Every timed line's kind, line number and stamp, in line order."""

    kinds: list[str] = field(default_factory=list)
    lines: list[int] = field(default_factory=list)
    stamps: list[float] = field(default_factory=list)
    # The line's text hashed, not kept: a log's worth of text would stay in memory. Two
    # different lines sharing a 64-bit hash among a million is a chance under 1 in 10**7.
    digests: list[int] = field(default_factory=list)

    def add(self, kind: str, lineno: int, line: str) -> None:
        self.kinds.append(kind)
        self.lines.append(lineno)
        self.stamps.append(_quick_stamp(line))
        self.digests.append(hash(line.strip()))

    def duplicates(self, used: list[str]) -> dict[str, dict[int, int]]:
        """Per used kind, its lines that repeat an earlier one of it exactly: line -> the first."""
        kinds = np.asarray(self.kinds, dtype=object)
        digests = np.asarray(self.digests, dtype=np.int64)
        lines = np.asarray(self.lines, dtype=np.int64)
        out: dict[str, dict[int, int]] = {}
        for k in used:
            mine = kinds == k
            h, at = digests[mine], lines[mine]
            _, first, inverse = np.unique(h, return_index=True, return_inverse=True)
            origin = first[inverse.reshape(-1)]
            again = origin != np.arange(h.shape[0])
            if again.any():
                out[k] = dict(zip(at[again].tolist(), at[origin[again]].tolist(), strict=True))
        return out

    def timing(self, used: list[str], anchor: str | None, tolerance: float) -> _Timing:
        """Check each used stream's stamps without its exact duplicate lines; if one is degenerate,
        time every used line by its line order (the ``anchor`` stream, the scans, at its nominal rate)."""
        dups = self.duplicates(used)
        # Duplicates are left out of the check: five copies of a line would otherwise make a
        # run of repeated stamps, and a good clock look degenerate.
        timing = self._check(used, anchor, tolerance, dups)
        # Under a clock that fails anyway (%g stamps repeat for hundreds of lines, in every
        # stream), a line equal to an earlier one can be a reading that repeated (a robot
        # standing still), not a record written twice: those stay.
        degenerate = any(c.degenerate for c in timing.checks.values())
        alike = {k: len(d) for k, d in dups.items()} if degenerate else {}
        if alike:
            dups = {k: d for k, d in dups.items() if k not in alike}
            timing = self._check(used, anchor, tolerance, dups)
        for k, n in alike.items():
            timing.record["streams"][k]["identical_kept"] = n
        timing.dropped, timing.alike = dups, alike
        return timing

    def _check(self, used: list[str], anchor: str | None, tolerance: float, drop: dict[str, dict[int, int]]) -> _Timing:
        """The clock check of the used lines but those in ``drop``, and line-order times if it fails."""
        kinds = np.asarray(self.kinds, dtype=object)
        stamps = np.asarray(self.stamps, dtype=np.float64)
        lines = np.asarray(self.lines, dtype=np.int64)
        keep = np.isin(kinds, used) if used else np.zeros(kinds.shape[0], dtype=bool)
        dropped = [line for d in drop.values() for line in d]
        if dropped:
            keep &= ~np.isin(lines, dropped)
        kinds, stamps, lines = kinds[keep], stamps[keep], lines[keep]
        clock = check_clock(kinds, stamps, streams=used, anchor=anchor, tolerance=tolerance, what="lines")
        for k in used:
            clock.record["streams"][k]["duplicates"] = len(drop.get(k, {}))
        times = None if clock.times is None else dict(zip(lines.tolist(), clock.times.tolist(), strict=True))
        return _Timing(clock.checks, times, clock.record, clock.note)
