"""``bayeslog motion sample`` and ``bayeslog motion fit``: controls, sample clouds, fitted alphas."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from pipeline import __version__
from pipeline.config import SECTIONS
from pipeline.errors import BadConfigError, BadInputError
from pipeline.geometry import interpolate_poses, relative
from pipeline.motion.fast import sample_odometry, sample_omni, sample_velocity
from pipeline.motion.fit import (
    MIN_VARIANCE,
    OdometryFit,
    fit_all_noise_laws,
    fit_odometry_alphas,
)
from pipeline.motion.noise import NOISE_LAWS, noise_law
from pipeline.motion.odometry import check_alpha, odometry_controls
from pipeline.motion.omni import choose_robot_model
from pipeline.motion.velocity import velocity_controls
from pipeline.store import (
    load_cmd_vel,
    load_odometry,
    load_reference,
    load_scan_poses,
    made_from,
    read_meta,
    read_number_rows,
    read_tum,
    stage_dir,
    write_json,
    write_table,
    write_text,
)
from pipeline.timing import PhaseTimer

MODELS = ("odometry", "velocity")
VELOCITY_SOURCES = ("auto", "cmd_vel", "twist", "poses")
#: motion.alpha1..alpha4's defaults (nav2_amcl's rotation noise, a quarter of its translation noise).
DEFAULT_ODOMETRY_ALPHA = tuple(float(SECTIONS["motion"][f"alpha{i}"].default) for i in range(1, 5))
DEFAULT_VELOCITY_ALPHA = (0.1, 0.01, 0.01, 0.1, 0.01, 0.01)


@dataclass
class Controls:
    """Controls between consecutive scans that both have an odometry pose."""

    step: np.ndarray  # index of the scan the control ends at
    t: np.ndarray  # time of that scan
    dt: np.ndarray
    values: dict[str, np.ndarray]
    start: np.ndarray  # the odometry pose at the first usable scan
    skipped_scans: int


def derive_controls(run: Path, model: str, *, velocity_source: str = "auto") -> Controls:
    """Odometry controls (rot1, trans, rot2) or velocity controls (v, w, dt) between scans."""
    if model not in MODELS:
        raise BadConfigError(f"--model {model}: expected one of {', '.join(MODELS)}")
    if velocity_source not in VELOCITY_SOURCES:
        raise BadConfigError(
            f"--velocity-source {velocity_source}: expected one of {', '.join(VELOCITY_SOURCES)}"
        )
    t, odom, _ref = load_scan_poses(run)
    ok = np.isfinite(odom).all(axis=1)
    if ok.sum() < 2:
        raise BadInputError(
            run / "ingest" / "scans.parquet",
            None,
            f"{int(ok.sum())} scans have an odometry pose; motion needs at least 2 (does the log have odometry?)",
        )
    idx = np.flatnonzero(ok)
    tt, pp = t[idx], odom[idx]
    dt = np.diff(tt)
    if model == "velocity" and (dt <= 0).any():
        k = int(np.argmax(dt <= 0))
        raise BadInputError(
            run / "ingest" / "scans.parquet",
            f"scan {idx[k + 1]}",
            f"time {tt[k + 1]:.6f} does not follow {tt[k]:.6f}: the velocity model needs dt > 0 between scans",
        )
    values: dict[str, np.ndarray]
    if model == "odometry":
        u = odometry_controls(pp[:-1], pp[1:])
        values = {"rot1": u[:, 0], "trans": u[:, 1], "rot2": u[:, 2]}
    else:
        source = _velocity_source(run) if velocity_source == "auto" else velocity_source
        values = _velocity_controls(run, source, tt, pp, dt)
        values["source"] = np.full(dt.shape[0], source)
    return Controls(idx[1:], tt[1:], dt, values, pp[0], int((~ok).sum()))


def _velocity_source(run: Path) -> str:
    """The velocity model's controls are commands: cmd_vel if the log has them, else the
    odometry's twists, else arcs through the odometry poses."""
    c = load_cmd_vel(run)
    if c is not None and len(c) > 0:
        return "cmd_vel"
    o = load_odometry(run)
    if o.v is not None and np.isfinite(o.v).any():
        return "twist"
    return "poses"


