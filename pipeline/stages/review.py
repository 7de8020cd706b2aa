"""``bayeslog review RUN``: the whole run directory as one rerun recording (.rrd).

Per-scan data goes out with ``send_columns`` (one call per entity, not one log per scan):
rerun's own measurements put that at about 100x the rate of logging row by row."""

from __future__ import annotations

import math
import uuid
from pathlib import Path
from typing import Any

import numpy as np

from pipeline.errors import BadConfigError, BadInputError
from pipeline.evaluate import associate
from pipeline.geometry import beam_endpoints, compose, interpolate_poses, relative, wrap_angle
from pipeline.store import atomic_path, load_ingest, made_from, read_meta
from pipeline.timing import PhaseTimer

MAX_TRAJECTORY_VERTICES = 400


#: The recording's chunk batcher: a tick long past any review, and the SDK's default size threshold.
BATCH_FOREVER_S = 1e9
BATCH_BYTES = 2 * 1024 * 1024

def _grid_transform(rr: Any, grid: Any) -> Any:
    """Pixel (u, v) of a flipped grid image -> world (x0 + u res, y0 + (H - v) res)."""
    x0, y0 = grid.origin[0], grid.origin[1]
    return rr.Transform3D(translation=[x0, y0 + grid.height * grid.resolution, 0.0], scale=[grid.resolution, -grid.resolution, 1.0])


def _weight_colors(w: np.ndarray) -> np.ndarray:
    from pipeline.maps.image import heat_rgb

    top = w.max() if w.size and w.max() > 0 else 1.0
    return heat_rgb((0.25 + 0.75 * w / top)[None, :])[0]


def _ellipse(mean: np.ndarray, cov: np.ndarray, *, sigma: float = 2.0, n: int = 32) -> np.ndarray:
    """The ``sigma`` contour of a 2-D Gaussian, (n + 1, 2)."""
    vals, vecs = np.linalg.eigh(0.5 * (cov + cov.T))
    vals = np.clip(vals, 0.0, None)
    a = np.linspace(0.0, 2 * math.pi, n + 1)
    circle = np.stack([np.cos(a), np.sin(a)], axis=-1) * (sigma * np.sqrt(vals))[None, :]
    return mean[None, :] + circle @ vecs.T


def _prefix(xy: np.ndarray, k: int) -> np.ndarray:
    """The path up to and including vertex k, at most MAX_TRAJECTORY_VERTICES vertices."""
    stride = max(1, math.ceil((k + 1) / MAX_TRAJECTORY_VERTICES))
    idx = np.unique(np.append(np.arange(0, k + 1, stride), k))
    p = xy[idx]
    return p[np.isfinite(p).all(axis=1)]


def review_options(conf: dict[str, dict[str, Any]]) -> dict[str, Any] | None:
    """``write_review``'s keywords from the ``[review]`` section (None: ``review.enabled`` is false)."""
    rv = conf["review"]
    if not rv["enabled"]:
        return None
    return {"every": rv["every"], "max_particles": rv["max_particles"], "seed": rv["seed"], "likelihood": rv["likelihood"]}


