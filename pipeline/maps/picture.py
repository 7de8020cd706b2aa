"""A map as a picture a person reads right in any image viewer: walls black, free white, unknown
blue-grey (map_server's raw mode, which bayeslog keeps for graded maps, shows free space black)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from pipeline.types import GridMap

#: Map shades: walls black, free white, unknown a light blue-grey (not a grey a wall could be).
WALL, FREE, UNKNOWN = (0.0, 0.0, 0.0), (1.0, 1.0, 1.0), (0.85, 0.88, 0.93)


def map_rgb(grid: GridMap, *, free_below: float = 0.25, occupied_above: float = 0.65) -> NDArray[np.float64]:
    """(H, W, 3) colours of a map, row 0 at the top (as imshow draws it): walls, free and unknown
    each their own colour, the cells in between a grey by their probability."""
    occ = np.asarray(grid.occupancy, dtype=np.float64)
    known = np.isfinite(occ)
    p = np.where(known, np.clip(occ, 0.0, 1.0), 0.0)
    grey = (1.0 - p)[..., None] * np.ones(3)
    rgb = np.where((p >= occupied_above)[..., None], WALL, grey)
    rgb = np.where((p <= free_below)[..., None], FREE, rgb)
    rgb = np.where(known[..., None], rgb, UNKNOWN)
    return np.asarray(np.flipud(rgb), dtype=np.float64)


def save_map_png(grid: GridMap, path: Path) -> None:
    """:func:`map_rgb` as an 8-bit PNG, one pixel a cell (a temporary name, then renamed)."""
    from PIL import Image

    rgb = np.round(map_rgb(grid) * 255).astype(np.uint8)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}.png")
    Image.fromarray(rgb, "RGB").save(tmp)
    os.replace(tmp, path)