def _velocity_controls(
    run: Path, source: str, t: np.ndarray, poses: np.ndarray, dt: np.ndarray
) -> dict[str, np.ndarray]:
    arcs = velocity_controls(poses[:-1], poses[1:], dt)
    if source == "poses":
        return {"v": arcs[:, 0], "w": arcs[:, 1], "gamma": arcs[:, 2]}
    if source == "twist":
        o = load_odometry(run)
        if o.v is None or o.w is None or not np.isfinite(o.v).any():
            raise BadInputError(
                run / "ingest" / "odometry.parquet", None, "no v, w columns: the log's odometry has no twists"
            )
        return {"v": _interval_mean(o.t, o.v, t), "w": _interval_mean(o.t, o.w, t)}
    c = load_cmd_vel(run)
    if c is None or len(c) == 0:
        raise BadInputError(run / "ingest", None, "no cmd_vel.parquet: the log has no velocity commands")
    # Zero-order hold: the command in force at the start of each interval.
    i = np.searchsorted(c.t, t[:-1], side="right") - 1
    have = i >= 0
    v = np.where(have, c.v[np.clip(i, 0, None)], 0.0)
    w = np.where(have, c.w[np.clip(i, 0, None)], 0.0)
    return {"v": v, "w": w}


def _interval_mean(ts: np.ndarray, vals: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """Mean of the samples in each (edges[k], edges[k+1]]; interpolated where there are none."""
    good = np.isfinite(vals)
    ts, vals = ts[good], vals[good]
    c = np.concatenate([[0.0], np.cumsum(vals)])
    lo = np.searchsorted(ts, edges[:-1], side="right")
    hi = np.searchsorted(ts, edges[1:], side="right")
    n = hi - lo
    mid = 0.5 * (edges[:-1] + edges[1:])
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = (c[hi] - c[lo]) / n
    return np.where(n > 0, mean, np.interp(mid, ts, vals))


def robot_model_of_run(run: Path, setting: str) -> tuple[str, float]:
    """The odometry model ``setting`` (``motion.robot_model_type``) means for the run's log, and
    the odometry's sideways share (:func:`pipeline.motion.omni.choose_robot_model`)."""
    return choose_robot_model(setting, load_scan_poses(run)[1])


def parse_alpha(text: str | None, model: str) -> tuple[float, ...]:
    """``a1,a2,a3,a4[,a5,a6]`` as floats (4 for odometry, 6 for velocity), checked."""
    n = 4 if model == "odometry" else 6
    if text is None:
        return DEFAULT_ODOMETRY_ALPHA if model == "odometry" else DEFAULT_VELOCITY_ALPHA
    try:
        vals = [float(v) for v in text.split(",")]
    except ValueError:
        raise BadConfigError(f"--alpha {text}: expected {n} comma-separated numbers") from None
    return tuple(float(a) for a in check_alpha(vals, n))


def circular_std(theta: np.ndarray, axis: int = -1) -> np.ndarray:
    r = np.hypot(np.cos(theta).mean(axis=axis), np.sin(theta).mean(axis=axis))
    return np.sqrt(-2.0 * np.log(np.clip(r, 1e-300, 1.0)))


def motion_options(conf: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """``sample_motion``'s keywords from the ``[motion]`` section."""
    mo = conf["motion"]
    alpha = (mo["alpha1"], mo["alpha2"], mo["alpha3"], mo["alpha4"])
    return {"model": mo["model"], "noise": mo["noise"], "alpha": alpha if mo["model"] == "odometry" else None,
            "particles": mo["sample_particles"], "every": mo["sample_every"], "seed": mo["seed"],
            "robot_model": mo["robot_model_type"], "alpha5": mo["alpha5"]}


def motion_fit_options(conf: dict[str, dict[str, Any]]) -> dict[str, Any] | None:
    """How ``run`` fits the alphas to the reference (None: ``motion.fit`` is false)."""
    mo = conf["motion"]
    return {"backwards": mo["backwards"], "robot_model_type": mo["robot_model_type"]} if mo["fit"] else None


def sample_motion(
    run: Path,
    *,
    model: str = "odometry",
    noise: str = "normal",
    alpha: tuple[float, ...] | None = None,
    particles: int = 1000,
    every: int = 1,
    seed: int = 0,
    velocity_source: str = "auto",
    backwards: bool = False,
    robot_model: str = "differential",
    alpha5: float = 0.2,
) -> dict[str, Any]:
    """Propagate ``particles`` samples through the controls; write RUN/motion/.

    ``robot_model`` (odometry model): ``differential``, ``omni`` (nav2's omni model, with
    ``alpha5``) or ``auto`` (omni when the run's odometry moves sideways)."""
    timer = PhaseTimer()
    noise_law(noise)
    a = alpha if alpha is not None else parse_alpha(None, model)
    check_alpha(a, 4 if model == "odometry" else 6)
    lateral = None
    if model == "odometry":
        robot_model, lateral = robot_model_of_run(run, robot_model)
        if robot_model == "omni":
            a = (*a[:4], float(check_alpha([alpha5], 1)[0]))
    if particles < 1:
        raise BadConfigError(f"--particles {particles}: must be at least 1")
    if every < 1:
        raise BadConfigError(f"--every {every}: must be at least 1")
    ingest_meta = read_meta(run)
    sources = made_from(run, ["ingest"])
    timer.lap("load")  # the run's odometry model and meta read
    with timer.phase("derive_controls"):
        c = derive_controls(run, model, velocity_source=velocity_source)
    rng = np.random.default_rng(seed)
    x = np.repeat(c.start[None, :], particles, axis=0)
    m = c.t.shape[0]
    kept: list[tuple[int, np.ndarray]] = [(0, x.copy())]
    spread = [_spread(0, float(c.t[0] - c.dt[0]), x)]
    with timer.phase("sample"):
        for k in range(m):
            if model == "odometry":
                u = np.array([c.values["rot1"][k], c.values["trans"][k], c.values["rot2"][k]])
                if robot_model == "omni":
                    x = sample_omni(x, u, a, rng, noise=noise)
                else:
                    x = sample_odometry(x, u, a, rng, noise=noise, backwards=backwards)
            else:
                u = np.array([c.values["v"][k], c.values["w"][k]])
                x = sample_velocity(x, u, float(c.dt[k]), a, rng, noise=noise)
            step = k + 1
            if step % every == 0 or step == m:
                kept.append((step, x.copy()))
                spread.append(_spread(step, float(c.t[k]), x))
    timer.work("sample", "rng", 3 * particles * m)  # three noise draws per particle and step
    with stage_dir(run, "motion", sources=sources) as folder:
        with timer.phase("write"):
            cols = {
                "step": np.arange(1, m + 1, dtype=np.int64),
                "scan": c.step.astype(np.int64),
                "t": c.t,
                "dt": c.dt,
            }
            cols.update({k: v for k, v in c.values.items() if k != "source"})
            write_table(folder / "controls.parquet", cols)
            steps = np.concatenate([np.full(particles, s, dtype=np.int64) for s, _ in kept])
            pid = np.tile(np.arange(particles, dtype=np.int64), len(kept))
            xs = np.concatenate([p for _, p in kept])
            write_table(
                folder / "samples.parquet",
                {"step": steps, "particle": pid, "x": xs[:, 0], "y": xs[:, 1], "theta": xs[:, 2]},
            )
        meta = {
            "stage": "motion sample",
            "version": __version__,
            "config": {
                "model": model,
                "noise": noise,
                "alpha": list(a),
                "particles": particles,
                "every": every,
                "velocity_source": str(c.values["source"][0]) if model == "velocity" and m else None,
                "backwards": backwards,
                "robot_model_type": robot_model if model == "odometry" else None,
                "lateral_share": lateral,
            },
            "seed": seed,
            "inputs": {"log": ingest_meta.get("source"), "sha256": ingest_meta.get("sha256")},
            "frame": "odometry",
            "counts": {"controls": m, "kept_steps": len(kept), "scans_without_odometry": c.skipped_scans},
            "spread": spread,
            "timings": timer.timings(sample_s=timer.phases["sample"]),
        }
        write_json(folder / "meta.json", meta)
    return meta


def _spread(step: int, t: float, x: np.ndarray) -> dict[str, float]:
    return {
        "step": step,
        "t": t,
        "std_x": float(x[:, 0].std()),
        "std_y": float(x[:, 1].std()),
        "std_theta": float(circular_std(x[:, 2])),
    }


# -- fit --------------------------------------------------------------------------------


#: The reference is interpolated at a scan only between two of its poses at most this far apart
#: (s); a sparser one (a corrected log's or a SLAM system's keyframes) is taken only at the scans
#: it has a pose for. Interpolated across its gaps it invents motion: on MIT CSAIL (csail.log's
#: poses every 2-4 scans) the sampler-direction fit read alpha1 = 148 from the pairs it made.
MAX_REFERENCE_GAP = 0.25
#: A scan has the reference's own pose when one is this close in time (s).
REFERENCE_MATCH = 1e-3


def reference_at_scans(t_ref: np.ndarray, poses: np.ndarray, t_scan: np.ndarray) -> np.ndarray:
    """The reference pose at each scan (NaN where there is none): its own pose within
    :data:`REFERENCE_MATCH`, else interpolated between poses at most :data:`MAX_REFERENCE_GAP` apart."""
    t_ref = np.asarray(t_ref, dtype=np.float64)
    out, ok = interpolate_poses(t_ref, poses, t_scan)
    if t_ref.shape[0] < 2:
        return out
    hi = np.clip(np.searchsorted(t_ref, t_scan), 1, t_ref.shape[0] - 1)
    own = (np.abs(t_ref[hi] - t_scan) <= REFERENCE_MATCH) | (np.abs(t_ref[hi - 1] - t_scan) <= REFERENCE_MATCH)
    close = (t_ref[hi] - t_ref[hi - 1]) <= MAX_REFERENCE_GAP
    out[~(ok & (own | close))] = np.nan
    return out


def motion_pairs_from_run(run: Path, reference: str) -> tuple[np.ndarray, np.ndarray]:
    """(odometry controls, true relative motions) between consecutive scans of a run that have
    a reference pose (:func:`reference_at_scans`: a sparse reference pairs its own poses).

    ``reference``: the word ``reference`` (the run's own reference poses) or a TUM file.
    """
    t, odom, at_scans = load_scan_poses(run)
    if reference == "reference":
        if at_scans is None:
            raise BadInputError(
                run / "ingest", None, "the run has no reference poses; give a TUM file with --reference"
            )
        traj = load_reference(run)
        # a log whose laser lines carry the reference has it row for row (stamps may repeat)
        same_rows = traj.t.shape == t.shape and np.array_equal(traj.t, t)
        ref = at_scans if same_rows else reference_at_scans(traj.t, traj.xyt, t)
    else:
        traj = read_tum(Path(reference))
        ref = reference_at_scans(traj.t, traj.xyt, t)
    ok = np.isfinite(odom).all(axis=1) & np.isfinite(ref).all(axis=1)
    o, r = odom[ok], ref[ok]
    if o.shape[0] < 2:
        raise BadInputError(
            reference, None, f"only {o.shape[0]} scans have both odometry and reference poses"
        )
    return odometry_controls(o[:-1], o[1:]), relative(r[:-1], r[1:])


def read_motions(path: Path) -> np.ndarray:
    """A file of relative motions, one ``dx dy dtheta`` a line (robot frame)."""
    return read_number_rows(path, 3, "dx dy dtheta")


def fit_motion(
    u: np.ndarray, truth: np.ndarray, *, noise: str | None = None, backwards: bool = True,
    robot_model: str = "differential",
) -> list[OdometryFit]:
    """The fits (all laws, or one), best first; ``backwards``: nav2's differential model (the
    filter's default, ``motion.backwards``) or the book's; ``robot_model``: ``differential``
    (alpha1..4) or ``omni`` (alpha1..5, nav2's omni model)."""
    if noise is None:
        return fit_all_noise_laws(u, truth, backwards=backwards, model=robot_model)
    noise_law(noise)
    return [fit_odometry_alphas(u, truth, noise=noise, backwards=backwards, model=robot_model)]


def fit_result(fits: list[OdometryFit], source: dict[str, Any], *, backwards: bool = True) -> dict[str, Any]:
    best = fits[0]
    out: dict[str, Any] = {f"alpha{i + 1}": a for i, a in enumerate(best.alpha)}
    out["noise"] = best.noise
    out["model"] = "odometry"
    out["robot_model_type"] = best.model
    out["backwards"] = backwards
    out["log_likelihood"] = {f.noise: f.log_likelihood for f in fits}
    out["unexplained_pairs"] = {f.noise: f.unexplained for f in fits}
    out["n_motions"] = best.n_motions
    out["min_variance"] = MIN_VARIANCE
    out["source"] = source
    return out


def motion_toml(result: dict[str, Any]) -> str:
    """The fit as the ``[motion]`` config section later stages read."""
    from pipeline.config import toml_text

    motion: dict[str, Any] = {
        "model": "odometry", "noise": result["noise"], "backwards": bool(result.get("backwards", True)),
        "robot_model_type": result.get("robot_model_type", "differential"),
        **{f"alpha{i}": float(result[f"alpha{i}"]) for i in range(1, 6) if f"alpha{i}" in result},
    }
    fitted: dict[str, Any] = {"n_motions": int(result["n_motions"])}
    fitted.update({f"log_likelihood_{law}": float(result["log_likelihood"][law])
                   for law in NOISE_LAWS if law in result["log_likelihood"]})
    motion["fitted"] = fitted
    return toml_text({"motion": motion}, [
        "Odometry motion model fitted by bayeslog (maximum likelihood, table 5.5).",
        "alpha1..alpha4 as nav2_amcl's alpha1..alpha4 (ROS 1 amcl: odom_alpha1..4): variances",
        "  rot: alpha1 rot^2 + alpha2 trans^2;  trans: alpha3 trans^2 + alpha4 (rot1^2 + rot2^2)",
        "(robot_model_type omni: nav2's omni model, trans: alpha3 trans^2 + alpha4 rot^2,",
        "  strafe: alpha4 rot^2 + alpha5 trans^2, rot: alpha1 rot^2 + alpha2 trans^2)",
    ])


FIT_DIR = "motion_fit"


def write_fit(run: Path, result: dict[str, Any], *, sources: dict[str, str] | None = None) -> Path:
    """RUN/motion_fit/fit.toml (a config section) and fit.json (the whole result), as one folder
    (``motion sample`` owns RUN/motion/); returns the TOML file's path. ``sources``: the folders
    the fit read (:func:`pipeline.store.made_from`)."""
    with stage_dir(run, FIT_DIR, sources=sources) as folder:
        write_text(folder / "fit.toml", motion_toml(result))
        write_json(folder / "fit.json", result)
    return run / FIT_DIR / "fit.toml"