def write_review(
    run: Path,
    out: Path | None = None,
    *,
    every: int = 1,
    max_particles: int = 2000,
    seed: int = 0,
    likelihood: bool = True,
) -> dict[str, Any]:
    """Write ``out`` (default RUN/review.rrd) atomically; return what went into it. ``likelihood``:
    the scan's coarse likelihood map at each step the filter kept particles (world/likelihood/coarse)."""
    timer = PhaseTimer()
    with timer.phase("import"):  # the rerun SDK (a second in a fresh process)
        import rerun as rr
        import rerun.blueprint as rrb

    if every < 1:
        raise BadConfigError(f"--every {every}: must be >= 1")
    if max_particles < 0:
        raise BadConfigError(f"--max-particles {max_particles}: must be >= 0")
    if not (run / "ingest").is_dir():
        raise BadInputError(run, None, "not a run directory (no ingest/); run `bayeslog ingest LOG -o RUN` first")
    made_from(run, ["ingest", "map", "motion", "filter", "likelihood"])  # refuses any that is stale
    out = out or run / "review.rrd"
    rng = np.random.default_rng(seed)
    data = load_ingest(run)
    timer.lap("load")
    counts: dict[str, Any] = {}

    # A recording id derived from the run and the options: a review of the same run holds the same
    # content (`rerun rrd compare` agrees), though not the same bytes (rows carry time-based ids).
    rid = uuid.uuid5(uuid.NAMESPACE_URL, f"bayeslog:{run.resolve()}:{seed}:{every}:{max_particles}:{likelihood}")
    # Rows are cut into chunks by size alone (2 MiB, the SDK's default), never by the clock: its
    # 0.2 s tick split the same rows 13 / 1 in one review and 1 / 13 in the next on a loaded
    # machine, and `rerun rrd compare` (in order) then failed on equal content.
    batcher = rr.ChunkBatcherConfig(flush_tick=BATCH_FOREVER_S, flush_num_bytes=BATCH_BYTES,
                                    flush_num_rows=rr.ChunkBatcherConfig.DEFAULT().flush_num_rows)
    rec = rr.RecordingStream("bayeslog", recording_id=rid, send_properties=False, batcher_config=batcher)
    blueprint = rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                rrb.Spatial2DView(origin="/world", name="map"),
                rrb.TextDocumentView(origin="/legend", name="legend"),
                row_shares=[6, 1],
            ),
            rrb.Vertical(*(rrb.TimeSeriesView(origin=o, name=title) for o, title in SERIES_VIEWS)),
            column_shares=[3, 2],
        ),
        collapse_panels=True,
    )
    with atomic_path(out) as tmp:
        rec.save(tmp, default_blueprint=blueprint)
        rec.set_log_time_enabled(False)
        timer.lap("open")  # the recording stream, its blueprint and file
        try:
            grid = None
            if (run / "map" / "map.yaml").exists():
                from pipeline.stages.map import run_map

                grid = run_map(run)
                occ = grid.occupancy
                img = np.where(np.isfinite(occ), 255 - 255 * np.clip(occ, 0, 1), 200).astype(np.uint8)
                rec.log("world/map", _grid_transform(rr, grid), static=True)
                rec.log("world/map/occupancy", rr.Image(np.flipud(img), color_model="L", draw_order=-10.0), static=True)
                counts["map"] = [grid.width, grid.height]
            lk = run / "likelihood"
            if grid is not None and lk.is_dir():
                from pipeline.maps.image import heat_rgb

                shown, skipped = 0, 0
                for p in sorted(lk.glob("*.npy")):
                    a = np.load(p)
                    if a.shape != (grid.height, grid.width):
                        skipped += 1  # a layer on another grid (the histogram's belief) would be misplaced
                        continue
                    image = rr.Image(np.flipud(heat_rgb(a, span=20.0)), opacity=0.6, draw_order=-5.0)
                    kind, _, number = p.stem.rpartition("_")
                    # Each layer carries the map's transform itself (not world/likelihood): the coarse
                    # layer beside them has a grid of its own.
                    if kind == "scan" and number.isdigit() and data.scans is not None and int(number) < data.scans.t.shape[0]:
                        # A scan's likelihood map is shown from its scan on, under one entity.
                        k = int(number)
                        rec.log("world/likelihood/scan", _grid_transform(rr, grid), static=True)  # the same for every scan
                        rec.set_time("scan", sequence=k)
                        rec.set_time("time", timestamp=(data.scans.t[k : k + 1] * 1e9).astype("datetime64[ns]")[0])
                        rec.log("world/likelihood/scan", image)
                    else:
                        rec.log(f"world/likelihood/{p.stem}", _grid_transform(rr, grid), image, static=True)
                    shown += 1
                rec.reset_time()
                counts["likelihood_layers"] = shown
                counts["likelihood_layers_skipped"] = skipped
            timer.lap("layers")  # the map and the likelihood layers
            with timer.phase("per_scan"):  # scans, particles, poses, trajectories and series logged
                counts.update(_per_scan(rec, rr, run, data, grid, every=every, max_particles=max_particles, rng=rng,
                                        likelihood=likelihood))
            with timer.phase("write"):
                rec.flush()
        finally:
            with timer.phase("write"):
                rec.disconnect()
    return {"output": str(out), "bytes": out.stat().st_size, "counts": counts, "timings": timer.timings()}


