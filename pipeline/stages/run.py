"""``bayeslog run``: every stage in order, skipping those whose outputs are up to date.

A stage is up to date when its outputs exist, its inputs hold the content they held when it
last ran (a SHA-256 per input, re-read only where a file's size or time changed since), and its
``meta.json`` records the same effective config and code version (the ``pipeline`` key,
written after the stage succeeds). Inputs inside the run are named relative to it, so a run
copied elsewhere, or a log given by another path, is still up to date; a file touched but not
changed does not rerun anything.
"""

from __future__ import annotations

import functools
import json
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pipeline import __version__
from pipeline.config import Config, effective, load_partial
from pipeline.errors import BadConfigError, BadInputError, DivergedError
from pipeline.store import (
    finite_or_null,
    folders_in_run,
    made_from,
    read_json,
    read_meta,
    refresh_made_from,
    remove_stale_temporaries,
    run_lock,
    run_relative,
    sha256_of,
    stage_id,
    write_json,
)
from pipeline.timing import PhaseTimer

STAGES = ("ingest", "map", "motion", "sensor", "calibrate", "filter", "evaluate", "review")

RAN, SKIPPED, NOT_ASKED, RUNNING = "ran", "up to date", "not run", "running"


@dataclass
class StageReport:
    """What happened to one stage."""

    name: str
    status: str  # RAN, SKIPPED or NOT_ASKED
    why: str = ""
    seconds: float = 0.0
    info: dict[str, Any] = field(default_factory=dict)


Progress = Callable[[StageReport], None]


def _meta_path(run: Path, stage: str) -> Path:
    return run / stage / "meta.json"


def _files(paths: list[Path]) -> list[Path]:
    """Files of ``paths``, folders expanded (a ROS 2 bag is a folder)."""
    out: list[Path] = []
    for p in paths:
        if p.is_dir():
            out += sorted(q for q in p.rglob("*") if q.is_file())
        else:
            out.append(p)
    return out


def _canonical(record: dict[str, Any]) -> str:
    # nan != nan: compare the JSON text, with NaN as null as meta.json keeps it.
    return json.dumps(finite_or_null(record), sort_keys=True, default=str)


def fingerprint(path: Path, run: Path) -> dict[str, Any]:
    """An input as the record names it: relative to the run (:func:`run_relative`), its size and
    newest modification time (all of a folder's files: a ROS 2 bag is a folder)."""
    stats = [f.stat() for f in _files([path])]
    name = run_relative(path, run)
    return {"path": name, "size": sum(s.st_size for s in stats), "mtime_ns": max((s.st_mtime_ns for s in stats), default=0)}


@functools.lru_cache(maxsize=256)
def _sha256_at(key: tuple[str, int, int]) -> str:
    """The SHA-256 of the file (or folder) at (path, size, time), read once per key: one run checks
    and records the same inputs for several stages (the scans for the map, motion, filter, review)."""
    return sha256_of(Path(key[0]))


def content_hash(path: Path, run: Path) -> str:
    """``path``'s SHA-256 (:func:`_sha256_at` at its current :func:`fingerprint`)."""
    fp = fingerprint(path, run)
    return _sha256_at((str(path.resolve()), fp["size"], fp["mtime_ns"]))


def _input_changed(run: Path, old: Any, path: Path) -> str | None:
    """Why ``path`` is not the input ``old`` recorded (None: the same content)."""
    if not isinstance(old, dict) or "sha256" not in old:
        return "its inputs were recorded by an older bayeslog"
    if not path.exists():
        return "an input is missing"
    now = fingerprint(path, run)
    if all(now[k] == old.get(k) for k in ("path", "size", "mtime_ns")):
        return None  # as it was when hashed
    if now["size"] != old.get("size") or content_hash(path, run) != old["sha256"]:
        inside = path.resolve().is_relative_to(run.resolve())
        return f"{now['path'] if inside else path.resolve()} changed"
    return None


