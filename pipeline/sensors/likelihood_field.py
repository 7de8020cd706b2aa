"""The likelihood field (Probabilistic Robotics, table 6.3): a scan endpoint's likelihood is
z_hit N(d; 0, sigma_hit) + z_rand / z_max, d the distance from the endpoint to the nearest
occupied cell (scipy's Euclidean distance transform). Max-range beams are skipped; endpoints
outside the map or in unknown cells get ``outside`` (by default the z_rand / z_max floor)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit, prange
from numpy.typing import ArrayLike, NDArray
from scipy import ndimage

from pipeline.maps.grid import occupied_mask
from pipeline.sensors.params import FieldParams
from pipeline.types import GridMap

F64 = NDArray[np.float64]


@dataclass(frozen=True)
class LikelihoodField:
    """log p per cell of the grid (float32), and the map geometry to index it."""

    grid: GridMap
    log_p: NDArray[np.float32]
    distance: NDArray[np.float32]  # metres to the nearest occupied cell
    outside: float  # log-likelihood of an endpoint off the map or in unknown space
    z_max: float

    @classmethod
    def build(
        cls,
        grid: GridMap,
        params: FieldParams,
        *,
        z_max: float,
        occupied: float = 0.65,
        outside: float | None = None,
    ) -> LikelihoodField:
        occ = occupied_mask(grid, occupied)
        if occ.any():
            d = ndimage.distance_transform_edt(~occ) * grid.resolution
        else:
            d = np.full(occ.shape, np.inf)
        s = params.sigma_hit
        p = params.z_hit * np.exp(-0.5 * (d / s) ** 2) / (math.sqrt(2 * math.pi) * s) + params.z_rand / z_max
        log_p = np.log(p)
        floor = math.log(params.z_rand / z_max) if params.z_rand > 0 else -50.0
        out = floor if outside is None else outside
        log_p[~np.isfinite(grid.occupancy)] = out
        return cls(grid, log_p.astype(np.float32), d.astype(np.float32), float(out), z_max)

    def log_likelihood(
        self,
        poses: ArrayLike,
        ranges: ArrayLike,
        angles: ArrayLike,
        *,
        mount: tuple[float, float, float] = (0.0, 0.0, 0.0),
        range_min: float = 0.0,
    ) -> F64:
        """sum over usable beams of log p(z_k | x, m) for each pose (N, 3) -> (N,)."""
        r = np.asarray(ranges, dtype=np.float64)
        a = np.asarray(angles, dtype=np.float64)
        ok = np.isfinite(r) & (r < self.z_max) & (r >= range_min)
        x = np.ascontiguousarray(np.asarray(poses, dtype=np.float64).reshape(-1, 3))
        out = np.empty(x.shape[0])
        ox, oy, oyaw = self.grid.origin
        _field_kernel(
            self.log_p,
            x,
            np.ascontiguousarray(r[ok]),
            np.ascontiguousarray(a[ok]),
            mount[0],
            mount[1],
            mount[2],
            ox,
            oy,
            oyaw,
            1.0 / self.grid.resolution,
            np.float32(self.outside),
            out,
        )
        return out


@njit(parallel=True, cache=True)
def _field_kernel(log_p, poses, r, a, mx, my, mth, ox, oy, oyaw, inv_res, outside, out):
    h, w = log_p.shape
    co, so = math.cos(-oyaw), math.sin(-oyaw)
    # Beam endpoints in the robot frame, in cells, once for all poses.
    n = r.shape[0]
    ex = np.empty(n)
    ey = np.empty(n)
    for k in range(n):
        ex[k] = (r[k] * math.cos(a[k] + mth) + mx) * inv_res
        ey[k] = (r[k] * math.sin(a[k] + mth) + my) * inv_res
    for i in prange(poses.shape[0]):
        # The pose in the grid's frame and units.
        dx, dy = poses[i, 0] - ox, poses[i, 1] - oy
        gx0 = (co * dx - so * dy) * inv_res
        gy0 = (so * dx + co * dy) * inv_res
        th = poses[i, 2] - oyaw
        c, s = math.cos(th), math.sin(th)
        total = 0.0
        for k in range(n):
            gx = gx0 + c * ex[k] - s * ey[k]
            gy = gy0 + s * ex[k] + c * ey[k]
            if 0.0 <= gx < w and 0.0 <= gy < h:
                total += log_p[int(gy), int(gx)]
            else:
                total += outside
        out[i] = total