def _per_scan(
    rec: Any, rr: Any, run: Path, data: Any, grid: Any, *, every: int, max_particles: int, rng: np.random.Generator,
    likelihood: bool = True,
) -> dict[str, Any]:
    import pyarrow.parquet as pq

    scans = data.scans
    traj_path = run / "filter" / "trajectory.parquet"
    if traj_path.exists():
        tb = pq.read_table(traj_path)
        cols = {n: tb.column(n).to_numpy() for n in tb.column_names}
        t = cols["t"].astype(np.float64)
        est = np.column_stack([cols["x"], cols["y"], cols["theta"]]).astype(np.float64)
    elif scans is not None:
        cols, t, est = {}, scans.t, None
    else:
        return {}
    n = t.shape[0]
    steps = np.arange(0, n, every)
    counts: dict[str, Any] = {"scans": int(n), "steps": int(steps.size)}

    def times(sel: np.ndarray) -> list[Any]:
        return [
            rr.TimeColumn("scan", sequence=sel.astype(np.int64)),
            rr.TimeColumn("time", timestamp=(t[sel] * 1e9).astype("datetime64[ns]")),
        ]

    # The laser endpoints at the estimated pose (odometry when there is no filter).
    if scans is not None:
        hit, si = associate(t[steps], scans.t, max_diff=1e-6)
        at = est[steps[hit]] if est is not None else scans.odom[si]
        ok = np.isfinite(at).all(axis=1)
        sel, si, at = steps[hit[ok]], si[ok], at[ok]
        if sel.size:
            r = np.asarray(scans.ranges[si], dtype=np.float64)
            good = np.isfinite(r) & (r < scans.range_max) & (r > 0)
            _, ex, ey = beam_endpoints(at, r, scans.angles, scans.mount)
            ex, ey = ex[good], ey[good]
            lengths = good.sum(axis=1)
            rec.send_columns(
                "world/scan", indexes=times(sel),
                columns=rr.Points2D.columns(positions=np.column_stack([ex, ey])).partition(lengths),
            )
            rec.log("world/scan", rr.Points2D.from_fields(radii=0.03, colors=[20, 160, 60]), static=True)
            counts["scan_rows"] = int(sel.size)

    # Trajectories so far: odometry (dead reckoning, moved to start at the estimate's first
    # pose), the filter's estimate and the reference.
    paths: dict[str, np.ndarray] = {}
    if est is not None:
        paths["estimate"] = est[:, :2]
    ref_pose = None
    if data.reference is not None:
        ref_pose = interpolate_poses(data.reference.t, data.reference.xyt, t)[0]
        paths["reference"] = ref_pose[:, :2]
    if scans is not None and scans.odom is not None:
        odom = interpolate_poses(scans.t, scans.odom, t)[0]
        if est is not None and np.isfinite(odom[0]).all():
            odom = compose(est[0], relative(odom[0], odom))
        paths["odometry"] = odom[:, :2]
    colors = {"estimate": [220, 40, 40], "reference": [30, 120, 230], "odometry": [150, 150, 150]}
    for name, xy in paths.items():
        strips = [_prefix(xy, int(k)) for k in steps]
        keep = np.array([s.shape[0] >= 2 for s in strips])
        if not keep.any():
            continue
        kept = [s for s, k in zip(strips, keep, strict=True) if k]
        rec.send_columns(
            f"world/trajectory/{name}", indexes=times(steps[keep]),
            columns=rr.LineStrips2D.columns(strips=kept).partition(np.ones(len(kept), dtype=np.int64)),
        )
        # the name drawn at the line itself: the map view's legend
        rec.log(f"world/trajectory/{name}", rr.LineStrips2D.from_fields(colors=colors[name], radii=0.02, labels=[name],
                                                                         show_labels=True), static=True)
        counts[f"trajectory_{name}_rows"] = int(keep.sum())
    if paths:
        rec.log("legend", rr.TextDocument(_legend(colors, list(paths)), media_type=rr.MediaType.MARKDOWN), static=True)

    if est is not None:
        rec.send_columns(
            "world/estimate/pose", indexes=times(steps),
            columns=rr.Arrows2D.columns(origins=est[steps, :2], vectors=0.5 * np.column_stack([np.cos(est[steps, 2]), np.sin(est[steps, 2])])),
        )
        rec.log("world/estimate/pose", rr.Arrows2D.from_fields(colors=[220, 40, 40]), static=True)
        if "cov_xx" in cols:
            c = np.stack([cols["cov_xx"], cols["cov_xy"], cols["cov_yx"], cols["cov_yy"]], axis=-1).reshape(-1, 2, 2)
            ells = [_ellipse(est[k, :2], c[k]) for k in steps]
            rec.send_columns(
                "world/estimate/covariance", indexes=times(steps),
                columns=rr.LineStrips2D.columns(strips=ells).partition(np.ones(len(ells), dtype=np.int64)),
            )
            rec.log("world/estimate/covariance", rr.LineStrips2D.from_fields(colors=[250, 160, 0], radii=0.015), static=True)

    # The particles of every step the filter kept, thinned to max_particles, coloured by weight.
    ppath = run / "filter" / "particles.parquet"
    if ppath.exists() and max_particles > 0:
        pt = pq.read_table(ppath)
        step = pt.column("step").to_numpy()
        px, py, pw = (pt.column(c).to_numpy() for c in ("x", "y", "weight"))
        bounds = np.flatnonzero(np.diff(step)) + 1
        starts = np.concatenate([[0], bounds])
        ends = np.concatenate([bounds, [step.shape[0]]])
        sel_steps, chunks, lengths, shown = [], [], [], []
        for a, b in zip(starts, ends, strict=True):
            k = int(step[a])
            if k % every:
                continue
            idx = np.arange(a, b)
            if idx.size > max_particles:
                idx = np.sort(rng.choice(idx, max_particles, replace=False))
            sel_steps.append(k)
            chunks.append(idx)
            lengths.append(idx.size)
        if chunks:
            idx = np.concatenate(chunks)
            rgb = np.concatenate([_weight_colors(pw[c]) for c in chunks])
            rec.send_columns(
                "world/particles", indexes=times(np.asarray(sel_steps)),
                columns=rr.Points2D.columns(positions=np.column_stack([px[idx], py[idx]]), colors=rgb).partition(lengths),
            )
            # The filter keeps particles every few scans (filter.every): at the scan after a kept
            # one the cloud is cleared, so a step without particles shows none (not stale ones).
            held = set(sel_steps)
            clear = np.asarray([k + 1 for k in sel_steps if k + 1 < n and k + 1 not in held], dtype=np.int64)
            if clear.size:
                rec.send_columns(
                    "world/particles", indexes=times(clear),
                    columns=rr.Points2D.columns(positions=np.zeros((0, 2))).partition(np.zeros(clear.size, dtype=np.int64)),
                )
            rec.log("world/particles", rr.Points2D.from_fields(radii=0.02), static=True)
            shown = lengths
            counts["particle_clears"] = int(clear.size)
        counts["particle_rows"] = len(shown)
        counts["particles_shown"] = int(sum(shown))

    if likelihood and grid is not None and scans is not None and ppath.exists():
        counts.update(_likelihood_layer(rec, rr, run, scans, grid, t, times, every=every))

    # The motion model's samples (RUN/motion, dead-reckoned from the first scan in the odometry
    # frame), each kept step's cloud on the timeline at its scan and carried onto the estimate
    # there (the reference without a filter): the motion model's spread around where the robot
    # is, not a cloud that drifts off the map with the odometry.
    counts.update(_motion_samples(rec, rr, run, scans, est if est is not None else ref_pose, n, times,
                                  every=every, max_particles=max_particles, rng=rng))

    # Time series: every scan, sent as columns, one view a quantity (SERIES_VIEWS): the error in
    # metres and in degrees, the particle counts, the log-likelihood; where the filter lost track
    # and where its set collapsed, as points on those lines.
    series = {f"particles/{k}": cols[k] for k in ("ess", "n_particles") if k in cols}
    if "log_likelihood" in cols:
        series["log_likelihood/log_likelihood"] = cols["log_likelihood"]
    if est is not None and ref_pose is not None:
        series["error_m/position"] = np.hypot(est[:, 0] - ref_pose[:, 0], est[:, 1] - ref_pose[:, 1])
        series["error_deg/heading"] = np.degrees(np.abs(wrap_angle(est[:, 2] - ref_pose[:, 2])))
    everything = np.arange(n)
    for name, v in series.items():
        v = np.asarray(v, dtype=np.float64)
        ok = np.isfinite(v)
        rec.send_columns(f"series/{name}", indexes=times(everything[ok]), columns=rr.Scalars.columns(scalars=v[ok]))
        rec.log(f"series/{name}", rr.SeriesLines(names=name.split("/")[-1]), static=True)
    marks = _flags(run, cols, t, scans.t if scans is not None else None)
    for name, (rows, on) in marks.items():
        if rows.size and on in series:
            v = np.asarray(series[on], dtype=np.float64)[rows]
            ok = np.isfinite(v)
            if ok.any():
                path = f"series/{on.split('/')[0]}/{name}"
                rec.send_columns(path, indexes=times(rows[ok]), columns=rr.Scalars.columns(scalars=v[ok]))
                rec.log(path, rr.SeriesPoints(names=name, markers="cross", marker_sizes=6.0), static=True)
    counts["series"] = sorted(series)
    counts["flags"] = {k: int(r.size) for k, (r, _) in marks.items()}
    return counts