def check_up_to_date(run: Path, stage: str, record: dict[str, Any], inputs: list[Path], outputs: list[Path]) -> str | None:
    """None when the stage can be skipped, else why it must run."""
    meta_path = _meta_path(run, stage)
    if not meta_path.exists():
        return "not run yet"
    try:
        meta = json.loads(meta_path.read_text())
    except (OSError, json.JSONDecodeError):
        return "its meta.json is unreadable"
    old = meta.get("pipeline")
    if not isinstance(old, dict):
        return "its meta.json was written by another command"
    if old.get("version") != record["version"]:
        return f"code version {old.get('version')} -> {record['version']}"
    if _canonical(old.get("config", {})) != _canonical(record["config"]):
        changed = _changed_keys(old.get("config", {}), record["config"])
        return "config changed: " + ", ".join(changed) if changed else "config changed"
    missing = [p for p in outputs if not p.exists()]
    if missing:
        return f"{missing[0].relative_to(run) if missing[0].is_relative_to(run) else missing[0]} is missing"
    recorded = old.get("inputs", [])
    if not isinstance(recorded, list) or len(recorded) != len(inputs):
        return "its inputs are other files"
    for was, path in zip(recorded, inputs, strict=True):
        why = _input_changed(run, was, path)
        if why:
            return why
    return None


def _changed_keys(old: dict[str, Any], new: dict[str, Any]) -> list[str]:
    out = []
    for section in sorted(set(old) | set(new)):
        a, b = old.get(section, {}), new.get(section, {})
        if not isinstance(a, dict) or not isinstance(b, dict):
            if _canonical({"v": a}) != _canonical({"v": b}):
                out.append(section)
            continue
        for k in sorted(set(a) | set(b)):
            if _canonical({"v": a.get(k)}) != _canonical({"v": b.get(k)}):
                out.append(f"{section}.{k}")
    return out


def stamp(run: Path, stage: str, record: dict[str, Any], extra: dict[str, Any] | None = None, *,
          read: Sequence[str] = ()) -> None:
    """Record in the stage's meta.json what it was run with (after it succeeded), and among the
    folders it was made from the run's folders it ``read`` (the fits the filter's config took)."""
    path = _meta_path(run, stage)
    meta: dict[str, Any] = {}
    if path.exists():
        meta = read_json(path)
    else:
        path.parent.mkdir(parents=True, exist_ok=True)
    meta.update(extra or {})
    sources = dict(meta.get("made_from") or {})
    sources.update({f: ident for f in read if f != stage and (ident := stage_id(run, f)) is not None})
    meta["made_from"] = sources
    meta["pipeline"] = record
    write_json(path, meta)


def needs_of_log(conf: Config, log: Path, given: Path | None, ingest_meta: dict[str, Any]) -> str:
    """Where the run's map comes from (file, log or build), after checking that the log (as its
    ingest ``ingest_meta`` describes it) holds what the stages will need: a map or poses to build
    one, scans with odometry poses to filter, reference poses for a start at them. Raises naming
    what is missing."""
    from pipeline.stages.map import map_options

    has_map = bool(ingest_meta.get("topics", {}).get("map"))
    has_reference = "reference" in (ingest_meta.get("files") or {})
    mopt = map_options(conf)
    source = mopt["source"]
    if source == "auto":
        if given is not None:
            source = "file"
        elif has_map:
            source = "log"
        elif has_reference:
            source = "build"
        else:
            raise BadInputError(
                log, None, "no map: the log has none and no reference poses to build one; give --map MAP.yaml"
            )
    if source == "file":
        if given is None:
            raise BadConfigError("map.source = file needs --map MAP or map.file")
        if not given.exists():
            raise BadInputError(given, None, "no such map file")
    elif source == "log" and not has_map:
        raise BadInputError(log, None, "map.source = log, but the log has no map; give --map MAP")
    elif source == "build" and mopt["build"]["poses"] == "reference" and not has_reference:
        raise BadInputError(log, None, "map.source = build from reference poses, but the log has none; give --map "
                            "MAP, or map.build_poses = a TUM file")
    scans = (ingest_meta.get("counts") or {}).get("scans")
    if "scans" not in (ingest_meta.get("files") or {}) or (isinstance(scans, dict) and not scans.get("count")):
        raise BadInputError(log, None, "the log has no scans: nothing to localize")
    if isinstance(scans, dict) and not scans.get("odometry_from_log", 0) + scans.get("odometry_interpolated", 0):
        raise BadInputError(log, None, "no scan has an odometry pose; the filter needs odometry")
    if conf["filter"]["init"] == "reference" and not has_reference:
        raise BadInputError(log, None, "filter.init = reference, but the log has no reference poses; use "
                            "filter.init = global or pose")
    return source


