"""Motion and maps (Probabilistic Robotics, section 5.6): a robot does not pass through walls.
The book multiplies the motion model by p(x | m), zero for a pose in an occupied cell; a particle
that moved 0.5 m in one update can also have jumped a wall it did not end in, so here the whole
straight path from the old pose to the new one is tested."""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange
from numpy.typing import NDArray

from pipeline.maps.grid import occupied_mask
from pipeline.types import GridMap


def wall_cells(grid: GridMap) -> NDArray[np.uint8]:
    """1 where a cell is known to be occupied (unknown cells do not block: a map built from a
    log's poses leaves unseen space unknown, and the robot may well be there)."""
    return np.ascontiguousarray(occupied_mask(grid).astype(np.uint8))


def path_blocked(walls: NDArray[np.uint8], grid: GridMap, start: NDArray[np.float64], end: NDArray[np.float64]) -> NDArray[np.bool_]:
    """For each particle, whether the straight path from ``start`` (N, 3) to ``end`` (N, 3)
    enters an occupied cell of ``walls`` (:func:`wall_cells`) other than its start cell, sampled
    every half cell."""
    ox, oy, oyaw = grid.origin
    out = np.zeros(start.shape[0], dtype=np.bool_)
    _blocked_kernel(
        walls,
        np.ascontiguousarray(start, dtype=np.float64),
        np.ascontiguousarray(end, dtype=np.float64),
        float(ox),
        float(oy),
        float(oyaw),
        1.0 / grid.resolution,
        out,
    )
    return out


@njit(parallel=True, cache=True)
def _blocked_kernel(walls, a, b, ox, oy, oyaw, inv_res, out):
    h, w = walls.shape
    co, so = math.cos(-oyaw), math.sin(-oyaw)
    for i in prange(a.shape[0]):
        ax, ay = a[i, 0] - ox, a[i, 1] - oy
        bx, by = b[i, 0] - ox, b[i, 1] - oy
        # in cells, along the grid's axes
        gx0, gy0 = (co * ax - so * ay) * inv_res, (so * ax + co * ay) * inv_res
        gx1, gy1 = (co * bx - so * by) * inv_res, (so * bx + co * by) * inv_res
        steps = int(2.0 * max(abs(gx1 - gx0), abs(gy1 - gy0))) + 1
        hit = False
        c0, r0 = math.floor(gx0), math.floor(gy0)
        for k in range(1, steps + 1):
            f = k / steps
            c = math.floor(gx0 + f * (gx1 - gx0))
            r = math.floor(gy0 + f * (gy1 - gy0))
            # not the start cell: a particle in a wall (a jittered start) may leave it
            if (r != r0 or c != c0) and 0 <= r < h and 0 <= c < w and walls[r, c]:
                hit = True
                break
        out[i] = hit
