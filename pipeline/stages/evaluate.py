"""``bayeslog evaluate RUN``: score the filter's trajectory into RUN/evaluate/."""

from __future__ import annotations

import math
import re
from pathlib import Path
from typing import Any

import numpy as np

from pipeline import __version__
from pipeline.errors import BadConfigError, BadInputError
from pipeline.evaluate import (
    align_se2,
    ape,
    apply_se2,
    associate,
    associate_rows,
    convergence,
    nees_values,
    rpe,
    scan_rows,
    stats,
)
from pipeline.store import (
    load_ingest,
    load_scan_poses,
    made_from,
    read_meta,
    read_tum,
    run_relative,
    stage_dir,
    write_json,
    write_table,
)
from pipeline.timing import PhaseTimer


def _summary(e: Any, heading: np.ndarray) -> dict[str, float]:
    out = stats(e)
    out["heading_rmse_deg"] = math.degrees(float(np.sqrt(np.mean(heading * heading))))
    out["heading_max_deg"] = math.degrees(float(np.max(heading)))
    return out


def evaluate_options(conf: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """``evaluate_run``'s keywords from the ``[evaluate]`` section."""
    ev = conf["evaluate"]
    return {"reference": Path(ev["reference"]) if ev["reference"] else None, "align": ev["align"],
            "max_diff": ev["max_diff"], "delta": ev["delta"], "delta_unit": ev["delta_unit"],
            "converged_within": ev["converged_within"], "converged_heading_deg": ev["converged_heading"],
            "beam_within": ev["beam_within"]}


def evaluate_run(
    run: Path,
    *,
    reference: Path | None = None,
    align: bool = False,
    max_diff: float = 0.01,
    delta: float = 1.0,
    delta_unit: str = "m",
    converged_within: float = 0.3,
    converged_heading_deg: float = 10.0,
    beam_within: float = 0.1,
    estimate: Path | None = None,
    name: str | None = None,
) -> dict[str, Any]:
    """Compare RUN/filter/trajectory.parquet with the run's reference (or a TUM file); write
    RUN/evaluate/metrics.json, errors.parquet and trajectories.png; return the metrics.

    ``estimate``: score that TUM file instead (somebody else's estimate, e.g. nav2's recorded
    /amcl_pose as evo writes it), by the same metrics, into RUN/evaluate-STEM/; its poses are
    paired with the reference by time, and there is no NEES (a TUM file has no covariance).
    ``name``: the folder's STEM instead of the file's."""

    if delta_unit not in ("m", "frames"):
        raise BadConfigError(f"--delta-unit {delta_unit!r}: expected m or frames")
    if not delta > 0 or (delta_unit == "frames" and delta != int(delta)):
        raise BadConfigError(f"--delta {delta}: expected > 0 (a whole number of frames with --delta-unit frames)")
    if not max_diff >= 0:
        raise BadConfigError(f"--max-diff {max_diff}: expected >= 0 s")
    timer = PhaseTimer()
    sources = made_from(run, ["ingest", "map", *(["filter"] if estimate is None else [])])
    cols = _estimate_columns(run, estimate)
    t = cols["t"].astype(np.float64)
    est = np.column_stack([cols["x"], cols["y"], cols["theta"]]).astype(np.float64)
    raw_est = est
    data = load_ingest(run)
    # Which scan each estimate belongs to (filters write one pose per scan, in order; another
    # tool's estimate is paired by time).
    rows = None
    if data.scans is not None and estimate is None:
        rows = scan_rows(t, data.scans.t, np.asarray(np.isfinite(data.scans.odom).all(axis=1)))

    ref_at_scan = None
    if reference is not None:
        ref_poses = read_tum(reference)
        ref_name = run_relative(reference, run)
    elif data.reference is not None:
        ref_poses = data.reference
        ref_name = "ingest reference"
        if read_meta(run).get("reference_per_scan") and estimate is None:
            # The reference poses come from the scans' own log lines: pair by scan, not by stamp.
            ref_at_scan = load_scan_poses(run)[2]
    else:
        ref_poses = None
        ref_name = None

    timer.lap("load")
    metrics: dict[str, Any] = {"stage": "evaluate", "version": __version__, "reference": ref_name, "poses": int(t.shape[0]),
                               "estimate": run_relative(estimate, run) if estimate is not None else "filter/trajectory.parquet"}
    err_cols: dict[str, Any] = {"t": t}
    ref_xyt = None
    if ref_poses is not None:
        if ref_at_scan is not None and rows is not None:
            i, j = associate_rows(rows, ref_at_scan)
            r = ref_at_scan[j]
            metrics["association"] = "by scan: the reference is the scans' own poses"
            if i.size < 2:
                raise BadInputError(
                    run / "ingest" / "scans.parquet", None,
                    f"only {i.size} of {t.shape[0]} estimated poses are at a scan with a reference pose",
                )
        else:
            i, j = associate(t, ref_poses.t, max_diff=max_diff)
            r = ref_poses.xyt[j]
            metrics["association"] = f"by time, within {max_diff} s"
            if i.size < 2:
                raise BadInputError(
                    Path(ref_name or ""), None,
                    f"only {i.size} of {t.shape[0]} estimated poses have a reference pose within {max_diff} s; "
                    "check the time base or widen --max-diff",
                )
        timer.lap("pair")
        e = est[i]
        # Convergence and NEES judge the filter in the map frame: never after alignment.
        raw = ape(e, r)
        g = align_se2(e, r) if align else None
        a = ape(apply_se2(g, e), r) if g is not None else raw
        metrics["matched"] = int(i.size)
        metrics["unmatched"] = int(t.shape[0] - i.size)
        metrics["aligned"] = align
        if g is not None:
            metrics["alignment"] = {"x": float(g[0]), "y": float(g[1]), "theta_deg": math.degrees(float(g[2]))}
        metrics["ate"] = _summary(a.translation, a.heading)
        try:
            rp = rpe(e, r, delta=delta, unit=delta_unit)
            metrics["rpe"] = {"delta": delta, "unit": delta_unit, "pairs": int(rp.translation.size), **_summary(rp.translation, rp.heading)}
        except BadInputError as err:
            metrics["rpe"] = {"delta": delta, "unit": delta_unit, "pairs": 0, "skipped": err.problem}
        metrics["convergence"] = {
            "within_m": converged_within,
            "within_heading_deg": converged_heading_deg,
            **convergence(t[i], raw.translation, raw.heading, max_error=converged_within, max_heading=math.radians(converged_heading_deg)),
        }
        names = [f"cov_{p}{q}" for p in "xyt" for q in "xyt"]
        if all(n in cols for n in names):
            cov = np.stack([cols[n] for n in names], axis=-1).reshape(-1, 3, 3)[i]
            vals, singular = nees_values(e, r, cov)
            metrics["nees"] = float(np.mean(vals)) if vals.size else None
            metrics["nees_detail"] = {
                "median": float(np.median(vals)) if vals.size else None,
                "poses": int(vals.size),
                "singular_covariances": singular,
                "consistent_mean": 3.0,
            }
        else:
            metrics["nees"] = None
        te = np.full(t.shape[0], np.nan)
        he = np.full(t.shape[0], np.nan)
        te[i], he[i] = a.translation, np.degrees(a.heading)
        err_cols.update({"translation_error": te, "heading_error_deg": he})
        ref_xyt = np.full_like(est, np.nan)
        ref_xyt[i] = r
        if g is not None:
            est = apply_se2(g, est)
        timer.lap("metrics")
    else:
        for k in ("ate", "rpe", "convergence", "nees"):
            metrics[k] = None

    with timer.phase("beam_agreement"):  # a distance transform of the map and a lookup per endpoint
        metrics["beam_agreement"] = _beam_agreement(run, data, t, raw_est, rows, within=beam_within,
                                                    interpolate=estimate is not None)
    if metrics["beam_agreement"] is not None:
        timer.work("beam_agreement", "gather", metrics["beam_agreement"]["scans"] * (data.scans.n_beams if data.scans is not None else 0))
    with stage_dir(run, evaluate_folder(estimate, name), sources=sources) as folder:
        with timer.phase("write"):
            write_table(folder / "errors.parquet", err_cols)
            write_json(folder / "metrics.json", metrics)
        from pipeline.maps.picture import save_figure
        from pipeline.maps.trajectory_png import report_figure

        with timer.phase("picture"):
            save_figure(report_figure(metrics, title=f"{run.name}: the estimate against {metrics['reference'] or 'no reference'} ({metrics.get('association', 'no reference')})"),
                        folder / "report.png")
            conv = metrics.get("convergence") or {}
            _picture(run, folder / "trajectories.png", est, ref_xyt, err_cols.get("translation_error"), t,
                     converged_at=conv.get("time_to_converge_s"),
                     title=f"ATE RMSE {metrics['ate']['rmse']:.3f} m, max {metrics['ate']['max']:.3f} m"
                     if metrics.get("ate") else "the estimate (no reference)")
        # the folder's meta.json (its id and made_from are stamped beside): where the time went
        write_json(folder / "meta.json", {"stage": "evaluate", "version": __version__, "timings": timer.timings()})
    return metrics


def evaluate_folder(estimate: Path | None, name: str | None = None) -> str:
    """The run's folder for the metrics: ``evaluate`` for the filter's trajectory,
    ``evaluate-STEM`` for a TUM file's (STEM: ``name`` or the file's name without the suffix,
    in safe characters)."""
    if estimate is None:
        return "evaluate"
    stem = re.sub(r"[^A-Za-z0-9_.-]+", "_", name or estimate.stem).strip("._") or "estimate"
    return f"evaluate-{stem}"


def recorded_estimate(run: Path, topic: str) -> tuple[Path, str]:
    """The TUM file ``ingest --estimate-topic`` wrote for ``topic``, and the folder name it is
    scored under; an error naming what to do when the run kept no estimate or another topic's."""
    kept = read_meta(run).get("topics", {}).get("estimate")
    path = run / "ingest" / "estimate.tum"
    if kept is None or not path.exists():
        raise BadInputError(run / "ingest", f"--estimate-topic {topic}",
                            "the run kept no estimate; ingest the log with --estimate-topic " + topic)
    if kept != topic:
        raise BadInputError(run / "ingest", f"--estimate-topic {topic}", f"the run kept {kept}, not {topic}")
    return path, topic


def _estimate_columns(run: Path, estimate: Path | None) -> dict[str, np.ndarray]:
    """The estimate's columns: the filter's trajectory (with covariances), or a TUM file's poses."""
    import pyarrow.parquet as pq

    if estimate is not None:
        p = read_tum(estimate)
        if p.t.shape[0] < 2:
            raise BadInputError(estimate, None, f"{p.t.shape[0]} poses; an estimate to score needs at least 2")
        return {"t": p.t, "x": p.x, "y": p.y, "theta": p.theta}
    path = run / "filter" / "trajectory.parquet"
    if not path.exists():
        raise BadInputError(path, None, "no filtered trajectory; run `bayeslog filter RUN` first")
    table = pq.read_table(path)
    return {n: table.column(n).to_numpy() for n in table.column_names}


def _beam_agreement(
    run: Path, data: Any, t: np.ndarray, est: np.ndarray, rows: np.ndarray | None, *, within: float,
    interpolate: bool = False,
) -> dict[str, Any] | None:
    """The reference-free score: share of non-max-range endpoints within ``within`` of a wall."""
    from pipeline.maps.mapping import endpoint_agreement
    from pipeline.stages.map import run_map

    if data.scans is None or not (run / "map" / "map.yaml").exists():
        return None
    s = data.scans
    if rows is not None:
        i, j = np.arange(rows.shape[0]), rows
        at = est[i]
    elif interpolate:
        # another tool's estimate, at its own times: carried to the scans within its span
        from pipeline.geometry import interpolate_poses

        at_all, ok = interpolate_poses(t, est, s.t)
        j = np.flatnonzero(ok)
        i, at = j, at_all[j]
    else:
        i, j = associate(t, s.t, max_diff=1e-6)
        at = est[i]
    if i.size == 0:
        return None
    grid = run_map(run)
    share = endpoint_agreement(grid, at, s.ranges[j], s.angles, range_max=s.range_max, mount=s.mount, within=within)
    return {"within_m": within, "share": share, "scans": int(i.size)}


def _picture(run: Path, path: Path, est: np.ndarray, ref: np.ndarray | None, err: Any, t: np.ndarray, *,
             converged_at: float | None, title: str) -> None:
    from pipeline.maps.picture import save_figure
    from pipeline.maps.trajectory_png import trajectory_figure
    from pipeline.stages.map import run_map

    grid = run_map(run) if (run / "map" / "map.yaml").exists() else None
    save_figure(trajectory_figure(est=est, ref=ref, error=err, t=t, grid=grid, converged_at=converged_at, title=title),
                path)
