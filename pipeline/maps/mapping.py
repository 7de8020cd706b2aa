"""Occupancy grid mapping with known poses (Probabilistic Robotics, table 9.1) in log-odds,
with an inverse range-sensor model along each beam that respects range noise and grazing beams.

Along a beam that returned at range L, with the sensor's range noise sigma (``hit_band``):

* occupied evidence: the endpoint's cell and the cells whose stretch of the beam has its
  midpoint less than sigma from L. A reading says "a surface within about sigma of here", not
  "in this one cell"; with sigma at half a cell (the least allowed) these are the endpoint's cell
  and the cells the beam clips just before or after it.
* free evidence: only the cells the beam leaves more than 2 sigma before the surface it hit
  (95 % of a surface's readings land within 2 sigma of it, so nearer cells may hold the surface
  itself), measured perpendicular to that surface. A beam meeting a wall at incidence a runs
  within 2 sigma of it for 2 sigma / sin(a) before its endpoint, through cells of that very wall,
  so free evidence stops that far back (:func:`free_stop`): grazing beams do not erase the walls
  that steeper beams see. Cells between the two get nothing from this beam.
* a max-range beam (no return) clears free space only, up to ``clear_range``, and marks nothing.

Every return clears the cells before it, however far: "no return" is as often glass or an
open door as open space, but a return proves that the beam went through.
"""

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

#: How far a beam without a return clears free space by default (m): beyond a few metres,
#: "no return" is as often glass or an open door as open space, and clearing through them
#: erases real walls.
CLEAR_RANGE = 5.0

#: Free evidence stops this many sigmas (perpendicular to the surface) before a return.
FREE_MARGIN = 2.0

#: A grazing beam's free evidence stops at most this many times FREE_MARGIN sigmas before its
#: endpoint (incidence down to asin(1/8) = 7 deg): a beam down a long corridor still clears the
#: corridor behind its last few decimetres.
MAX_GRAZING = 8.0

#: The arc (rad) either side of a beam whose endpoints give the direction of the surface it hit.
SURFACE_ARC = math.radians(3.0)

#: Where a built map explains fewer endpoints than this (within AGREEMENT_WITHIN), the map
#: stage warns: the poses, or the hit band, do not fit the scans.
AGREEMENT_WITHIN = 0.2
AGREEMENT_WARN = 0.8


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
def _integrate(logodds, touched, ox, oy, ex, ey, hit, band, stop, l_occ, l_free, clamp):
    """One beam per row: from (ox, oy) to (ex, ey) in cell units; traverse with Amanatides-Woo.

    The beam crosses a cell over its parameters [t_in, t_out) (cells from the origin). On a hit
    beam of length L: l_occ to the cell holding L and to those whose stretch has its midpoint
    less than ``band`` from L; l_free to those with t_out <= L - stop[k]. On a beam without a
    return, l_free to the cells it leaves before L."""
    h, w = logodds.shape
    for k in range(ox.shape[0]):
        x0, y0, x1, y1 = ox[k], oy[k], ex[k], ey[k]
        dx, dy = x1 - x0, y1 - y0
        length = math.hypot(dx, dy)
        if length <= 0:
            continue
        dx, dy = dx / length, dy / length
        cx, cy, sx, tmx, tdx, sy, tmy, tdy = traversal_start(x0, y0, dx, dy, 0.0)
        is_hit = hit[k]
        if is_hit:
            end = length + band
            free_until = length - stop[k]
        else:
            end = length
            free_until = length
        t_in = 0.0
        while t_in <= end:
            t_out = min(tmx, tmy)
            if 0 <= cx < w and 0 <= cy < h:
                if is_hit and ((t_in <= length < t_out) or abs(0.5 * (t_in + t_out) - length) < band):
                    logodds[cy, cx] = min(clamp, logodds[cy, cx] + l_occ)
                    touched[cy, cx] = True
                elif t_out <= free_until:
                    logodds[cy, cx] = max(-clamp, logodds[cy, cx] + l_free)
                    touched[cy, cx] = True
            if not is_hit and t_out > length:
                break
            if tmx < tmy:
                cx += sx
                tmx += tdx
            else:
                cy += sy
                tmy += tdy
            t_in = t_out


def range_noise(ranges: NDArray[np.floating], *, range_min: float, range_max: float) -> float:
    """The scans' range noise sigma (m), from the second differences of neighbouring beams'
    returns: on a smooth surface r[i-1] - 2 r[i] + r[i+1] is noise of variance 6 sigma^2 (the
    geometry adds little at the beams' spacing). Depth edges and stray readings are outliers:
    start from the median (robust) and clip at 3 sigma until it settles. NaN without triples."""
    r = np.asarray(ranges, dtype=np.float64)
    if r.ndim != 2 or r.shape[1] < 3:
        return math.nan
    ok = np.isfinite(r) & (r < range_max) & (r >= range_min)
    v = ok[:, :-2] & ok[:, 1:-1] & ok[:, 2:]
    x = np.abs(r[:, :-2] - 2 * r[:, 1:-1] + r[:, 2:])[v]
    if x.size == 0:
        return math.nan
    s = 1.4826 * float(np.median(x))
    for _ in range(20):
        kept = x[x < 3 * s]
        if kept.size == 0 or s == 0:
            break
        # the standard deviation of a normal law truncated at 3 sigma is 0.9866 sigma
        new = math.sqrt(float(np.mean(kept**2))) / 0.9866
        if abs(new - s) <= 1e-4 * s:
            s = new
            break
        s = new
    return s / math.sqrt(6.0)


