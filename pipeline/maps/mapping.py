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

#: A scan whose share of endpoints on the map's walls (within 0.1 m) is under this fraction of
#: the median scan's has walls the other scans erased: inconsistent poses between visits, or a
#: room changed since. Its stretch of scans puts them back (:func:`restore_walls`).
RESTORE_BELOW = 0.6

#: Poorly explained scans this close (scans) belong to one stretch.
RESTORE_GAP = 5

#: A stretch shorter than this (scans) is not restored: a scan or two the map fails alone are
#: more often poses gone wrong for a moment (a scan matcher's glitch) than walls, and their
#: "walls" would be phantoms (csail-corrected: 1-3 such scans three times, and the filter's
#: ATE 0.065-0.070 m became 0.075-0.081 m with them restored).
RESTORE_MIN_SCANS = 10

#: The log-odds of the occupied threshold (0.65, map_server's occupied_thresh).
OCCUPIED_LOGODDS = math.log(0.65 / 0.35)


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


@dataclass(frozen=True)
class _Frame:
    """A grid's placement: lower-left corner (m) and size (cells)."""

    x0: float
    y0: float
    width: int
    height: int
    resolution: float


@dataclass(frozen=True)
class _Beams:
    """Beams ready to integrate: sensor origins and endpoints (m), whether each returned, and
    where free evidence stops before it (m)."""

    ox: F64
    oy: F64
    ex: F64
    ey: F64
    hit: NDArray[np.bool_]
    stop: F64


def _prepare(
    poses: F64,
    ranges: NDArray[np.floating],
    angles: F64,
    *,
    range_max: float,
    range_min: float,
    mount: tuple[float, float, float],
    clear: float,
    band: float,
    max_grazing: float,
) -> _Beams:
    r = np.asarray(ranges, dtype=np.float64)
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
    return _Beams(
        np.broadcast_to(lp[:, 0:1], ex.shape)[use],
        np.broadcast_to(lp[:, 1:2], ey.shape)[use],
        ex[use],
        ey[use],
        hit[use],
        stop[use],
    )


def _evidence(beams: _Beams, frame: _Frame, band: float, model: InverseSensorModel) -> tuple[F64, NDArray[np.bool_]]:
    """The log-odds and touched cells of ``beams`` on ``frame``, from no prior evidence."""
    res = frame.resolution
    logodds = np.zeros((frame.height, frame.width))
    touched = np.zeros((frame.height, frame.width), dtype=np.bool_)
    _integrate(
        logodds,
        touched,
        (beams.ox - frame.x0) / res,
        (beams.oy - frame.y0) / res,
        (beams.ex - frame.x0) / res,
        (beams.ey - frame.y0) / res,
        beams.hit,
        band / res,
        beams.stop / res,
        model.l_occ,
        model.l_free,
        model.clamp,
    )
    return logodds, touched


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
    restore_below: float = RESTORE_BELOW,
    restored: NDArray[np.bool_] | None = None,
) -> GridMap:
    """A grid map from scans at known poses (N, 3); ranges (N, B) over beam angles (B,).

    ``hit_band`` is the range noise sigma (m); None: measured from the scans
    (:func:`range_noise`). Either way at least half a cell (:func:`hit_band_used`).

    ``restore_below`` > 0: the walls of scans the plain sum of the evidence explains poorly are
    put back (:func:`unexplained_scans`, :func:`restore_walls`): stretches of at least
    RESTORE_MIN_SCANS such scans, when the plain map explains at least AGREEMENT_WARN of all
    endpoints; 0: the plain sum. ``restored`` (N,), if given, is set to the scans restored."""
    model = model or InverseSensorModel()
    clear = min(range_max, clear_range) if clear_range is not None else min(range_max, CLEAR_RANGE)
    band = hit_band_used(
        np.asarray(ranges), hit_band, range_min=range_min, range_max=range_max, resolution=resolution
    )

    def prepare(p: F64, r: NDArray[np.floating]) -> _Beams:
        return _prepare(
            p, r, angles, range_max=range_max, range_min=range_min, mount=mount, clear=clear, band=band,
            max_grazing=max_grazing,
        )

    beams = prepare(poses, ranges)
    xs = np.concatenate([beams.ox, beams.ex])
    ys = np.concatenate([beams.oy, beams.ey])
    pad = margin + math.ceil(band / resolution) * resolution  # the band reaches past the endpoints
    x0, y0 = xs.min() - pad, ys.min() - pad
    frame = _Frame(
        float(x0),
        float(y0),
        math.ceil((xs.max() + pad - x0) / resolution),
        math.ceil((ys.max() + pad - y0) / resolution),
        resolution,
    )
    logodds, touched = _evidence(beams, frame, band, model)
    grid = _grid(logodds, touched, frame)
    done = np.zeros(np.asarray(poses).shape[0], dtype=bool)
    # Poses that do not fit their scans (raw odometry) explain little anywhere: restoring would
    # hide that behind walls drawn from every stretch, so only a map that explains its scans
    # as a whole is mended.
    if restore_below > 0 and endpoint_agreement(
        grid, poses, ranges, angles, range_max=range_max, mount=mount, within=AGREEMENT_WITHIN
    ) >= AGREEMENT_WARN:
        poor = unexplained_scans(grid, poses, ranges, angles, range_max=range_max, mount=mount, below=restore_below)
        for lo, hi in _stretches(poor):
            if hi - lo < RESTORE_MIN_SCANS:
                continue
            local, _ = _evidence(prepare(poses[lo:hi], np.asarray(ranges)[lo:hi]), frame, band, model)
            restore_walls(logodds, local)
            done[lo:hi] = True
        if done.any():
            grid = _grid(logodds, touched, frame)
    if restored is not None:
        restored[...] = done
    return grid


