"""Global localization with the defaults a new user gets (issue 11, item 8), over many filter seeds.

Every log of issue 11's item 1 goes through `run_pipeline` (what `bayeslog run LOG [--map MAP] -o RUN`
does) with no config but what describes the data: `ingest.reference_from_laser` for the corrected CARMEN
logs, a map, a reference to evaluate against. Only `filter.seed` changes between seeds. The review
stage is off (`review.enabled = false`: it does not touch the estimate).

    wean-hall-1/3        robotdata1/3.log on wean.dat; judged against wean-hall-consensus/ (no reference)
    wean-hall-1-from-250, wean-hall-3-from-450, wean-hall-3-from-850 (and robotdata1 from 100, 400,
    520, robotdata3 from 200, 650, 1050: starts added once the first three had been worked on)
                         the same logs started at that scan (the lines before it dropped): other global
                         localizations in the same building, judged against the same consensus
    wean-hall-1-reversed, wean-hall-3-reversed
                         robotdata1/3 played backwards (pipeline.stages.scenarios.cmu_reversed): a global
                         localization from the log's last place, driving in reverse all the way; judged
                         against the consensus played back so, without its first 30 % of the time
    mit-csail-global     mit-csail.clf (raw odometry) on the map built from csail.log, csail.log's poses
                         as the reference (`evaluate.reference`, a TUM file written from them)
    mit-csail-tracking   the same from csail.log's first pose: `filter --init reference --reference
                         csail.log` carries it to the first scan by odometry; here, as `run` has no
                         --reference, that pose is given as filter.init = pose, x, y, theta
    aces, csail-corrected, freiburg-079, intel-corrected (radish-corrected/*.log.gz), intel-gfs
                         reference_from_laser = true: map and reference from the log's own poses
    aces-from-300, csail-corrected-from-130, freiburg-079-from-3000, intel-corrected-from-300
                         the same started at that scan (the map built from what is left): other
                         buildings' global localizations
    intel-corrected-x3   intel-corrected with every length times 3 (pipeline.stages.scenarios.carmen_scaled):
                         a building of 9x the area, 2-3 m between scans; reference_from_laser as above
    aces-odometry, csail-corrected-odometry, freiburg-079-odometry, intel-corrected-odometry
                         the corrected logs given a wheel robot's odometry back (their own is the corrected
                         poses; pipeline.stages.scenarios.carmen_wheel_odometry, WHEEL_ODOMETRY below): the
                         corrected poses as TRUEPOS lines, the reference and the map's poses
    turtlebot4-mac       the ROS 2 bag on mac_1st_floor_final.yaml; no reference: judged by the seeds
                         agreeing with each other (the largest group within 0.5 m of one another)
    corridor, twin-rooms, office-kidnap, office-reverse, office-noisy, csail-sim, wean-sim,
    wean-kidnap, wean-reverse, wean-noisy
                         the hard simulated logs (pipeline.stages.scenarios.write_hard_logs, simulator
                         seed 0 or --sim-seed's, written once into OUT/hard-logs); their truth is the reference

Per log: runs right (median position error after the first 30 % of the time < 0.5 m, and < 0.5 m from
some scan to the end), how many of the wrong runs and of the right ones the filter warned of
(`pipeline.stages.filter.filter_warnings`: lost track, a place not decided, a trajectory that jumps, a
collapsed set; a filter must say when it is not right, and a warning on every run says nothing), median
and worst scans to converge (the first scan from which the error stays < 0.5 m; on the kidnap log,
before the kidnapping; counted from the first scan that has an error, as MIT CSAIL's reference starts at
scan 61), median ATE RMSE (RUN/evaluate/metrics.json: ate.rmse), median NEES (nees_detail.median: each
run's median over its poses, singular covariances left out; a consistent filter's NEES is chi-square
with 3 degrees of freedom, median 2.37), median beam agreement (beam_agreement.share), median seconds
of the filter stage (filter/meta.json), and on a kidnap log the median scans from the kidnap step
until the error is back below 0.3 m, and until it stays below it (one figure where the two agree:
on a log whose tracking error itself reaches 0.3 m now and then, the second counts that too). A run that fails (a pipeline error) is a note in its log's row, and
counts as warned of. Then a line per target of the issue. The table is Markdown.

On the symmetric logs (corridor, twin-rooms) the truth is decidable only once the distinguishing
feature is in view (`feature_in_view_at_step` of the log's truth): their scans to converge are counted
from that step.

    python bench/localization.py [--seeds 10] [--logs NAME,...] [--out DIR] [-j 1] [--data DIR] [--csv FILE]
                                 [--set KEY=VALUE ...] [--sim-seed 0] [--first-seed 0]

`--set` (repeatable) is given to every run: measure a setting over every log before making it a default.
"""

