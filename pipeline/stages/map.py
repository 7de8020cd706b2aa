"""``bayeslog map load`` (and ``map build``): the run's map in RUN/map/."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from pipeline import __version__
from pipeline.maps.mapserver import load_map_checked, load_map_server, save_map_server
from pipeline.store import made_from, run_relative, sha256_of, stage_dir, write_json
from pipeline.timing import PhaseTimer
from pipeline.types import GridMap


def map_counts(grid: GridMap) -> dict[str, Any]:
    occ = grid.occupancy
    known = np.isfinite(occ)
    return {
        "width": grid.width,
        "height": grid.height,
        "resolution": grid.resolution,
        "origin": list(grid.origin),
        "unknown": int((~known).sum()),
        "occupied": int((known & (occ >= 0.65)).sum()),
        "free": int((known & (occ <= 0.196)).sum()),
        "confidently_free": int((known & (occ <= 0.15)).sum()),
    }


def write_run_map(run: Path, grid: GridMap, meta: dict[str, Any], *, sources: dict[str, str] | None = None,
                  timer: PhaseTimer | None = None) -> dict[str, Any]:
    """RUN/map/map.yaml + map.pgm + meta.json, atomically; ``sources``: the folders it was made
    from (:func:`pipeline.store.made_from`; none for a map file); ``timer``: the stage's, whose
    phases so far the meta's ``timings`` gets (a new one: only the write)."""
    timer = timer or PhaseTimer()
    meta = {"stage": "map", "version": __version__, **meta, "counts": map_counts(grid)}
    with stage_dir(run, "map", sources=sources) as folder:
        with timer.phase("write"):
            save_map_server(grid, folder / "map.yaml", picture=True)
        meta["timings"] = timer.timings()
        write_json(folder / "meta.json", meta)
    return meta


def load_into_run(map_path: Path, run: Path) -> dict[str, Any]:
    """``bayeslog map load MAP RUN``; ``warnings`` in the meta say what is doubtful about the map."""
    timer = PhaseTimer()
    with timer.phase("load"):
        grid, warnings = load_map_checked(map_path)
    with timer.phase("digest"):
        sha = sha256_of(map_path)
    return write_run_map(run, grid, {"source": run_relative(map_path, run), "sha256": sha, "how": "loaded",
                                     "warnings": warnings}, timer=timer)


def map_options(conf: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """The ``[map]`` section as the run's map stage takes it: where the map comes from (``source``,
    ``file``) and how a built one is made (``build_into_run``'s keywords under ``build``)."""
    m = conf["map"]
    return {"source": m["source"], "file": Path(m["file"]) if m["file"] else None,
            "build": {"poses": m["build_poses"], "resolution": m["resolution"], "hit_band": m["hit_band"],
                      "restore_below": m["restore_below"]}}


def run_map(run: Path) -> GridMap:
    """The run's map (RUN/map/map.yaml)."""
    return load_map_server(run / "map" / "map.yaml")


def build_into_run(
    run: Path,
    *,
    poses: str = "reference",
    resolution: float = 0.05,
    clear_range: float | None = None,
    hit_band: float = 0.0,
    restore_below: float | None = None,
) -> dict[str, Any]:
    """``bayeslog map build RUN --poses reference|odometry|TUM``: mapping with known poses.

    ``hit_band`` is the range noise (m) the map allows for; 0: measured from the scans. The
    meta records the band used, how many scans had their walls restored (``restore_below``,
    None: RESTORE_BELOW; 0: none), the share of endpoints within AGREEMENT_WITHIN of an occupied
    cell, and ``warnings`` (for cli/ to show) when that share is under AGREEMENT_WARN."""
    from pipeline.errors import BadConfigError, BadInputError
    from pipeline.geometry import interpolate_poses
    from pipeline.maps.mapping import (
        AGREEMENT_WARN,
        AGREEMENT_WITHIN,
        RESTORE_BELOW,
        build_map,
        endpoint_agreement,
        hit_band_used,
    )
    from pipeline.store import load_ingest, read_tum

    if not resolution > 0:
        raise BadConfigError(f"--resolution {resolution}: must be > 0 m")
    timer = PhaseTimer()
    sources = made_from(run, ["ingest"])
    with timer.phase("load"):
        data = load_ingest(run)
    s = data.scans
    if s is None:
        raise BadInputError(run / "ingest", None, "the run has no scans to build a map from")
    if poses == "reference":
        if data.reference is None:
            raise BadInputError(
                run / "ingest", None, "the run has no reference poses; give --poses odometry or a TUM file"
            )
        at = interpolate_poses(data.reference.t, data.reference.xyt, s.t)[0]
    elif poses == "odometry":
        at = s.odom
    else:
        traj = read_tum(Path(poses))
        at = interpolate_poses(traj.t, traj.xyt, s.t)[0]
    ok = np.isfinite(at).all(axis=1)
    if ok.sum() == 0:
        raise BadInputError(run / "ingest", None, f"no scan has a pose from {poses}")
    if not hit_band >= 0:
        raise BadConfigError(f"map.hit_band {hit_band}: must be >= 0 m (0: measured from the scans)")
    band = hit_band_used(s.ranges[ok], hit_band, range_min=s.range_min, range_max=s.range_max, resolution=resolution)
    below = RESTORE_BELOW if restore_below is None else restore_below
    if not 0 <= below < 1:
        raise BadConfigError(f"map.restore_below {below}: must be in [0, 1) (0: no walls restored)")
    restored = np.zeros(int(ok.sum()), dtype=bool)
    n_rays = int(ok.sum()) * s.n_beams
    with timer.phase("grid_update"):  # the evidence of every beam marched into the grid, walls restored
        grid = build_map(
            at[ok],
            s.ranges[ok],
            s.angles,
            range_max=s.range_max,
            range_min=s.range_min,
            mount=s.mount,
            resolution=resolution,
            clear_range=clear_range,
            hit_band=band,
            restore_below=below,
            restored=restored,
        )
    timer.work("grid_update", "ray", n_rays)
    with timer.phase("agreement"):  # the share of endpoints near a wall: a distance transform and a lookup each
        agreement = endpoint_agreement(
            grid, at[ok], s.ranges[ok], s.angles, range_max=s.range_max, mount=s.mount, within=AGREEMENT_WITHIN
        )
    timer.work("agreement", "gather", n_rays)
    warnings = []
    if agreement < AGREEMENT_WARN:
        warnings.append(
            f"the map built from {poses} poses explains only {agreement:.0%} of the scans' endpoints "
            f"(within {AGREEMENT_WITHIN:g} m of an occupied cell; expected >= {AGREEMENT_WARN:.0%}): the poses "
            f"do not fit the scans, or the range noise is larger than the hit band ({band:.3g} m, map.hit_band)"
        )
    return write_run_map(
        run,
        grid,
        {
            "how": "built",
            "poses": poses,
            "scans_used": int(ok.sum()),
            "scans_without_pose": int((~ok).sum()),
            "hit_band": band,
            "hit_band_from": "config" if hit_band > 0 else "scans",
            "restore_below": below,
            "scans_restored": int(restored.sum()),
            "endpoint_agreement": agreement,
            "endpoint_agreement_within_m": AGREEMENT_WITHIN,
            "warnings": warnings,
        },
        sources=sources,
        timer=timer,
    )
