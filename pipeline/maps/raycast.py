"""Ray casting on an occupancy grid: the expected range of many (x, y, theta) rays at once.

Two methods over the same "blocked" cells (occupancy >= a threshold; unknown cells block
or not, by choice):

* :func:`cast_exact`, the reference: a grid traversal (Amanatides and Woo, 1987) that visits
  every cell the ray crosses and stops at the first blocked one.
* :func:`cast` on a :class:`RayCaster`, the fast one: sphere tracing on the Euclidean distance
  transform while far from obstacles (a jump of the distance to the nearest blocked cell,
  less a cell diagonal, can skip nothing; a coarse level of 8 x 8 blocks serves the long jumps
  from cache), and the exact traversal for the last cells near one. It visits the same cells
  as the reference where it matters, so the two agree.

A range is the distance from the ray's origin to where it enters the first blocked cell;
``max_range`` when it meets none within ``max_range`` or leaves the map; 0 from inside one.
"""

from __future__ import annotations

import hashlib
import math
from collections import OrderedDict
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numba import njit, prange
from numpy.typing import ArrayLike, NDArray
from scipy import ndimage

from pipeline.maps.grid import occupied_mask
from pipeline.types import GridMap

F64 = NDArray[np.float64]

#: The step (m) a :class:`RangeTable` keeps its ranges in, and the beam model looks them up in.
TABLE_STEP = 0.01


def blocked_cells(
    grid: GridMap, *, threshold: float = 0.65, unknown_blocks: bool = False
) -> NDArray[np.uint8]:
    """1 where a beam stops: occupied cells, and unknown ones if ``unknown_blocks``."""
    b = occupied_mask(grid, threshold)
    if unknown_blocks:
        b |= ~np.isfinite(grid.occupancy)
    return b.astype(np.uint8)


def _map_frame(grid: GridMap, x: ArrayLike, y: ArrayLike, theta: ArrayLike) -> tuple[F64, F64, F64]:
    """Rays in grid units (cells) of the map's own frame."""
    ox, oy, oyaw = grid.origin
    x, y, th = (
        np.ascontiguousarray(a, dtype=np.float64).reshape(-1) for a in np.broadcast_arrays(x, y, theta)
    )
    dx, dy = x - ox, y - oy
    c, s = math.cos(-oyaw), math.sin(-oyaw)
    return (c * dx - s * dy) / grid.resolution, (s * dx + c * dy) / grid.resolution, th - oyaw


@njit(inline="always")
def traversal_start(px, py, dx, dy, t):
    """Amanatides-Woo set-up at the point (px, py), at parameter t along the unit direction
    (dx, dy), in cells: the cell, and per axis the step, the parameter of the next boundary and
    the parameter between boundaries."""
    cx, cy = math.floor(px), math.floor(py)
    if dx > 0:
        sx, tmx, tdx = 1, t + (cx + 1 - px) / dx, 1.0 / dx
    elif dx < 0:
        sx, tmx, tdx = -1, t + (px - cx) / -dx, -1.0 / dx
    else:
        sx, tmx, tdx = 0, math.inf, math.inf
    if dy > 0:
        sy, tmy, tdy = 1, t + (cy + 1 - py) / dy, 1.0 / dy
    elif dy < 0:
        sy, tmy, tdy = -1, t + (py - cy) / -dy, -1.0 / dy
    else:
        sy, tmy, tdy = 0, math.inf, math.inf
    return cx, cy, sx, tmx, tdx, sy, tmy, tdy


