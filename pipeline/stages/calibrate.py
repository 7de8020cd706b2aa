"""``bayeslog calibrate``: the odometry alphas and both sensor models fitted to a run's scans and
map with no reference poses, into RUN/calibrate/.

Rounds alternate (a) localizing with the current alphas (pipeline.filters.calibration: every scan
an update, a fixed-lag smoother over the particle history), (b) fitting the sensor models (EM for
the beam mixture, maximum likelihood for the likelihood field) at the smoothed poses of the scans
where the filter was confident, and (c) fitting the alphas to the smoothed particle pairs, until
the alphas and sigma_hit stop moving.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from pipeline import __version__
from pipeline.cache import table_cache
from pipeline.config import Config, toml_text
from pipeline.errors import BadInputError
from pipeline.filters.calibration import em_limit, motion_samples, smoothed_pass
from pipeline.filters.mcl import Mcl, MclConfig
from pipeline.motion.fit import fit_odometry_alphas
from pipeline.nav2 import amcl_parameters, write_amcl_yaml
from pipeline.sensors.beam import beam_density
from pipeline.sensors.correlation import effective_beams
from pipeline.sensors.params import BeamParams
from pipeline.stages.filter import mcl_config, start_belief, with_robot_model
from pipeline.stages.map import run_map
from pipeline.stages.sensor import fit_sensor_models
from pipeline.store import load_ingest, made_from, stage_dir, write_json, write_text
from pipeline.timing import PhaseTimer

#: Converged: no alpha is further than this factor from the limit of its EM steps
#: (pipeline.filters.calibration.em_limit), and sigma_hit (the field's and the beam model's)
#: moved by no more than SIGMA_TOLERANCE from one round to the next.
ALPHA_TOLERANCE = 1.1
SIGMA_TOLERANCE = 0.05
#: An EM step of an alpha below this (in log) is Monte Carlo noise, not a trend to extrapolate:
#: alpha1 wanders 0.048-0.056 from round to round about its fixed point on a simulated log.
EM_NOISE = math.log(ALPHA_TOLERANCE) / 2
#: Particles of the later rounds' passes (a fixed count: KLD-sampling would thin the pairs).
E_STEP_PARTICLES = 2000
#: Updates whose pairs the alpha fit needs at least.
MIN_CONFIDENT = 20

Progress = Callable[[int, int, dict[str, Any]], None]


def calibrate_options(conf: dict[str, dict[str, Any]]) -> dict[str, Any] | None:
    """``calibrate``'s keywords but the config (None: ``calibrate.enabled`` is false)."""
    ca = conf["calibrate"]
    return {"rounds": ca["rounds"], "lag": ca["lag"]} if ca["enabled"] else None


