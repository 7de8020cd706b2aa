"""``bayeslog map load`` (and ``map build``): the run's map in RUN/map/."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from pipeline import __version__
from pipeline.maps.mapserver import load_map, load_map_server, save_map_server
from pipeline.store import sha256_of, stage_dir, write_json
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


def write_run_map(run: Path, grid: GridMap, meta: dict[str, Any]) -> dict[str, Any]:
    """RUN/map/map.yaml + map.pgm + meta.json, atomically."""
    meta = {"stage": "map", "version": __version__, **meta, "counts": map_counts(grid)}
    with stage_dir(run, "map") as folder:
        save_map_server(grid, folder / "map.yaml")
        write_json(folder / "meta.json", meta)
    return meta


def load_into_run(map_path: Path, run: Path) -> dict[str, Any]:
    """``bayeslog map load MAP RUN``."""
    grid = load_map(map_path)
    return write_run_map(run, grid, {"source": str(map_path), "sha256": sha256_of(map_path), "how": "loaded"})


def run_map(run: Path) -> GridMap:
    """The run's map (RUN/map/map.yaml)."""
    return load_map_server(run / "map" / "map.yaml")
