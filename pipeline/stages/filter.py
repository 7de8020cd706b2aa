"""``bayeslog filter``: Monte Carlo localization over a run's scans, on the run's map."""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from pipeline import __version__
from pipeline.cache import table_cache
from pipeline.errors import BadConfigError, BadInputError, DivergedError
from pipeline.filters.backward import (
    replace_rows,
    retrace_backward,
    scan_scores,
    trace_alternatives,
)
from pipeline.filters.driver import Estimate, Events, Track, drive, jumps, retrace
from pipeline.filters.mcl import HYPOTHESIS_SEPARATION, HYPOTHESIS_SWITCH, Mcl, MclConfig
from pipeline.filters.placement import PlaceCheck, check_place, place_evidence, stretch_alternatives
from pipeline.filters.reverse import (
    AGREE_M,
    AGREE_RAD,
    MIN_UPDATES,
    Verdict,
    apart_near,
    compare_passes,
)
from pipeline.filters.smoothing import FixedLagSmoother, decided_by_lag
from pipeline.filters.two_filter import fuse_passes
from pipeline.geometry import compose, interpolate_poses, relative, wrap_angle
from pipeline.maps.grid import free_mask, world_to_cell
from pipeline.motion.omni import ROBOT_MODEL_TYPES, choose_robot_model
from pipeline.nav2 import amcl_parameters, write_amcl_yaml
from pipeline.sensors.params import FieldParams
from pipeline.stages.map import run_map
from pipeline.store import (
    load_ingest,
    made_from,
    read_tum,
    stage_dir,
    write_json,
    write_table,
    write_tum,
)
from pipeline.timing import PhaseTimer
from pipeline.types import GridMap, Poses, Scans

INITS = ("global", "pose", "reference")


def _start_pose(
    run: Path, init: str, pose: tuple[float, float, float] | None, reference: str | None
) -> tuple[np.ndarray, float | None] | None:
    """The start's pose and, for a reference pose, its time (None: a global start)."""
    if init == "global":
        return None
    if init == "pose":
        if pose is None:
            raise BadConfigError("--init pose needs --x, --y and --theta")
        return np.asarray(pose, dtype=np.float64), None
    # reference: the run's own reference poses, a TUM file, or a log with corrected poses
    if reference in (None, "reference"):
        data = load_ingest(run)
        if data.reference is None:
            raise BadInputError(
                run / "ingest", None, "--init reference: the run has no reference poses; give --reference"
            )
        ref = data.reference
    elif str(reference).endswith(".tum") or str(reference).endswith(".txt"):
        ref = read_tum(Path(str(reference)))
    else:
        from pipeline.sources.base import ReadOptions
        from pipeline.stages.ingest import read_log

        loaded = read_log(Path(str(reference)), options=ReadOptions(reference_from_laser=True))
        if loaded.data.reference is None:
            raise BadInputError(reference, None, "holds no reference poses")
        ref = loaded.data.reference
    return np.array([ref.x[0], ref.y[0], ref.theta[0]]), float(ref.t[0])


def initial_pose(
    run: Path, scans: Any, ok: Any, grid: Any, *, init: str, pose: tuple[float, float, float] | None,
    reference: str | None,
) -> np.ndarray | None:
    """Where a pose start puts the robot at the first scan with odometry (None: a global start):
    the given pose, or the reference's first pose carried to that scan by odometry (the reference
    starts at its own time); a BadConfigError for a pose off the map or in a wall."""
    s = scans
    start = _start_pose(run, init, pose, reference)
    if start is None:
        return None
    p0, t_ref = start
    first = int(np.argmax(ok))
    if t_ref is not None:
        k = int(np.argmin(np.abs(s.t - t_ref)))
        if ok[k] and ok[first]:
            p0 = compose(p0, relative(s.odom[k], s.odom[first]))
    r, c = world_to_cell(grid, p0[None, :2])
    inside = 0 <= r[0] < grid.height and 0 <= c[0] < grid.width
    if not inside or not free_mask(grid, 0.5)[r[0], c[0]]:
        raise BadConfigError(f"initial pose ({p0[0]:.3f}, {p0[1]:.3f}) is outside the map or inside a wall")
    return np.asarray(p0, dtype=np.float64)


def _filter_inputs(run: Path, init: str) -> tuple[GridMap, Scans, np.ndarray, dict[str, str]]:
    """What either filter reads: the run's map, its scans, which scans have an odometry pose
    (errors naming what is missing), and the identities of the folders they came from."""
    if init not in INITS:
        raise BadConfigError(f"--init {init}: expected one of {', '.join(INITS)}")
    sources = made_from(run, ["ingest", "map"])
    grid = run_map(run)
    s = load_ingest(run).scans
    if s is None or len(s) == 0:
        raise BadInputError(run / "ingest", None, "the run has no scans to filter")
    ok = np.asarray(np.isfinite(s.odom).all(axis=1), dtype=bool)
    if ok.sum() < 1:
        raise BadInputError(run / "ingest", None, "no scan has an odometry pose; the filter needs odometry")
    return grid, s, ok, sources


def _write_trajectory(folder: Path, cols: dict[str, Any]) -> None:
    """trajectory.parquet (every column) and trajectory.tum (the poses) into the filter's folder."""
    write_table(folder / "trajectory.parquet", cols)
    write_tum(folder / "trajectory.tum", Poses(cols["t"], cols["x"], cols["y"], cols["theta"]))


def _track_columns(t: np.ndarray, track: Track) -> dict[str, Any]:
    """trajectory.parquet's t, x, y, theta and 3 x 3 covariance (cov_xx ... cov_tt) of a driven log."""
    cols: dict[str, Any] = {"t": np.asarray(t, dtype=np.float64), "x": track.poses[:, 0], "y": track.poses[:, 1],
                            "theta": track.poses[:, 2]}
    cov = track.covariances().reshape(-1, 9)
    for j, name in enumerate(f"cov_{p}{q}" for p in "xyt" for q in "xyt"):
        cols[name] = cov[:, j]
    return cols


def with_robot_model(cfg: MclConfig, odom: Any) -> tuple[MclConfig, dict[str, Any]]:
    """``cfg`` with ``auto`` resolved from the log's odometry poses (N, 3), and what was
    found (for meta.json): the model and the odometry's sideways share of its translation."""
    import dataclasses

    model, share = choose_robot_model(cfg.robot_model, odom)
    info = {"robot_model_type": model, "chosen": cfg.robot_model == "auto", "lateral_share": round(share, 4)}
    return dataclasses.replace(cfg, robot_model=model), info


def start_belief(
    mcl: Mcl, run: Path, scans: Any, ok: Any, *, init: str, pose: tuple[float, float, float] | None,
    reference: str | None,
) -> bool:
    """The filter's first belief: a global start (``mcl.cfg.global_init``) or a pose's. True for a
    global start."""
    start = initial_pose(run, scans, ok, mcl.grid, init=init, pose=pose, reference=reference)
    if start is None:
        start_global(mcl, scans.ranges[int(np.argmax(ok))])
        return True
    mcl.init_pose(start)
    return False


def start_global(mcl: Mcl, ranges: np.ndarray) -> None:
    """A global start (``mcl.cfg.global_init``) at the scan ``ranges``."""
    if mcl.cfg.global_init == "beam":
        mcl.init_global_beam(ranges)
    else:
        mcl.init_global()


@dataclasses.dataclass
class _Pass:
    """One localization driven over the log's scans, decided offline: its track (poses replaced by
    the place the end decided), events, the row of each update, the smoothed pose by update, and
    what the offline decision changed (at_end: the odds of a hypothesis that took over at the end;
    retraced: the updates given another place's pose, start: of them, a global start's; rows: the
    rows that changed; undecided: the rows whose pose is still the heaviest of the places a global
    start held then, scan by scan, no place's line; held: the rows where it held them and the row
    that decided, whatever replaced them since)."""

    track: Track
    events: Events
    update_rows: list[int]
    smoothed: dict[int, np.ndarray]
    at_end: float | None
    retraced: int
    start: int
    rows: int
    undecided: np.ndarray
    held: np.ndarray


def _localize(mcl: Mcl, s: Scans, scans: np.ndarray, *, smoother_lag: int, retrace_place: bool,
              observers: list[Callable[[int, int, Estimate], None]] | None = None) -> _Pass:
    """Drive ``mcl`` (its belief set) over ``scans`` (indices into ``s``, in the order to step them);
    with ``retrace_place``, the place likeliest at the end is the answer, traced back."""
    events = Events.empty()
    smoother = FixedLagSmoother(smoother_lag) if smoother_lag > 0 else None
    update_rows: list[int] = []  # the row of each update
    smoothed: dict[int, np.ndarray] = {}  # update -> smoothed pose
    holding = np.zeros(scans.shape[0], dtype=bool)  # each row: a global start still holding every place

    def smooth(row: int, scan: int, est: Estimate) -> None:
        holding[row] = bool(mcl.hold)
        if est.updated and smoother is not None and mcl.last_update is not None:
            update_rows.append(row)
            smoothed.update(smoother.push(*mcl.last_update))

    track = drive(mcl, s.odom, s.ranges, scans, observers=[events, smooth, *(observers or [])])
    if smoother is not None:
        smoothed.update(smoother.flush())
    # offline, the answer is the place likeliest at the end, even short of the margin an
    # online switch waits for
    at_end = mcl.decide_at_end() if retrace_place else None
    # a hypothesis that took over late was the place all along: its poses replace the
    # tracked set's before then (and the smoother's, which followed the tracked set)
    retraced = mcl.retraced() if retrace_place else {}
    # while a global start held several places, the filter's pose was the heaviest one's
    # then; the smoother's, from a set that had decided, is the place the log decided
    start = [] if not retrace_place else [
        k for k in decided_by_lag(holding[update_rows].tolist(), smoother_lag)
        if k in smoothed and k not in retraced and np.isfinite(smoothed[k]).all()]
    retraced.update({k: (smoothed[k], track.estimates[update_rows[k]].cov) for k in start})
    rows = retrace(track, s.odom, scans, retraced)
    smoothed.update({k: pose for k, (pose, _) in retraced.items()})
    # the row that decided is the start's too: its pose is the mean of the whole set, which still
    # holds the other places' last particles (robotdata1 from 100 seed 1: 1.3 m off, the next row back)
    held = holding.copy()
    held[1:] |= holding[:-1]
    holding[rows] = False  # a place's line now, not the heaviest of the places held
    return _Pass(track, events, update_rows, smoothed, at_end, len(retraced), len(start), len(rows), holding, held)