#: The coarse likelihood layer: cell size [m] (a whole number of the map's cells, at least one),
#: headings the best is taken over, most beams of a scan, and the colour scale's depth [nats, in the
#: filter's tempered ones]: cells further below the best are left clear. 20 nats coloured most of
#: the demo's office; 10 leave the estimate's place and its look-alikes.
LIKELIHOOD_CELL = 0.3
LIKELIHOOD_HEADINGS = 36
LIKELIHOOD_BEAMS = 60
LIKELIHOOD_SPAN = 10.0


def _likelihood_layer(rec: Any, rr: Any, run: Path, scans: Any, grid: Any, t: np.ndarray, times: Any, *,
                      every: int) -> dict[str, Any]:
    """At each step the filter kept particles: the scan's likelihood map under the field the filter
    weighed with (RUN/filter/meta.json), on LIKELIHOOD_CELL cells, shown at its scan and cleared at
    the next, like the particles."""

    import pyarrow.parquet as pq

    from pipeline.filters.mcl import beam_weight
    from pipeline.maps.grid import free_mask
    from pipeline.maps.image import heat_rgb
    from pipeline.sensors.beam import select_beams
    from pipeline.sensors.likelihood_field import LikelihoodField
    from pipeline.sensors.params import FieldParams
    from pipeline.stages.likelihood import coarse_grid, coarse_scan_likelihood

    step = pq.read_table(run / "filter" / "particles.parquet", columns=["step"]).column("step").to_numpy()
    kept = np.unique(step)
    kept = kept[(kept % every == 0) & (kept < t.shape[0])]
    hit, si = associate(t[kept], scans.t, max_diff=1e-6)  # each step's scan
    kept = kept[hit]
    cfg = read_meta(run, "filter").get("config", {}) if (run / "filter" / "meta.json").exists() else {}
    free = free_mask(grid)
    mask, coarse, window = coarse_grid(grid, free, round(LIKELIHOOD_CELL / grid.resolution))
    if kept.size == 0 or not mask.any():
        return {"likelihood_steps": 0}
    default = FieldParams()
    # The filter's field, its hit no sharper than half a coarse cell: a cell is scored at one pose
    # up to half a cell (and half a heading step) from where the robot was, and a sharper hit
    # scores the right cell as a miss (on the demo's log, 0.2 m cells: the best cell was within
    # 0.5 m of the estimate at 84 % of the kept steps with the fitted 0.05 m, 97 % with 0.1 m; 0.3 m
    # cells with 0.15 m: 97 % too, at half the cost of 0.2 m; 30 beams instead of 60: 71 %).
    fc = cfg.get("field", cfg)  # the field's mixture (flat in the meta.json of runs before it was one key)
    sigma = max(float(fc.get("sigma_hit", default.sigma_hit)), 0.5 * coarse.resolution)
    params = FieldParams(z_hit=fc.get("z_hit", default.z_hit), z_rand=fc.get("z_rand", default.z_rand),
                         sigma_hit=sigma, max_dist=fc.get("max_dist", default.max_dist))
    field = LikelihoodField.build(grid, params, z_max=scans.range_max)
    beams = min(int(cfg.get("max_beams", LIKELIHOOD_BEAMS)), LIKELIHOOD_BEAMS)
    used = select_beams(scans.n_beams, beams)
    images = []
    for i in si:
        z = scans.ranges[i, used]
        n_used = int((np.isfinite(z) & (z < scans.range_max) & (z >= scans.range_min)).sum())
        # The scan in the filter's nats: its likelihood to the power it counts as independent beams.
        w = beam_weight(n_used, float(cfg.get("independent_beams", 0.0)))
        v, _ = coarse_scan_likelihood(grid, scans, int(i), field, mask, window, headings=LIKELIHOOD_HEADINGS,
                                      max_beams=beams, weight=w)
        top = np.nanmax(v) if np.isfinite(v).any() else 0.0
        shown = np.isfinite(v) & (v >= top - LIKELIHOOD_SPAN)  # the rest is as good as ruled out: the map shows
        rgba = np.concatenate([heat_rgb(v, span=LIKELIHOOD_SPAN), np.where(shown, 255, 0).astype(np.uint8)[..., None]],
                              axis=-1)
        images.append(np.flipud(rgba))
    h, w_ = images[0].shape[:2]
    path = "world/likelihood/coarse"
    fmt = rr.components.ImageFormat(width=w_, height=h, color_model="RGBA", channel_datatype="U8")
    rec.log(path, _grid_transform(rr, coarse), rr.Image.from_fields(format=fmt, opacity=0.7, draw_order=-4.0),
            static=True)
    rec.send_columns(path, indexes=times(kept), columns=rr.Image.columns(buffer=np.stack(images).reshape(len(images), -1)))
    clear = np.setdiff1d(kept + 1, kept)
    clear = clear[clear < t.shape[0]]
    for k in clear:  # at the scan after each one, as the particles are
        rec.set_time("scan", sequence=int(k))
        rec.set_time("time", timestamp=(t[k : k + 1] * 1e9).astype("datetime64[ns]")[0])
        rec.log(path, rr.Clear(recursive=False))
    rec.reset_time()
    return {"likelihood_steps": int(kept.size), "likelihood_cell_m": coarse.resolution, "likelihood_cells": int(mask.sum()),
            "likelihood_params": {"z_hit": params.z_hit, "sigma_hit": params.sigma_hit, "max_dist": params.max_dist}}