from __future__ import annotations

import argparse
import csv
import math
import re
import sys
import tempfile
import time
import traceback
from concurrent.futures import ProcessPoolExecutor, as_completed
from multiprocessing import get_context
from pathlib import Path
from typing import Any

import numpy as np

DATA = Path(__file__).resolve().parents[2] / "shared" / "datasets"
RADISH = {
    "aces": "aces-corrected.log.gz",
    "csail-corrected": "csail-corrected.log.gz",
    "freiburg-079": "freiburg-079-corrected.log.gz",
    "intel-corrected": "intel-corrected.log.gz",
}
#: The hard simulated logs: bench name -> write_hard_logs' name.
HARD = {
    "corridor": "corridor",
    "twin-rooms": "twin-rooms",
    "office-kidnap": "office-kidnap",
    "office-reverse": "office-reverse",
    "office-noisy": "office-noisy",
    "csail-sim": "csail",
    "wean-sim": "wean",
    "wean-kidnap": "wean-kidnap",
    "wean-reverse": "wean-reverse",
    "wean-noisy": "wean-noisy",
}
#: Wean Hall logs started at a later scan: other global localizations on the same data (bench name -> the
#: log's number and its first scan), judged against the same consensus.
WEAN_FROM = {
    "wean-hall-1-from-250": (1, 250), "wean-hall-3-from-450": (3, 450), "wean-hall-3-from-850": (3, 850),
    # added after the three above had been worked on (6294fa5): starts nothing was tuned on
    "wean-hall-1-from-100": (1, 100), "wean-hall-1-from-400": (1, 400), "wean-hall-1-from-520": (1, 520),
    "wean-hall-3-from-200": (3, 200), "wean-hall-3-from-650": (3, 650), "wean-hall-3-from-1050": (3, 1050),
}
#: Wean Hall logs played backwards (bench name -> the log's number): the robot drives all of it in
#: reverse from the log's last place, at the same poses; judged against the consensus played back the
#: same way, without its first SETTLE_SHARE (the consensus's own convergence: not meaningful there).
#: Added 2026-12-23; nothing was tuned on them.
WEAN_REVERSED = {"wean-hall-1-reversed": 1, "wean-hall-3-reversed": 3}
#: The corrected CARMEN logs started at a later scan (bench name -> RADISH's name and the first scan), on
#: the map built from what is left of each: other buildings' global localizations, as a user would run
#: them. Added 2026-12-22; nothing was tuned on them.
RADISH_FROM = {
    "aces-from-300": ("aces", 300), "csail-corrected-from-130": ("csail-corrected", 130),
    "freiburg-079-from-3000": ("freiburg-079", 3000), "intel-corrected-from-300": ("intel-corrected", 300),
}
#: A corrected CARMEN log with every length times a factor (bench name -> RADISH's name, the factor;
#: pipeline.stages.scenarios.carmen_scaled), on the map built from its own scaled poses: a building
#: that much larger (Intel 3x: 9x the area, 2 m between scans where the log has 0.67, 3 m at its 90th
#: percentile). Added 2026-12-24; nothing was tuned on it.
RADISH_SCALED = {"intel-corrected-x3": ("intel-corrected", 3.0)}
#: A corrected CARMEN log given a wheel robot's odometry back (bench name -> RADISH's name;
#: pipeline.stages.scenarios.carmen_wheel_odometry with WHEEL_ODOMETRY): GMapping's logs carry their
#: corrected poses as the odometry, so on them the filter follows a perfect one; here every step is
#: WHEEL_ODOMETRY's 3 % long, turns 2 % too far and has 2 % noise (Intel's odometry then ends 15 m and
#: 74 degrees off after its 500 m), and the corrected poses are the reference. Added 2026-12-25;
#: nothing was tuned on them.
RADISH_ODOMETRY = {f"{n}-odometry": n for n in ("aces", "csail-corrected", "freiburg-079", "intel-corrected")}
WHEEL_ODOMETRY = {"scale": 1.03, "turn_scale": 1.02, "noise": 0.02, "seed": 0}
#: Any other start: wean-hall-K-from-N, or a RADISH log's name + -from-N (the same preparation as the
#: starts above; for checking a start nothing was tuned on without editing the tables).
OTHER_START = re.compile(r"^(?:wean-hall-(?P<k>[13])|(?P<base>[a-z0-9-]+?))-from-(?P<first>[0-9]+)$")


