"""The hard simulated logs (issue 11): logs on which a filter that is not robust gets lost, each
with its ``LOG.truth.json`` saying what makes it hard and where (steps). ``bench/scenarios.py``
writes them; a localization benchmark can call :func:`write_hard_logs` for its seeds."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from pipeline.errors import BadInputError
from pipeline.simulate import reverse_segments
from pipeline.stages.simulate import simulate
from pipeline.store import read_json, write_text
from pipeline.types import Poses

#: Odometry noise of every hard log: the simulator's own (modest) alphas, not the config's
#: defaults (0.2 each, nav2's), so that what makes a log hard is the scenario.
MOTION = ["motion.alpha1=0.05", "motion.alpha2=0.01", "motion.alpha3=0.02", "motion.alpha4=0.01"]
#: The beam model of the noisy log: 0.2 m range noise and 20 % random readings.
NOISY = [
    "sensor.z_hit=0.7",
    "sensor.z_short=0.05",
    "sensor.z_max=0.05",
    "sensor.z_rand=0.2",
    "sensor.sigma_hit=0.2",
]


def cmu_from_scan(log: Path, first: int, out: Path) -> Path:
    """The CMU log ``log`` from its ``first``-th laser line (0-based) on, written to ``out``: the
    same robot's global localization from another place (the lines before it dropped)."""
    lines = log.read_text().splitlines(keepends=True)
    laser = [i for i, line in enumerate(lines) if line.startswith("L ")]
    if first >= len(laser):
        raise BadInputError(log, None, f"has {len(laser)} scans, not {first + 1}")
    out.parent.mkdir(parents=True, exist_ok=True)
    write_text(out, "".join(lines[laser[first]:]))
    return out


def cmu_reversed(log: Path, out: Path) -> tuple[Path, float]:
    """The CMU log ``log`` played backwards, written to ``out``: the robot drives every metre of
    it in reverse, from the log's last place, at the same poses (a stamp t becomes t0 + t1 - t,
    t0 and t1 the first and last). Another global localization on the same data, from its end,
    and reverse driving all the way. Returns the file and t0 + t1 (:func:`poses_reversed`)."""
    lines = [line for line in log.read_text().splitlines() if line.strip()]
    try:
        stamps = [float(line.rsplit(None, 1)[1]) for line in lines]
    except (IndexError, ValueError) as err:
        raise BadInputError(log, None, "expected a stamp at the end of every line") from err
    if not stamps:
        raise BadInputError(log, None, "has no lines")
    mirror = min(stamps) + max(stamps)
    out.parent.mkdir(parents=True, exist_ok=True)
    write_text(out, "".join(f"{line.rsplit(None, 1)[0]} {mirror - t:.6f}\n"
                            for line, t in zip(reversed(lines), reversed(stamps), strict=True)))
    return out, mirror


def poses_reversed(poses: Poses, mirror: float) -> Poses:
    """A trajectory of ``cmu_reversed``'s log: the same poses at ``mirror`` - t, in time order."""
    order = poses.t.argsort()[::-1]
    xyt = poses.xyt[order]
    return Poses(mirror - poses.t[order], xyt[:, 0], xyt[:, 1], xyt[:, 2])


def carmen_from_scan(log: Path, first: int, out: Path) -> Path:
    """The CARMEN log ``log`` (plain or gzipped) from its ``first``-th scan (0-based; the laser
    kind the reader takes for the scans) on, written uncompressed to ``out``: another global
    localization on the same data. The header lines (comments and ``PARAM``) stay, every
    message before that scan goes, ``NEFF`` lines included."""
    from pipeline.sources.carmen import LASER_KINDS
    from pipeline.sources.textlog import iter_lines

    lines = [text for _, text in iter_lines(log)]
    kinds = [line.split(" ", 1)[0] for line in lines]
    kind = next((k for k in LASER_KINDS if k in kinds), None)
    laser = [i for i, k in enumerate(kinds) if k == kind]
    if first >= len(laser):
        raise BadInputError(log, None, f"has {len(laser)} scans, not {first + 1}")
    head = [line for line, k in zip(lines[: laser[first]], kinds, strict=False) if k == "PARAM" or line.startswith("#")]
    out.parent.mkdir(parents=True, exist_ok=True)
    write_text(out, "".join(f"{line}\n" for line in [*head, *lines[laser[first]:]]))
    return out


def _number(log: Path, no: int, v: str) -> float:
    """A CARMEN field read as a number, or the line named in the error."""
    try:
        return float(v)
    except ValueError as err:
        raise BadInputError(log, f"line {no}", f"expected a number, got {v!r}") from err


