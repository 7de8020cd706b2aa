"""Occupancy grid mapping with known poses (Probabilistic Robotics, table 9.1) in log-odds,
with an inverse range-sensor model along each beam: the cells a beam crosses before its
endpoint are evidence of free space, the endpoint's cell of an obstacle; a max-range beam
clears free space only (up to ``clear_range``) and marks nothing."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit
from numpy.typing import NDArray

from pipeline.geometry import beam_endpoints
from pipeline.maps.raycast import traversal_start
from pipeline.types import GridMap

F64 = NDArray[np.float64]

#: How far a beam clears free space by default (m): beyond a few metres, "no return" is as
#: often glass or an open door as open space, and clearing through them erases real walls.
CLEAR_RANGE = 5.0


@dataclass(frozen=True)
class InverseSensorModel:
    """Log-odds increments and bounds; p_occ and p_free are the model's beliefs per hit."""

    p_occ: float = 0.7
    p_free: float = 0.35
    clamp: float = 6.0

    @property
    def l_occ(self) -> float:
        return math.log(self.p_occ / (1 - self.p_occ))

    @property
    def l_free(self) -> float:
        return math.log(self.p_free / (1 - self.p_free))


@njit(cache=True)
def _integrate(logodds, touched, ox, oy, ex, ey, hit, l_occ, l_free, clamp):
    """One beam per row: from (ox, oy) to (ex, ey) in cell units; traverse with Amanatides-Woo."""
    h, w = logodds.shape
    for k in range(ox.shape[0]):
        x0, y0, x1, y1 = ox[k], oy[k], ex[k], ey[k]
        dx, dy = x1 - x0, y1 - y0
        length = math.hypot(dx, dy)
        if length <= 0:
            continue
        dx, dy = dx / length, dy / length
        cx, cy, sx, tmx, tdx, sy, tmy, tdy = traversal_start(x0, y0, dx, dy, 0.0)
        # The endpoint's cell: a hair past the reading, so that a beam that ends exactly on a
        # cell boundary (as a ray cast to a wall does) ends in the wall, from either side.
        gx, gy = math.floor(x1 + 1e-6 * dx), math.floor(y1 + 1e-6 * dy)
        t = 0.0
        while t < length and not (cx == gx and cy == gy):
            if 0 <= cx < w and 0 <= cy < h:
                logodds[cy, cx] = max(-clamp, logodds[cy, cx] + l_free)
                touched[cy, cx] = True
            if tmx < tmy:
                cx += sx
                t = tmx
                tmx += tdx
            else:
                cy += sy
                t = tmy
                tmy += tdy
        if hit[k] and 0 <= gx < w and 0 <= gy < h:
            logodds[gy, gx] = min(clamp, logodds[gy, gx] + l_occ)
            touched[gy, gx] = True


def build_map(
    poses: F64,
    ranges: NDArray[np.floating],
    angles: F64,
    *,
    range_max: float,
    range_min: float = 0.0,
    mount: tuple[float, float, float] = (0.0, 0.0, 0.0),
    resolution: float = 0.05,
    clear_range: float | None = None,
    model: InverseSensorModel | None = None,
    margin: float = 1.0,
) -> GridMap:
    """A grid map from scans at known poses (N, 3); ranges (N, B) over beam angles (B,)."""
    model = model or InverseSensorModel()
    clear = min(range_max, clear_range) if clear_range is not None else min(range_max, CLEAR_RANGE)
    r = np.asarray(ranges, dtype=np.float64)
    usable = np.isfinite(r) | np.isposinf(r)
    usable &= ~(r < range_min)
    is_max = np.isposinf(r) | (r >= range_max)
    length = np.where(is_max, clear, np.minimum(r, clear))
    hit = usable & ~is_max & (r <= clear)
    lp, ex, ey = beam_endpoints(poses, length, angles, mount)
    use = usable & np.isfinite(length)
    xs = np.concatenate([np.broadcast_to(lp[:, 0:1], ex.shape)[use], ex[use]])
    ys = np.concatenate([np.broadcast_to(lp[:, 1:2], ey.shape)[use], ey[use]])
    x0, y0 = xs.min() - margin, ys.min() - margin
    w = math.ceil((xs.max() + margin - x0) / resolution)
    h = math.ceil((ys.max() + margin - y0) / resolution)
    logodds = np.zeros((h, w))
    touched = np.zeros((h, w), dtype=np.bool_)
    ox = (np.broadcast_to(lp[:, 0:1], ex.shape)[use] - x0) / resolution
    oy = (np.broadcast_to(lp[:, 1:2], ey.shape)[use] - y0) / resolution
    _integrate(
        logodds,
        touched,
        ox,
        oy,
        (ex[use] - x0) / resolution,
        (ey[use] - y0) / resolution,
        hit[use],
        model.l_occ,
        model.l_free,
        model.clamp,
    )
    occ = np.where(touched, 1.0 - 1.0 / (1.0 + np.exp(logodds)), np.nan)
    return GridMap(occ, resolution, (float(x0), float(y0), 0.0))


def endpoint_agreement(
    grid: GridMap,
    poses: F64,
    ranges: NDArray[np.floating],
    angles: F64,
    *,
    range_max: float,
    mount: tuple[float, float, float] = (0.0, 0.0, 0.0),
    within: float = 0.1,
) -> float:
    """The share of non-max-range endpoints within ``within`` m of an occupied cell: how well a
    map and a trajectory explain the scans (1 for a perfect map and poses)."""
    from scipy import ndimage

    from pipeline.maps.grid import occupied_mask, world_to_cell

    occ = occupied_mask(grid)
    d = ndimage.distance_transform_edt(~occ) * grid.resolution
    r = np.asarray(ranges, dtype=np.float64)
    ok = np.isfinite(r) & (r < range_max)
    _, ex, ey = beam_endpoints(poses, r, angles, mount)
    ex, ey = ex[ok], ey[ok]
    rows, cols = world_to_cell(grid, np.stack([ex, ey], axis=-1))
    inside = (rows >= 0) & (cols >= 0) & (rows < grid.height) & (cols < grid.width)
    near = np.zeros(rows.shape, dtype=bool)
    near[inside] = d[rows[inside], cols[inside]] <= within
    return float(near.mean()) if near.size else 0.0
