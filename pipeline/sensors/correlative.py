"""Correlative placement of many scans at once (Olson 2009, "Real-time correlative scan
matching"): the endpoints of a stretch of scans, at their poses relative to one of them (the
pivot), form a cloud; its score at a pivot pose is the sum of the likelihood field's log p over
its points. Every pivot cell at every heading is scored at once: per heading, the cloud is
rasterised and cross-correlated with the field by FFT, on a coarse grid whose cells hold the
field's maximum over the fine cells they cover (so a coarse score bounds the fine ones near
it); the best coarse placements are then refined on the fine field.

A particle filter finds a place by sampling; a place no particle came near is never scored. This
search misses none: it says where else a whole stretch of the log fits the map, and how well.

The functions are pure: arrays in, arrays out."""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray
from scipy import fft

from pipeline.geometry import wrap_angle
from pipeline.sensors.likelihood_field import LikelihoodField

F64 = NDArray[np.float64]


@dataclass(frozen=True)
class Placement:
    """A pose of the cloud's frame in the map, and the cloud's summed log p there."""

    pose: F64
    score: float


def cloud_in_frame(ends: list[F64], frame: F64) -> F64:
    """World points (arrays (K_i, 2), one a scan) in the coordinates of the pose ``frame``,
    stacked (M, 2)."""
    pts = np.vstack(ends) if ends else np.empty((0, 2))
    c, s = math.cos(frame[2]), math.sin(frame[2])
    d = pts - frame[:2]
    return np.column_stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]])


def score_placements(field: LikelihoodField, cloud: F64, poses: F64) -> F64:
    """The cloud's summed log p at each pivot pose (N, 3), on the fine field."""
    r = np.hypot(cloud[:, 0], cloud[:, 1])
    a = np.arctan2(cloud[:, 1], cloud[:, 0])
    # the field's kernel drops readings at or beyond z_max: no cloud point is a max-range reading
    big = replace(field, z_max=math.inf)  # its tables (and their index) shared
    return big.log_likelihood(np.atleast_2d(poses), r, a)