def other_start(name: str) -> None:
    """Adds ``name`` to WEAN_FROM or RADISH_FROM if it is a start of the OTHER_START form."""
    m = OTHER_START.match(name)
    if m is None or name in WEAN_FROM or name in RADISH_FROM:
        return
    if m["k"]:
        WEAN_FROM[name] = (int(m["k"]), int(m["first"]))
    elif m["base"] in RADISH:
        RADISH_FROM[name] = (m["base"], int(m["first"]))


LOGS = (
    "wean-hall-1", "wean-hall-3", *WEAN_FROM, *WEAN_REVERSED, "mit-csail-global", "mit-csail-tracking", *RADISH, *RADISH_FROM,
    *RADISH_SCALED, *RADISH_ODOMETRY, "intel-gfs",
    "turtlebot4-mac", *HARD,
)
#: Constant for every run; none of them is filter tuning.
COMMON = ["review.enabled=false"]
FROM_LASER = ["ingest.reference_from_laser=true"]
RIGHT_M = 0.5  # a run is in the right place within this [m]
RECOVERED_M = 0.3  # back after the kidnapping within this [m]
SETTLE_SHARE = 0.3  # the first 30 % of the time is left out of the right-place test
TARGET_SCANS = 50


# --- preparing the logs (in the main process, once) -------------------------------------------------


def csail_reference(data: Path, out: Path) -> tuple[Path, Path]:
    """The map built from csail.log (cached in OUT/hard-logs/csail-map, where write_hard_logs keeps it)
    and csail.log's corrected poses as a TUM file."""
    from pipeline.stages.scenarios import csail_map
    from pipeline.store import load_ingest, write_tum

    work = out / "hard-logs" / "csail-map"
    yaml = csail_map(data / "mit-csail" / "csail.log", work)
    tum = out / "csail-reference.tum"
    if not tum.exists():
        ref = load_ingest(work).reference
        assert ref is not None
        write_tum(tum, ref)
    return yaml, tum


def tracking_start(clf: Path, tum: Path, out: Path) -> tuple[float, float, float]:
    """What `filter --init reference --reference csail.log` starts from: the first corrected pose,
    carried by odometry from its own time to the raw log's first scan with odometry."""
    from pipeline.geometry import compose, relative
    from pipeline.stages.ingest import ingest
    from pipeline.store import load_ingest, read_tum

    work = out / "cache" / "mit-csail-clf"
    if not (work / "ingest" / "scans.parquet").exists():
        ingest(clf, work)
    s = load_ingest(work).scans
    assert s is not None
    ref = read_tum(tum)
    ok = np.isfinite(s.odom).all(axis=1)
    first, k = int(np.argmax(ok)), int(np.argmin(np.abs(s.t - ref.t[0])))
    p0 = np.array([ref.x[0], ref.y[0], ref.theta[0]])
    if ok[k]:
        p0 = compose(p0, relative(s.odom[k], s.odom[first]))
    return float(p0[0]), float(p0[1]), float(p0[2])


def reversed_wean(data: Path, k: int, out: Path) -> tuple[Path, Path]:
    """robotdata``k`` played backwards, and its consensus so (without the consensus's first
    SETTLE_SHARE of the time, its own convergence)."""
    from pipeline.stages.scenarios import cmu_reversed, poses_reversed
    from pipeline.store import read_tum, write_tum
    from pipeline.types import Poses

    log, mirror = cmu_reversed(data / "wean-hall" / f"robotdata{k}.log", out / f"robotdata{k}-reversed.log")
    c = read_tum(data / "wean-hall-consensus" / f"robotdata{k}.tum")
    keep = late(c.t)
    tum = out / f"robotdata{k}-reversed.tum"
    write_tum(tum, poses_reversed(Poses(c.t[keep], c.x[keep], c.y[keep], c.theta[keep]), mirror))
    return log, tum