def run_filter(
    run: Path,
    *,
    cfg: MclConfig | None = None,
    seed: int = 0,
    init: str = "global",
    pose: tuple[float, float, float] | None = None,
    reference: str | None = None,
    every: int = 10,
    fail_on_divergence: bool = False,
    smoother_lag: int = 10,
    retrace_place: bool = True,
    reverse_pass: bool = True,
    place_check: bool = True,
    stretch_check: bool = True,
    jump_check: bool = True,
    two_filter: bool = False,
    progress: Callable[[int, int], None] | None = None,
) -> dict[str, Any]:
    """Filter every scan of the run; write RUN/filter/ (with ``smoother_lag`` > 0 also the
    fixed-lag smoothed trajectory, smoothed.parquet and smoothed.tum). ``progress``: called
    after each scan with (scans done, scans in all)."""
    timer = PhaseTimer()
    cfg = cfg or MclConfig()
    if every < 1:
        raise BadConfigError(f"--every {every}: must be at least 1")
    with timer.phase("load"):
        grid, s, ok, sources = _filter_inputs(run, init)
    with timer.phase("setup"):  # the engine built (likelihood field, ray caster) and its first belief
        cfg, robot = with_robot_model(cfg, s.odom[ok])
        rng = np.random.default_rng(seed)
        mcl = Mcl.build(grid, cfg, angles=s.angles, range_max=s.range_max, range_min=s.range_min, mount=s.mount,
                        rng=rng, tables=table_cache())
        global_start = start_belief(mcl, run, s, ok, init=init, pose=pose, reference=reference)
    kept: list[tuple[int, np.ndarray, np.ndarray]] = []
    proposals = 0  # updates that drew from the mixture proposal (filter.proposal_ess)

    def observe(row: int, scan: int, est: Estimate) -> None:
        nonlocal proposals
        if est.updated:
            proposals += mcl.proposed > 0
        if (row + 1) % every == 1 or every == 1:
            kept.append((row, mcl.particles.copy(), np.exp(mcl.logw)))
        if progress is not None:
            progress(row + 1, n_scans)

    n_scans = int(ok.sum())
    scans = np.flatnonzero(ok)

    # what a global start's scoring put in the engine's phases is setup's
    engine_s, engine_n = dict(mcl.timings), dict(mcl.work)
    with timer.phase("steps"):
        fwd = _localize(mcl, s, scans, smoother_lag=smoother_lag, retrace_place=retrace_place, observers=[observe])
    track, events, smoothed, update_rows = fwd.track, fwd.events, fwd.smoothed, fwd.update_rows
    # the forward pass's own position uncertainty at each row (the offline passes replace rows' covariances)
    settling = JUMP_SIGMAS * track.position_spread()
    back = None
    replaced = np.zeros(scans.shape[0], dtype=bool)  # the rows a backward pass replaced
    if retrace_place and events.relocalized:
        with timer.phase("backward"):
            back = retrace_backward(mcl, track, s.odom, s.ranges, scans, events.relocalized)
        if back["scans"]:
            replaced[int(np.searchsorted(scans, back["from_scan"])):int(np.searchsorted(scans, back["to_scan"])) + 1] = True
    traced: list[dict[str, Any]] = []
    if retrace_place and any(h.log_odds >= AMBIGUOUS_LOG_ODDS for h in mcl.others):
        with timer.phase("backward"):
            traced = trace_alternatives(mcl, track, s.odom, s.ranges, scans,
                                        min_log_odds=AMBIGUOUS_LOG_ODDS)
        if any(a["taken"] for a in traced):
            replaced[:] = True
    reverse: dict[str, Any] | None = None
    from_end: ReversePass | None = None
    if retrace_place and global_start and reverse_pass:
        with timer.phase("reverse"):
            from_end = localize_from_end(mcl, track, s, scans, seed=seed, smoother_lag=smoother_lag,
                                         undecided=fwd.undecided)
        verdict = from_end.verdict
        reverse = {**verdict.as_dict(scans), "scans": [int(scans[0]), int(scans[-1])]}
        replaced |= verdict.rows(scans.shape[0])
    place: dict[str, Any] | None = None
    if global_start and place_check:
        with timer.phase("place_check"):
            place = settle_place(mcl, track, s, scans, seed=seed, smoother_lag=smoother_lag)
        if place["moved"]:
            replaced[:] = True
    stretches: dict[str, Any] | None = None
    if retrace_place and global_start and stretch_check:
        with timer.phase("stretch_check"):
            stretches, moved = settle_stretches(mcl, track, s, scans, seed=seed)
        replaced |= moved
    jumped: dict[str, Any] | None = None
    if retrace_place and jump_check:
        with timer.phase("jump_check"):
            jumped, moved = settle_jumps(mcl, track, s, scans, seed=seed, skip=fwd.held, spread=settling)
        replaced |= moved
    if from_end is not None and reverse is not None and two_filter:
        with timer.phase("two_filter"):
            fusion = fuse_passes(track.poses, track.covariances(), from_end.poses, from_end.covs)
            # the rows that are the reverse pass's own poses already stay as they are
            rows = np.flatnonzero(fusion.fused & ~from_end.verdict.rows(scans.shape[0]))
            replace_rows(track, fusion.poses, fusion.covs, rows)
        reverse["fused_scans"] = int(rows.shape[0])
    # the smoother followed the forward place there: its poses are the backward one's
    smoothed.update({k: track.poses[r].copy() for k, r in enumerate(update_rows) if replaced[r]})
    # the steps as the engine timed them, and the rest of each step (the driver, the observers, the
    # smoother, the other hypotheses' weights)
    filter_s = timer.phases.pop("steps")
    for name, seconds in mcl.timings.items():
        timer.add(name, seconds - engine_s.get(name, 0.0))
    timer.add("step_rest", max(0.0, filter_s - sum(timer.phases[k] for k in mcl.timings)))
    n = {k: v - engine_n.get(k, 0) for k, v in mcl.work.items()}
    timer.work("motion", "rng", 3 * n["motion"])  # three noise draws a particle moved
    timer.work("measurement", "gather" if cfg.measurement == "field" else "ray", n["measurement"])
    est = track.estimates
    cols = _track_columns(s.t[ok], track)
    cols.update(
        {
            "n_particles": np.array([e.n_particles for e in est], dtype=np.int64),
            "ess": np.array([e.ess for e in est], dtype=np.float64),
            "log_likelihood": np.array([e.log_likelihood for e in est], dtype=np.float64),
            "resampled": np.array([e.resampled for e in est], dtype=bool),
            "updated": track.updated(),
        }
    )
    lost_at = events.lost
    meta = {
        "stage": "filter",
        "version": __version__,
        "method": "mcl",
        "seed": seed,
        "init": init,
        "config": {k: (list(v) if isinstance(v, tuple) else v) for k, v in cfg.__dict__.items()},
        # motion.robot_model_type: the odometry model, and the sideways share that chose it
        "robot_model": robot,
        "counts": {
            "scans": int(ok.sum()),
            "updates": int(cols["updated"].sum()),
            "resamples": int(cols["resampled"].sum()),
            # a scan far sharper than the motion noise: particles drawn around its peak too
            "proposal_updates": proposals,
            "scans_without_odometry": int((~ok).sum()),
        },
        # Lost: the reference-free test fired and the trajectory keeps it (lost_kept); set below
        "diverged": False,
        "diverged_at_scan": lost_at[0] if lost_at else None,
        "lost_at_scans": lost_at,
        "relocalized_at_scans": events.relocalized,
        # the agreement dropped there, but no other place explained the scan clearly better
        "doubted_at_scans": events.doubted,
        # another place's scans' evidence overtook the tracked one's, and it took over
        "switched_at_scans": events.switched,
        # the log odds of the hypothesis that was likelier than the tracked set at the end and
        # took over then (None: the tracked set was the likeliest)
        "switched_at_end": fwd.at_end,
        # the updates whose pose is not the tracked set's but, traced back from the place tracked
        # at the end, another hypothesis's (the trajectory is the place the whole log decided)
        # (of them, those of an undecided global start, at the smoother's pose from the set that
        # had decided: start_updates)
        "retraced": {"updates": fwd.retraced, "scans": fwd.rows, "start_updates": fwd.start},
        # after a re-localization, the end's belief tracked back in time (filters.backward; from:
        # "end", or the scan a tracker from the re-localized place started at when the end's was lost
        # before reaching the re-localization): how far it reached (first_scan; lost: it found itself
        # lost there, the robot was carried), and the scans where its trajectory replaced the filter's
        # (from_scan, to_scan, scans; gain: the scans' log-likelihood it gained). None: no
        # re-localization, or retrace off
        "retraced_back": back,
        # offline, after a global start, the log localized again from its end backwards
        # (filters.reverse): the median distance of the two trajectories [m], the scans'
        # log-likelihood the reverse one gains over the log, whether it lost track, agrees (the
        # median under 0.5 m); stretches: where the two are at two places, taken: of them, those
        # the reverse one replaced (scan ranges, first and last), taken_undecided: of them, those
        # in the forward pass's undecided global start (its pose there the likeliest of the places it
        # held, scan by scan: the reverse line of the place it decided on is taken whatever the
        # scores), taken_gain: what the others gained; undecided: apart over the log and about as
        # likely; opening: the first and last scan of the log's opening rows taken from the reverse one
        # because the forward set still spread over places there (unsettled_opening; None: none);
        # scans: the log's first and last; fused_scans: the rows where the two passes were one place
        # and the pose is their fusion (filter.two_filter, pipeline.filters.two_filter).
        # None: a pose start, or filter.reverse_pass / filter.retrace off
        "reverse_pass": reverse,
        # offline, after a global start, the trajectory as it stands moved rigidly over the whole map
        # (filters.placement): score, its scans' log-likelihood at its place (weighted as the updates
        # weigh them); elsewhere, the best placement at least a hypothesis's separation away (the
        # middle pose moved there, its score, how far it moved and turned); margin, ours less that;
        # points, the scan endpoints scored; tracked: the placements within RETRACK_MARGIN of ours (at
        # most MAX_TRACKED, best first), the log tracked again from each (from: the pose at_scan it
        # started from, both ways; moved_m: how far that is from ours there; gain: the scans'
        # log-likelihood that trajectory gains on ours tracked again the same way, by the best of its
        # TRACKS_PER_PLACE tracks (by the configured field); beam_gain: the same tracks' gain by the
        # beam model; evidence: the two together, each in units of its tracker's noise (place_evidence);
        # tracks: each track's gain, ours_tracks: ours' tracks' (how far one place's tracks differ is
        # the tracker's own noise in the gain), beam_tracks and beam_ours_tracks by the beam model;
        # lost; ours_lost: ours tracked again lost track too (then a place that lost it may be taken);
        # taken: the one taken), [] when none came that near;
        # moved: the tracked placements that were taken (they never lost track, or ours did too, and their
        # evidence was above 1: the trajectory is the last one's, the check above its); decided: no
        # placement within RETRACK_MARGIN, or each one tracked again lost track or has evidence below
        # -1. None: a pose start, or filter.place_check off
        "place_check": place,
        # stretches moved near where they were, tracked again (None: a pose start, or off)
        "stretch_check": stretches,
        # the jumps of the trajectory as it stood after the checks above, tracked across from either
        # side (jumps: how many, tried: the first MAX_JUMPS, each side's track as the stretch check's;
        # taken: the side whose line replaced the rows; None: none). None: filter.jump_check or retrace off
        "jump_check": jumped,
        # the other places still kept at the end (filter.hypotheses), likeliest first: log odds
        # against the estimate's place (0: as likely)
        # (traced_back: one as likely as the estimate's, within AMBIGUOUS_LOG_ODDS, tracked back over
        # the log: lost going back, and the scans' log-likelihood its trajectory gains on the
        # filter's over the scans it reached; taken: it gained more than HYPOTHESIS_SWITCH, and
        # the trajectory is its)
        "other_hypotheses": [
            {**dict(zip(("x", "y", "theta"), map(float, h.centre()), strict=True)), "log_odds": float(h.log_odds),
             **({"traced_back": traced[k]} if k < len(traced) else {})}
            for k, h in enumerate(sorted(mcl.others, key=lambda h: -h.log_odds))
        ],
        "agreement": _agreement_summary(events.agreement),
        "collapse": collapse_summary(cols["ess"], cols["n_particles"], track.covariances(), cols["updated"]),
        # sensor.field_refit: the field's mixture from each update on (the configured one again
        # at a global start); the last is what the filter ended with
        "field_refits": [{"update": u, "sigma_hit": sg, "z_hit": zh} for u, sg, zh in mcl.fits],
        # motion.noise_refit: the scale on the configured alphas' variances over the forward pass's updates
        "motion_noise": _noise_summary(mcl.noise_scales),
        # where the trajectory written jumps against its odometry, after the global start decided
        # (filters.driver.jumps, beyond JUMP_M and JUMP_SIGMAS of the forward pass's uncertainty):
        # the scan, how far [m], and how far the odometry moved
        "jumps": [{"scan": int(scans[k]), "jump_m": j, "odometry_m": m}
                  for k, j, m in jumps(track.poses, s.odom[scans], beyond=JUMP_M, skip=fwd.held, spread=settling)],
    }
    meta["diverged"] = bool(lost_kept(meta))
    timer.lap("summary")  # the trajectory's columns and the meta since the steps
    with stage_dir(run, "filter", sources=sources) as folder:
        with timer.phase("write"):
            _write_trajectory(folder, cols)
            step = np.concatenate([np.full(p.shape[0], k, dtype=np.int64) for k, p, _ in kept])
            pp = np.concatenate([p for _, p, _ in kept])
            ww = np.concatenate([w for _, _, w in kept])
            write_table(
                folder / "particles.parquet",
                {"step": step, "x": pp[:, 0], "y": pp[:, 1], "theta": pp[:, 2], "weight": ww},
            )
            write_amcl_yaml(folder / "nav2_amcl.yaml", amcl_parameters(cfg), comments=nav2_comments(mcl.fits))
            if smoother_lag > 0:
                sm = smoothed_trajectory(cols["t"], s.odom[ok], update_rows, smoothed)
                write_table(folder / "smoothed.parquet", {"t": cols["t"], "x": sm[:, 0], "y": sm[:, 1], "theta": sm[:, 2]})
                write_tum(folder / "smoothed.tum", Poses(cols["t"], sm[:, 0], sm[:, 1], sm[:, 2]))
        # phases_s: load, setup, the engine's motion / measurement / resampling, step_rest, summary, write
        meta["timings"] = timer.timings(
            filter_s=filter_s, per_update_ms=1e3 * filter_s / max(1, int(cols["updated"].sum()))
        )
        # what the CLI says on stderr, for scripts: warnings put the result in doubt, notes do not
        warnings = filter_warnings(meta)
        meta["warnings"], meta["notes"] = warnings, filter_notes(meta)
        write_json(folder / "meta.json", meta)
    if fail_on_divergence and meta["diverged"]:
        raise DivergedError(f"{run / 'filter'}: the {divergence(meta)} (outputs written)")
    return meta