@njit(inline="always")
def _traverse(dist, gx, gy, dx, dy, t, t_max, stop_dist):
    """Amanatides-Woo from the point at parameter t (cells) along the ray through ``dist``
    (0 = blocked, else the distance to the nearest blocked cell in whole cells); returns
    (hit parameter, or -1 if it leaves the map / passes t_max; the parameter it stopped at).
    With ``stop_dist`` > 0 it stops early (returning -2) on reaching a cell farther than
    stop_dist from any obstacle: open space again, where jumps are faster."""
    h, w = dist.shape
    px, py = gx + t * dx, gy + t * dy
    cx, cy = math.floor(px), math.floor(py)
    if cx < 0 or cy < 0 or cx >= w or cy >= h:
        return -1.0, t
    if dist[cy, cx] == 0:
        return t, t
    cx, cy, sx, tmx, tdx, sy, tmy, tdy = traversal_start(px, py, dx, dy, t)
    while True:
        if tmx < tmy:
            cx += sx
            t = tmx
            tmx += tdx
        else:
            cy += sy
            t = tmy
            tmy += tdy
        if t > t_max or cx < 0 or cy < 0 or cx >= w or cy >= h:
            return -1.0, t
        d = dist[cy, cx]
        if d == 0:
            return t, t
        if stop_dist > 0 and d > stop_dist:
            return -2.0, t


@njit(parallel=True, cache=True)
def _cast_exact(dist, gx, gy, th, t_max, res, out):
    for i in prange(gx.shape[0]):
        hit, _ = _traverse(dist, gx[i], gy[i], math.cos(th[i]), math.sin(th[i]), 0.0, t_max, 0)
        out[i] = hit * res if hit >= 0 else t_max * res


NEAR = 2  # cells: this close to an obstacle, traverse cell by cell


#: Cells per side of the coarse blocks: 8 x 8 cells, one byte each, keep a 2000 x 2000 map's
#: coarse level at 62 KB, in cache, so that jumps through open space rarely miss it.
COARSE_SHIFT = 3
COARSE_JUMP = 6


@njit(inline="always")
def _march(dist, coarse, x0, y0, dx, dy, t_max):
    """One ray from (x0, y0) (cells) along the unit (dx, dy): the hit parameter, or t_max.

    ``coarse`` holds the least distance in each 8 x 8 block: a lower bound for every cell in
    it, so a jump by it (less sqrt 2) is as safe as one by the cell's own distance."""
    h, w = dist.shape
    t = 0.0
    while t <= t_max:
        cx, cy = math.floor(x0 + t * dx), math.floor(y0 + t * dy)
        if cx < 0 or cy < 0 or cx >= w or cy >= h:
            return t_max
        dc = coarse[cy >> COARSE_SHIFT, cx >> COARSE_SHIFT]
        if dc > COARSE_JUMP:
            t += dc - 1.415
            continue
        d = dist[cy, cx]
        if d > NEAR:
            t += d - 1.415  # the distance to the nearest blocked cell, less a cell diagonal (sqrt 2)
            continue
        hit, t = _traverse(dist, x0, y0, dx, dy, t, t_max, NEAR + 1)
        if hit >= 0:
            return min(hit, t_max)
        if hit == -1.0:
            return t_max
        # Far from walls again, at a cell boundary: step just inside the new cell, or the
        # point would floor back into the old one and the march would never move on.
        t += 1e-7
    return t_max


@njit(parallel=True, cache=True)
def _cast_edt(dist, coarse, gx, gy, th, t_max, res, out):
    for i in prange(gx.shape[0]):
        out[i] = _march(dist, coarse, gx[i], gy[i], math.cos(th[i]), math.sin(th[i]), t_max) * res


@njit(parallel=True, cache=True)
def _cast_scan_edt(dist, coarse, px, py, pth, ca, sa, t_max, res, out):
    """Every beam (angles given by their cos, sin) from every laser pose (grid frame)."""
    for i in prange(px.shape[0]):
        c, s = math.cos(pth[i]), math.sin(pth[i])
        for k in range(ca.shape[0]):
            dx = c * ca[k] - s * sa[k]
            dy = s * ca[k] + c * sa[k]
            out[i, k] = _march(dist, coarse, px[i], py[i], dx, dy, t_max) * res