def calibrate(
    run: Path,
    conf: Config,
    *,
    rounds: int = 10,
    lag: int = 10,
    max_readings: int = 200_000,
    progress: Progress | None = None,
) -> dict[str, Any]:
    """Calibrate the run's models (``conf``: the effective config, whose filter localizes and whose
    alphas start the rounds); write RUN/calibrate/ (params.toml, meta.json, nav2_amcl.yaml)."""
    timer = PhaseTimer()
    sources = made_from(run, ["ingest", "map"])
    with timer.phase("load"):
        data = load_ingest(run)
    s = data.scans
    if s is None or len(s) == 0:
        raise BadInputError(run / "ingest", None, "the run has no scans to calibrate with")
    ok = np.isfinite(s.odom).all(axis=1)
    if ok.sum() < MIN_CONFIDENT:
        raise BadInputError(run / "ingest", None, f"{int(ok.sum())} scans have odometry; calibrate needs {MIN_CONFIDENT}")
    with timer.phase("load"):
        grid = run_map(run)
    # The filter's own update spacing (filter.update_min_d, update_min_a): the alphas are per update,
    # as the filter and nav2 apply them (over m scans of independent noise a per-scan alpha is m
    # times too large for one update of the whole motion).
    base, robot = with_robot_model(mcl_config(conf), s.odom[ok])
    omni = base.robot_model == "omni"
    fi = conf["filter"]
    pose = None if any(math.isnan(fi[k]) for k in ("x", "y", "theta")) else (fi["x"], fi["y"], fi["theta"])
    alpha: tuple[float, ...] = (*base.alpha, base.alpha5) if omni else base.alpha  # alpha1..4 (and alpha5)
    history: list[dict[str, Any]] = []
    converged = False
    beam_fit = field_fit = None
    n_eff: float | None = None  # what the last round's scans were worth, in independent beams
    start: tuple[int, np.ndarray] | None = None  # (row, smoothed pose) where round 1 was first confident
    chain: list[np.ndarray] = []  # log alphas of the current run of EM steps: its start, then each step's
    tables = table_cache()  # every round's engine reads the range table another round or process cast
    for r in range(rounds):
        t0 = time.perf_counter()
        # No mixture proposal (filter.proposal_ess): the E-step reads each particle and its
        # ancestor as a draw of the motion model weighted by the scans; the proposal's particles
        # have no ancestor, and its weights are not the scan's alone (alpha4 came out 5x the truth).
        # The alphas are what the rounds fit: the filter's own scaling of them (motion.noise_refit)
        # would make the E-step's motion model another than the round's.
        cfg = dataclasses.replace(with_alphas(base, alpha), proposal_ess=0.0, noise_refit=False)
        rows = np.flatnonzero(ok)
        if start is not None and beam_fit is not None and n_eff is not None:
            # Later rounds track from where the first was sure, weighing by the fitted beam model
            # (the scans' generative model: the likelihood field's posterior is off by more than
            # EM can tell from the motion, 2.7 against 1.2 cm on a simulated log), each scan counted
            # as the independent beams its correlation says it is worth (pipeline.sensors.correlation):
            # the E-step needs the model's own posterior. The filter's fixed 12 leaves the motion
            # prior in charge on a simulated log whose beams are independent, and EM keeps the
            # alphas it started from; all beams as independent on the TurtleBot's, whose errors are
            # not, let the scans' errors pass for motion noise (alpha3 0.05 -> 0.31 in 8 rounds).
            cfg = dataclasses.replace(cfg, measurement="beam", beam=beam_fit.params, refit=False,
                                      independent_beams=n_eff,
                                      min_particles=E_STEP_PARTICLES, max_particles=E_STEP_PARTICLES)
            rows = rows[rows >= start[0]]
        with timer.phase("localize"):  # the filter's smoothed pass over the scans (the E-step)
            mcl = Mcl.build(grid, cfg, angles=s.angles, range_max=s.range_max, range_min=s.range_min,
                            mount=s.mount, rng=np.random.default_rng(fi["seed"]), tables=tables)
            if start is None:
                start_belief(mcl, run, s, ok, init=fi["init"], pose=pose, reference=None)
            else:
                mcl.init_pose(start[1], (0.05, 0.05, 0.02))
            sp = smoothed_pass(mcl, s.odom, s.ranges, rows, lag=lag)
        sure = sp.confident & np.isfinite(sp.smoothed).all(axis=1)
        with timer.phase("motion_fit"):
            u, truth, w = motion_samples(sp, s.odom)
        if int(sure.sum()) < MIN_CONFIDENT or w.size == 0:
            raise BadInputError(
                run / "ingest", None,
                f"the filter was confident at {int(sure.sum())} of {sp.rows.shape[0]} updates; calibrate needs "
                f"{MIN_CONFIDENT} (does it localize on this map? try bayeslog filter first)",
            )
        with timer.phase("motion_fit"):
            fit = fit_odometry_alphas(u, truth, noise=cfg.noise, backwards=cfg.backwards, weights=w,
                                      reading_scaled=True, model=cfg.robot_model)
        if start is None:
            first = int(np.argmax(sure))
            start = (int(sp.rows[first]), sp.smoothed[first])
        at = np.full((s.ranges.shape[0], 3), np.nan)
        at[sp.rows[sure]] = sp.smoothed[sure]
        # its phases: ray_cast, beam_em, field_fit (summed over the rounds)
        fits = fit_sensor_models(grid, s, at, sp.rows[sure], max_beams=cfg.max_beams, max_readings=max_readings,
                                 timer=timer)
        beam_fit, field_fit, used = fits.beam, fits.field, fits.rows
        with np.errstate(divide="ignore"):
            per_beam = np.log(beam_density(fits.z, fits.z_exp, s.range_max, beam_fit.params))
        n_eff = effective_beams(np.where(np.isfinite(fits.z), per_beam, np.nan))
        entry = {
            "round": r + 1,
            "alpha": list(fit.alpha),
            "alpha_before": list(alpha),
            "beam": dataclasses.asdict(beam_fit.params),
            "field": {"z_hit": field_fit.params.z_hit, "z_rand": field_fit.params.z_rand,
                      "sigma_hit": field_fit.params.sigma_hit},
            "log_likelihood": float(np.sum(sp.log_likelihood[np.isfinite(sp.log_likelihood)])),
            "beam_agreement": float(np.nanmedian(sp.agreement)) if np.isfinite(sp.agreement).any() else None,
            "independent_beams": n_eff,
            "independent_beams_used": cfg.independent_beams or None,
            "confident_scans": int(sure.sum()),
            "scans": int(sp.rows.shape[0]),
            "lost": sp.lost,
            "motion_samples": int(w.size),
            "sensor_scans": int(used.shape[0]),
            "seconds": time.perf_counter() - t0,
        }
        # The rounds after the first share one E-step (the fitted beam model): every two of their
        # EM steps, the sequence's geometric limit (em_limit) is where the next round starts, and
        # convergence is judged by the distance to that limit: one round's move alone hides the
        # creep (alpha2 moved 7 % in round 9 of a simulated log and was still 20 % above the truth).
        log_fit = np.log(np.maximum(fit.alpha, 1e-12))
        if r > 0:
            chain = chain or [np.log(np.maximum(alpha, 1e-12))]
            chain.append(log_fit)
        entry["limit"] = None
        if len(chain) == 3:
            limit, distance = em_limit(*chain, noise=EM_NOISE)
            chain = []
            alpha = tuple(float(a) for a in np.exp(limit))
            entry["limit"] = list(alpha)
            moved: float | None = float(distance.max())
        else:
            alpha = fit.alpha
            moved = None
        history.append(entry)
        sigma_moved = _sigma_change(history)
        if progress is not None:
            progress(r + 1, rounds, entry)
        if moved is not None and moved < math.log(ALPHA_TOLERANCE) and sigma_moved < SIGMA_TOLERANCE:
            converged = True
            break
    assert beam_fit is not None and field_fit is not None
    final = history[-1]
    result = {
        "motion": {**{f"alpha{i + 1}": a for i, a in enumerate(alpha)}, "noise": base.noise,
                   "backwards": base.backwards, **({"robot_model_type": "omni"} if omni else {})},
        "sensor": {**final["beam"], **{f"field_{k}": v for k, v in final["field"].items()}},
    }
    meta = {
        "stage": "calibrate",
        "version": __version__,
        "converged": converged,
        "rounds": history,
        "result": result,
        "seed": fi["seed"],
        "init": fi["init"],
        "lag": lag,
        "robot_model": robot,
        "warnings": beam_fit.at_bounds,
    }
    cfg = dataclasses.replace(
        with_alphas(base, alpha),
        field=dataclasses.replace(base.field, sigma_hit=field_fit.params.sigma_hit, z_hit=field_fit.params.z_hit,
                                  z_rand=field_fit.params.z_rand),
        beam=BeamParams(**final["beam"]),
    )
    with stage_dir(run, "calibrate", sources=sources) as folder:
        with timer.phase("write"):
            write_text(folder / "params.toml", params_toml(result, meta))
            write_amcl_yaml(folder / "nav2_amcl.yaml", amcl_parameters(cfg), comments=[
                f"nav2_amcl parameters calibrated by bayeslog calibrate (no reference poses): alpha1..alpha{len(alpha)}",
                "from the filter's smoothed particle pairs, the sensor models at its confident poses",
                f"({len(history)} rounds, {'converged' if converged else 'NOT converged'}; RUN/calibrate/meta.json).",
            ])
        meta["timings"] = timer.timings()
        write_json(folder / "meta.json", meta)
    return meta