def free_stop(
    lp: F64, ex: F64, ey: F64, hit: NDArray[np.bool_], margin: float, *, span: int, max_grazing: float = MAX_GRAZING
) -> F64:
    """Per beam (N, B): how far before its endpoint free evidence stops (the unit of
    ``margin``): margin / sin(a), a the angle between the beam and the surface it hit, at
    most ``max_grazing`` margins (1: no grazing correction).

    The surface's direction is the chord between the endpoints of the beams ``span`` either
    side (one side where the other did not return). At a depth edge the chord runs along the
    beam and the beam counts as grazing, which only clears less; a beam whose neighbours both
    missed stops at the margin."""
    n, nb = ex.shape
    stop = np.full((n, nb), float(margin))
    if nb < 3 or max_grazing <= 1:
        return stop
    k = int(min(max(1, span), (nb - 1) // 2))
    idx = np.arange(nb)
    lo, hi = np.clip(idx - k, 0, nb - 1), np.clip(idx + k, 0, nb - 1)
    a_ok, b_ok = hit[:, lo], hit[:, hi]
    ax, ay = np.where(a_ok, ex[:, lo], ex), np.where(a_ok, ey[:, lo], ey)
    bx, by = np.where(b_ok, ex[:, hi], ex), np.where(b_ok, ey[:, hi], ey)
    cx, cy = bx - ax, by - ay
    ux, uy = ex - lp[:, 0:1], ey - lp[:, 1:2]
    norm = np.hypot(cx, cy) * np.hypot(ux, uy)
    with np.errstate(invalid="ignore", divide="ignore"):
        sin_a = np.where(norm > 0, np.abs(ux * cy - uy * cx) / norm, 1.0)
    return np.where(hit, margin / np.maximum(sin_a, 1.0 / max_grazing), stop)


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
    hit_band: float | None = None,
    model: InverseSensorModel | None = None,
    margin: float = 1.0,
    max_grazing: float = MAX_GRAZING,
) -> GridMap:
    """A grid map from scans at known poses (N, 3); ranges (N, B) over beam angles (B,).

    ``hit_band`` is the range noise sigma (m); None: measured from the scans
    (:func:`range_noise`). Either way at least half a cell (:func:`hit_band_used`)."""
    model = model or InverseSensorModel()
    clear = min(range_max, clear_range) if clear_range is not None else min(range_max, CLEAR_RANGE)
    r = np.asarray(ranges, dtype=np.float64)
    band = hit_band_used(r, hit_band, range_min=range_min, range_max=range_max, resolution=resolution)
    usable = np.isfinite(r) | np.isposinf(r)
    usable &= ~(r < range_min)
    is_max = np.isposinf(r) | (r >= range_max)
    length = np.where(is_max, clear, r)
    hit = usable & ~is_max
    lp, ex, ey = beam_endpoints(poses, length, angles, mount)
    use = usable & np.isfinite(length)
    step = float(np.median(np.abs(np.diff(angles)))) if len(angles) > 1 else 0.0
    span = max(1, round(SURFACE_ARC / step)) if step > 0 else 1
    stop = free_stop(lp, ex, ey, hit & use, FREE_MARGIN * band, span=span, max_grazing=max_grazing)
    xs = np.concatenate([np.broadcast_to(lp[:, 0:1], ex.shape)[use], ex[use]])
    ys = np.concatenate([np.broadcast_to(lp[:, 1:2], ey.shape)[use], ey[use]])
    pad = margin + math.ceil(band / resolution) * resolution  # the band reaches past the endpoints
    x0, y0 = xs.min() - pad, ys.min() - pad
    w = math.ceil((xs.max() + pad - x0) / resolution)
    h = math.ceil((ys.max() + pad - y0) / resolution)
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
        band / resolution,
        stop[use] / resolution,
        model.l_occ,
        model.l_free,
        model.clamp,
    )
    occ = np.where(touched, 1.0 - 1.0 / (1.0 + np.exp(logodds)), np.nan)
    return GridMap(occ, resolution, (float(x0), float(y0), 0.0))


def hit_band_used(
    ranges: NDArray[np.floating], hit_band: float | None, *, range_min: float, range_max: float, resolution: float
) -> float:
    """The band build_map uses (m): ``hit_band``, or if None (or 0) the scans' range noise, and
    at least half a cell (a band under half a cell is the endpoint's cell alone)."""
    sigma = hit_band if hit_band else range_noise(ranges, range_min=range_min, range_max=range_max)
    return max(float(sigma) if math.isfinite(sigma) else 0.0, 0.5 * resolution)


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