def fitted_layer(run: Path, conf_user: Config) -> Config:
    """What the asked-for fits wrote into the run, as a partial config."""
    asked = effective(conf_user)
    out: Config = {}
    calibrated = run / "calibrate" / "params.toml"
    if asked["calibrate"]["enabled"] and calibrated.exists():
        out.update({s: v for s, v in load_partial(calibrated).items() if s in ("motion", "sensor")})
    for section, path in (("motion", run / "motion_fit" / "fit.toml"), ("sensor", run / "sensor" / "params.toml")):
        if asked[section]["fit"] and path.exists():
            fitted = load_partial(path).get(section, {})
            out[section] = {**out.get(section, {}), **fitted}
    return out


def run_pipeline(
    log: Path,
    run: Path,
    *,
    user: Config | None = None,
    map_path: Path | None = None,
    force: bool = False,
    progress: Progress | None = None,
    until: str | None = None,
) -> dict[str, Any]:
    """Every stage on ``log`` into ``run``; returns the summary (stages, key metrics, paths).
    ``until = "calibrate"``: stop after the calibrate stage (what ``bayeslog calibrate LOG`` runs).

    ``user`` is the user's checked partial config (file and ``--set``); ``map_path`` is
    ``--map`` and wins over ``map.file``. Raises DivergedError at the end, with every
    output written, when the filter diverged and ``filter.fail_on_divergence`` is set.
    The run is held for this process throughout (:func:`pipeline.store.run_lock`): a second
    process's run into it is a BadInputError naming this one.
    """
    with run_lock(run, command=f"run {log}") as broke:
        summary = _run_pipeline(log, run, user=user, map_path=map_path, force=force, progress=progress, until=until)
    if broke:
        summary["warnings"].insert(0, broke)
    return summary