def _noise_summary(scales: list[float]) -> dict[str, Any]:
    """What the forward pass's motion noise was, as a scale on the configured alphas (1: as configured)."""
    k = np.asarray(scales, dtype=np.float64)
    if not k.size:
        return {"updates": 0}
    return {"updates": int(k.size), "scaled_updates": int(np.sum(k < 1.0)), "median_scale": float(np.median(k)),
            "min_scale": float(k.min()), "final_scale": float(k[-1])}


class ReversePass(NamedTuple):
    """The pass from the end: its verdict on the forward pass, and its own poses and covariances
    by row (in the forward pass's row order)."""

    verdict: Verdict
    poses: np.ndarray
    covs: np.ndarray


def localize_from_end(mcl: Mcl, track: Track, s: Scans, scans: np.ndarray, *, seed: int,
                      smoother_lag: int, undecided: np.ndarray) -> ReversePass:
    """Offline, after a global start: the log localized again from its last scan backwards by a
    fresh engine of ``mcl``'s map and models (:mod:`pipeline.filters.reverse`), and its trajectory
    compared with ``track``'s, which takes it in the stretches where it is the log's answer
    (``undecided``: the rows where ``track``'s global start still held every place)."""
    rev = mcl.twin(np.random.default_rng([seed, 1]))  # its own stream: the forward pass's stays as it was
    order = scans[::-1]
    start_global(rev, s.ranges[order[0]])
    back = _localize(rev, s, order, smoother_lag=smoother_lag, retrace_place=True)
    poses = back.track.poses[::-1].copy()
    covs = back.track.covariances()[::-1]
    updated = track.updated()
    rows = np.flatnonzero(updated)
    ours, theirs = scan_scores(mcl, np.stack([track.poses, poses]), s.ranges, scans, rows)
    verdict = compare_passes(track.poses, poses, ours, theirs, updated, reverse_lost=bool(back.events.lost),
                             forward_undecided=undecided, reverse_undecided=back.undecided[::-1],
                             forward_spread=track.position_spread(),
                             reverse_spread=np.sqrt(covs[:, 0, 0] + covs[:, 1, 1]))
    replace_rows(track, poses, covs, np.flatnonzero(verdict.rows(len(track.estimates))))
    return ReversePass(verdict, poses, covs)


#: A placement elsewhere within this of ours (weighted nats) is tracked again before our place counts
#: as decided: the rigid move is a lower bound on the other place, and a trajectory tracked at its own
#: place fits it better than its shape moved elsewhere does (robotdata3 from 850, tracked at the place
#: driving the corridor the other way: its shape moved to the truth fits 15-32 nats worse than it, where
#: the truth tracked fits within 10).
RETRACK_MARGIN = 5 * HYPOTHESIS_SWITCH
#: At most this many moves to a placement elsewhere (each checked in turn).
MAX_MOVES = 2
#: At most this many placements within RETRACK_MARGIN tracked again at each check, best first: the
#: best rigid placement is not always the best place tracked (robotdata3 from 850 seed 2, moved to the
#: place driving the corridor the other way: the truth is its third placement, at -17.6, behind one
#: 1.6 m along the corridor at -14.8 that tracked again explains the log as well as ours).
MAX_TRACKED = 3


