"""``bayeslog sensor fit``: the beam model's and the likelihood field's parameters from the
run's scans at known poses, into RUN/sensor/."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from pipeline import __version__
from pipeline.errors import BadInputError
from pipeline.geometry import beam_endpoints, interpolate_poses
from pipeline.maps.grid import world_to_cell
from pipeline.maps.raycast import RayCaster
from pipeline.nav2 import amcl_parameters, write_amcl_yaml
from pipeline.sensors.beam import select_beams
from pipeline.sensors.fit import BeamFit, FieldFit, fit_beam_model, fit_likelihood_field
from pipeline.sensors.likelihood_field import LikelihoodField
from pipeline.sensors.params import FieldParams
from pipeline.stages.map import run_map
from pipeline.store import (
    folders_in_run,
    load_ingest,
    load_scan_poses,
    made_from,
    read_json,
    read_tum,
    stage_dir,
    write_json,
    write_text,
)
from pipeline.timing import PhaseTimer


def scan_poses(run: Path, poses: str, t: np.ndarray, ref: np.ndarray | None) -> np.ndarray:
    """Robot poses at the scans: the run's reference (``reference``) or a TUM file."""
    if poses == "reference":
        if ref is None:
            raise BadInputError(
                run / "ingest", None, "the run has no reference poses; give a TUM file with --poses"
            )
        return ref
    if poses == "odometry":
        raise BadInputError(
            None, "--poses odometry", "odometry is not in the map's frame; give reference poses"
        )
    traj = read_tum(Path(poses))
    return interpolate_poses(traj.t, traj.xyt, t)[0]


def sensor_fit_options(conf: dict[str, dict[str, Any]]) -> dict[str, Any] | None:
    """``fit_sensor``'s keywords but the config (None: ``sensor.fit`` is false)."""
    se = conf["sensor"]
    return {"max_beams": se["max_beams"]} if se["fit"] else None


def fit_sensor(
    run: Path,
    *,
    poses: str = "reference",
    max_beams: int = 60,
    max_readings: int = 200_000,
    config: dict[str, dict[str, Any]] | None = None,
) -> dict[str, Any]:
    """Fit both sensor models at the scans' ``poses``; write RUN/sensor/ (params.toml, meta.json
    and nav2_amcl.yaml: ``config``'s filter, by default bayeslog's defaults, with the fitted
    mixtures and, where ``motion fit`` wrote RUN/motion_fit/fit.json, the fitted alphas)."""
    timer = PhaseTimer()
    sources = made_from(run, ["ingest", "map", "motion_fit", *folders_in_run(run, [] if poses in ("reference", "odometry") else [poses])])
    with timer.phase("load"):
        data = load_ingest(run)
        s = data.scans
        if s is None:
            raise BadInputError(run / "ingest", None, "the run has no scans")
        grid = run_map(run)
        ref_at_scans = None
        if data.reference is not None:
            ref_at_scans = interpolate_poses(data.reference.t, data.reference.xyt, s.t)[0]
        at = scan_poses(run, poses, s.t, ref_at_scans)
    rows = np.flatnonzero(np.isfinite(at).all(axis=1))
    if rows.shape[0] == 0:
        raise BadInputError(run / "ingest", None, "no scan has a pose to fit at")
    fits = fit_sensor_models(grid, s, at, rows, max_beams=max_beams, max_readings=max_readings, timer=timer)
    result = _result(fits.beam, fits.field, poses, fits.rows.shape[0], fits.beams.shape[0])
    with stage_dir(run, "sensor", sources=sources) as folder:
        with timer.phase("write"):
            write_text(folder / "params.toml", params_toml(result))
            params, comments = nav2_parameters(run, result, config)
            write_amcl_yaml(folder / "nav2_amcl.yaml", params, comments=comments)
        write_json(
            folder / "meta.json",
            {
                "stage": "sensor fit",
                "version": __version__,
                **result,
                "timings": timer.timings(),
            },
        )
    return result


@dataclass(frozen=True)
class SensorFits:
    """Both models' fits, and the scans (rows), beams, readings z and cast ranges z_exp they used."""

    beam: BeamFit
    field: FieldFit
    rows: np.ndarray
    beams: np.ndarray
    z: np.ndarray
    z_exp: np.ndarray