def specs(
    names: list[str], data: Path, out: Path, extra: list[str] | None = None, sim_seed: int = 0
) -> tuple[list[dict[str, Any]], dict[str, str]]:
    """One spec per log (log, map, --set items, how it is judged); and the logs that could not be
    prepared, with why. ``extra``: --set items for every run; ``sim_seed``: the simulator's seed of
    the hard logs."""
    extra = extra or []
    failed: dict[str, str] = {}
    out_specs: list[dict[str, Any]] = []

    def add(name: str, log: Path, *, map_path: Path | None = None, sets: list[str] | None = None,
            judge: str = "reference", consensus: Path | None = None, kidnap_at: int | None = None,
            decidable_at: int | None = None) -> None:
        out_specs.append({
            "name": name, "log": str(log), "map": str(map_path) if map_path else None,
            "sets": [*(sets or []), *extra], "judge": judge, "consensus": str(consensus) if consensus else None,
            "kidnap_at": kidnap_at, "decidable_at": decidable_at,
        })

    def guarded(wanted: list[str], make: Any) -> Any:
        try:
            return make()
        except Exception as err:  # a missing or bad input file: a row saying so, not a crash
            for n in wanted:
                failed[n] = f"preparing: {type(err).__name__}: {err}"
            return None

    for n in ("wean-hall-1", "wean-hall-3"):
        if n in names:
            k = n[-1]
            add(n, data / "wean-hall" / f"robotdata{k}.log", map_path=data / "wean-hall" / "wean.dat",
                judge="consensus", consensus=data / "wean-hall-consensus" / f"robotdata{k}.tum")
    from pipeline.stages.scenarios import cmu_from_scan

    for n, (k, first) in WEAN_FROM.items():
        if n in names:
            log = guarded([n], lambda k=k, first=first: cmu_from_scan(
                data / "wean-hall" / f"robotdata{k}.log", first, out / "hard-logs" / f"robotdata{k}-from-{first}.log"))
            if log is not None:
                add(n, log, map_path=data / "wean-hall" / "wean.dat", judge="consensus",
                    consensus=data / "wean-hall-consensus" / f"robotdata{k}.tum")
    for n, k in WEAN_REVERSED.items():
        if n in names:
            got = guarded([n], lambda k=k: reversed_wean(data, k, out / "hard-logs"))
            if got is not None:
                add(n, got[0], map_path=data / "wean-hall" / "wean.dat", judge="consensus", consensus=got[1])
    csail_runs = [n for n in ("mit-csail-global", "mit-csail-tracking") if n in names]
    if csail_runs:
        got = guarded(csail_runs, lambda: csail_reference(data, out))
        if got is not None:
            yaml, tum = got
            clf = data / "mit-csail" / "mit-csail.clf"
            ev = [f"evaluate.reference={tum}"]
            if "mit-csail-global" in names:
                add("mit-csail-global", clf, map_path=yaml, sets=ev)
            if "mit-csail-tracking" in names:
                start = guarded(["mit-csail-tracking"], lambda: tracking_start(clf, tum, out))
                if start is not None:
                    pose = ["filter.init=pose", f"filter.x={start[0]!r}", f"filter.y={start[1]!r}",
                            f"filter.theta={start[2]!r}"]
                    add("mit-csail-tracking", clf, map_path=yaml, sets=ev + pose)
    for n, file in RADISH.items():
        if n in names:
            add(n, data / "radish-corrected" / file, sets=FROM_LASER)
    from pipeline.stages.scenarios import carmen_from_scan

    for n, (base, first) in RADISH_FROM.items():
        if n in names:
            log = guarded([n], lambda base=base, first=first: carmen_from_scan(
                data / "radish-corrected" / RADISH[base], first, out / "hard-logs" / f"{base}-from-{first}.log"))
            if log is not None:
                add(n, log, sets=FROM_LASER)
    from pipeline.stages.scenarios import carmen_scaled

    for n, (base, factor) in RADISH_SCALED.items():
        if n in names:
            log = guarded([n], lambda base=base, factor=factor, n=n: carmen_scaled(
                data / "radish-corrected" / RADISH[base], factor, out / "hard-logs" / f"{n}.log"))
            if log is not None:
                add(n, log, sets=FROM_LASER)
    from pipeline.stages.scenarios import carmen_wheel_odometry

    for n, base in RADISH_ODOMETRY.items():
        if n in names:
            log = guarded([n], lambda base=base, n=n: carmen_wheel_odometry(
                data / "radish-corrected" / RADISH[base], out / "hard-logs" / f"{n}.log", **WHEEL_ODOMETRY))
            if log is not None:
                add(n, log)  # the reference is its TRUEPOS lines, the map built from them
    if "intel-gfs" in names:
        add("intel-gfs", data / "intel" / "intel.gfs.log", sets=FROM_LASER)
    if "turtlebot4-mac" in names:
        tb = data / "turtlebot4-mac"
        add("turtlebot4-mac", tb / "bags" / "macfirst_floor_take_2",
            map_path=tb / "maps" / "mac_1st_floor_final.yaml", judge="seeds")
    hard = [n for n in HARD if n in names]
    if hard:
        from pipeline.stages.scenarios import write_hard_logs

        csail_log = data / "mit-csail" / "csail.log"
        rows = guarded(hard, lambda: write_hard_logs(
            out / "hard-logs", [sim_seed], csail_log=csail_log if "csail-sim" in names else None,
            wean_map=data / "wean-hall" / "wean.dat" if any(n.startswith("wean-") and n in HARD for n in names) else None))
        by_name = {r["name"]: r for r in rows or []}
        for n in hard:
            r = by_name.get(HARD[n])
            if r is None:
                failed.setdefault(n, "preparing: write_hard_logs wrote no such log")
                continue
            map_file = Path(r["map_file"])
            add(n, Path(r["file"]), map_path=map_file if map_file.is_file() else None,
                kidnap_at=r.get("kidnapped_at_step"), decidable_at=r.get("feature_in_view_at_step"))
    return out_specs, failed