def carmen_scaled(log: Path, factor: float, out: Path) -> Path:
    """The CARMEN log ``log`` (plain or gzipped; ``FLASER``, ``RLASER`` and ``ODOM`` messages) with
    every length times ``factor``, written uncompressed to ``out``: the same building ``factor``
    times as large (walls, doorways and corridors too) driven as far between scans in the same
    time. Ranges and the poses (x, y; headings kept) scale; a reading at the log's largest range
    (no return) stays one, and one that would reach beyond it becomes one."""
    from pipeline.sources.carmen import LASER_KINDS
    from pipeline.sources.textlog import iter_lines

    # each line split once: laser lines checked (count, ranges, poses) before any is scaled
    rows: list[tuple[int, str, list[str]]] = []
    for no, text in iter_lines(log):
        f = text.split()
        kind = f[0] if f else ""
        if kind in LASER_KINDS and kind not in ("FLASER", "RLASER"):
            raise BadInputError(log, f"line {no}", f"has {kind} messages; scaling takes FLASER, RLASER and ODOM")
        need = {"FLASER": 2, "RLASER": 2, "ODOM": 5}.get(kind, 0)
        if kind in ("FLASER", "RLASER") and len(f) >= 2:
            need = 2 + int(_number(log, no, f[1])) + 6
        if len(f) < need:
            raise BadInputError(log, f"line {no}", f"{kind}: expected at least {need} fields, got {len(f)}")
        rows.append((no, text, f))
    top = max((_number(log, no, v) for no, _, f in rows if f and f[0] in ("FLASER", "RLASER")
               for v in f[2:2 + int(_number(log, no, f[1]))]), default=0.0)
    out_lines = []
    for no, text, f in rows:
        kind = f[0] if f else ""
        if kind in ("FLASER", "RLASER"):
            n = int(_number(log, no, f[1]))
            for i in range(2, 2 + n):
                r = _number(log, no, f[i])
                f[i] = f[i] if r >= top else f"{min(r * factor, top):.3f}"
            for i in (2 + n, 3 + n, 5 + n, 6 + n):  # the laser's x, y and the odometry's
                f[i] = f"{_number(log, no, f[i]) * factor:.4f}"
            text = " ".join(f)
        elif kind == "ODOM":
            for i in (1, 2, 4):  # x, y and the translational velocity
                f[i] = f"{_number(log, no, f[i]) * factor:.4f}"
            text = " ".join(f)
        out_lines.append(text)
    out.parent.mkdir(parents=True, exist_ok=True)
    write_text(out, "".join(f"{line}\n" for line in out_lines))
    return out


def carmen_wheel_odometry(log: Path, out: Path, *, scale: float, turn_scale: float, noise: float,
                          seed: int = 0) -> Path:
    """The corrected CARMEN log ``log`` (GMapping's output: ``FLASER`` / ``RLASER`` lines whose
    poses are the corrected ones, serving as odometry and reference) given a wheel robot's
    odometry back, written uncompressed to ``out``: each step between laser lines, in the frame of
    the pose before it, has its translation times ``scale`` (a wheel radius that much off) and its
    heading change times ``turn_scale`` (the wheel base), then Gaussian noise: sd ``noise`` x the
    step's length on each translation component, and ``noise`` x (the heading change + 0.1 rad a
    metre driven) on the heading. The odometry is those steps chained from the first pose; the
    corrected poses stay as TRUEPOS lines, the reference. GMapping's ODOM echoes and NEFF lines
    are dropped (without NEFF the laser poses are read as odometry only). Laser lines keep their
    ranges and stamps."""
    import math

    import numpy as np

    from pipeline.sources.carmen import LASER_KINDS
    from pipeline.sources.textlog import iter_lines

    if not (scale > 0 and turn_scale > 0 and noise >= 0):
        raise BadInputError(None, None, f"scale {scale}, turn_scale {turn_scale} must be > 0 and noise {noise} >= 0")
    rng = np.random.default_rng(seed)

    out_lines: list[str] = []
    true_prev: tuple[float, float, float] | None = None
    odom = (0.0, 0.0, 0.0)
    lasers = 0
    for no, text in iter_lines(log):
        f = text.split()
        kind = f[0] if f else ""
        if kind in ("ODOM", "NEFF"):
            continue
        if kind in LASER_KINDS and kind not in ("FLASER", "RLASER"):
            raise BadInputError(log, f"line {no}", f"has {kind} messages; the wheel odometry takes FLASER and RLASER")
        if kind not in ("FLASER", "RLASER"):
            out_lines.append(text)
            continue
        n = int(_number(log, no, f[1])) if len(f) > 1 else -1
        if n < 0 or len(f) < 2 + n + 7:
            raise BadInputError(log, f"line {no}", f"{kind}: expected the count, its ranges, two poses and a stamp")
        i = 2 + n
        true = (_number(log, no, f[i]), _number(log, no, f[i + 1]), _number(log, no, f[i + 2]))
        if true_prev is None:
            odom = true
        else:
            c, s = math.cos(true_prev[2]), math.sin(true_prev[2])
            dx, dy = true[0] - true_prev[0], true[1] - true_prev[1]
            lx, ly = c * dx + s * dy, -s * dx + c * dy
            turn = math.remainder(true[2] - true_prev[2], 2 * math.pi)
            length = math.hypot(lx, ly)
            ex, ey, et = rng.normal(0.0, 1.0, 3)
            lx, ly = scale * lx + noise * length * ex, scale * ly + noise * length * ey
            turn = turn_scale * turn + noise * (abs(turn) + 0.1 * length) * et
            c, s = math.cos(odom[2]), math.sin(odom[2])
            odom = (odom[0] + c * lx - s * ly, odom[1] + s * lx + c * ly, math.remainder(odom[2] + turn, 2 * math.pi))
        true_prev = true
        lasers += 1
        stamp = f[i + 6]
        f[i:i + 6] = [f"{v:.6f}" for v in (*odom, *odom)]
        out_lines.append(" ".join(f))
        out_lines.append(f"TRUEPOS {' '.join(f'{v:.6f}' for v in (*true, *odom))} {stamp} bayeslog {stamp}")
    if lasers == 0:
        raise BadInputError(log, None, "no FLASER or RLASER lines: nothing to give odometry to")
    out.parent.mkdir(parents=True, exist_ok=True)
    write_text(out, "".join(f"{line}\n" for line in out_lines))
    return out