def settle_place(mcl: Mcl, track: Track, s: Scans, scans: np.ndarray, *, seed: int,
                 smoother_lag: int) -> dict[str, Any]:
    """Offline, after a global start: the trajectory checked over the whole map
    (:func:`pipeline.filters.placement.check_place`); the placements elsewhere within RETRACK_MARGIN of
    it (at most MAX_TRACKED) are tracked again (:func:`localize_at_placements`), and the one with the
    most evidence is taken if it beats ours (:func:`pipeline.filters.placement.place_evidence` above 1:
    the field and the beam model together; ``track`` replaced), the new place checked in turn; after
    MAX_MOVES moves, a placement still within the margin leaves the place not decided (it was not
    tried). What it found, for meta.json."""
    rows = np.flatnonzero(track.updated())
    moves: list[dict[str, Any]] = []
    judge: Mcl | None = None
    while True:
        check = check_place(mcl, track.poses, s.ranges, scans, rows)
        near = [o for o in check.others if o[1] > check.score - RETRACK_MARGIN]
        tracked: list[dict[str, Any]] = []
        if not near:
            decided = check.decided
            break
        if len(moves) >= MAX_MOVES:  # a place within the margin is left untried: not decided
            decided = False
            break
        judge = judge or beam_judge(mcl)  # built once, its ray caster with it
        tracked = localize_at_placements(mcl, track, s, scans, check, [pose for pose, _ in near[:MAX_TRACKED]],
                                         stream=[seed, 2 + 4 * len(moves)], smoother_lag=smoother_lag, judge=judge)
        taken = [t for t in tracked if t["taken"]]
        if not taken:  # decided if each tracked again lost track or explains the log clearly worse
            decided = all((t["lost"] and not t["ours_lost"]) or t["evidence"] < -1.0 for t in tracked)
            break
        moves.append(taken[0])
    return {**check.as_dict(), "decided": bool(decided), "tracked": tracked, "moved": moves}


def track_both_ways(mcl: Mcl, s: Scans, scans: np.ndarray, row: int, pose: np.ndarray, *, stream: list[int],
                    smoother_lag: int) -> tuple[np.ndarray, np.ndarray, bool]:
    """The log tracked from ``pose`` at ``row``, forward to the end and back to the start, by fresh
    engines of ``mcl``'s map and models (random streams ``stream`` and the next): a pose and a
    covariance per row, and whether either lost track."""
    fwd = mcl.twin(np.random.default_rng(stream))
    bwd = mcl.twin(np.random.default_rng([*stream[:-1], stream[-1] + 1]))
    fwd.init_pose(pose)
    bwd.init_pose(pose)
    ahead = _localize(fwd, s, scans[row:], smoother_lag=smoother_lag, retrace_place=True)
    behind = _localize(bwd, s, scans[:row + 1][::-1], smoother_lag=smoother_lag, retrace_place=True)
    poses = np.concatenate([behind.track.poses[::-1][:-1], ahead.track.poses])
    covs = np.concatenate([behind.track.covariances()[::-1][:-1], ahead.track.covariances()])
    return poses, covs, bool(ahead.events.lost or behind.events.lost)


#: Each place is tracked again this many times (random streams apart), and its best track counts: a
#: track that lags or loses a stretch only loses nats, so the best of a few is the place's score with
#: less of the tracker's own noise (robotdata3 from 850: the right place tracked again scored +24 over
#: the wrong one in one run, where the final trajectories differ by about +114).
TRACKS_PER_PLACE = 2


@dataclasses.dataclass(frozen=True)
class PlaceTrack:
    """A place tracked again (:func:`best_track`): its best track's poses, covariances and whether it
    lost track; that track's score by the configured field and by the beam model, and every track's
    (how far one place's tracks differ is the tracker's own noise in a comparison)."""

    score: float
    poses: np.ndarray
    covs: np.ndarray
    lost: bool
    scores: list[float]
    beam: float
    beam_scores: list[float]


def best_track(mcl: Mcl, s: Scans, scans: np.ndarray, row: int, pose: np.ndarray, rows: np.ndarray, *,
               stream: list[int], smoother_lag: int, judge: Mcl) -> PlaceTrack:
    """Of TRACKS_PER_PLACE tracks of the log from ``pose`` at ``row`` (:func:`track_both_ways`, the first
    on ``stream``), the one whose poses explain the scans of ``rows`` best by ``mcl``'s field, of those
    that never lost track if any did not; each also scored by ``judge`` (an engine weighing by the
    beam model)."""
    # later tracks on ``stream`` + [101], + [102] ...: a place's own streams end in 2k, or 2k + 1 for
    # its backward track (k < MAX_TRACKED), so none of them is reused
    tracks = [track_both_ways(mcl, s, scans, row, pose, stream=stream if i == 0 else [*stream, 100 + i],
                              smoother_lag=smoother_lag) for i in range(TRACKS_PER_PLACE)]
    many = np.stack([poses for poses, _, _ in tracks])
    # one call a scan for all of them: its beams are cast once
    scores = scan_scores(mcl, many, s.ranges, scans, rows).sum(axis=1)
    beams = scan_scores(judge, many, s.ranges, scans, rows).sum(axis=1)
    kept = [k for k in range(len(tracks)) if not tracks[k][2]] or list(range(len(tracks)))
    b = max(kept, key=lambda k: scores[k])
    return PlaceTrack(float(scores[b]), *tracks[b], [float(v) for v in scores], float(beams[b]),
                      [float(v) for v in beams])


def beam_judge(mcl: Mcl) -> Mcl:
    """An engine of ``mcl``'s map that weighs scans by the beam model (its configured mixture), to
    score trajectories with (:func:`pipeline.filters.placement.place_evidence`)."""
    return mcl.twin(mcl.rng, dataclasses.replace(mcl.cfg, measurement="beam"))


def localize_at_placements(mcl: Mcl, track: Track, s: Scans, scans: np.ndarray, check: PlaceCheck,
                           places: list[np.ndarray], *, stream: list[int], smoother_lag: int,
                           judge: Mcl) -> list[dict[str, Any]]:
    """The log tracked again at each of ``places`` (the middle pose of ``check``'s trajectory moved
    to a placement elsewhere) and at ours the same way (:func:`best_track`, from the middle pose,
    where the placement is exact: the ends of a rigid move are as far off as the odometry drifted),
    so that the places are compared by one estimator and by both sensor models
    (:func:`pipeline.filters.placement.place_evidence`; ``judge``: the beam model's engine,
    :func:`beam_judge`). ``track`` takes the trajectory of the place with the most evidence if it never lost
    track (or ours tracked again lost it too) and beats ours (evidence above 1). What each did
    (``taken``: the one taken), for meta.json."""
    assert check.frame is not None
    p = check.frame_row
    rows = np.flatnonzero(track.updated())
    # ours on the stream after the first place's (as when only the best placement was tracked again)
    ours = best_track(mcl, s, scans, p, check.frame, rows, stream=[*stream[:-1], stream[-1] + 2],
                      smoother_lag=smoother_lag, judge=judge)
    out: list[dict[str, Any]] = []
    best: tuple[float, PlaceTrack, int] | None = None
    for k, pose in enumerate(places):
        sk = stream if k == 0 else [*stream, 2 * k]
        there = best_track(mcl, s, scans, p, pose, rows, stream=sk, smoother_lag=smoother_lag, judge=judge)
        gain, beam_gain = there.score - ours.score, there.beam - ours.beam
        evidence = place_evidence(gain, beam_gain, _spread(ours.scores, there.scores),
                                  _spread(ours.beam_scores, there.beam_scores))
        # tracks: every track's gain on ours, and ours' on ours (the spread of each is the tracker's noise)
        out.append({"from": [float(v) for v in pose], "at_scan": int(scans[p]),
                    "moved_m": float(math.hypot(*(pose[:2] - check.frame[:2]))), "gain": gain,
                    "beam_gain": beam_gain, "evidence": evidence, "lost": there.lost, "taken": False,
                    "tracks": [v - ours.score for v in there.scores],
                    "ours_tracks": [v - ours.score for v in ours.scores],
                    "beam_tracks": [v - ours.beam for v in there.beam_scores],
                    "beam_ours_tracks": [v - ours.beam for v in ours.beam_scores], "ours_lost": ours.lost})
        # a track that lost track is no answer, unless ours, tracked again the same way, lost it too:
        # then the log loses every tracker (a cluttered room at its end), and the scores decide
        if (not there.lost or ours.lost) and evidence > 1.0 and (best is None or evidence > best[0]):
            best = (evidence, there, k)
    if best is not None:
        replace_rows(track, best[1].poses, best[1].covs, range(len(track.estimates)))
        out[best[2]]["taken"] = True
    return out


def _spread(*scores: list[float]) -> float:
    """The most two tracks of one place differ, over the places' lists of track scores."""
    return max((max(v) - min(v) for v in scores if v), default=0.0)


#: At most this many stretches moved elsewhere are tracked again (the best first): over the bench's
#: 10 seeds of the forward Wean Hall logs and 3 of every other log (179 runs, 0b941ca), the one
#: stretch taken was the first tried, and each track costs 0.5-1.5 s.
MAX_STRETCHES = 2


