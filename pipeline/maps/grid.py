"""Grid geometry: world coordinates to cells and back, free-space masks."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pipeline.types import GridMap

F64 = NDArray[np.float64]


def world_to_cell(grid: GridMap, xy: ArrayLike) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """(row, col) of the cells holding world points (N, 2); may lie outside the grid."""
    p = np.asarray(xy, dtype=np.float64)
    ox, oy, oyaw = grid.origin
    dx, dy = p[..., 0] - ox, p[..., 1] - oy
    c, s = np.cos(-oyaw), np.sin(-oyaw)
    gx, gy = c * dx - s * dy, s * dx + c * dy
    return np.floor(gy / grid.resolution).astype(np.int64), np.floor(gx / grid.resolution).astype(np.int64)


def cell_centres(grid: GridMap, rows: ArrayLike, cols: ArrayLike) -> F64:
    """World (x, y) of the centres of cells."""
    r, c = np.asarray(rows, dtype=np.float64), np.asarray(cols, dtype=np.float64)
    gx, gy = (c + 0.5) * grid.resolution, (r + 0.5) * grid.resolution
    ox, oy, oyaw = grid.origin
    cs, sn = np.cos(oyaw), np.sin(oyaw)
    return np.stack([ox + cs * gx - sn * gy, oy + sn * gx + cs * gy], axis=-1)


def free_mask(grid: GridMap, max_occupancy: float = 0.15) -> NDArray[np.bool_]:
    """Cells known to be free: occupancy probability at most ``max_occupancy``."""
    occ = grid.occupancy
    return np.isfinite(occ) & (occ <= max_occupancy)


def occupied_mask(grid: GridMap, min_occupancy: float = 0.65) -> NDArray[np.bool_]:
    """Cells known to be occupied."""
    occ = grid.occupancy
    return np.isfinite(occ) & (occ >= min_occupancy)