def _legend(colors: dict[str, list[int]], shown: list[str]) -> str:
    """The recording's legend as Markdown: each line's colour and what it is."""
    what = {
        "estimate": "the filter's estimate (its pose: the arrow; its 2-sigma covariance: the orange ellipse)",
        "reference": "the reference poses of the log",
        "odometry": "the raw odometry, moved to the estimate's start (its drift at a glance)",
    }
    rows = [f"| {name} | rgb{tuple(colors[name])} | {what[name]} |" for name in shown]
    return "\n".join(["| line | colour | what it is |", "|---|---|---|", *rows,
                      "", "Particles are coloured by weight; scan endpoints are green; motion samples blue."])


#: Motion samples shown a step, at the most.
MOTION_SAMPLES_SHOWN = 200


def _motion_samples(rec: Any, rr: Any, run: Path, scans: Any, anchor: np.ndarray | None, n: int, times: Any, *,
                    every: int, max_particles: int, rng: np.random.Generator) -> dict[str, Any]:
    import pyarrow.parquet as pq

    path = run / "motion" / "samples.parquet"
    if not path.exists() or scans is None or anchor is None or max_particles == 0:
        return {}
    ok = np.flatnonzero(np.isfinite(scans.odom).all(axis=1))  # motion's steps and the filter's rows both
    tb = pq.read_table(path)
    step = tb.column("step").to_numpy()
    xyt = np.column_stack([tb.column(c).to_numpy() for c in ("x", "y", "theta")]).astype(np.float64)
    order = np.argsort(step, kind="stable")
    step, xyt = step[order], xyt[order]
    starts = np.flatnonzero(np.r_[True, np.diff(step) > 0])
    ends = np.r_[starts[1:], step.shape[0]]
    rows, clouds, lengths = [], [], []
    keep = min(MOTION_SAMPLES_SHOWN, max_particles)
    for a, b in zip(starts, ends, strict=True):
        k = int(step[a])  # the step's row: the k-th scan with odometry
        if k >= min(n, ok.shape[0]) or k % every or not np.isfinite(anchor[k]).all():
            continue
        idx = np.arange(a, b)
        if idx.size > keep:
            idx = np.sort(rng.choice(idx, keep, replace=False))
        odom_k = scans.odom[ok[k]]
        rows.append(k)
        clouds.append(compose(anchor[k], relative(odom_k, xyt[idx]))[:, :2])
        lengths.append(idx.size)
    if not rows:
        return {}
    rec.send_columns(
        "world/motion/samples", indexes=times(np.asarray(rows)),
        columns=rr.Points2D.columns(positions=np.concatenate(clouds)).partition(lengths),
    )
    rec.log("world/motion/samples", rr.Points2D.from_fields(radii=0.01, colors=[90, 90, 220]), static=True)
    return {"motion_sample_rows": len(rows), "motion_samples": int(sum(lengths))}