def track_until_rejoined(mcl: Mcl, s: Scans, scans: np.ndarray, row: int, pose: np.ndarray,
                         ours: np.ndarray, *, stream: list[int]) -> tuple[np.ndarray, np.ndarray, bool, bool]:
    """The log tracked from ``pose`` at ``row`` forward and backward by tracking engines of ``mcl``'s
    map and models (:meth:`Mcl.tracker`; random streams ``stream`` and the next), each until it has been within
    AGREE_M and AGREE_RAD of ``ours`` (a pose per row) for MIN_UPDATES updates running, loses track
    or reaches the log's end: ``ours`` with the rows tracked replaced, their covariances (``ours``'
    rows: NaN), whether either lost track, and whether either rejoined ours."""
    poses = ours.copy()
    covs = np.full((ours.shape[0], 3, 3), np.nan)
    lost = rejoined = False
    for k, order in enumerate((np.arange(row, scans.shape[0]), np.arange(row, -1, -1))):
        # a drop is a loss, not first checked against the beam model's places: a track that drops is no answer
        eng = mcl.tracker(confirm_loss=False, rng=np.random.default_rng([*stream[:-1], stream[-1] + k]))
        eng.init_pose(pose)
        near = 0

        def until(i: int, est: Estimate, order: np.ndarray = order) -> bool:
            nonlocal near
            if est.lost or not est.updated:
                return est.lost
            q = ours[order[i]]
            close = (math.hypot(est.pose[0] - q[0], est.pose[1] - q[1]) <= AGREE_M
                     and abs(float(wrap_angle(est.pose[2] - q[2]))) <= AGREE_RAD)
            near = near + 1 if close else 0
            return near >= MIN_UPDATES

        got = drive(eng, s.odom, s.ranges, scans[order], until=until)
        done = order[:got.poses.shape[0]]
        poses[done] = got.poses
        covs[done] = got.covariances()
        lost |= any(e.lost for e in got.estimates)
        rejoined |= near >= MIN_UPDATES
    return poses, covs, lost, rejoined


def settle_stretches(mcl: Mcl, track: Track, s: Scans, scans: np.ndarray, *,
                     seed: int) -> tuple[dict[str, Any], np.ndarray]:
    """Offline, after a global start and the checks of the whole trajectory: each stretch of it moved
    rigidly near where it is (:func:`pipeline.filters.placement.stretch_alternatives`); where such a
    move fits the stretch's scans better by more than HYPOTHESIS_SWITCH, the log is tracked again from
    there both ways until it rejoins ours (:func:`track_until_rejoined`), and the stretches where
    the two are at two places are decided as the pass from the end's are
    (:func:`pipeline.filters.reverse.compare_passes`, by their scans' scores): ``track`` takes those
    the new track explains better by more than HYPOTHESIS_SWITCH, unless it lost track or never
    rejoined ours (apart over the whole log, it is another place for the log: the place check's
    question, which tracks both again before it moves). What it found, for meta.json, and the rows
    it replaced."""
    updated = track.updated()
    rows = np.flatnonzero(updated)
    found = stretch_alternatives(mcl, track.poses, s.ranges, scans, rows)
    tried: list[dict[str, Any]] = []
    done = np.zeros(scans.shape[0], dtype=bool)  # rows a track from an earlier stretch has decided
    moved = np.zeros(scans.shape[0], dtype=bool)
    for k, alt in enumerate(found):
        if len(tried) >= MAX_STRETCHES:
            break
        if done[alt.row]:
            continue
        moved_m = math.hypot(alt.pose[0] - track.poses[alt.row, 0], alt.pose[1] - track.poses[alt.row, 1])
        poses, covs, lost, rejoined = track_until_rejoined(mcl, s, scans, alt.row, alt.pose, track.poses,
                                                           stream=[seed, 40 + 2 * k])
        tracked = np.flatnonzero(np.isfinite(covs[:, 0, 0]))
        if not lost and rejoined:  # else it decided nothing: the stretches it crossed are tried on their own
            done[tracked] = True
        at = rows[np.isin(rows, tracked)]
        ours, theirs = scan_scores(mcl, np.stack([track.poses, poses]), s.ranges, scans, at)
        verdict = compare_passes(track.poses, poses, ours, theirs, updated, reverse_lost=lost)
        taken = np.flatnonzero(verdict.rows(scans.shape[0])) if rejoined else np.zeros(0, dtype=np.int64)
        replace_rows(track, poses, covs, taken)
        done[taken] = True
        moved[taken] = True
        tried.append({"scans": [int(scans[alt.first]), int(scans[alt.last])], "at_scan": int(scans[alt.row]),
                      "from": [float(v) for v in alt.pose], "moved_m": moved_m, "moved_gain": alt.gain,
                      "lost": lost, "rejoined": rejoined,
                      "tracked": [int(scans[tracked[0]]), int(scans[tracked[-1]])], "gain": verdict.gain,
                      "taken": verdict.as_dict(scans)["taken"] if rejoined else [],
                      "taken_gain": verdict.taken_gain if rejoined else 0.0})
    return {"stretches": len(found), "tried": tried,
            "taken": [ab for t in tried for ab in t["taken"]]}, moved


#: At most this many jumps are tracked across (the first ones; each costs two tracks of 0.5-1.5 s).
#: Over the bench's 195 runs (the 110 forward Wean Hall runs, 5 of each of five other Wean starts, 3
#: of the 20 others) none tried more than one; Intel scaled 3x (2-3 m between scans) found 7, and a
#: budget of 3 left its excursions of up to 13.6 m at scans 111-145 untried (10: every one, 5.9 s;
#: ATE 0.622 -> 0.146 m).
MAX_JUMPS = 10


def settle_jumps(mcl: Mcl, track: Track, s: Scans, scans: np.ndarray, *, seed: int, skip: np.ndarray,
                 spread: np.ndarray) -> tuple[dict[str, Any], np.ndarray]:
    """Offline, the trajectory's last check: where it jumps (:func:`pipeline.filters.driver.jumps`,
    ``skip`` and ``spread`` as for the warning) one side of the jump is wrong, unless the robot was
    carried. The log is tracked from the pose on each side across the jump until it rejoins ours
    (:func:`track_until_rejoined`). Where a track and ours are apart about the jump (not within
    AGREE_M and AGREE_RAD; however few updates: a jump is no wobble) ``track`` takes the track's
    poses if their scans' scores gain more than HYPOTHESIS_SWITCH on ours there (the side that gains
    most), unless it lost track (the robot was carried: the place it left does not explain the
    scans after). robotdata1 from 460 seeds 1-3: a re-localization's or the pass from the end's line
    jumped 1.5-31 m a row into a cluttered room at the log's end; tracked on from the pose before,
    the doorway explained those scans better by 32-135 nats. What it did, for meta.json, and the
    rows it replaced."""
    updated = track.updated()
    found = jumps(track.poses, s.odom[scans], beyond=JUMP_M, skip=skip, spread=spread)
    tried: list[dict[str, Any]] = []
    moved = np.zeros(scans.shape[0], dtype=bool)
    for k, jump_m, _ in found:
        if len(tried) >= MAX_JUMPS:
            break
        # a track across an earlier jump took this one's rows, or the row before it: that track
        # rejoined ours here, where our line came back (the jump back from an excursion)
        if moved[k] or moved[k - 1]:
            continue
        best: tuple[float, str, np.ndarray, np.ndarray, np.ndarray] | None = None
        sides: list[dict[str, Any]] = []
        for side, row in (("before", k - 1), ("after", k)):
            j = len(tried) * 2 + len(sides)
            poses, covs, lost, rejoined = track_until_rejoined(mcl, s, scans, row, track.poses[row].copy(),
                                                               track.poses, stream=[seed, 60 + 2 * j])
            a, b = _apart_around(track.poses, poses, np.isfinite(covs[:, 0, 0]), k)
            at = np.flatnonzero(updated[a:b]) + a
            ours, theirs = scan_scores(mcl, np.stack([track.poses, poses]), s.ranges, scans, at).sum(axis=1)
            gain = float(theirs - ours)
            taken = not lost and b > a and gain > HYPOTHESIS_SWITCH
            sides.append({"side": side, "lost": lost, "rejoined": rejoined,
                          "apart": [int(scans[a]), int(scans[b - 1])] if b > a else None, "gain": gain})
            if taken and (best is None or gain > best[0]):
                best = (gain, side, poses, covs, np.arange(a, b))
        if best is not None:
            replace_rows(track, best[2], best[3], best[4])
            moved[best[4]] = True
        tried.append({"scan": int(scans[k]), "jump_m": jump_m, "sides": sides, "taken": best[1] if best else None})
    return {"jumps": len(found), "tried": tried}, moved


def _apart_around(ours: np.ndarray, poses: np.ndarray, tracked: np.ndarray, k: int) -> tuple[int, int]:
    """The rows (start, end exclusive) about the jump into row ``k`` where a track (``poses``, its
    rows ``tracked``) and ours are not within AGREE_M and AGREE_RAD: the stretch it would replace."""
    apart = tracked & ~apart_near(ours, poses)[1]
    a = b = k
    if apart[k - 1] or apart[k]:
        a = k if apart[k] else k - 1
        b = a
        while a > 0 and apart[a - 1]:
            a -= 1
        while b < apart.shape[0] and apart[b]:
            b += 1
    return a, b


def _moved(place: dict[str, Any] | None) -> bool:
    """The place check moved the trajectory (the passes' events are not its)."""
    return bool((place or {}).get("moved"))


#: A filter's place is not decided while another hypothesis's log odds are at least this (e^-10:
#: about 1 in 20,000) at the end of the log.
AMBIGUOUS_LOG_ODDS = -10.0