def csail_map(csail_log: Path, work: Path) -> Path:
    """The map built from ``csail.log``'s corrected poses (``ingest --reference-from-laser``,
    then ``map build --poses reference``) in the run ``work``; built once, then reused."""
    from pipeline.sources.base import ReadOptions
    from pipeline.stages.ingest import ingest
    from pipeline.stages.map import build_into_run

    yaml = work / "map" / "map.yaml"
    if not yaml.exists():
        ingest(csail_log, work, options=ReadOptions(reference_from_laser=True))
        build_into_run(work, poses="reference")
    return yaml


def _describe(name: str, r: dict[str, Any]) -> str:
    if "kidnap" in r:
        k = r["kidnap"]
        return f"kidnapped {k['distance']:.1f} m at step {k['step']} (odometry does not jump)"
    if "reverse_segments" in r:
        segs = ", ".join(f"{a}-{b}" for a, b in r["reverse_segments"])
        return f"drives backwards (v < 0) in steps {segs}"
    if r.get("feature") is not None:
        return (
            f"symmetric; the one feature ({r['feature']}) in view only from step "
            f"{r['feature_in_view_at_step']} ({r['feature_in_view_steps']} steps in all)"
        )
    if name.endswith("-noisy"):
        s = r["sensor"]
        return f"range noise sigma_hit {s['sigma_hit']:g} m, z_rand {s['z_rand']:g}"
    if name.startswith("wean"):
        return "Wean Hall's map (wean.dat), 8 m laser, farthest-point route"
    return "a large real map (built from csail.log's corrected poses), farthest-point route"


def write_hard_logs(
    out_dir: Path,
    seeds: list[int],
    *,
    steps: int = 600,
    csail_log: Path | None = None,
    wean_map: Path | None = None,
    format: str = "mcap",
) -> list[dict[str, Any]]:
    """Write every hard log for every seed into ``out_dir`` (``NAME-sSEED.mcap`` + its
    ``.truth.json`` and, on a built-in map, ``.map.yaml``); existing logs are kept (their
    truth is read back). Without ``csail_log`` the CSAIL log is left out, without ``wean_map``
    (Wean Hall's ``wean.dat``) the four on Wean Hall. Returns one row per log: file, map, steps, what
    makes it hard, and the simulator's facts."""

    out_dir.mkdir(parents=True, exist_ok=True)
    # What --reverse drives (5 s back every 30 s from 20 s), scaled down for short logs.
    backing = reverse_segments(steps, first=min(100, steps // 3), length=min(25, max(2, steps // 10)))
    scenarios: list[tuple[str, str | Path, dict[str, Any]]] = [
        ("corridor", "corridor", {}),
        ("twin-rooms", "twin-rooms", {}),
        ("office-kidnap", "office", {"kidnap_at": steps // 2, "kidnap_distance": 10.0}),
        ("office-reverse", "office", {"reverse_at": backing}),
        ("office-noisy", "office", {"overrides": NOISY}),
    ]
    if csail_log is not None:
        scenarios.append(("csail", csail_map(csail_log, out_dir / "csail-map"), {}))
    if wean_map is not None:
        # the building of the real logs that fail most, with the truth known: its corridors alias,
        # and the simulated laser's 8 m sees far less of them than the logs' SICK
        scenarios.append(("wean", wean_map, {}))
        # carried 10 m at mid-log in a building of look-alike corridors: found again, or lost for good
        scenarios.append(("wean-kidnap", wean_map, {"kidnap_at": steps // 2, "kidnap_distance": 10.0}))
        scenarios.append(("wean-reverse", wean_map, {"reverse_at": backing}))
        scenarios.append(("wean-noisy", wean_map, {"overrides": NOISY}))
    suffix = {"mcap": ".mcap", "ros1": ".bag", "carmen": ".clf"}.get(format, "")
    rows = []
    for seed in seeds:
        for name, map_spec, options in scenarios:
            out = out_dir / f"{name}-s{seed}{suffix}"
            truth = out.with_name(out.name + ".truth.json")
            if out.exists() and truth.exists():
                r = read_json(truth)
            else:
                opts = {**options, "overrides": MOTION + options.get("overrides", [])}
                r = simulate(map_spec, out, format=format, seed=seed, steps=steps, **opts)
            rows.append({"file": str(out), "name": name, "hard": _describe(name, r), **r})
    return rows