# --- one run (in a worker process when -j > 1) ------------------------------------------------------


def run_one(spec: dict[str, Any], seed: int, run: str) -> dict[str, Any]:
    """`bayeslog run` of one log at one filter seed; what the table needs from it."""
    import json

    import pyarrow.parquet as pq

    from pipeline.config import user_layers
    from pipeline.errors import BayeslogError
    from pipeline.evaluate import scan_rows
    from pipeline.geometry import interpolate_poses
    from pipeline.stages.filter import filter_warnings
    from pipeline.stages.run import run_pipeline
    from pipeline.store import load_ingest, read_tum

    out: dict[str, Any] = {"name": spec["name"], "seed": seed, "run": run, "error": None}
    path = Path(run)
    try:
        user = user_layers(None, [*COMMON, *spec["sets"], f"filter.seed={seed}"])
        run_pipeline(Path(spec["log"]), path, user=user, map_path=Path(spec["map"]) if spec["map"] else None)
    except BayeslogError as err:
        out["error"] = f"exit {err.exit_code}: {err}"
        return out
    except Exception as err:  # never a crash of the bench
        out["error"] = f"{type(err).__name__}: {err} ({traceback.extract_tb(err.__traceback__)[-1].name})"
        return out
    metrics = json.loads((path / "evaluate" / "metrics.json").read_text())
    fmeta = json.loads((path / "filter" / "meta.json").read_text())
    out["ate_rmse"] = (metrics.get("ate") or {}).get("rmse")
    out["beam"] = (metrics.get("beam_agreement") or {}).get("share")
    out["nees"] = (metrics.get("nees_detail") or {}).get("median")
    out["filter_s"] = fmeta.get("timings", {}).get("total_s")
    out["warnings"] = filter_warnings(fmeta)
    traj = pq.read_table(path / "filter" / "trajectory.parquet")
    t = traj.column("t").to_numpy().astype(np.float64)
    xy = np.column_stack([traj.column("x").to_numpy(), traj.column("y").to_numpy()]).astype(np.float64)
    scans = load_ingest(path).scans
    rows = None
    if scans is not None:
        rows = scan_rows(t, scans.t, np.asarray(np.isfinite(scans.odom).all(axis=1)))
    out["t"], out["xy"] = t, xy
    out["scan"] = rows if rows is not None else np.arange(t.shape[0])
    if spec["judge"] == "reference":
        errs = pq.read_table(path / "evaluate" / "errors.parquet")
        out["err"] = errs.column("translation_error").to_numpy().astype(np.float64)
    elif spec["judge"] == "consensus":
        c = read_tum(Path(spec["consensus"]))
        ref, ok = interpolate_poses(c.t, c.xyt, t)
        err = np.hypot(xy[:, 0] - ref[:, 0], xy[:, 1] - ref[:, 1])
        out["err"] = np.where(ok, err, np.nan)
    return out


# --- judging ----------------------------------------------------------------------------------------


def settled(scan: np.ndarray, err: np.ndarray, bound: float, after: int = -1, upto: int | None = None) -> int | None:
    """The first scan (> after, <= upto) from which the error stays below ``bound`` to ``upto`` (or the
    end); None if it is not below it at the last scan with an error."""
    keep = np.isfinite(err) & (scan > after) & (scan <= (upto if upto is not None else scan.max()))
    s, e = scan[keep], err[keep]
    if s.size == 0 or e[-1] >= bound:
        return None
    bad = np.flatnonzero(e >= bound)
    return int(s[bad[-1] + 1]) if bad.size else int(s[0])