#: The trajectory jumps where a pose is farther from the one before, carried by the odometry, than
#: two hypotheses' places must be apart (HYPOTHESIS_SEPARATION): another place, not one place's
#: noise. On the Wean Hall bench the right runs' largest such step after the first 30 % of the time was
#: 0.72 m (125 runs), the wrong ones' up to 31 m.
JUMP_M = HYPOTHESIS_SEPARATION[0]
#: ... and than this many standard deviations of the forward pass's position at either row: a step
#: within them is its set settling after the start (ACES seed 0: 1.4 m where it was 7 m unsure).
JUMP_SIGMAS = 3.0

#: A particle set has collapsed when its ESS is below this share of its particles (or 2).
COLLAPSED_ESS = 0.01
#: ... and the run is warned of when at least this share of its poses has a singular covariance.
COLLAPSE_WARN_SHARE = 0.01


def smoothed_trajectory(t: np.ndarray, odom: np.ndarray, update_rows: list[int],
                        smoothed: dict[int, np.ndarray]) -> np.ndarray:
    """A pose per row: the smoothed pose at each update's row, carried by odometry to the rows
    between updates (as the filter's own poses are); NaN before the first update."""
    out = np.full((t.shape[0], 3), np.nan)
    known = np.zeros(t.shape[0], dtype=bool)
    for k, r in enumerate(update_rows):
        if k in smoothed:
            out[r], known[r] = smoothed[k], True
    last = -1
    for r in range(t.shape[0]):
        if known[r]:
            last = r
        elif last >= 0:
            out[r] = compose(out[last], relative(odom[last], odom[r]))
    return out


def nav2_comments(fits: list[tuple[int, float, float]]) -> list[str]:
    """The header of RUN/filter/nav2_amcl.yaml: what it is, and the field the refit ended with."""
    out = ["nav2_amcl parameters for what bayeslog's filter ran with (RUN/filter/meta.json: config),",
           "in nav2's names; paste under your amcl node. Frames and topics are your robot's."]
    if fits:
        _, sigma, z_hit = fits[-1]
        out.append(f"The field refitted online (sensor.field_refit) ended at sigma_hit {sigma:.4g}, z_hit {z_hit:.4g}, "
                   f"z_rand {1 - z_hit:.4g}: nav2 does not refit, start from these on this robot and map.")
    return out


def collapse_summary(ess: np.ndarray, n: np.ndarray, cov: np.ndarray, updated: np.ndarray) -> dict[str, Any]:
    """How often the particle set collapsed: updates whose ESS fell below COLLAPSED_ESS of the
    particles, and poses whose covariance is singular (a set of copies of one particle)."""
    from pipeline.evaluate import singular_covariances

    u = np.asarray(updated, dtype=bool)
    low = (ess < np.maximum(2.0, COLLAPSED_ESS * n)) & u
    return {
        "updates": int(u.sum()),
        "low_ess_updates": int(low.sum()),
        "min_ess": float(np.min(ess[u])) if u.any() else None,
        "singular_covariances": int(singular_covariances(cov).sum()),
    }


def filter_warnings(meta: dict[str, Any]) -> list[str]:
    """What a user must hear about a filter run, as its result may be wrong: where it lost track, a
    place the log did not decide, a trajectory that jumps where the filter changed its mind, and
    particle collapse (:func:`filter_notes` has the rest)."""
    place = meta.get("place_check")
    rev = meta.get("reverse_pass")
    if _moved(place):  # tracked again from elsewhere: the passes' events are not the trajectory's
        return _overruled_warning(place, rev) + _place_warning(place) + _jump_warning(meta)
    out = []
    lost = lost_kept(meta)
    if lost:
        again = meta.get("relocalized_at_scans") or []
        out.append(
            f"filter lost track at scan{'s' if len(lost) > 1 else ''} {', '.join(map(str, lost[:5]))}"
            f"{' ...' if len(lost) > 5 else ''}"
            + (f"; re-localized {len(again)} time{'s' if len(again) > 1 else ''}" if again else "; not re-localized")
        )
    # a place traced back over the whole log and found not to fit it (lost going back, or worse by
    # the margin) is decided against, whatever its odds since it was split off
    others = [o for o in meta.get("other_hypotheses") or [] if not _traced_against(o.get("traced_back"))]
    if rev and not _kept([rev["scans"][1]], rev):
        others = []
    if others and others[0]["log_odds"] >= AMBIGUOUS_LOG_ODDS:
        o = others[0]
        out.append(
            f"filter's place is not decided: another, at ({o['x']:.2f}, {o['y']:.2f}, {o['theta']:.2f}), explains "
            f"the scans since the global start almost as well (log odds {o['log_odds']:.1f}; it would take over at "
            f"+{HYPOTHESIS_SWITCH:g}); the log may not tell them apart"
        )
    switched = _kept(meta.get("switched_at_scans") or [], rev)
    if switched and not (meta.get("retraced") or {}).get("scans"):
        out.append(_switch_line(switched, "the trajectory jumps there"))
    if rev and rev["undecided"]:
        how = "but it lost track itself" if rev["lost"] and rev["gain"] > HYPOTHESIS_SWITCH else \
            f"within the +-{HYPOTHESIS_SWITCH:g} of a switch"
        out.append(
            f"filter's place is not decided: localized again from the end of the log backwards, the robot is a median "
            f"{rev['distance_m']:.1f} m from this trajectory, and that one explains the scans "
            f"{'better' if rev['gain'] > 0 else 'almost as well'} (by {rev['gain']:+.1f}; {how}): the log may not "
            "tell them apart (filter.reverse_pass)"
        )
    return out + _place_warning(place) + _jump_warning(meta) + _collapse_warning(meta)


def lost_kept(meta: dict[str, Any]) -> list[int]:
    """The scans where the forward pass lost track that the trajectory keeps: not where the pass
    from the end replaced it, nor when the place check moved it all, nor when the re-localized
    place, traced back, explains the log from its start (then the loss was the global start's,
    not the robot's). What ``diverged`` and --fail-on-divergence go by."""
    if _moved(meta.get("place_check")) or _traced_to_start(meta):
        return []
    return _kept(meta.get("lost_at_scans") or [], meta.get("reverse_pass"))


def _place_warning(place: dict[str, Any] | None) -> list[str]:
    """The warning of a place the check found undecided, if it was."""
    if not place or place["decided"]:
        return []
    e = place["elsewhere"]
    where = (f"the whole trajectory moved {e['distance_m']:.1f} m and turned {e['heading_deg']:.0f} deg (its middle "
             f"pose to ({e['x']:.2f}, {e['y']:.2f}, {e['theta']:.2f}))")
    near = [t for t in place.get("tracked") or [] if not t["lost"] and _evidence(t) >= -1.0]
    if near:  # within the margin either way: a trajectory tracked there explains the log about as well
        t = max(near, key=_evidence)
        x, y, th = t["from"]
        how = (f"tracked again from its middle pose moved to ({x:.2f}, {y:.2f}, {th:.2f}), the log explains the scans "
               f"about as well as at ours (by {t['gain']:+.1f}"
               + (f"; by the beam model {t['beam_gain']:+.1f}, evidence {t['evidence']:+.1f}" if "evidence" in t else "")
               + ")")
    else:
        how = f"{where} fits the scans {'better' if place['margin'] < 0 else 'almost as well'} (by {-place['margin']:+.1f})"
    return [f"filter's place is not decided: {how}; the margin of a switch is {HYPOTHESIS_SWITCH:g}: the log may not "
            "tell them apart, or the filter is in the wrong place (filter.place_check)"]


def _evidence(tracked: dict[str, Any]) -> float:
    """A place tracked again's evidence against ours (a run written before the beam model had a say:
    its field gain in switch margins)."""
    return float(tracked.get("evidence", tracked["gain"] / HYPOTHESIS_SWITCH))


def _overruled_warning(place: dict[str, Any] | None, reverse: dict[str, Any] | None) -> list[str]:
    """The warning of a place check that moved the trajectory away from a place the forward pass and the
    pass from the end had agreed on: two global localizations, one from each end of the log, found that
    place on their own; that the whole log tracked elsewhere explains the scans better says the scans
    alone do not decide between the two (robotdata3 from its scan 650, seed 3: moved 7 m by +39.2, the
    wrong place, where the other nine seeds stay right)."""
    if not (place and place.get("moved") and reverse and reverse.get("agrees")):
        return []
    m = place["moved"][0]
    return [f"filter's place is not decided: the forward pass and the pass from the end agreed on one place, and "
            f"the place check moved the whole trajectory {m.get('moved_m', float('nan')):.1f} m from it, tracked "
            f"again from scan {m['at_scan']} (better by {m['gain']:+.1f}): the two passes and the check of the whole "
            "map disagree; the log may not tell the places apart (filter.place_check)"]


def _kept(scans: list[int], reverse: dict[str, Any] | None) -> list[int]:
    """Of ``scans`` (the forward pass's events), those outside the stretches the pass from the end
    replaced."""
    taken = (reverse or {}).get("taken") or []
    return [k for k in scans if not any(a <= k <= b for a, b in taken)]


def _spans(spans: list[list[int]]) -> str:
    """Scan ranges, as a short list: 'scans 3-40, 90-120' (the first five)."""
    text = ", ".join(f"{a}-{b}" for a, b in spans[:5])
    return f"scans {text}{' ...' if len(spans) > 5 else ''}"