def fit_sensor_models(
    grid: Any, s: Any, at: np.ndarray, rows: np.ndarray, *, max_beams: int, max_readings: int,
    timer: PhaseTimer | None = None,
) -> SensorFits:
    """Both sensor models fitted to the scans ``rows`` of ``s`` at the poses ``at`` (a row per
    scan), thinned evenly to at most ``max_readings`` readings. ``timer`` gets the phases
    ``ray_cast`` (the expected ranges), ``beam_em`` and ``field_fit``."""
    timer = timer or PhaseTimer()
    beams = select_beams(s.n_beams, max_beams)
    per_scan = max(1, beams.shape[0])
    if rows.shape[0] * per_scan > max_readings:
        rows = rows[np.linspace(0, rows.shape[0] - 1, max_readings // per_scan).astype(int)]
    with timer.phase("ray_cast"):
        caster = RayCaster.build(grid)
        z = s.ranges[np.ix_(rows, beams)].astype(np.float64)
        z_exp = caster.cast_scan(at[rows], s.angles[beams], max_range=s.range_max, mount=s.mount)
    timer.work("ray_cast", "ray", z_exp.size)
    with timer.phase("beam_em"):
        beam_fit = fit_beam_model(z, z_exp, s.range_max)
    with timer.phase("field_fit"):  # the field built (a distance transform), a lookup per endpoint, the fit
        field_fit = _fit_field(grid, at[rows], z, s.angles[beams], s.mount, s.range_max)
    timer.work("field_fit", "gather", z.size)
    return SensorFits(beam_fit, field_fit, rows, beams, z, z_exp)


def _fit_field(
    grid: Any,
    poses: np.ndarray,
    z: np.ndarray,
    angles: np.ndarray,
    mount: tuple[float, float, float],
    z_max: float,
) -> FieldFit:
    lf = LikelihoodField.build(grid, FieldParams(), z_max=z_max)
    use = np.isfinite(z) & (z < z_max)
    _, ex, ey = beam_endpoints(poses, z, angles, mount)
    r, c = world_to_cell(grid, np.stack([ex[use], ey[use]], axis=-1))
    return fit_likelihood_field(lf.cell_distance(r, c), max_dist=FieldParams().max_dist)


def _result(b: BeamFit, f: FieldFit, poses: str, n_scans: int, n_beams: int) -> dict[str, Any]:
    p = b.params
    return {
        "sensor": {
            k: getattr(p, k) for k in ("z_hit", "z_short", "z_max", "z_rand", "sigma_hit", "lambda_short")
        },
        "likelihood_field": {
            "z_hit": f.params.z_hit,
            "z_rand": f.params.z_rand,
            "sigma_hit": f.params.sigma_hit,
        },
        "log_likelihood": {
            "before": b.log_likelihood_before,
            "after": b.log_likelihood_after,
            "field": f.log_likelihood,
        },
        "iterations": b.iterations,
        "readings": b.n_readings,
        "scans": n_scans,
        "beams_per_scan": n_beams,
        "poses": poses,
        "warnings": b.at_bounds,
    }


def params_toml(result: dict[str, Any]) -> str:
    """The fit as the ``[sensor]`` config section later stages read (``field_*``: the likelihood field's)."""
    from pipeline.config import toml_text

    s, f, ll = result["sensor"], result["likelihood_field"], result["log_likelihood"]
    sensor: dict[str, Any] = {**s, **{f"field_{k}": v for k, v in f.items()}}
    sensor["fitted"] = {"log_likelihood_before": ll["before"], "log_likelihood_after": ll["after"],
                        "readings": result["readings"]}
    return toml_text({"sensor": sensor}, [
        "Beam model fitted by bayeslog sensor fit (EM, Probabilistic Robotics table 6.2);",
        "field_*: the likelihood field's mixture, fitted by maximum likelihood.",
    ])


def nav2_parameters(
    run: Path, result: dict[str, Any], config: dict[str, dict[str, Any]] | None
) -> tuple[dict[str, Any], list[str]]:
    """nav2_amcl's parameters for ``config``'s filter with the fitted sensor models (and the fitted
    alphas when RUN/motion_fit/fit.json holds them), and the file's header lines."""
    import dataclasses

    from pipeline.config import defaults
    from pipeline.sensors.params import BeamParams
    from pipeline.stages.filter import mcl_config, with_robot_model

    conf = config or defaults()
    cfg = mcl_config(conf)
    f = result["likelihood_field"]
    cfg = dataclasses.replace(cfg, field=dataclasses.replace(cfg.field, z_hit=f["z_hit"], z_rand=f["z_rand"],
                                                             sigma_hit=f["sigma_hit"]),
                              beam=BeamParams(**result["sensor"]))
    comments = ["nav2_amcl parameters: the beam model and the likelihood field as bayeslog sensor fit",
                f"fitted them at the scans' {result['poses']} poses; laser_model_type is the filter's "
                f"(sensor.model {conf['sensor']['model']!r})."]
    fit = run / "motion_fit" / "fit.json"
    if fit.is_file():
        m = read_json(fit)
        cfg = dataclasses.replace(cfg, alpha=(float(m["alpha1"]), float(m["alpha2"]), float(m["alpha3"]),
                                              float(m["alpha4"])), alpha5=float(m.get("alpha5", cfg.alpha5)),
                                  robot_model=m.get("robot_model_type", "differential"))
        comments.append("alpha1..alpha5: bayeslog motion fit's (RUN/motion_fit/fit.json).")
    else:
        cfg = with_robot_model(cfg, load_scan_poses(run)[1])[0]
        comments.append("alpha1..alpha5: the config's (no RUN/motion_fit/fit.json).")
    return amcl_parameters(cfg), comments