#: The recording's time-series views: (entity origin, title).
SERIES_VIEWS = (
    ("/series/error_m", "position error [m]"),
    ("/series/error_deg", "heading error [deg]"),
    ("/series/particles", "ESS and particles"),
    ("/series/log_likelihood", "log-likelihood of the scan"),
)


def _flags(run: Path, cols: dict[str, Any], t: np.ndarray, scan_t: np.ndarray | None) -> dict[str, tuple[np.ndarray, str]]:
    """The rows the filter said it lost track at (filter/meta.json: scans, found in the
    trajectory's rows by their stamps) and those where its set had collapsed (ESS below 1 % of
    the particles at an update), each with the series it marks."""

    from pipeline.stages.filter import COLLAPSED_ESS

    n = t.shape[0]
    out: dict[str, tuple[np.ndarray, str]] = {}
    if (run / "filter" / "meta.json").exists() and scan_t is not None:
        lost = [k for k in read_meta(run, "filter").get("lost_at_scans") or [] if 0 <= k < scan_t.shape[0]]
        rows = np.clip(np.searchsorted(t, scan_t[lost]), 0, max(n - 1, 0)) if lost else np.zeros(0, dtype=np.int64)
        out["lost"] = (np.asarray(rows, dtype=np.int64), "log_likelihood/log_likelihood")
    if "ess" in cols and "n_particles" in cols:
        ess, npart = np.asarray(cols["ess"], float), np.asarray(cols["n_particles"], float)
        upd = np.asarray(cols.get("updated", np.ones(n, dtype=bool)), dtype=bool)
        low = np.flatnonzero(upd & (ess < np.maximum(2.0, COLLAPSED_ESS * npart)))
        out["collapsed"] = (low.astype(np.int64), "particles/ess")
    return out