def divergence(meta: dict[str, Any]) -> str:
    """What --fail-on-divergence says of a run that lost track: its first warning, or where it was lost."""
    warnings = filter_warnings(meta)
    return warnings[0] if warnings else f"filter lost track at scan {meta['lost_at_scans'][0]}"


def _jump_warning(meta: dict[str, Any]) -> list[str]:
    """The warning of a trajectory that jumps (``jumps``) after its global start decided: whatever
    joined two places' lines there (a switch, one offline pass's line joined to another's), the
    robot was at one of them, unless it was carried."""
    got = meta.get("jumps") or []
    if not got:
        return []
    where = ", ".join(f"{j['scan']} ({j['jump_m']:.1f} m; the odometry {j['odometry_m']:.2f} m)" for j in got[:3])
    return [f"the trajectory jumps at scan{'s' if len(got) > 1 else ''} {where}{' ...' if len(got) > 3 else ''}: "
            "the poses on either side are two places, and one of them is wrong unless the robot was carried "
            "there (meta.json: jumps)"]


def _collapse_warning(meta: dict[str, Any]) -> list[str]:
    """The warning of a collapsed particle set, if it was one."""
    col = meta.get("collapse") or {}
    # A low ESS alone is the rule when the motion noise is much broader than the scan's evidence
    # (nav2's alphas on a sharp scanner: the track is fine); singular covariances mean the set
    # is copies of a few particles, and the uncertainty the filter reports says nothing.
    if col.get("updates") and col.get("singular_covariances", 0) >= COLLAPSE_WARN_SHARE * col["updates"]:
        return [
            f"filter's particle set collapsed: {col['singular_covariances']} of {col['updates']} poses have a "
            f"singular covariance (copies of a few particles: their uncertainty says nothing); ESS below "
            f"{COLLAPSED_ESS:.0%} of the particles in {col['low_ess_updates']} updates (min {col['min_ess']:.1f})"
        ]
    return []


def filter_notes(meta: dict[str, Any]) -> list[str]:
    """What a user may want to know of a filter run that does not put its result in doubt: a change
    of mind the trajectory was retraced over (the whole log's evidence decided; a right run on a
    corridor often has several)."""
    moved = (meta.get("place_check") or {}).get("moved") or []
    if moved:  # the passes' changes of mind are not the trajectory's
        return [*(f"the whole trajectory fitted the map better elsewhere: the log was tracked again from ({m['from'][0]:.2f}, "
                f"{m['from'][1]:.2f}, {m['from'][2]:.2f}) at scan {m['at_scan']}, both ways, and explains its scans "
                f"better (by {m['gain']:.1f}): the trajectory is that one (filter.place_check)" for m in moved),
                *_jump_notes(meta)]
    switched = meta.get("switched_at_scans") or []
    retraced = (meta.get("retraced") or {}).get("scans", 0)
    out = []
    if switched and retraced:
        out.append(_switch_line(switched, f"the trajectory is the place tracked at the end, retraced over {retraced} "
                                          "scans (filter.retrace)"))
    back = meta.get("retraced_back") or {}
    # traced back from the end of the log, or (the end's tracker lost first) from the re-localized place
    start = f" from scan {back['from']}" if isinstance(back.get("from"), int) else ""
    if _traced_to_start(meta):
        lost = meta.get("lost_at_scans") or []
        out.append(f"filter lost track at scan{'s' if len(lost) > 1 else ''} {', '.join(map(str, lost[:5]))} and "
                   f"re-localized; traced back in time{start}, the place it found explains the scans before better (by "
                   f"{back['gain']:.1f}) back to the start: the robot was not carried, and the trajectory is that place's, "
                   f"retraced over {back['scans']} scans (filter.retrace)")
    elif back.get("scans"):
        upto = f" to {back['to_scan']}" if start else " on"
        out.append(f"traced back in time{start}, the place the filter re-localized to explains the scans from scan "
                   f"{back['from_scan']}{upto} better (by {back['gain']:.1f}): the trajectory is retraced there "
                   f"({back['scans']} scans); before scan {back['first_scan']} that place does not fit (filter.retrace)")
    taken = [o for o in meta.get("other_hypotheses") or [] if (o.get("traced_back") or {}).get("taken")]
    if taken:
        o = taken[0]
        out.append(f"traced back in time over the whole log, another place, at the end at ({o['x']:.2f}, {o['y']:.2f}, "
                   f"{o['theta']:.2f}), explains its scans better (by {o['traced_back']['gain']:.1f}) than the one the "
                   f"filter tracked: the trajectory is that place's (filter.retrace)")
    rev = meta.get("reverse_pass") or {}
    open_start = list(rev.get("taken_undecided") or [])
    scored = [ab for ab in rev.get("taken") or [] if ab not in open_start]
    if scored:
        out.append(f"localized again from the end of the log backwards, the robot was elsewhere at {_spans(scored)}, "
                   f"and that trajectory explains those scans better (by {rev['taken_gain']:.1f}): the trajectory is "
                   "that one there (filter.reverse_pass)")
    if open_start:
        out.append(f"at {_spans(open_start)} the global start had not decided (its pose the likeliest of the places "
                   "it held, scan by scan); localized again from the end of the log backwards, the place it decided "
                   "on was elsewhere then: the trajectory is that place's line there (filter.reverse_pass)")
    for t in (meta.get("stretch_check") or {}).get("tried") or []:
        if t["taken"]:
            out.append(f"scans {t['scans'][0]}-{t['scans'][1]} fitted the map better {t['moved_m']:.1f} m from where they "
                       f"were: tracked again from there both ways, the robot was elsewhere at {_spans(t['taken'])}, and "
                       f"that trajectory explains those scans better (by {t['taken_gain']:.1f}): the trajectory is that "
                       "one there (filter.stretch_check)")
    if meta.get("switched_at_end") is not None:
        out.append(f"at the end of the log another place was likelier than the tracked one (log odds "
                   f"+{meta['switched_at_end']:.1f}, short of the +{HYPOTHESIS_SWITCH:g} a switch waits for): the "
                   f"trajectory is traced back from it (filter.retrace)")
    return out + _jump_notes(meta)


def _jump_notes(meta: dict[str, Any]) -> list[str]:
    """The jumps the jump check tracked across and took a side of."""
    out = []
    for t in (meta.get("jump_check") or {}).get("tried") or []:
        side = next((sd for sd in t["sides"] if sd["side"] == t["taken"]), None)
        if side is not None:
            out.append(f"the trajectory jumped {t['jump_m']:.1f} m at scan {t['scan']}: tracked across it from the pose "
                       f"{side['side']} it, the robot was elsewhere at {_spans([side['apart']])}, and that track explains "
                       f"those scans better (by {side['gain']:.1f}): the trajectory is that one there (filter.jump_check)")
    return out


def _traced_against(traced: dict[str, Any] | None) -> bool:
    """A place tracked back over the log that did not fit it, or became the trajectory."""
    return traced is not None and (traced["lost"] or traced["taken"] or traced["gain"] < AMBIGUOUS_LOG_ODDS)


def _traced_to_start(meta: dict[str, Any]) -> bool:
    """The re-localized place, tracked back, was never lost and replaced the trajectory from the start."""
    back = meta.get("retraced_back") or {}
    return bool(back.get("scans")) and not back.get("lost")


def _switch_line(switched: list[int], where: str) -> str:
    return (f"filter changed its mind at scan{'s' if len(switched) > 1 else ''} {', '.join(map(str, switched[:5]))}"
            f"{' ...' if len(switched) > 5 else ''}: another place explained the scans since the global start "
            f"better and took over (filter.hypotheses); {where}")


def _agreement_summary(a: list[float]) -> dict[str, Any]:
    v = np.asarray(a, dtype=np.float64)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return {"median": None, "min": None}
    return {"median": float(np.median(v)), "min": float(np.min(v))}


def position_errors(run: Path) -> np.ndarray:
    """Distance from each filtered pose to the run's reference at the same time (NaN if none)."""
    import pyarrow.parquet as pq

    t = pq.read_table(run / "filter" / "trajectory.parquet")
    data = load_ingest(run)
    if data.reference is None:
        raise BadInputError(run / "ingest", None, "the run has no reference poses")
    ref, ok = interpolate_poses(data.reference.t, data.reference.xyt, t.column("t").to_numpy())
    e = np.hypot(t.column("x").to_numpy() - ref[:, 0], t.column("y").to_numpy() - ref[:, 1])
    return np.where(ok, e, np.nan)