def _run_pipeline(
    log: Path,
    run: Path,
    *,
    user: Config | None,
    map_path: Path | None,
    force: bool,
    progress: Progress | None,
    until: str | None,
) -> dict[str, Any]:
    from pipeline.stages.calibrate import calibrate_options
    from pipeline.stages.evaluate import evaluate_options, evaluate_run
    from pipeline.stages.filter import (
        divergence,
        filter_from_config,
        filter_notes,
        filter_warnings,
        mcl_config,
    )
    from pipeline.stages.ingest import ingest, ingest_options
    from pipeline.stages.map import build_into_run, load_into_run, map_options
    from pipeline.stages.motion import (
        fit_motion,
        fit_result,
        motion_fit_options,
        motion_options,
        motion_pairs_from_run,
        robot_model_of_run,
        sample_motion,
        write_fit,
    )
    from pipeline.stages.review import review_options, write_review
    from pipeline.stages.sensor import fit_sensor, sensor_fit_options

    user = user or {}
    if not log.exists():
        raise BadInputError(log, None, "no such log")
    stale = remove_stale_temporaries(run)
    reports: list[StageReport] = []
    t_all = time.perf_counter()

    def do(stage: str, record_conf: dict[str, Any], inputs: list[Path], outputs: list[Path],
           work: Callable[[], dict[str, Any] | None]) -> dict[str, Any] | None:
        record: dict[str, Any] = {"version": __version__, "config": record_conf}
        why = "--force" if force else check_up_to_date(run, stage, record, inputs, outputs)
        if why is None:
            # its inputs hold what they held: it was made from what its upstream folders hold now
            refresh_made_from(run, stage)
            rep = StageReport(stage, SKIPPED)
            reports.append(rep)
            if progress:
                progress(rep)
            return None
        if progress:
            progress(StageReport(stage, RUNNING, why))
        t0 = time.perf_counter()
        info = work() or {}
        # what the inputs held when it ran (hashed now: an input a stage reads is an earlier one's output)
        record["inputs"] = [{**fingerprint(p, run), "sha256": content_hash(p, run)} for p in inputs]
        stamp(run, stage, record, info.pop("_meta", None), read=folders_in_run(run, inputs))
        rep = StageReport(stage, RAN, why, time.perf_counter() - t0, info)
        reports.append(rep)
        if progress:
            progress(rep)
        return info

    def not_run(stage: str, why: str) -> None:
        rep = StageReport(stage, NOT_ASKED, why)
        reports.append(rep)
        if progress:
            progress(rep)

    ing = run / "ingest"
    conf = effective(user)
    # Keys that must agree with each other (weights summing to 1, min <= max particles):
    # checked before any stage runs, not when the filter starts.
    mcl_config(conf)

    mopt = map_options(conf)
    given = map_path or mopt["file"]

    # ingest: what the later stages need of the log is checked before the run's ingest/ is replaced
    def _ingest() -> dict[str, Any]:
        meta = ingest(log, run, **ingest_options(conf), check=lambda m: needs_of_log(conf, log, given, m))
        info = {"counts": meta.get("counts", {}), "skipped": meta.get("skipped", {}).get("total", 0)}
        stamps = meta.get("stamps") or {}
        if stamps.get("note"):
            # What the user must hear about the log (its clock was replaced); cli/ prints it.
            info["notes"] = [stamps["note"]]
        return info

    do("ingest", {"ingest": conf["ingest"]}, [log], [ing / "meta.json", ing / "scans.parquet"], _ingest)
    ingest_meta = read_meta(run, "ingest")
    has_reference = (ing / "reference.parquet").exists()
    has_odometry = (ing / "odometry.parquet").exists()

    # map
    build = mopt["build"]
    source = needs_of_log(conf, log, given, ingest_meta)
    map_outputs = [run / "map" / "map.yaml", run / "map" / "map.pgm"]
    if source == "file":
        assert given is not None
        map_inputs = [given] + _map_companions(given)
        do("map", {"map": {"source": "file"}}, map_inputs, map_outputs,
           lambda: _counts(load_into_run(given, run)))
    elif source == "log":
        # ingest wrote RUN/map/ itself; the stage only checks and records it
        do("map", {"map": {"source": "log"}}, [log], map_outputs, lambda: {"how": "from the log"})
    else:
        poses = build["poses"]
        map_inputs = [ing / "scans.parquet"] + ([ing / "reference.parquet"] if poses == "reference" else [])
        if poses not in ("reference", "odometry"):
            map_inputs.append(Path(poses))
        do("map", {"map": {"source": "build", "build_poses": poses, "resolution": build["resolution"],
                           "hit_band": build["hit_band"], "restore_below": build["restore_below"]}},
           map_inputs, map_outputs, lambda: _counts(build_into_run(run, **build)))
    map_files = map_outputs
    # A log whose lines may not say what ingest took them to say, a built map that does not explain its
    # scans, a loaded one that reads unknown grey as free: said on every run, not only the one that made them.
    warnings = list(ingest_meta.get("warnings", [])) + list(read_meta(run, "map").get("warnings", []))

    # motion: sampling, and the fit when asked and possible
    mo = conf["motion"]
    motion_inputs = [ing / "scans.parquet"] + ([ing / "odometry.parquet"] if has_odometry else [])
    mfit = motion_fit_options(conf)
    fit_motion_now = mfit is not None and has_reference
    if fit_motion_now:
        motion_inputs.append(ing / "reference.parquet")

    def _motion() -> dict[str, Any]:
        meta = sample_motion(run, **motion_options(conf))
        info: dict[str, Any] = {"controls": meta["counts"]["controls"]}
        if fit_motion_now:
            assert mfit is not None
            timer = PhaseTimer()  # the fit is this stage's work too: its phases go into motion/meta.json
            with timer.phase("fit"):
                u, truth = motion_pairs_from_run(run, "reference")
                robot = robot_model_of_run(run, mfit["robot_model_type"])[0]
                result = fit_result(fit_motion(u, truth, backwards=mfit["backwards"], robot_model=robot),
                                    {"run": ".", "reference": "reference"}, backwards=mfit["backwards"])
            with timer.phase("fit_write"):
                write_fit(run, result, sources=made_from(run, ["ingest"]))
            info["fit"] = {f"alpha{i}": result[f"alpha{i}"] for i in range(1, 6) if f"alpha{i}" in result}
            info["_meta"] = {"timings": timer.extend(meta["timings"])}
        return info

    motion_out = [run / "motion" / "samples.parquet", run / "motion" / "controls.parquet"]
    if fit_motion_now:
        motion_out.append(run / "motion_fit" / "fit.toml")
    do("motion", {"motion": mo, "fit": fit_motion_now}, motion_inputs, motion_out, _motion)

    # sensor fit
    sfit = sensor_fit_options(conf)
    if sfit is not None and has_reference:
        do("sensor", {"sensor": {"fit": True, **sfit}},
           [ing / "scans.parquet", ing / "reference.parquet", *map_files], [run / "sensor" / "params.toml"],
           lambda: {k: v for k, v in fit_sensor(run, **sfit, config=conf).items()
                   if k in ("sensor", "likelihood_field")})
    elif sfit is not None:
        not_run("sensor", "sensor.fit is set but the log has no reference poses")
    else:
        not_run("sensor", "sensor.fit is not set")

    # calibrate (no reference poses needed)
    ca = calibrate_options(conf)
    if ca is not None:
        from pipeline.stages.calibrate import calibrate

        def _calibrate() -> dict[str, Any]:
            assert ca is not None
            meta = calibrate(run, conf, **ca)
            return {"rounds": len(meta["rounds"]), "converged": meta["converged"], **meta["result"]}

        do("calibrate", {"calibrate": conf["calibrate"], "filter": conf["filter"], "motion": conf["motion"], "sensor": conf["sensor"]},
           [ing / "scans.parquet", *map_files], [run / "calibrate" / "params.toml"], _calibrate)
    else:
        not_run("calibrate", "calibrate.enabled is false")
    if until == "calibrate":
        return {"log": str(log), "run": str(run), "seconds": round(time.perf_counter() - t_all, 3),
                "stages": [{"stage": r.name, "status": r.status, "why": r.why, "seconds": round(r.seconds, 3), **r.info}
                           for r in reports], "warnings": warnings, "removed_temporaries": [str(p) for p in stale]}

    # filter, with the fits' values under the user's own
    conf = effective(fitted_layer(run, user), user)
    fi = conf["filter"]
    filter_inputs = [ing / "scans.parquet", *map_files]
    if has_reference and fi["init"] == "reference":
        filter_inputs.append(ing / "reference.parquet")
    if conf["motion"]["fit"] and (run / "motion_fit" / "fit.toml").exists():
        filter_inputs.append(run / "motion_fit" / "fit.toml")
    if conf["sensor"]["fit"] and (run / "sensor" / "params.toml").exists():
        filter_inputs.append(run / "sensor" / "params.toml")
    if conf["calibrate"]["enabled"] and (run / "calibrate" / "params.toml").exists():
        filter_inputs.append(run / "calibrate" / "params.toml")
    filter_record = {
        "filter": {k: v for k, v in fi.items() if k != "fail_on_divergence"},
        "motion": {k: conf["motion"][k] for k in ("noise", "robot_model_type", "alpha1", "alpha2", "alpha3", "alpha4", "alpha5")},
        "sensor": {k: v for k, v in conf["sensor"].items() if k != "fit"},
    }

    def _filter() -> dict[str, Any]:
        meta = filter_from_config(run, conf, fail_on_divergence=False)  # said at the end, every output written
        return {"updates": meta["counts"].get("updates"), "diverged": bool(meta.get("diverged"))}

    do("filter", filter_record, filter_inputs,
       [run / "filter" / "trajectory.parquet", run / "filter" / "trajectory.tum"], _filter)
    filter_meta = read_meta(run, "filter")
    warnings += filter_warnings(filter_meta)

    # evaluate
    ev = evaluate_options(conf)
    eval_inputs = [run / "filter" / "trajectory.parquet", *map_files]
    ref_file = ev["reference"]
    if ref_file is not None:
        eval_inputs.append(ref_file)
    elif has_reference:
        eval_inputs.append(ing / "reference.parquet")

    def _evaluate() -> dict[str, Any]:
        evaluate_run(run, **ev)
        return {}

    do("evaluate", {"evaluate": conf["evaluate"]}, eval_inputs, [run / "evaluate" / "metrics.json"], _evaluate)

    # review
    rv = review_options(conf)
    rrd = run / "review.rrd"
    if rv is not None:
        review_inputs = [ing / "scans.parquet", run / "filter" / "trajectory.parquet", *map_files]
        # what the review shows when it is there (a histogram run has no particles)
        review_inputs += [p for p in (run / "filter" / "particles.parquet", run / "motion" / "samples.parquet") if p.exists()]
        if rv["likelihood"] and (run / "filter" / "meta.json").exists():
            review_inputs.append(run / "filter" / "meta.json")  # the field the likelihood layer is drawn with
        lik = run / "likelihood"
        if lik.exists():
            review_inputs.append(lik)

        def _review() -> dict[str, Any]:
            info = write_review(run, rrd, **rv)
            return {"_meta": {"stage": "review", "version": __version__, **info, "output": run_relative(rrd, run)},
                    "bytes": rrd.stat().st_size}

        do("review", {"review": {k: v for k, v in conf["review"].items() if k != "enabled"}}, review_inputs,
           [rrd], _review)
    else:
        not_run("review", "review.enabled is false")

    metrics = read_json(run / "evaluate" / "metrics.json")
    summary = {
        "log": str(log),
        "run": str(run),
        "stages": [
            {"stage": r.name, "status": r.status, "why": r.why, "seconds": round(r.seconds, 3), **r.info}
            for r in reports
        ],
        "ran": [r.name for r in reports if r.status == RAN],
        "skipped": [r.name for r in reports if r.status == SKIPPED],
        "metrics": key_metrics(metrics),
        "diverged": bool(filter_meta.get("diverged")),
        "review": str(rrd) if rv is not None and rrd.exists() else None,
        "seconds": round(time.perf_counter() - t_all, 3),
        "removed_temporaries": [str(p) for p in stale],
        "warnings": warnings,
        "notes": filter_notes(filter_meta),  # what does not put the result in doubt (a retraced change of mind)
    }
    if summary["diverged"] and conf["filter"]["fail_on_divergence"]:
        raise DivergedError(f"{run / 'filter'}: the {divergence(filter_meta)} (every output written)")
    return summary


def _counts(meta: dict[str, Any]) -> dict[str, Any]:
    """The map's size for the summary (the map stage's meta.json has it under counts)."""
    return {k: v for k, v in meta.get("counts", {}).items() if k in ("width", "height", "resolution")}


def _map_companions(path: Path) -> list[Path]:
    """The image a map_server YAML names (its change must rerun the map stage too)."""
    if path.suffix not in (".yaml", ".yml"):
        return []
    try:
        from ruamel.yaml import YAML

        doc = YAML(typ="safe").load(path.read_text())
        image = doc.get("image") if isinstance(doc, dict) else None
    except Exception:  # the map loader will name the problem
        return []
    if not isinstance(image, str):
        return []
    p = Path(image)
    return [p if p.is_absolute() else path.parent / p]


def key_metrics(metrics: dict[str, Any]) -> dict[str, Any]:
    """The figures ``report`` tabulates (None where the run has no such metric)."""
    from pipeline.stages.report import COLUMNS, metric

    return {name: metric(metrics, key) for name, key in COLUMNS}
