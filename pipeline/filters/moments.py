"""Weighted moments of a particle set: the mean pose and covariance, and the heaviest cluster.

Both run once or twice per update over every particle, so they are numba kernels (a numpy pass
builds a temporary per operation; at 10,000 particles they were a third of an update).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from numpy.typing import NDArray

from pipeline.motion.kernels import wrap_scalar

F64 = NDArray[np.float64]

#: Most cells of the dense (x, y, heading) histogram of :func:`heaviest_cluster` (and at most 16
#: per particle: zeroing it must not cost more than hashing); a larger box (a global start's set
#: over a building) is summed in a hash table of the occupied cells instead.
DENSE_CELLS = 1 << 22


def weighted_covariance(p: F64, w: F64) -> tuple[F64, F64]:
    """The weighted mean pose (circular mean heading) and 3 x 3 covariance of poses (N, 3)
    with normalised weights ``w``; the covariance unbiased for reliability weights (divided by
    1 - sum w^2, i.e. 1 - 1/ESS): a set whose weight sits on a few particles (a sharp scan after
    broad motion noise) would otherwise report a spread several times too small."""
    mean = np.empty(3)
    cov = np.empty((3, 3))
    _moments_kernel(np.ascontiguousarray(p, dtype=np.float64), np.ascontiguousarray(w, dtype=np.float64), mean, cov)
    return mean, cov


def weighted_covariances(p: F64, w: F64) -> tuple[F64, F64]:
    """:func:`weighted_covariance` of each of K sets of equal size at once: poses (K, N, 3) and
    normalised weights (K, N) -> means (K, 3) and covariances (K, 3, 3). The hypotheses' sets are
    small: one call for them all, not a call each."""
    means = np.empty((p.shape[0], 3))
    covs = np.empty((p.shape[0], 3, 3))
    _moments_rows_kernel(np.ascontiguousarray(p, dtype=np.float64), np.ascontiguousarray(w, dtype=np.float64),
                         means, covs)
    return means, covs


@njit(cache=True)
def _moments_rows_kernel(p, w, means, covs):
    for k in range(p.shape[0]):
        _moments_kernel(p[k], w[k], means[k], covs[k])


@njit(cache=True)
def _moments_kernel(p, w, mean, cov):
    n = p.shape[0]
    mx = my = sn = cs = ww = 0.0
    for i in range(n):
        mx += w[i] * p[i, 0]
        my += w[i] * p[i, 1]
        sn += w[i] * math.sin(p[i, 2])
        cs += w[i] * math.cos(p[i, 2])
        ww += w[i] * w[i]
    mth = math.atan2(sn, cs)
    c = np.zeros((3, 3))
    d = np.empty(3)
    for i in range(n):
        d[0] = p[i, 0] - mx
        d[1] = p[i, 1] - my
        d[2] = wrap_scalar(p[i, 2] - mth)
        for a in range(3):
            for b in range(a, 3):
                c[a, b] += w[i] * d[a] * d[b]
    spare = 1.0 - ww
    scale = 1.0 / spare if spare > 1e-9 else 1.0
    for a in range(3):
        for b in range(a, 3):
            cov[a, b] = cov[b, a] = c[a, b] * scale
    mean[0], mean[1], mean[2] = mx, my, mth


def heaviest_cluster(p: F64, w: F64, radius: float, angle: float) -> NDArray[np.bool_]:
    """The particles within ``radius`` [m] and ``angle`` [rad] of the heaviest place: poses (N, 3)
    are binned in cells of those sizes, and the place is the heaviest cell's weighted mean."""
    out = np.empty(p.shape[0], dtype=np.bool_)
    _cluster_kernel(
        np.ascontiguousarray(p, dtype=np.float64), np.ascontiguousarray(w, dtype=np.float64), radius, angle,
        min(DENSE_CELLS, 16 * p.shape[0]), out,
    )
    return out


@njit(cache=True)
def _cluster_kernel(p, w, r, a, dense, out):
    n = p.shape[0]
    bx = np.empty(n, dtype=np.int64)
    by = np.empty(n, dtype=np.int64)
    bt = np.empty(n, dtype=np.int64)
    for i in range(n):
        bx[i] = math.floor(p[i, 0] / r)
        by[i] = math.floor(p[i, 1] / r)
        bt[i] = math.floor((wrap_scalar(p[i, 2]) + math.pi) / a)
    x0, y0 = bx.min(), by.min()
    ny, nt = by.max() - y0 + 1, bt.max() + 1
    key = ((bx - x0) * ny + (by - y0)) * nt + bt
    size = (bx.max() - x0 + 1) * ny * nt
    if size <= dense:
        mass = np.zeros(size)
        for i in range(n):
            mass[key[i]] += w[i]
        top = np.argmax(mass)
    else:
        top = _heaviest_key(key, w)
    # The heaviest cell's weighted mean (a circular mean heading) ...
    sw = mx = my = sn = cs = 0.0
    for i in range(n):
        if key[i] == top:
            sw += w[i]
            mx += w[i] * p[i, 0]
            my += w[i] * p[i, 1]
            sn += w[i] * math.sin(p[i, 2])
            cs += w[i] * math.cos(p[i, 2])
    if sw > 0:
        mx, my = mx / sw, my / sw
    mth = math.atan2(sn, cs)
    # ... and every particle near it, in the cell or not.
    for i in range(n):
        out[i] = math.hypot(p[i, 0] - mx, p[i, 1] - my) <= r and abs(wrap_scalar(p[i, 2] - mth)) <= a


@njit(cache=True)
def _heaviest_key(key, w):
    """The key of largest summed weight (the smallest such key on a tie), by an open-addressing
    hash table of twice the keys' count: at 10,000 particles spread over 80 x 80 m it takes 0.14 ms
    where sorting the keys took 0.87 ms, and a global start asks twice an update."""
    n = key.shape[0]
    cap = 1
    while cap < 2 * n:
        cap <<= 1
    slots = np.full(cap, -1, dtype=np.int64)
    mass = np.zeros(cap)
    for i in range(n):
        k = key[i]
        j = ((k ^ (k >> 16)) * 2654435761) & (cap - 1)
        while slots[j] != -1 and slots[j] != k:
            j = (j + 1) & (cap - 1)
        slots[j] = k
        mass[j] += w[i]
    top, best = -1, -1.0
    for j in range(cap):
        if slots[j] != -1 and (mass[j] > best or (mass[j] == best and slots[j] < top)):
            top, best = slots[j], mass[j]
    return top