def late(t: np.ndarray) -> np.ndarray:
    """The poses after the first SETTLE_SHARE of the time."""
    return t >= t[0] + SETTLE_SHARE * (t[-1] - t[0])


def right_place(t: np.ndarray, scan: np.ndarray, err: np.ndarray) -> bool:
    e = err[late(t) & np.isfinite(err)]
    return bool(e.size) and float(np.median(e)) < RIGHT_M and settled(scan, err, RIGHT_M) is not None


def judge_by_seeds(ok: list[dict[str, Any]]) -> list[int]:
    """No reference: the largest group of runs within RIGHT_M of one another's median (late) distance;
    each run's error is then its distance to the group's per-scan median position. Returns the group."""
    n = len(ok)
    d = np.full((n, n), np.inf)
    for a in range(n):
        for b in range(n):
            if ok[a]["xy"].shape == ok[b]["xy"].shape:
                m = late(ok[a]["t"])
                d[a, b] = float(np.median(np.hypot(*(ok[a]["xy"][m] - ok[b]["xy"][m]).T)))
    group = max((list(np.flatnonzero(d[a] < RIGHT_M)) for a in range(n)), key=len, default=[])
    if group:
        centre = np.median(np.stack([ok[g]["xy"] for g in group]), axis=0)
        for r in ok:
            same = r["xy"].shape == centre.shape
            r["err"] = np.hypot(*(r["xy"] - centre).T) if same else np.full(r["t"].shape, np.nan)
    return [int(g) for g in group]


def median(values: list[float | None]) -> float | None:
    v = [x for x in values if x is not None]
    return float(np.median(v)) if v else None


def summarize(spec: dict[str, Any], results: list[dict[str, Any]], n: int) -> dict[str, Any]:
    """One row of the table from a log's runs."""
    ok = [r for r in results if r["error"] is None]
    notes = [f"seed {r['seed']}: {r['error']}" for r in results if r["error"] is not None]
    group = judge_by_seeds(ok) if spec["judge"] == "seeds" and ok else []
    k_at = spec.get("kidnap_at")
    right, conv, recovery, back_in = 0, [], [], []
    # runs right / wrong the filter warned of (filter_warnings; a run that failed warned loudly)
    warned = {True: 0, False: len(results) - len(ok)}
    firsts: set[int] = set()
    for i, r in enumerate(ok):
        err = r.get("err")
        if err is None:
            continue
        good = right_place(r["t"], r["scan"], err)
        good = good and (spec["judge"] != "seeds" or i in group)
        right += int(good)
        warned[good] += int(bool(r.get("warnings")))
        c = settled(r["scan"], err, RIGHT_M, upto=k_at) if k_at is not None else settled(r["scan"], err, RIGHT_M)
        # counted from the first scan that can be judged (MIT CSAIL's reference starts at scan 61), or
        # on a symmetric log from the step its feature comes into view
        judged = r["scan"][np.isfinite(err)]
        first = int(judged[0]) if judged.size else 0
        if first > 0:
            firsts.add(first)
        conv.append(math.inf if c is None else max(0, c - max(first, spec.get("decidable_at") or 0)))
        r["converged_at"] = c
        if k_at is not None:
            back = settled(r["scan"], err, RECOVERED_M, after=k_at)
            recovery.append(math.inf if back is None else back - k_at)
            within = r["scan"][(r["scan"] > k_at) & (err < RECOVERED_M)]  # NaN errors compare False
            back_in.append(math.inf if within.size == 0 else int(within[0]) - k_at)
    judged = {"reference": "reference", "consensus": "consensus", "seeds": "seeds agree"}[spec["judge"]]
    return {
        "log": spec["name"],
        "judged_by": judged,
        "runs": n,
        "right": right,
        "scans_to_converge": float(np.median(conv)) if conv else None,
        "worst_scans": max(conv) if conv else None,
        "ate_rmse_m": median([r.get("ate_rmse") for r in ok]),
        "beam_agreement": median([r.get("beam") for r in ok]),
        "nees": median([r.get("nees") for r in ok]),
        "filter_s": median([r.get("filter_s") for r in ok]),
        "recovery_scans": float(np.median(recovery)) if recovery else None,
        "back_scans": float(np.median(back_in)) if back_in else None,
        "warned_wrong": warned[False],
        "warned_right": warned[True],
        "notes": "; ".join(notes + ([f"judged from scan {min(firsts)}"] if firsts else [])
                           + ([f"counted from step {spec['decidable_at']}"] if spec.get("decidable_at") else [])),
    }


# --- output -----------------------------------------------------------------------------------------


