"""The beam model (Probabilistic Robotics, table 6.1): a mixture of four densities over a
measured range z given the expected range z* (by ray casting) and the maximum range.

    p_hit    a Gaussian around z*, normalised over [0, z_max]
    p_short  an exponential, normalised over [0, z*] (unexpected obstacles in front; over
             [0, max_width] when z* is closer than that)
    p_max    a point mass at z_max, made a uniform of width ``max_width`` just below it
    p_rand   uniform over [0, z_max)

Readings at or beyond z_max (and inf) are max-range readings, z = z_max.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange
from numpy.typing import ArrayLike, NDArray
from scipy.special import ndtr

from pipeline.maps.raycast import TABLE_STEP
from pipeline.sensors.params import BeamParams
from pipeline.types import GridMap

F64 = NDArray[np.float64]


def beam_components(z: ArrayLike, z_exp: ArrayLike, z_max: float, p: BeamParams) -> tuple[F64, F64, F64, F64]:
    """(p_hit, p_short, p_max, p_rand) at each (z, z*), before the mixture weights."""
    z = np.minimum(np.asarray(z, dtype=np.float64), z_max)
    ze = np.clip(np.asarray(z_exp, dtype=np.float64), 0.0, z_max)
    s = p.sigma_hit
    inside = (z >= 0) & (z <= z_max)
    eta = ndtr((z_max - ze) / s) - ndtr(-ze / s)
    hit = np.where(inside, np.exp(-0.5 * ((z - ze) / s) ** 2) / (np.sqrt(2 * np.pi) * s * eta), 0.0)
    lam = p.lambda_short
    zs = np.maximum(ze, p.max_width)  # z* ~ 0: the short readings' mass sits in [0, max_width]
    short_norm = -np.expm1(-lam * zs)  # 1 - exp(-lambda z*)
    short = np.where((z >= 0) & (z <= zs), lam * np.exp(-lam * z) / short_norm, 0.0)
    mx = np.where((z >= z_max - p.max_width) & (z <= z_max), 1.0 / p.max_width, 0.0)
    rand = np.where((z >= 0) & (z < z_max), 1.0 / z_max, 0.0)
    return hit, short, mx, rand


def beam_density(z: ArrayLike, z_exp: ArrayLike, z_max: float, p: BeamParams) -> F64:
    """p(z | z*) of the four-part mixture."""
    hit, short, mx, rand = beam_components(z, z_exp, z_max, p)
    return p.z_hit * hit + p.z_short * short + p.z_max * mx + p.z_rand * rand


def select_beams(n_beams: int, max_beams: int | None) -> NDArray[np.int64]:
    """Indices of at most ``max_beams`` beams spread evenly over the scan (all if None)."""
    if max_beams is None or max_beams >= n_beams:
        return np.arange(n_beams)
    return np.unique(np.round(np.linspace(0, n_beams - 1, max_beams)).astype(np.int64))


def beam_log_likelihood(z: ArrayLike, z_exp: ArrayLike, z_max: float, p: BeamParams) -> F64:
    """sum over beams of log p(z | z*): z (B,), z_exp (N, B) -> (N,). NaN readings are skipped."""
    z = np.asarray(z, dtype=np.float64)
    ok = ~np.isnan(z)
    zz = np.where(np.isinf(z) | (z > z_max), z_max, z)[ok]
    dens = beam_density(zz[None, :], np.asarray(z_exp)[:, ok], z_max, p)
    with np.errstate(divide="ignore"):
        return np.log(dens).sum(axis=1)


@njit(inline="always")
def beam_log_density(zk, ze, z_max, zh, zs, zm, zr, sigma, lam, width):
    """log p(z | z*) of the mixture for one reading (z already clipped to z_max)."""
    ze = min(max(ze, 0.0), z_max)
    inv_s = 1.0 / sigma
    r2 = math.sqrt(2.0)
    eta = 0.5 * (math.erf((z_max - ze) * inv_s / r2) - math.erf(-ze * inv_s / r2))
    d = (zk - ze) * inv_s
    p = zh * math.exp(-0.5 * d * d) / (math.sqrt(2.0 * math.pi) * sigma * eta)
    zsh = max(ze, width)
    if zk <= zsh:
        p += zs * lam * math.exp(-lam * zk) / -math.expm1(-lam * zsh)
    if zk >= z_max - width:
        p += zm / width
    if zk < z_max:
        p += zr / z_max
    return math.log(p) if p > 0 else -math.inf


@njit(parallel=True, cache=True)
def _beam_ll_kernel(z, z_exp, z_max, zh, zs, zm, zr, sigma, lam, width, out):
    n, b = z_exp.shape
    for i in prange(n):
        total = 0.0
        for k in range(b):
            total += beam_log_density(z[k], z_exp[i, k], z_max, zh, zs, zm, zr, sigma, lam, width)
        out[i] = total


def beam_log_likelihood_fast(z: ArrayLike, z_exp: ArrayLike, z_max: float, p: BeamParams) -> F64:
    """:func:`beam_log_likelihood` in one parallel pass (numba), the same numbers."""
    zz = np.asarray(z, dtype=np.float64)
    ok = ~np.isnan(zz)
    zz = np.where(np.isinf(zz) | (zz > z_max), z_max, zz)[ok]
    ze = np.ascontiguousarray(np.asarray(z_exp, dtype=np.float64)[:, ok])
    out = np.empty(ze.shape[0])
    _beam_ll_kernel(
        np.ascontiguousarray(zz),
        ze,
        float(z_max),
        p.z_hit,
        p.z_short,
        p.z_max,
        p.z_rand,
        p.sigma_hit,
        p.lambda_short,
        p.max_width,
        out,
    )
    return out




#: Robot cells a thread scores together, beam by beam: the block's sums stay in L1 and one
#: beam's row of the log table in L2, and a beam's expected ranges are read in cell order.
TABLE_BLOCK = 2048


@njit(parallel=True, cache=True)
def _table_ll_kernel(index, table, rows, cols, dr, dc, j0, dj, logp, out):
    """Beam log-likelihood of one scan from robot cells (rows, cols) at one heading: the laser
    sits (dr, dc) cells away, beam k looks along table direction (j0 + dj[k]) mod D, the table
    holds expected ranges in steps, and ``logp[k, m]`` is log p(z_k | z* = m step)."""
    h, w = index.shape
    d = table.shape[0]
    top = logp.shape[1] - 1
    n = rows.shape[0]
    for b in prange((n + TABLE_BLOCK - 1) // TABLE_BLOCK):
        lo, hi = b * TABLE_BLOCK, min(n, (b + 1) * TABLE_BLOCK)
        at = np.empty(hi - lo, dtype=np.int64)
        total = np.zeros(hi - lo)
        for i in range(lo, hi):
            r, c = rows[i] + dr, cols[i] + dc
            # -1: the laser would be inside a wall or off the map
            at[i - lo] = index[r, c] if 0 <= r < h and 0 <= c < w else -1
        for k in range(dj.shape[0]):
            expected = table[(j0 + dj[k]) % d]
            lk = logp[k]
            for i in range(hi - lo):
                if at[i] >= 0:
                    total[i] += lk[min(int(expected[at[i]]), top)]
        for i in range(hi - lo):
            out[lo + i] = total[i] if at[i] >= 0 else -math.inf


def beam_log_table(z: ArrayLike, max_range: float, p: BeamParams) -> F64:
    """log p(z_k | z* = m TABLE_STEP) for the scan's non-NaN readings k (in order) and every m up
    to ``max_range``: what :func:`beam_log_likelihood_table` looks expected ranges up in."""
    zz = np.asarray(z, dtype=np.float64)
    zz = np.where(np.isinf(zz) | (zz > max_range), max_range, zz)[~np.isnan(zz)]
    grid_z = np.arange(math.ceil(max_range / TABLE_STEP) + 1) * TABLE_STEP
    with np.errstate(divide="ignore"):
        return np.log(beam_density(zz[:, None], grid_z[None, :], max_range, p))


def laser_cell_offset(grid: GridMap, heading: float, mount: tuple[float, float, float]) -> tuple[int, int]:
    """(rows, cols) from a robot's cell to its laser's, the robot facing ``heading`` (world)."""
    th_map = heading - grid.origin[2]
    mx, my, _ = mount
    dc = round((math.cos(th_map) * mx - math.sin(th_map) * my) / grid.resolution)
    dr = round((math.sin(th_map) * mx + math.cos(th_map) * my) / grid.resolution)
    return int(dr), int(dc)


def beam_log_likelihood_table(
    table: object,
    rows: NDArray[np.int64],
    cols: NDArray[np.int64],
    heading: float,
    z: ArrayLike,
    angles: ArrayLike,
    p: BeamParams,
    *,
    mount: tuple[float, float, float] = (0.0, 0.0, 0.0),
    log_table: F64 | None = None,
) -> F64:
    """The beam model from a :class:`~pipeline.maps.raycast.RangeTable`: robot at the centres
    of cells (rows, cols) facing ``heading``; the laser's position snapped to the nearest cell,
    each beam's direction to the nearest table direction, the expected range to TABLE_STEP.
    ``log_table``: :func:`beam_log_table` of the scan, when many headings score the same scan."""
    from pipeline.maps.raycast import RangeTable

    assert isinstance(table, RangeTable)
    g = table.grid
    zz = np.asarray(z, dtype=np.float64)
    a = np.asarray(angles, dtype=np.float64)
    ok = ~np.isnan(zz)
    zz = np.where(np.isinf(zz) | (zz > table.max_range), table.max_range, zz)[ok]
    a = a[ok]
    th_map = heading - g.origin[2]  # the heading in the map's frame
    mth = mount[2]
    dr, dc = laser_cell_offset(g, heading, mount)
    step = 2 * math.pi / table.directions
    j0 = round((th_map + mth) / step) % table.directions
    dj = np.round(a / step).astype(np.int64) % table.directions
    logp = log_table if log_table is not None else beam_log_table(z, table.max_range, p)
    out = np.empty(rows.shape[0])
    _table_ll_kernel(
        table.index, table.steps, rows, cols, int(dr), int(dc), int(j0), dj, logp, out
    )
    return out
