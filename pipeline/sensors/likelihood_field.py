"""The likelihood field (Probabilistic Robotics, table 6.3): a scan endpoint's likelihood is a
function of d, the distance from the endpoint to the nearest occupied cell (scipy's Euclidean
distance transform), by :meth:`FieldParams.log_density` (a hit part around the wall and an
unexplained part, over d capped at ``max_dist``). Max-range beams are skipped; endpoints in
unknown cells, or farther than ``margin`` outside the map, get ``outside`` (by default the
unexplained floor). Within the margin the field goes on: the map's edge is where the
drawing stops, not a wall, and a reading a little beyond a wall on the edge is as likely as
one a little beyond any other wall."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numba import njit, prange
from numpy.typing import ArrayLike, NDArray
from scipy import ndimage

from pipeline.errors import BadInputError
from pipeline.maps.grid import occupied_mask
from pipeline.sensors.params import FieldParams
from pipeline.types import GridMap

F64 = NDArray[np.float64]

LOG_P_MIN = -50.0


@dataclass(frozen=True)
class LikelihoodField:
    """log p per cell of the grid (float32), and the map geometry to index it."""

    grid: GridMap
    log_p: NDArray[np.float32]  # over the map padded by ``pad`` cells on every side
    distance: NDArray[np.float32]  # metres to the nearest occupied cell, same padded shape
    outside: float  # log-likelihood of an endpoint off the map or in unknown space
    z_max: float
    pad: int = 0
    _cache: list[tuple[F64, NDArray[np.intp], NDArray[np.bool_]]] = field(
        default_factory=list, repr=False, compare=False
    )

    @classmethod
    def build(
        cls,
        grid: GridMap,
        params: FieldParams,
        *,
        z_max: float,
        occupied: float = 0.65,
        outside: float | None = None,
        margin: float = 1.0,
    ) -> LikelihoodField:
        pad = max(0, math.ceil(margin / grid.resolution))
        h, w = grid.occupancy.shape
        if (h + 2 * pad + 2) * (w + 2 * pad + 2) >= 1 << 31:  # the particles' kernel indexes cells by int32
            raise BadInputError(None, None, f"a map of {h} x {w} cells: the likelihood field takes fewer than 2^31"
                                            " with its margin; use a coarser resolution")
        occ = np.pad(occupied_mask(grid, occupied), pad, constant_values=False)
        if occ.any():
            d = ndimage.distance_transform_edt(~occ) * grid.resolution
        else:
            d = np.full(occ.shape, np.inf)
        # A sharp field with no random part would give -inf far from walls: -50 nats is
        # already beyond anything a particle set can recover from.
        log_p = np.maximum(params.log_density(d), LOG_P_MIN)
        out = max(params.floor, LOG_P_MIN) if outside is None else outside
        unknown = np.pad(~np.isfinite(grid.occupancy), pad, constant_values=False)
        log_p[unknown] = out
        # The outermost ring holds the outside value: endpoints beyond it are clamped onto it,
        # so the kernel needs no bounds test (and runs branch-free).
        log_p = np.pad(log_p, 1, constant_values=out)
        d = np.pad(d, 1, constant_values=np.inf)
        pad += 1
        return cls(grid, log_p.astype(np.float32), d.astype(np.float32), float(out), z_max, pad)

    def with_params(self, params: FieldParams) -> LikelihoodField:
        """The same field (distances, unknown cells) under another mixture; endpoints off the
        map or in unknown space get its floor."""
        levels, inverse, unknown = self._levels()
        out = max(params.floor, LOG_P_MIN)
        table = np.maximum(params.log_density(levels), LOG_P_MIN).astype(np.float32)
        log_p = table[inverse]
        log_p[unknown] = np.float32(out)
        return LikelihoodField(self.grid, log_p, self.distance, float(out), self.z_max, self.pad, self._cache)

    def _levels(self) -> tuple[F64, NDArray[np.intp], NDArray[np.bool_]]:
        """The distinct distances (a grid's are few), each cell's index into them, and the
        unknown cells (with the outside ring): built once, shared by the fields derived."""
        if not self._cache:
            levels, inverse = np.unique(self.distance, return_inverse=True)
            unknown = np.pad(~np.isfinite(self.grid.occupancy), self.pad - 1, constant_values=False)
            self._cache.append((levels.astype(np.float64), inverse.reshape(self.distance.shape),
                                np.pad(unknown, 1, constant_values=True)))
        return self._cache[0]

    def cell_distance(self, rows: NDArray[np.int64], cols: NDArray[np.int64]) -> F64:
        """Distances (m) at grid cells (the map's own indices; NaN beyond the padding)."""
        r, c = rows + self.pad, cols + self.pad
        h, w = self.distance.shape
        inside = (r >= 0) & (c >= 0) & (r < h) & (c < w)
        out = np.full(r.shape, np.nan)
        out[inside] = self.distance[r[inside], c[inside]]
        return out

    def _kernel_args(self, poses: ArrayLike, ranges: ArrayLike, angles: ArrayLike, *,
                     mount: tuple[float, float, float], range_min: float) -> tuple[Any, ...]:
        """The kernels' arguments after the field: poses, the usable beams' ranges and angles,
        the mount, the padded field's origin and 1 / resolution."""
        r = np.asarray(ranges, dtype=np.float64)
        a = np.asarray(angles, dtype=np.float64)
        ok = np.isfinite(r) & (r < self.z_max) & (r >= range_min)
        x = np.ascontiguousarray(np.asarray(poses, dtype=np.float64).reshape(-1, 3))
        ox, oy, oyaw = self.grid.origin
        # The padded field's origin: ``pad`` cells before the map's, along the map's axes.
        off = self.pad * self.grid.resolution
        ox, oy = ox - off * (math.cos(oyaw) - math.sin(oyaw)), oy - off * (math.sin(oyaw) + math.cos(oyaw))
        return (x, np.ascontiguousarray(r[ok]), np.ascontiguousarray(a[ok]), mount[0], mount[1], mount[2],
                ox, oy, oyaw, 1.0 / self.grid.resolution)

    def beam_log_likelihoods(
        self,
        poses: ArrayLike,
        ranges: ArrayLike,
        angles: ArrayLike,
        *,
        mount: tuple[float, float, float] = (0.0, 0.0, 0.0),
        range_min: float = 0.0,
    ) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
        """Per pose (N) and usable beam (K): log p(z_k | x, m) and the endpoint's distance to
        the nearest wall [m] (inf off the field), each (N, K)."""
        x, r, a, mx, my, mth, ox, oy, oyaw, inv = self._kernel_args(poses, ranges, angles, mount=mount,
                                                                    range_min=range_min)
        lp = np.empty((x.shape[0], r.shape[0]), dtype=np.float32)
        dist = np.empty_like(lp)
        _field_beams_kernel(self.log_p, self.distance, x, r, a, mx, my, mth, ox, oy, oyaw, inv, lp, dist)
        return lp, dist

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
        x, r, a, mx, my, mth, ox, oy, oyaw, inv = self._kernel_args(poses, ranges, angles, mount=mount,
                                                                    range_min=range_min)
        out = np.empty(x.shape[0])
        _field_kernel(self.log_p.ravel(), self.log_p.shape[0], self.log_p.shape[1], x, r, a, mx, my, mth,
                      ox, oy, oyaw, inv, out)
        return out


def beam_skip_mask(near: NDArray[np.bool_], weights: F64, *, threshold: float, error_threshold: float) -> NDArray[np.bool_]:
    """The beams to score (nav2_amcl's beam skipping, ``do_beamskip``): those whose endpoint lies
    near a wall (``near``, (N, K)) for at least ``threshold`` of the belief (``weights``, (N,),
    normalised; nav2 counts particles). A beam the belief does not explain is an object the map
    lacks, and would pull the particles that happen to explain it. If more than ``error_threshold``
    of the beams would be skipped, every beam is scored: the belief is more likely wrong than the
    scan mostly clutter."""
    share = weights @ near if near.size else np.zeros(near.shape[1])
    keep = share >= threshold
    if keep.size and (~keep).sum() > error_threshold * keep.size:
        return np.ones(keep.shape, dtype=bool)
    return np.asarray(keep)


@njit(cache=True, fastmath=True, inline="always")
def _robot_endpoints(r, a, mx, my, mth, inv_res):
    """Beam endpoints in the robot frame, in cells (once for all poses)."""
    n = r.shape[0]
    ex = np.empty(n)
    ey = np.empty(n)
    for k in range(n):
        ex[k] = (r[k] * math.cos(a[k] + mth) + mx) * inv_res
        ey[k] = (r[k] * math.sin(a[k] + mth) + my) * inv_res
    return ex, ey


@njit(cache=True, fastmath=True, inline="always")
def _grid_pose(x, y, theta, ox, oy, oyaw, co, so, inv_res):
    """A pose in the field's frame and units: its cell coordinates and heading's cos, sin
    (``co``, ``so``: of -oyaw)."""
    dx, dy = x - ox, y - oy
    th = theta - oyaw
    return (co * dx - so * dy) * inv_res, (so * dx + co * dy) * inv_res, math.cos(th), math.sin(th)


#: Poses a thread takes at a time in :func:`_field_kernel` (one cell buffer for them all).
POSE_BLOCK = 64


@njit(parallel=True, cache=True, fastmath=True)
def _field_kernel(flat, h, w, poses, r, a, mx, my, mth, ox, oy, oyaw, inv_res, out):
    # Two passes a pose: the beams' cells first (arithmetic only, so it runs in SIMD lanes), then
    # the sum of their values, in beam order (the same floats as one pass; the gathers alone then
    # wait on memory). 1.75x faster than one pass at 10,000 poses x 180 beams on Wean Hall.
    ex, ey = _robot_endpoints(r, a, mx, my, mth, inv_res)
    co, so = math.cos(-oyaw), math.sin(-oyaw)
    n, m = r.shape[0], poses.shape[0]
    for b in prange((m + POSE_BLOCK - 1) // POSE_BLOCK):
        cell = np.empty(n, dtype=np.int32)
        for i in range(b * POSE_BLOCK, min(m, (b + 1) * POSE_BLOCK)):
            gx0, gy0, c, s = _grid_pose(poses[i, 0], poses[i, 1], poses[i, 2], ox, oy, oyaw, co, so, inv_res)
            for k in range(n):
                # Clamped onto the outside ring when off the field (min/max also catch NaN poses,
                # which convert to the lowest int32).
                ix = min(max(np.int32(gx0 + c * ex[k] - s * ey[k]), 0), w - 1)
                iy = min(max(np.int32(gy0 + s * ex[k] + c * ey[k]), 0), h - 1)
                cell[k] = iy * w + ix
            total = 0.0
            for k in range(n):
                total += flat[cell[k]]
            out[i] = total


@njit(parallel=True, cache=True, fastmath=True)
def _field_beams_kernel(log_p, dist, poses, r, a, mx, my, mth, ox, oy, oyaw, inv_res, lp_out, d_out):
    h, w = log_p.shape
    ex, ey = _robot_endpoints(r, a, mx, my, mth, inv_res)
    co, so = math.cos(-oyaw), math.sin(-oyaw)
    for i in prange(poses.shape[0]):
        gx0, gy0, c, s = _grid_pose(poses[i, 0], poses[i, 1], poses[i, 2], ox, oy, oyaw, co, so, inv_res)
        for k in range(r.shape[0]):
            ix = min(max(int(gx0 + c * ex[k] - s * ey[k]), 0), w - 1)
            iy = min(max(int(gy0 + s * ex[k] + c * ey[k]), 0), h - 1)
            lp_out[i, k] = log_p[iy, ix]
            d_out[i, k] = dist[iy, ix]