def fmt(v: Any, spec: str = ".3f") -> str:
    if v is None:
        return "-"
    if isinstance(v, float) and math.isinf(v):
        return "never"
    return f"{v:{spec}}"


HEADER = ("log", "judged by", "runs right", "wrong runs warned of", "right runs warned of",
          "scans to converge (median / worst)", "ATE RMSE [m]", "NEES", "beam agreement", "filter [s]",
          "kidnap recovery [scans] (back / stays)", "notes")


def recovered(r: dict[str, Any]) -> str:
    """The kidnap column: scans until back within RECOVERED_M, and until it stays (one figure when equal)."""
    back, stays = r.get("back_scans"), r.get("recovery_scans")
    if back is None or back == stays:
        return fmt(stays, ".0f")
    return f"{fmt(back, '.0f')} / {fmt(stays, '.0f')}"


def markdown(rows: list[dict[str, Any]]) -> str:
    lines = ["| " + " | ".join(HEADER) + " |", "|" + "|".join("---" for _ in HEADER) + "|"]
    for r in rows:
        conv = f"{fmt(r['scans_to_converge'], '.0f')} / {fmt(r['worst_scans'], '.0f')}"
        wrong = r["runs"] - r["right"]
        cells = (r["log"], r["judged_by"], f"{r['right']}/{r['runs']}", f"{r['warned_wrong']}/{wrong}",
                 f"{r['warned_right']}/{r['right']}", conv,
                 fmt(r["ate_rmse_m"]), fmt(r["nees"], ".2f"), fmt(r["beam_agreement"]), fmt(r["filter_s"], ".1f"),
                 recovered(r), r["notes"].replace("|", "/"))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def targets(rows: list[dict[str, Any]], n: int) -> list[str]:
    by = {r["log"]: r for r in rows}

    def line(what: str, met: bool | None, figure: str) -> str:
        return f"- {what}: {'not measured' if met is None else 'met' if met else 'NOT met'} ({figure})"

    out = []
    short = [f"{r['log']} {r['right']}/{r['runs']}" for r in rows if r["right"] < r["runs"]]
    out.append(line(f"every log right in {n}/{n} seeds", not short if rows else None,
                    ", ".join(short) if short else f"all {len(rows)} logs"))
    worst = [(r["worst_scans"], r["log"]) for r in rows if r["worst_scans"] is not None]
    unjudged = [r["log"] for r in rows if r["worst_scans"] is None]
    w = max(worst) if worst else None
    fig = f"slowest run: {fmt(w[0], '.0f')} scans ({w[1]})" if w else "no run judged"
    if unjudged:
        fig += "; no figure for " + ", ".join(unjudged)
    met = w is not None and w[0] <= TARGET_SCANS and not unjudged
    out.append(line(f"converged within {TARGET_SCANS} scans in every run", met if rows else None, fig))

    def metric(log: str, key: str, what: str, good: Any) -> None:
        if log not in by:
            out.append(line(what, None, f"{log} not run"))
            return
        v = by[log][key]
        out.append(line(what, v is not None and good(v), f"{log}: median {fmt(v)}" if v is not None
                        else f"{log}: no successful run"))

    metric("mit-csail-tracking", "ate_rmse_m", "MIT CSAIL tracking ATE RMSE <= 0.05 m", lambda v: v <= 0.05)
    metric("mit-csail-tracking", "nees", "MIT CSAIL tracking NEES median within [0.3, 3]", lambda v: 0.3 <= v <= 3)
    metric("turtlebot4-mac", "beam_agreement", "TurtleBot4 beam agreement >= 0.80", lambda v: v >= 0.80)
    metric("wean-hall-1", "beam_agreement", "Wean Hall 1 beam agreement >= 0.848", lambda v: v >= 0.848)
    metric("wean-hall-3", "beam_agreement", "Wean Hall 3 beam agreement >= 0.93", lambda v: v >= 0.93)
    return out


def write_csv(path: Path, rows: list[dict[str, Any]]) -> None:
    keys = ["log", "judged_by", "runs", "right", "warned_wrong", "warned_right", "scans_to_converge", "worst_scans", "ate_rmse_m", "nees", "beam_agreement",
            "filter_s", "back_scans", "recovery_scans", "notes"]
    with path.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=keys, extrasaction="ignore")
        w.writeheader()
        for r in rows:
            w.writerow({k: cell(r[k]) for k in keys})


def cell(v: Any) -> Any:
    """A CSV cell: 'never' for a run that did not converge, floats to 4 decimals."""
    if isinstance(v, float):
        return "never" if math.isinf(v) else round(v, 4)
    return v