def _coarse(field: LikelihoodField, factor: int) -> F64:
    """The padded field, less its outside value (so that zero padding is "outside"), max-pooled
    over ``factor`` x ``factor`` blocks."""
    lp = field.log_p.astype(np.float64) - field.outside
    h, w = lp.shape
    hh, ww = -(-h // factor) * factor, -(-w // factor) * factor
    lp = np.pad(lp, ((0, hh - h), (0, ww - w)))
    return lp.reshape(hh // factor, factor, ww // factor, factor).max(axis=(1, 3))


def correlative_search(field: LikelihoodField, cloud: F64, free: NDArray[np.bool_], *, coarse: float = 0.4,
                       heading_step: float = math.radians(2.0), per_heading: int = 4, top: int = 12,
                       separation: tuple[float, float] = (1.0, 0.5)) -> list[Placement]:
    """The ``top`` best placements of ``cloud`` (points (M, 2) in the pivot's frame) over every
    pivot pose whose cell is in ``free`` (the map's cells, unpadded), at least ``separation``
    (metres, radians) apart from one another, best first, each refined on the fine field."""
    grid = field.grid
    res = grid.resolution
    f = max(1, round(coarse / res))
    cres = f * res
    lc = _coarse(field, f)
    # a coarse cell may hold the pivot when any of its fine cells is free
    fp = np.pad(free, field.pad, constant_values=False)
    h, w = fp.shape
    fp = np.pad(fp, ((0, lc.shape[0] * f - h), (0, lc.shape[1] * f - w)))
    cfree = fp.reshape(lc.shape[0], f, lc.shape[1], f).any(axis=(1, 3))
    n = cloud.shape[0]
    if n == 0 or not cfree.any():
        return []
    oyaw = grid.origin[2]
    found: list[tuple[float, int, int, float]] = []
    spectra: dict[tuple[int, int], NDArray[np.complex128]] = {}
    for phi in np.arange(-math.pi, math.pi, heading_step):
        c, s = math.cos(phi), math.sin(phi)
        q = np.column_stack([c * cloud[:, 0] - s * cloud[:, 1], s * cloud[:, 0] + c * cloud[:, 1]])
        # the pivot sits at a coarse cell's centre: a point's offset in coarse cells from there
        d = np.floor(q / cres + 0.5).astype(np.int64)
        lo = d.min(axis=0)
        k = d.max(axis=0) - lo + 1
        shape = (fft.next_fast_len(lc.shape[0] + int(k[1]) - 1, real=True),
                 fft.next_fast_len(lc.shape[1] + int(k[0]) - 1, real=True))
        if shape not in spectra:
            spectra[shape] = fft.rfft2(lc, shape)
        hist = np.zeros((int(k[1]), int(k[0])))
        np.add.at(hist, (d[:, 1] - lo[1], d[:, 0] - lo[0]), 1.0)
        full = fft.irfft2(spectra[shape] * fft.rfft2(hist[::-1, ::-1], shape), shape)
        # S[i, j] = sum_uv hist[u, v] lc[i + u + lo_y, j + v + lo_x] = full[i + lo_y + k_y - 1, j + ...]
        oy, ox = int(lo[1] + k[1] - 1), int(lo[0] + k[0] - 1)
        score = np.full(lc.shape, -np.inf)
        iy, ix = np.nonzero(cfree)
        ok = (iy + oy >= 0) & (iy + oy < shape[0]) & (ix + ox >= 0) & (ix + ox < shape[1])
        score[iy[ok], ix[ok]] = full[iy[ok] + oy, ix[ok] + ox]
        flat = score.ravel()
        best = np.argpartition(flat, -per_heading)[-per_heading:]
        for b in best:
            if np.isfinite(flat[b]):
                found.append((float(flat[b]), int(b // lc.shape[1]), int(b % lc.shape[1]), float(phi)))
    found.sort(key=lambda t: -t[0])
    off = field.pad * res
    ox0, oy0, _ = grid.origin
    co, so = math.cos(oyaw), math.sin(oyaw)
    coarse_poses = []
    for _, i, j, phi in found:
        gx, gy = (j + 0.5) * cres - off, (i + 0.5) * cres - off  # the map's grid frame, metres
        coarse_poses.append(np.array([ox0 + co * gx - so * gy, oy0 + so * gx + co * gy, wrap_angle(phi + oyaw)]))
    kept: list[Placement] = []
    for pose in coarse_poses:
        if len(kept) >= top:
            break
        if any(not placements_apart(pose, p.pose, separation) for p in kept):
            continue
        p = refine_placement(field, cloud, pose, span=(cres, heading_step))
        if all(placements_apart(p.pose, o.pose, separation) for o in kept):
            kept.append(p)
    return sorted(kept, key=lambda p: -p.score)


def refine_placement(field: LikelihoodField, cloud: F64, pose: F64, *, span: tuple[float, float],
                     levels: int = 3, steps: int = 5) -> Placement:
    """The best pivot pose near ``pose`` (within ``span`` metres and radians), by grid searches
    that halve their span at each level, on the fine field."""
    best = np.asarray(pose, dtype=np.float64)
    best_score = float(score_placements(field, cloud, best[None])[0])
    dxy, dth = span
    for _ in range(levels):
        g = np.linspace(-1.0, 1.0, steps)
        cand = np.array([[best[0] + a * dxy, best[1] + b * dxy, best[2] + t * dth] for a in g for b in g for t in g])
        sc = score_placements(field, cloud, cand)
        k = int(np.argmax(sc))
        if sc[k] > best_score:
            best, best_score = cand[k], float(sc[k])
        dxy, dth = dxy / 2, dth / 2
    best = best.copy()
    best[2] = wrap_angle(best[2])
    return Placement(best, best_score)


def placements_apart(a: F64, b: F64, separation: tuple[float, float]) -> bool:
    """Poses ``a`` and ``b`` are farther apart than ``separation`` (metres, or radians of heading)."""
    return bool(math.hypot(a[0] - b[0], a[1] - b[1]) > separation[0]
                or abs(wrap_angle(a[2] - b[2])) > separation[1])
