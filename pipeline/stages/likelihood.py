"""``bayeslog likelihood``: where in the map could this scan have been taken?

RUN/likelihood/field.npy|png is the likelihood field of the map (log p of an endpoint per
cell). For each chosen scan, scan_NNNNN.npy|png holds log P(z | x, y, theta*, m) over every
confidently free cell, theta* the best of ``headings`` headings: the sensor model alone, the
measurement update a Bayes filter would make from a uniform prior.
"""

from __future__ import annotations

import time
import tomllib
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

from pipeline import __version__
from pipeline.errors import BadConfigError, BadInputError
from pipeline.maps.grid import cell_centres, free_mask
from pipeline.maps.image import save_npy
from pipeline.maps.picture import likelihood_figure, save_figure
from pipeline.maps.raycast import RangeTable, RayCaster
from pipeline.sensors.beam import beam_log_likelihood_table, beam_log_table, select_beams
from pipeline.sensors.likelihood_field import LikelihoodField
from pipeline.sensors.params import BeamParams, FieldParams
from pipeline.stages.map import run_map
from pipeline.store import load_ingest, stage_dir, write_json
from pipeline.types import GridMap, Scans

MODELS = ("auto", "field", "beam")
#: The pictures show log-likelihoods down to this far below the best (nats); lower is black.
PNG_SPAN = 60.0
#: The beam model's range table: directions per cell, and its largest size (float32 entries).
TABLE_DIRECTIONS = 360
MAX_TABLE_ENTRIES = 250_000_000


def _fitted(run: Path) -> dict[str, Any]:
    path = run / "sensor" / "params.toml"
    if not path.exists():
        return {}
    try:
        return dict(tomllib.loads(path.read_text()).get("sensor", {}))
    except tomllib.TOMLDecodeError as err:
        raise BadInputError(path, None, f"not valid TOML: {err}") from None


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
        table = RangeTable.build(
            RayCaster.build(grid), free, directions=TABLE_DIRECTIONS, max_range=scans.range_max
        )
    log_table = beam_log_table(z, table.max_range, beam) if table is not None and beam is not None else None
    for th in np.linspace(-np.pi, np.pi, headings, endpoint=False):
        if model == "field":
            assert field is not None
            poses = np.column_stack([xy, np.full(rc.shape[0], th)])
            ll = field.log_likelihood(poses, z, a, mount=scans.mount, range_min=scans.range_min)
        else:
            assert table is not None and beam is not None
            ll = beam_log_likelihood_table(
                table, rc[:, 0], rc[:, 1], th, z, a, beam, mount=scans.mount, log_table=log_table
            )
        better = ll > best
        best[better], best_th[better] = ll[better], th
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


def likelihood_maps(
    run: Path,
    *,
    scans: list[int] | None = None,
    model: str = "auto",
    headings: int = 72,
    max_beams: int = 60,
) -> dict[str, Any]:
    if model not in MODELS:
        raise BadConfigError(f"--model {model}: expected one of {', '.join(MODELS)}")
    if headings < 1:
        raise BadConfigError(f"--headings {headings}: must be at least 1")
    t0 = time.perf_counter()
    grid = run_map(run)
    data = load_ingest(run)
    s = data.scans
    if s is None:
        raise BadInputError(run / "ingest", None, "the run has no scans")
    chosen = scans if scans else [0]
    for i in chosen:
        if not 0 <= i < len(s):
            raise BadConfigError(f"--scan {i}: the run has scans 0..{len(s) - 1}")
    fitted = _fitted(run)
    field = LikelihoodField.build(grid, FieldParams.from_section(fitted), z_max=s.range_max)
    beam = BeamParams.from_section(fitted)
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
            f"{MAX_TABLE_ENTRIES * 4 / 1e9:.1f} GB"
        )
    if model == "beam":
        if not fits:
            raise BadConfigError(
                f"--model beam: the map has {n_free} free cells; a range table of {n_free} x {TABLE_DIRECTIONS} "
                f"directions would hold {n_free * TABLE_DIRECTIONS * 4 / 1e9:.1f} GB (the limit is "
                f"{MAX_TABLE_ENTRIES * 4 / 1e9:.1f}); use --model field, or a coarser map"
            )
        table = RangeTable.build(
            RayCaster.build(grid), free, directions=TABLE_DIRECTIONS, max_range=s.range_max
        )
    results = []
    with stage_dir(run, "likelihood", keep=("belief_*",)) as folder:
        inner = field.log_p[field.pad : field.pad + grid.height, field.pad : field.pad + grid.width]
        save_npy(inner, folder / "field.npy")
        save_figure(likelihood_figure(np.where(free, inner, np.nan), grid, span=None, relative=False,
                                      units="log p of an endpoint in the cell [nats]",
                                      title="the likelihood field (free cells)", cmap="YlOrRd"),
                    folder / "field.png")
        for i in chosen:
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
        meta = {
            "stage": "likelihood",
            "version": __version__,
            "model": model,
            "model_why": why,
            "headings": headings,
            "max_beams": max_beams,
            "sensor": beam.to_dict() if model == "beam" else asdict(FieldParams.from_section(fitted)),
            "scans": results,
            "timings": {"total_s": time.perf_counter() - t0},
        }
        write_json(folder / "meta.json", meta)
    return meta