# --- main -------------------------------------------------------------------------------------------


def bench(
    names: list[str], seeds: int, out: Path, data: Path, jobs: int, extra: list[str] | None = None,
    sim_seed: int = 0, first_seed: int = 0,
) -> list[dict[str, Any]]:
    todo, failed = specs(names, data, out, extra, sim_seed)
    tasks = [(s, seed, str(out / "runs" / s["name"] / f"seed-{seed}")) for s in todo
             for seed in range(first_seed, first_seed + seeds)]
    results: dict[str, list[dict[str, Any]]] = {s["name"]: [] for s in todo}

    def done(r: dict[str, Any], t0: float) -> None:
        results[r["name"]].append(r)
        what = r["error"] or (f"ATE RMSE {fmt(r.get('ate_rmse'))} m, beam agreement {fmt(r.get('beam'))}, "
                              f"filter {fmt(r.get('filter_s'), '.1f')} s"
                              + "".join(f"; {w}" for w in r.get("warnings") or []))
        print(f"  {r['name']} seed {r['seed']}: {what} ({time.perf_counter() - t0:.0f} s in all)", file=sys.stderr)

    t0 = time.perf_counter()
    if jobs <= 1:
        for task in tasks:
            done(run_one(*task), t0)
    else:
        # spawn, not fork: numba's thread pool does not survive a fork
        from pipeline.batch import share_cores

        with ProcessPoolExecutor(max_workers=jobs, mp_context=get_context("spawn"), initializer=share_cores,
                                 initargs=(jobs,)) as pool:
            futures = [pool.submit(run_one, *task) for task in tasks]
            for fut in as_completed(futures):
                done(fut.result(), t0)
    rows = []
    for name in names:
        if name in failed:
            rows.append({"log": name, "judged_by": "-", "runs": seeds, "right": 0, "scans_to_converge": None,
                         "worst_scans": None, "ate_rmse_m": None, "nees": None, "beam_agreement": None, "filter_s": None,
                         "recovery_scans": None, "warned_wrong": 0, "warned_right": 0, "notes": failed[name]})
        else:
            spec = next(s for s in todo if s["name"] == name)
            rows.append(summarize(spec, sorted(results[name], key=lambda r: r["seed"]), seeds))
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=int, default=10, help="how many filter seeds: S..S+N-1, S the --first-seed (default 10)")
    ap.add_argument("--first-seed", type=int, default=0,
                    help="start the seeds here (seeds S..S+N-1): more seeds of a bench already run")
    ap.add_argument("--logs", default=",".join(LOGS), help="comma-separated, of: " + ", ".join(LOGS) + "; or any other start, wean-hall-K-from-N or <corrected log>-from-N")
    ap.add_argument("--out", type=Path, default=None, help="run directories (default: a temporary one)")
    ap.add_argument("--data", type=Path, default=DATA, help=f"the shared datasets (default {DATA})")
    ap.add_argument("-j", "--jobs", type=int, default=1, help="runs at a time, one process each (default 1)")
    ap.add_argument("--csv", type=Path, default=None, help="also write the table as CSV")
    ap.add_argument("--set", dest="sets", action="append", default=[], metavar="KEY=VALUE",
                    help="a config setting for every run (repeatable); the table is then not the defaults'")
    ap.add_argument("--sim-seed", type=int, default=0,
                    help="the simulator's seed of the hard logs (default 0): other logs of the same kinds")
    args = ap.parse_args()
    names = [n.strip() for n in args.logs.split(",") if n.strip()]
    for n in names:
        other_start(n)
    unknown = [n for n in names if n not in LOGS and n not in WEAN_FROM and n not in RADISH_FROM]
    if unknown or not names or args.seeds < 1:
        ap.error(f"--logs: unknown {', '.join(unknown)}; choose from {', '.join(LOGS)}" if unknown
                 else "--seeds must be >= 1 and --logs must name a log")
    with tempfile.TemporaryDirectory(prefix="bench-localization-") as tmp:
        out = args.out or Path(tmp)
        how = "with " + " ".join(args.sets) if args.sets else "defaults"
        print(f"{len(names)} logs x {args.seeds} seeds, {how}, runs in {out}", file=sys.stderr)
        rows = bench(names, args.seeds, out, args.data, args.jobs, args.sets, args.sim_seed, args.first_seed)
    print(markdown(rows))
    print()
    print("\n".join(targets(rows, args.seeds)))
    if args.csv:
        write_csv(args.csv, rows)


if __name__ == "__main__":
    main()