def with_alphas(cfg: MclConfig, alpha: tuple[float, ...]) -> MclConfig:
    """``cfg`` with alpha1..alpha4 (and alpha5, for the omni model) from ``alpha``."""
    a1, a2, a3, a4 = alpha[:4]
    return dataclasses.replace(cfg, alpha=(a1, a2, a3, a4), alpha5=alpha[4] if len(alpha) > 4 else cfg.alpha5)


def _sigma_change(history: list[dict[str, Any]]) -> float:
    """The largest relative change of the two sigma_hit between the last two rounds (inf: one round)."""
    if len(history) < 2:
        return math.inf
    a, b = history[-2], history[-1]
    return max(abs(b["field"]["sigma_hit"] / a["field"]["sigma_hit"] - 1),
               abs(b["beam"]["sigma_hit"] / a["beam"]["sigma_hit"] - 1))


def params_toml(result: dict[str, Any], meta: dict[str, Any]) -> str:
    """RUN/calibrate/params.toml: a config file of the usual form (``--config`` takes it)."""
    last = meta["rounds"][-1]
    return toml_text({"motion": result["motion"], "sensor": result["sensor"]}, [
        "Calibrated by bayeslog calibrate without reference poses: alpha1..alpha4 (alpha5: omni; nav2's names) by EM over",
        "the filter's fixed-lag smoothed particle pairs, per scan; the beam model (EM, table 6.2) and the",
        "likelihood field (field_*, maximum likelihood) at its poses where it was confident.",
        f"{len(meta['rounds'])} rounds, {'converged' if meta['converged'] else 'NOT converged'}; last round: "
        f"log-likelihood {last['log_likelihood']:.1f}, beam agreement {last['beam_agreement']:.3f}.",
    ])