def run_histogram(
    run: Path,
    *,
    resolution: float = 0.2,
    headings: int = 36,
    alpha: tuple[float, float, float, float] = (0.2, 0.2, 0.2, 0.2),
    field: FieldParams | None = None,
    max_beams: int = 60,
    init: str = "global",
    init_std: tuple[float, float, float] = (0.25, 0.25, 0.26),
    pose: tuple[float, float, float] | None = None,
    reference: str | None = None,
    belief_every: int = 0,
    update_min_d: float = 0.25,
    update_min_a: float = 0.2,
    progress: Callable[[int, int], None] | None = None,
) -> dict[str, Any]:
    """Histogram localization over the run's scans; RUN/filter/, with belief maps in RUN/filter/beliefs/.
    ``field``: the likelihood field's mixture (None: the defaults); ``init_std``: a pose start's
    standard deviations (x, y, heading), at least half a cell and half a heading bin;
    ``progress``: called after each scan with (scans done, scans in all)."""
    from pipeline.filters.histogram import HistogramFilter
    from pipeline.maps.image import save_npy
    from pipeline.sensors.likelihood_field import LikelihoodField

    t_start = time.perf_counter()
    grid, s, ok, sources = _filter_inputs(run, init)
    params = field or FieldParams()
    hf = HistogramFilter.build(
        grid,
        LikelihoodField.build(grid, params, z_max=s.range_max),
        resolution=resolution,
        headings=headings,
        alpha=alpha,
        angles=s.angles,
        mount=s.mount,
        max_beams=max_beams,
        range_min=s.range_min,
        update_min_d=update_min_d,
        update_min_a=update_min_a,
    )
    # as the particle filter starts (the reference's first pose carried to the first scan)
    start = initial_pose(run, s, ok, grid, init=init, pose=pose, reference=reference)
    if start is not None:
        half_cell, half_bin = 0.5 * hf.resolution, math.pi / headings
        hf.init_pose(np.asarray(start), (max(init_std[0], half_cell), max(init_std[1], half_cell),
                                         max(init_std[2], half_bin)))
    n_scans = int(ok.sum())
    t_setup = time.perf_counter()
    with stage_dir(run, "filter", sources=sources) as folder:
        belief_dir = folder / "beliefs"  # the filter's own folder (RUN/likelihood/ is the likelihood command's)
        kept: list[int] = []

        def keep_belief(row: int, scan: int, est: Estimate) -> None:
            # written as they come: a belief every scan of a long log would not fit in memory
            if belief_every and row % belief_every == 0:
                belief_dir.mkdir(exist_ok=True)
                save_npy(hf.marginal_xy().astype(np.float32), belief_dir / f"belief_{scan:05d}.npy")
                kept.append(scan)

        def tick(row: int, scan: int, est: Estimate) -> None:
            if progress is not None:
                progress(row + 1, n_scans)

        track = drive(hf, s.odom, s.ranges, np.flatnonzero(ok), observers=[keep_belief, tick])
        t_filter = time.perf_counter()
        modes = np.stack([e.mode if e.mode is not None else np.full(3, np.nan) for e in track.estimates])
        cols = _track_columns(s.t[ok], track)
        cols.update(
            {
                "mode_x": modes[:, 0],
                "mode_y": modes[:, 1],
                "mode_theta": modes[:, 2],
                "log_likelihood": np.array([e.log_likelihood for e in track.estimates], dtype=np.float64),
                "updated": track.updated(),
            }
        )
        n_updates = int(cols["updated"].sum())
        _write_trajectory(folder, cols)
        if kept:
            from pipeline.maps.picture import likelihood_figure, save_figure

            for step_i in kept:
                b = np.load(belief_dir / f"belief_{step_i:05d}.npy")
                r = int(np.searchsorted(np.flatnonzero(ok), step_i))  # its row: scans without odometry have none
                at_mode = (float(cols["x"][r]), float(cols["y"][r]), float(cols["theta"][r]))
                fig = likelihood_figure(
                    np.where(np.isfinite(b), b, np.nan), grid, span=30.0, cell=hf.resolution, best=at_mode,
                    best_label="estimate", units="log belief (x, y; headings summed)",
                    title=f"histogram belief at scan {step_i}",
                )
                save_figure(fig, belief_dir / f"belief_{step_i:05d}.png")
        meta = {
            "stage": "filter",
            "version": __version__,
            "method": "histogram",
            "init": init,
            "config": {
                "resolution": hf.resolution,
                "headings": headings,
                "alpha": list(alpha),
                "field": dataclasses.asdict(params),
                "init_std": list(init_std),
                "max_beams": max_beams,
                "motion_update": "per-heading shift + Gaussian blur",
            },
            "counts": {"scans": n_scans, "updates": n_updates},
            "diverged": False,
            "timings": {
                "setup_s": t_setup - t_start,
                "filter_s": t_filter - t_setup,
                "phases_s": dict(hf.timings),
                "per_update_ms": 1e3 * (t_filter - t_setup) / max(1, n_updates),
                "total_s": time.perf_counter() - t_start,
            },
        }
        write_json(folder / "meta.json", meta)
    return meta


def beam_skipping(se: dict[str, Any]) -> bool:
    """Whether the filter skips beams: as in nav2, only the likelihood_field_prob model does."""
    if se["do_beamskip"] and se["model"] != "likelihood_field_prob":
        raise BadConfigError(
            f"sensor.do_beamskip = true needs sensor.model = likelihood_field_prob (as in nav2), not {se['model']!r}"
        )
    return bool(se["do_beamskip"])


def mcl_config(conf: dict[str, dict[str, Any]]) -> MclConfig:
    """The filter's settings from the ``[filter]``, ``[motion]`` and ``[sensor]`` sections."""
    from pipeline.sensors.params import BeamParams

    fi, mo, se = conf["filter"], conf["motion"], conf["sensor"]
    field = FieldParams.from_section(se)
    return MclConfig(
        min_particles=fi["min_particles"],
        max_particles=fi["max_particles"],
        global_particles=fi["global_particles"],
        global_init=fi["global_init"],
        measurement="beam" if se["model"] == "beam" else "field",
        init_std=(fi["std_xy"], fi["std_xy"], fi["std_theta"]),
        alpha=(mo["alpha1"], mo["alpha2"], mo["alpha3"], mo["alpha4"]),
        alpha5=mo["alpha5"],
        robot_model=ROBOT_MODEL_TYPES.get(mo["robot_model_type"], mo["robot_model_type"]),
        noise=mo["noise"],
        backwards=mo["backwards"],
        field=field,
        beam=BeamParams.from_section(se),
        max_beams=se["max_beams"],
        resampler=fi["resampler"],
        update_min_d=fi["update_min_d"],
        update_min_a=fi["update_min_a"],
        recovery_alpha_slow=fi["recovery_alpha_slow"],
        recovery_alpha_fast=fi["recovery_alpha_fast"],
        independent_beams=se["independent_beams"],
        refit=se["field_refit"],
        noise_refit=mo["noise_refit"],
        global_ess=fi["global_ess"],
        proposal_ess=fi["proposal_ess"],
        walls=fi["walls"],
        hypotheses=fi["hypotheses"],
        cluster_radius=fi["cluster_radius"],
        cluster_angle=fi["cluster_angle"],
        cluster_weight=fi["cluster_weight"],
        lost_window=fi["lost_window"],
        lost_ratio=fi["lost_ratio"],
        relocalize=fi["relocalize"],
        relocalize_keep=fi["relocalize_keep"],
        do_beamskip=beam_skipping(se),
        beam_skip_distance=se["beam_skip_distance"],
        beam_skip_threshold=se["beam_skip_threshold"],
        beam_skip_error_threshold=se["beam_skip_error_threshold"],
    )


def filter_options(conf: dict[str, dict[str, Any]]) -> tuple[str, dict[str, Any]]:
    """What the ``[filter]``, ``[motion]`` and ``[sensor]`` sections give the driver:
    ("histogram", ``run_histogram``'s keywords) or ("mcl", ``run_filter``'s), but the run and
    the reference to start from."""
    fi, mo, se = conf["filter"], conf["motion"], conf["sensor"]
    pose = None if any(math.isnan(fi[k]) for k in ("x", "y", "theta")) else (fi["x"], fi["y"], fi["theta"])
    if fi["method"] == "histogram":
        return "histogram", {
            "resolution": fi["resolution"],
            "headings": fi["headings"],
            "alpha": (mo["alpha1"], mo["alpha2"], mo["alpha3"], mo["alpha4"]),
            "field": FieldParams.from_section(se),
            "max_beams": se["max_beams"],
            "init": fi["init"],
            "init_std": (fi["std_xy"], fi["std_xy"], fi["std_theta"]),
            "pose": pose,
            "update_min_d": fi["update_min_d"],
            "update_min_a": fi["update_min_a"],
            "robot_model_type": mo["robot_model_type"],
        }
    return "mcl", {
        "cfg": mcl_config(conf),
        "seed": fi["seed"],
        "init": fi["init"],
        "pose": pose,
        "every": fi["every"],
        "fail_on_divergence": fi["fail_on_divergence"],
        "smoother_lag": fi["smoother_lag"],
        "retrace_place": fi["retrace"],
        "reverse_pass": fi["reverse_pass"],
        "place_check": fi["place_check"],
        "stretch_check": fi["stretch_check"],
        "jump_check": fi["jump_check"],
        "two_filter": fi["two_filter"],
    }


def filter_from_config(
    run: Path,
    conf: dict[str, dict[str, Any]],
    *,
    reference: str | None = None,
    belief_every: int = 0,
    fail_on_divergence: bool | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> dict[str, Any]:
    """``run_filter`` or ``run_histogram`` as the effective config says (``filter_options``).

    ``reference``: where ``init = reference`` takes its first pose (None: the run's own);
    ``fail_on_divergence``: None, as ``filter.fail_on_divergence`` says; ``progress``: called
    with (scans done, scans in all) after each scan."""
    method, options = filter_options(conf)
    if method == "histogram":
        from pipeline.stages.motion import robot_model_of_run

        model, share = robot_model_of_run(run, options.pop("robot_model_type"))
        if model == "omni":
            raise BadConfigError(
                f"the histogram filter has the differential motion model only, and this log's odometry drives "
                f"sideways for {100 * share:.0f} % of its travel (the omni model's); use filter.method = mcl, or "
                "motion.robot_model_type = differential to filter it as a differential base"
            )
        return run_histogram(run, reference=reference, belief_every=belief_every, progress=progress, **options)
    if fail_on_divergence is not None:
        options["fail_on_divergence"] = fail_on_divergence
    return run_filter(run, reference=reference, progress=progress, **options)