def _grid(logodds: F64, touched: NDArray[np.bool_], frame: _Frame) -> GridMap:
    occ = np.where(touched, 1.0 - 1.0 / (1.0 + np.exp(logodds)), np.nan)
    return GridMap(occ, frame.resolution, (frame.x0, frame.y0, 0.0))


def _stretches(flags: NDArray[np.bool_], gap: int = RESTORE_GAP) -> list[tuple[int, int]]:
    """[lo, hi) of the runs of True, runs less than ``gap`` apart merged."""
    idx = np.flatnonzero(flags)
    if idx.size == 0:
        return []
    cuts = np.flatnonzero(np.diff(idx) > gap)
    starts = np.concatenate([[idx[0]], idx[cuts + 1]])
    ends = np.concatenate([idx[cuts], [idx[-1]]]) + 1
    return [(int(a), int(b)) for a, b in zip(starts, ends, strict=True)]


def restore_walls(logodds: F64, local: F64) -> None:
    """Where the evidence of a stretch of scans alone (``local``) calls a cell occupied, the
    map's cell is at least that occupied (in place): a wall one stretch saw clearly is not
    erased by beams of other visits through it."""
    occupied = local >= OCCUPIED_LOGODDS
    np.maximum(logodds, local, out=logodds, where=occupied)


def unexplained_scans(
    grid: GridMap,
    poses: F64,
    ranges: NDArray[np.floating],
    angles: F64,
    *,
    range_max: float,
    mount: tuple[float, float, float] = (0.0, 0.0, 0.0),
    below: float = RESTORE_BELOW,
    within: float = 0.1,
) -> NDArray[np.bool_]:
    """The scans (N,) whose share of endpoints within ``within`` m of an occupied cell is
    under ``below`` x the median scan's: the ones a map built from every scan fails."""
    share = scan_agreement(grid, poses, ranges, angles, range_max=range_max, mount=mount, within=within)
    ok = np.isfinite(share)
    if not ok.any():
        return np.zeros(share.shape, dtype=bool)
    return ok & (share < below * float(np.median(share[ok])))


def hit_band_used(
    ranges: NDArray[np.floating], hit_band: float | None, *, range_min: float, range_max: float, resolution: float
) -> float:
    """The band build_map uses (m): ``hit_band``, or if None (or 0) the scans' range noise, and
    at least half a cell (a band under half a cell is the endpoint's cell alone)."""
    sigma = hit_band if hit_band else range_noise(ranges, range_min=range_min, range_max=range_max)
    return max(float(sigma) if math.isfinite(sigma) else 0.0, 0.5 * resolution)


def _near_walls(
    grid: GridMap,
    poses: F64,
    ranges: NDArray[np.floating],
    angles: F64,
    *,
    range_max: float,
    mount: tuple[float, float, float],
    within: float,
) -> tuple[NDArray[np.bool_], NDArray[np.bool_]]:
    """Per beam (N, B): whether its endpoint lies within ``within`` m of an occupied cell, and
    whether it returned (below ``range_max``)."""
    from scipy import ndimage

    from pipeline.maps.grid import occupied_mask, world_to_cell

    occ = occupied_mask(grid)
    d = ndimage.distance_transform_edt(~occ) * grid.resolution
    r = np.asarray(ranges, dtype=np.float64)
    ok = np.isfinite(r) & (r < range_max)
    _, ex, ey = beam_endpoints(poses, np.where(ok, r, 0.0), angles, mount)
    rows, cols = world_to_cell(grid, np.stack([ex, ey], axis=-1))
    inside = ok & (rows >= 0) & (cols >= 0) & (rows < grid.height) & (cols < grid.width)
    near = np.zeros(rows.shape, dtype=bool)
    near[inside] = d[rows[inside], cols[inside]] <= within
    return near, ok


def scan_agreement(
    grid: GridMap,
    poses: F64,
    ranges: NDArray[np.floating],
    angles: F64,
    *,
    range_max: float,
    mount: tuple[float, float, float] = (0.0, 0.0, 0.0),
    within: float = 0.1,
) -> F64:
    """Per scan (N,): the share of its returns within ``within`` m of an occupied cell (NaN for
    a scan without a return)."""
    near, ok = _near_walls(grid, poses, ranges, angles, range_max=range_max, mount=mount, within=within)
    n = ok.sum(axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(n > 0, near.sum(axis=1) / n, np.nan)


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
    near, ok = _near_walls(grid, poses, ranges, angles, range_max=range_max, mount=mount, within=within)
    return float(near[ok].mean()) if ok.any() else 0.0