def cast_exact(
    grid: GridMap,
    x: ArrayLike,
    y: ArrayLike,
    theta: ArrayLike,
    *,
    max_range: float,
    threshold: float = 0.65,
    unknown_blocks: bool = False,
) -> F64:
    """Reference ranges by exact grid traversal (Amanatides-Woo)."""
    b = blocked_cells(grid, threshold=threshold, unknown_blocks=unknown_blocks)
    gx, gy, th = _map_frame(grid, x, y, theta)
    out = np.empty(gx.shape[0])
    _cast_exact((b == 0).astype(np.uint8), gx, gy, th, max_range / grid.resolution, grid.resolution, out)
    return out


@dataclass
class RayCaster:
    """A map prepared for fast casting: one byte a cell, 0 where blocked, else the distance
    to the nearest blocked cell in whole cells (at most 255). One byte keeps a 2000 x 2000
    map at 4 MB, mostly in cache; flooring keeps every jump safe."""

    grid: GridMap
    dist: NDArray[np.uint8]
    coarse: NDArray[np.uint8]

    @classmethod
    def build(cls, grid: GridMap, *, threshold: float = 0.65, unknown_blocks: bool = False) -> RayCaster:
        b = blocked_cells(grid, threshold=threshold, unknown_blocks=unknown_blocks)
        if b.any():
            edt = ndimage.distance_transform_edt(b == 0)
            dist = np.minimum(np.floor(edt), 255).astype(np.uint8)
        else:
            dist = np.full(b.shape, 255, dtype=np.uint8)
        k = 1 << COARSE_SHIFT
        h, w = dist.shape
        padded = np.pad(dist, ((0, (-h) % k), (0, (-w) % k)), constant_values=0)
        coarse = padded.reshape(padded.shape[0] // k, k, padded.shape[1] // k, k).min(axis=(1, 3))
        return cls(grid, dist, np.ascontiguousarray(coarse, dtype=np.uint8))

    def cast(self, x: ArrayLike, y: ArrayLike, theta: ArrayLike, *, max_range: float) -> F64:
        """Expected ranges of rays from (x, y) at heading theta (broadcast together)."""
        gx, gy, th = _map_frame(self.grid, x, y, theta)
        out = np.empty(gx.shape[0])
        _cast_edt(
            self.dist, self.coarse, gx, gy, th, max_range / self.grid.resolution, self.grid.resolution, out
        )
        return out

    def cast_scan(
        self,
        poses: ArrayLike,
        angles: ArrayLike,
        *,
        max_range: float,
        mount: tuple[float, float, float] = (0.0, 0.0, 0.0),
    ) -> F64:
        """(N, B) expected ranges of a scan's beams from N robot poses (laser at ``mount``)."""
        from pipeline.geometry import compose

        p = compose(np.asarray(poses, dtype=np.float64).reshape(-1, 3), np.asarray(mount))
        a = np.asarray(angles, dtype=np.float64).reshape(-1)
        gx, gy, th = _map_frame(self.grid, p[:, 0], p[:, 1], p[:, 2])
        out = np.empty((gx.shape[0], a.shape[0]))
        _cast_scan_edt(
            self.dist,
            self.coarse,
            gx,
            gy,
            th,
            np.cos(a),
            np.sin(a),
            max_range / self.grid.resolution,
            self.grid.resolution,
            out,
        )
        return out


@dataclass
class RangeTable:
    """Expected ranges precomputed from every free cell's centre in ``directions`` directions
    (evenly spaced, map frame): casting a scan from a cell becomes a lookup, the beam's
    direction rounded to the nearest table direction (2 pi / directions apart). One direction's
    ranges from every cell are contiguous: a scan is scored beam by beam over many cells.
    Ranges are kept as whole TABLE_STEPs, the step the beam model looks them up in: two bytes a
    range where ``max_range`` allows (655 m), half the memory and gather of float32."""

    grid: GridMap
    index: NDArray[np.int64]  # (H, W): row in ``steps`` of each free cell, -1 elsewhere
    steps: NDArray[np.unsignedinteger]  # (directions, n_cells): expected range / TABLE_STEP, rounded
    max_range: float

    @classmethod
    def build(
        cls, caster: RayCaster, free: NDArray[np.bool_], *, directions: int = 360, max_range: float
    ) -> RangeTable:
        from pipeline.maps.grid import cell_centres

        g = caster.grid
        rc = np.argwhere(free)
        index = np.full(free.shape, -1, dtype=np.int64)
        index[rc[:, 0], rc[:, 1]] = np.arange(rc.shape[0])
        xy = cell_centres(g, rc[:, 0], rc[:, 1])
        poses = np.column_stack([xy, np.full(rc.shape[0], g.origin[2])])
        a = np.arange(directions) * (2 * np.pi / directions)
        top = math.ceil(max_range / TABLE_STEP)
        table = np.empty((directions, rc.shape[0]), dtype=np.uint16 if top <= np.iinfo(np.uint16).max else np.uint32)
        # in blocks: the caster returns float64, which for a whole large map would take four
        # times the table's memory for nothing
        for i in range(0, rc.shape[0], 20_000):
            r = caster.cast_scan(poses[i : i + 20_000], a, max_range=max_range).T
            table[:, i : i + 20_000] = np.minimum(np.floor(r / TABLE_STEP + 0.5), top)
        return cls(g, index, table, max_range)

    @classmethod
    def shared(
        cls, grid: GridMap, free: NDArray[np.bool_], *, directions: int = 360, max_range: float,
        store: TableStore | None = None,
    ) -> RangeTable:
        """:meth:`build` on ``grid``'s default :class:`RayCaster`, kept for the process: the
        same map, cells, directions and range reuse the table (read-only) instead of casting it
        again, as every seed of a batch and every engine of one run does (Wean Hall's takes
        2.8 s on one core, MIT CSAIL's lattice 7.4 s). The last SHARED_TABLES are kept. With a
        ``store`` (:class:`pipeline.cache.TableCache`), a table another process cast is read from
        it, and one cast here is given to it."""
        key = hashlib.blake2b(digest_size=16)
        for part in (grid.occupancy, np.asarray(free, dtype=np.bool_)):
            key.update(repr((part.shape, part.dtype.str)).encode())
            key.update(np.ascontiguousarray(part).tobytes())
        key.update(repr((float(grid.resolution), tuple(map(float, grid.origin)), int(directions),
                         float(max_range))).encode())
        k = key.digest()
        table = _SHARED.get(k)
        if table is None:
            kept = store.load(k) if store is not None else None
            n = int(np.count_nonzero(free))
            if (kept is not None and kept[0].shape == free.shape and kept[0].dtype == np.int64
                    and kept[1].shape == (directions, n) and kept[1].dtype in (np.uint16, np.uint32)):
                table = cls(grid, kept[0], kept[1], float(max_range))
            else:
                table = cls.build(RayCaster.build(grid), free, directions=directions, max_range=max_range)
                if store is not None:
                    store.save(k, table.index, table.steps)
            table.index.setflags(write=False)
            table.steps.setflags(write=False)
            _SHARED[k] = table
            while len(_SHARED) > SHARED_TABLES:
                _SHARED.popitem(last=False)
        else:
            _SHARED.move_to_end(k)
        return table

    @property
    def directions(self) -> int:
        return int(self.steps.shape[0])

    @property
    def ranges(self) -> NDArray[np.float64]:
        """The expected ranges (m), as the beam model reads them."""
        return self.steps * TABLE_STEP


class TableStore(Protocol):
    """Where :meth:`RangeTable.shared` keeps tables beyond the process (by its key)."""

    def load(self, key: bytes) -> tuple[NDArray[np.int64], NDArray[np.unsignedinteger]] | None: ...

    def save(self, key: bytes, index: NDArray[np.int64], steps: NDArray[np.unsignedinteger]) -> None: ...


#: Range tables :meth:`RangeTable.shared` keeps: one (MIT CSAIL's lattice takes 63 MB, Wean Hall's
#: 35 MB, the TurtleBot's 290 MB), so that a batch worker moving on to another map holds no more
#: than one run did.
SHARED_TABLES = 1
_SHARED: OrderedDict[bytes, RangeTable] = OrderedDict()
