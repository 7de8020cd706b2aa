"""``bayeslog likelihood``: where in the map could this scan have been taken?

RUN/likelihood/field.npy|png is the likelihood field of the map (log p of an endpoint per
cell). For each chosen scan, scan_NNNNN.npy|png holds log P(z | x, y, theta*, m) over every
confidently free cell, theta* the best of ``headings`` headings: the sensor model alone, the
measurement update a Bayes filter would make from a uniform prior.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

from pipeline import __version__
from pipeline.cache import table_cache
from pipeline.config import load_toml
from pipeline.errors import BadConfigError, BadInputError
from pipeline.maps.grid import cell_centres, free_mask
from pipeline.maps.image import save_npy
from pipeline.maps.picture import likelihood_figure, save_figure
from pipeline.maps.raycast import RangeTable
from pipeline.sensors.beam import beam_log_likelihood_table, beam_log_table, select_beams
from pipeline.sensors.likelihood_field import LikelihoodField
from pipeline.sensors.params import BeamParams, FieldParams
from pipeline.stages.map import run_map
from pipeline.store import load_ingest, made_from, stage_dir, write_json
from pipeline.timing import PhaseTimer
from pipeline.types import GridMap, Scans

MODELS = ("auto", "field", "beam")
#: The pictures show log-likelihoods down to this far below the best (nats); lower is black.
PNG_SPAN = 60.0
#: The beam model's range table: directions per cell, and its largest size (ranges, two bytes each).
TABLE_DIRECTIONS = 360
MAX_TABLE_ENTRIES = 250_000_000
TABLE_BYTES = 2
#: The likelihood field scores at most this many poses a kernel call (24 bytes each).
FIELD_POSES_PER_CALL = 1_000_000


def fitted_sensor(run: Path) -> dict[str, Any]:
    """RUN/sensor/params.toml's [sensor] section ({} when there is none): what ``sensor fit`` found."""
    path = run / "sensor" / "params.toml"
    if not path.exists():
        return {}
    return dict(load_toml(path).get("sensor", {}))


def scan_likelihood(
    grid: GridMap,
    scans: Scans,
    i: int,
    *,
    model: str,
    headings: int,
    max_beams: int,
    field: LikelihoodField | None = None,
    beam: BeamParams | None = None,
    free_cells: np.ndarray | None = None,
    table: RangeTable | None = None,
) -> tuple[np.ndarray, dict[str, Any]]:
    """(log-likelihood map over the grid, NaN off free space; where its maximum is)."""
    free = free_mask(grid) if free_cells is None else free_cells
    rc = np.argwhere(free)
    xy = cell_centres(grid, rc[:, 0], rc[:, 1])
    beams = select_beams(scans.n_beams, max_beams)
    z, a = scans.ranges[i, beams].astype(np.float64), scans.angles[beams]
    best = np.full(rc.shape[0], -np.inf)
    best_th = np.zeros(rc.shape[0])
    if model == "beam" and table is None:
        table = RangeTable.shared(grid, free, directions=TABLE_DIRECTIONS, max_range=scans.range_max)
    log_table = beam_log_table(z, table.max_range, beam) if table is not None and beam is not None else None
    thetas = np.linspace(-np.pi, np.pi, headings, endpoint=False)

    def per_heading() -> Iterator[tuple[float, np.ndarray]]:
        """(heading, log-likelihood of every cell there), in heading order."""
        if model == "field":
            assert field is not None
            # Several headings a kernel call: each call starts the kernel's threads, and on a busy
            # machine that start cost three times the scoring (2,600 calls of a review, 11,000 cells each).
            per = max(1, FIELD_POSES_PER_CALL // max(1, rc.shape[0]))
            for j in range(0, headings, per):
                th = thetas[j : j + per]
                poses = np.column_stack([np.tile(xy, (th.size, 1)), np.repeat(th, rc.shape[0])])
                ll = field.log_likelihood(poses, z, a, mount=scans.mount, range_min=scans.range_min)
                yield from zip(th.tolist(), ll.reshape(th.size, -1), strict=True)
        else:
            assert table is not None and beam is not None
            for th_one in thetas.tolist():
                yield th_one, beam_log_likelihood_table(
                    table, rc[:, 0], rc[:, 1], th_one, z, a, beam, mount=scans.mount, log_table=log_table
                )

    for th_one, ll in per_heading():  # the first of equal bests wins
        better = ll > best
        best[better], best_th[better] = ll[better], th_one
    out = np.full(grid.occupancy.shape, np.nan, dtype=np.float32)
    out[rc[:, 0], rc[:, 1]] = best
    k = int(np.argmax(best))
    return out, {
        "scan": i,
        "t": float(scans.t[i]),
        "max_log_likelihood": float(best[k]),
        "best_pose": [float(xy[k, 0]), float(xy[k, 1]), float(best_th[k])],
        "best_cell": [int(rc[k, 0]), int(rc[k, 1])],
        "cells": int(rc.shape[0]),
    }


def coarse_grid(grid: GridMap, free: np.ndarray, factor: int) -> tuple[np.ndarray, GridMap, tuple[slice, slice]]:
    """A coarser grid for cheap likelihood maps: one cell a ``factor`` x ``factor`` block of the
    map's, evaluated at the block's middle cell when that one is free. Returns the map's cells to
    evaluate (a mask over ``grid``), the coarse grid cropped to the blocks holding one (its
    occupancy NaN: only its geometry is used) and the window that picks those blocks out of a
    map-sized array (``values[window]``)."""
    f = max(1, int(factor))
    off = f // 2
    mask = np.zeros(free.shape, dtype=bool)
    mask[off::f, off::f] = free[off::f, off::f]
    blocks = mask[off::f, off::f]
    rows, cols = np.flatnonzero(blocks.any(axis=1)), np.flatnonzero(blocks.any(axis=0))
    if rows.size == 0:
        r0 = r1 = c0 = c1 = 0
    else:
        r0, r1, c0, c1 = int(rows[0]), int(rows[-1]) + 1, int(cols[0]), int(cols[-1]) + 1
    window = (slice(off + r0 * f, off + r1 * f, f), slice(off + c0 * f, off + c1 * f, f))
    x0, y0, yaw = grid.origin
    res = f * grid.resolution
    c, s = np.cos(yaw), np.sin(yaw)
    origin = (float(x0 + c * c0 * res - s * r0 * res), float(y0 + s * c0 * res + c * r0 * res), float(yaw))
    coarse = GridMap(np.full((max(r1 - r0, 1), max(c1 - c0, 1)), np.nan), res, origin)
    return mask, coarse, window


def coarse_scan_likelihood(
    grid: GridMap,
    scans: Scans,
    i: int,
    field: LikelihoodField,
    mask: np.ndarray,
    window: tuple[slice, slice],
    *,
    headings: int,
    max_beams: int,
    weight: float = 1.0,
) -> tuple[np.ndarray, dict[str, Any]]:
    """:func:`scan_likelihood` (the likelihood field, max over ``headings``) at the cells of
    :func:`coarse_grid`'s ``mask`` only, as the coarse grid's array (float32, NaN off free space)
    times ``weight`` (a filter's exponent on a scan's likelihood, to show its nats)."""
    full, info = scan_likelihood(grid, scans, i, model="field", headings=headings, max_beams=max_beams,
                                 field=field, free_cells=mask)
    out = np.asarray(full[window], dtype=np.float32) * np.float32(weight)
    info["max_log_likelihood"] *= weight
    return out, info


def likelihood_maps(
    run: Path,
    *,
    scans: list[int] | None = None,
    model: str = "auto",
    headings: int = 72,
    max_beams: int = 60,
    sensor: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """The likelihood maps of ``scans`` (RUN/likelihood/). ``sensor``: the [sensor] section whose
    beam mixture and field_* keys score them (None: RUN/sensor/params.toml's, else the defaults)."""
    if model not in MODELS:
        raise BadConfigError(f"--model {model}: expected one of {', '.join(MODELS)}")
    if headings < 1:
        raise BadConfigError(f"--headings {headings}: must be at least 1")
    timer = PhaseTimer()
    sources = made_from(run, ["ingest", "map", *(["sensor"] if sensor is None else [])])
    grid = run_map(run)
    data = load_ingest(run)
    s = data.scans
    if s is None:
        raise BadInputError(run / "ingest", None, "the run has no scans")
    chosen = scans if scans else [0]
    for i in chosen:
        if not 0 <= i < len(s):
            raise BadConfigError(f"--scan {i}: the run has scans 0..{len(s) - 1}")
    se = fitted_sensor(run) if sensor is None else sensor
    timer.lap("load")
    field = LikelihoodField.build(grid, FieldParams.from_section(se), z_max=s.range_max)
    timer.lap("field")  # the likelihood field: a distance transform
    beam = BeamParams.from_section(se)
    free = free_mask(grid)
    table = None
    n_free = int(free.sum())
    fits = n_free * TABLE_DIRECTIONS <= MAX_TABLE_ENTRIES
    why = f"--model {model}"
    if model == "auto":
        # The beam model sees what lies between the laser and the endpoint; the field only how
        # near each endpoint is to some wall, so on a large map with many walls a wrong place
        # can explain a scan as well as the right one (measured on a log simulated on the MIT
        # CSAIL map: the field's best cell was 38-48 m off on 2 of 8 scans, the beam model's
        # within 0.1 m on every one). The beam model when its range table fits.
        model = "beam" if fits else "field"
        why = (
            "the beam model: it sees what lies between the laser and the endpoint (the default when "
            "its range table fits)"
            if fits
            else f"the likelihood field: a beam-model range table of {n_free} free cells would not fit in "
            f"{MAX_TABLE_ENTRIES * TABLE_BYTES / 1e9:.1f} GB"
        )
    if model == "beam":
        if not fits:
            raise BadConfigError(
                f"--model beam: the map has {n_free} free cells; a range table of {n_free} x {TABLE_DIRECTIONS} "
                f"directions would hold {n_free * TABLE_DIRECTIONS * TABLE_BYTES / 1e9:.1f} GB (the limit is "
                f"{MAX_TABLE_ENTRIES * TABLE_BYTES / 1e9:.1f}); use --model field, or a coarser map"
            )
        table = RangeTable.shared(grid, free, directions=TABLE_DIRECTIONS, max_range=s.range_max, store=table_cache())
    timer.lap("range_table")  # the beam model's: rays from every free cell in TABLE_DIRECTIONS directions
    results = []
    with stage_dir(run, "likelihood", sources=sources) as folder:
        inner = field.log_p[field.pad : field.pad + grid.height, field.pad : field.pad + grid.width]
        with timer.phase("write"):
            save_npy(inner, folder / "field.npy")
        with timer.phase("picture"):
            save_figure(likelihood_figure(np.where(free, inner, np.nan), grid, span=None, relative=False,
                                          units="log p of an endpoint in the cell [nats]",
                                          title="the likelihood field (free cells)", cmap="YlOrRd"),
                        folder / "field.png")
        for i in chosen:
            timer.lap("picture")
            lmap, info = scan_likelihood(
                grid,
                s,
                i,
                model=model,
                headings=headings,
                max_beams=max_beams,
                field=field,
                beam=beam,
                free_cells=free,
                table=table,
            )
            timer.lap("scoring")  # every free cell and heading scored (max over the headings)
            with timer.phase("write"):
                save_npy(lmap, folder / f"scan_{i:05d}.npy")
            if data.reference is not None:
                from pipeline.geometry import interpolate_poses

                ref, ok = interpolate_poses(data.reference.t, data.reference.xyt, s.t[i : i + 1])
                if ok[0]:
                    info["reference_pose"] = [float(v) for v in ref[0]]
                    info["error_m"] = float(np.hypot(*(np.asarray(info["best_pose"][:2]) - ref[0, :2])))
            truth = info.get("reference_pose")
            fig = likelihood_figure(
                lmap, grid, span=PNG_SPAN, best=tuple(info["best_pose"]), truth=tuple(truth) if truth else None,
                title=f"scan {i}, {model} model, the best heading per cell"
                + (f"\nbest cell {info['error_m']:.2f} m from the true pose" if "error_m" in info else ""),
            )
            save_figure(fig, folder / f"scan_{i:05d}.png")
            results.append(info)
        timer.lap("picture")
        meta = {
            "stage": "likelihood",
            "version": __version__,
            "model": model,
            "model_why": why,
            "headings": headings,
            "max_beams": max_beams,
            "sensor": beam.to_dict() if model == "beam" else asdict(FieldParams.from_section(se)),
            "scans": results,
            "timings": timer.timings(),
        }
        write_json(folder / "meta.json", meta)
    return meta
