"""Histogram (grid) localization (Probabilistic Robotics, table 8.1) over (x, y, theta).

The belief lives on a coarse grid over the map's free space (``resolution`` metres by
``headings`` heading bins), as float32 probabilities that sum to 1. The motion update is a
per-heading shift and blur, not an exact convolution: every heading slice moves by the
control's translation along its own direction (bilinear), the headings turn by rot1 + rot2
(linear between bins), and a Gaussian blur whose widths are the odometry model's standard
deviations at this control spreads it. The measurement update multiplies in the likelihood
field's likelihood of the scan at every cell centre and heading that holds belief.

Both updates work inside the bounding box of the states that hold belief (grown by how far the
motion can carry it): a tracked belief covers a few hundred of the grid's million states, and
the states outside the box are zero before and after, so the box changes no result. A state
below ``PRUNE`` of the likeliest is set to zero (see there).
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass

import numba
import numpy as np
from numpy.typing import NDArray
from scipy import ndimage

from pipeline.errors import BadConfigError
from pipeline.filters.driver import Estimate
from pipeline.geometry import relative
from pipeline.maps.grid import free_mask
from pipeline.motion.odometry import odometry_controls
from pipeline.sensors.beam import select_beams
from pipeline.sensors.likelihood_field import LikelihoodField
from pipeline.types import GridMap

F64 = NDArray[np.float64]
F32 = NDArray[np.float32]

#: States below this share of the likeliest one are dropped. float32's smallest normal number is
#: 1.2e-38 (the float64 log belief before kept states to e^-745, ~1e-324): 1e-30 keeps the
#: belief clear of denormals, which slow every operation on them a hundredfold, and a state
#: e^-69 below the best holds no weight any estimate can show.
PRUNE = 1e-30

#: scipy's Gaussian filters cut their kernels at this many standard deviations.
TRUNCATE = 4.0

#: Below this many states the numba kernels run on one thread. A parallel region waits until
#: every worker thread has been scheduled: on a busy machine that took 4-30 ms a call (measured
#: beside another job on 2 cores), a hundred times a tracked belief's work (~0.05 ms).
PARALLEL_MIN_STATES = 50_000

Box = tuple[int, int, int, int]  # rows r0:r1, columns c0:c1 of the coarse grid


@dataclass
class HistogramFilter:
    grid: GridMap
    field: LikelihoodField
    resolution: float
    headings: int
    free: NDArray[np.bool_]  # (H, W) coarse cells that are free
    bel: F32  # (H, W, T) probabilities, summing to 1; zero off the free cells
    alpha: tuple[float, float, float, float]
    angles: F64
    mount: tuple[float, float, float]
    max_beams: int
    range_min: float
    # an update after this much travel [m] or turn [rad] since the last (nav2's update_min_d, _a)
    update_min_d: float = 0.25
    update_min_a: float = 0.2
    _last_odom: F64 | None = None
    _last: Estimate | None = None
    _box: Box | None = None  # every nonzero state lies inside; None: work it out
    # seconds spent per phase over the whole run (predict, correct, estimate)
    timings: dict[str, float] = dataclasses.field(default_factory=lambda: {"predict": 0.0, "correct": 0.0, "estimate": 0.0})

    @classmethod
    def build(
        cls,
        grid: GridMap,
        field: LikelihoodField,
        *,
        resolution: float = 0.2,
        headings: int = 36,
        alpha: tuple[float, float, float, float] = (0.2, 0.2, 0.2, 0.2),
        angles: F64,
        mount: tuple[float, float, float],
        max_beams: int = 60,
        range_min: float = 0.0,
        update_min_d: float = 0.25,
        update_min_a: float = 0.2,
    ) -> HistogramFilter:
        if not resolution >= grid.resolution:
            raise BadConfigError(
                f"histogram resolution {resolution} m: must be at least the map's {grid.resolution} m"
            )
        if headings < 4:
            raise BadConfigError(f"histogram headings {headings}: need at least 4")
        k = max(1, round(resolution / grid.resolution))
        fine = free_mask(grid)
        h, w = fine.shape[0] // k, fine.shape[1] // k
        free = fine[: h * k, : w * k].reshape(h, k, w, k).mean(axis=(1, 3)) > 0.5
        hf = cls(grid, field, k * grid.resolution, headings, free, np.zeros((h, w, headings), dtype=np.float32),
                 alpha, np.asarray(angles), mount, max_beams, range_min, update_min_d, update_min_a)
        hf.init_global()
        return hf

    def init_global(self) -> None:
        """A uniform belief over the free cells and headings."""
        n = int(self.free.sum()) * self.headings
        if n == 0:
            raise BadConfigError("the histogram grid has no free cell")
        self.bel[...] = 0.0
        self.bel[self.free] = 1.0 / n
        self._box = None

    def cell_poses(self) -> tuple[NDArray[np.int64], F64]:
        rc = np.argwhere(self.free)
        return rc, self._centres(rc[:, 0], rc[:, 1])

    def _centres(self, rows: NDArray[np.integer], cols: NDArray[np.integer]) -> F64:
        ox, oy, _ = self.grid.origin
        return np.column_stack([ox + (cols + 0.5) * self.resolution, oy + (rows + 0.5) * self.resolution])

    def heading_of(self) -> F64:
        return np.asarray(
            -np.pi + (np.arange(self.headings) + 0.5) * (2 * np.pi / self.headings), dtype=np.float64
        )

    def init_pose(self, pose: F64, std: tuple[float, float, float] = (0.3, 0.3, math.radians(20))) -> None:
        rc, xy = self.cell_poses()
        th = self.heading_of()
        d2 = ((xy[:, 0] - pose[0]) / std[0]) ** 2 + ((xy[:, 1] - pose[1]) / std[1]) ** 2
        dth = (th - pose[2] + np.pi) % (2 * np.pi) - np.pi
        lb = -0.5 * d2[:, None] - 0.5 * (dth[None, :] / std[2]) ** 2
        p = np.exp(lb - lb.max())
        self.bel[...] = 0.0
        self.bel[rc[:, 0], rc[:, 1], :] = p / p.sum()
        self._prune_and_box()

    def _prune_and_box(self) -> None:
        """Drop the states below PRUNE of the likeliest (inside the box) and shrink the box to
        the states left."""
        r0, r1, c0, c1 = self.box()
        sub = self.bel[r0:r1, c0:c1]
        sub[sub < PRUNE * sub.max()] = 0.0
        rows = np.flatnonzero(sub.any(axis=(1, 2)))
        cols = np.flatnonzero(sub.any(axis=(0, 2)))
        if rows.size == 0:
            raise BadConfigError("the histogram belief vanished")
        self._box = (r0 + int(rows[0]), r0 + int(rows[-1]) + 1, c0 + int(cols[0]), c0 + int(cols[-1]) + 1)

    def box(self) -> Box:
        """The rows and columns that hold every state with belief."""
        if self._box is None:
            self._box = (0, self.free.shape[0], 0, self.free.shape[1])
            self._prune_and_box()
        assert self._box is not None
        return self._box

    def step(self, odom: F64, ranges: NDArray[np.floating]) -> Estimate:
        """One scan with the odometry pose at its time: the motion update since the last update
        and the scan's (the first scan: the scan's alone), once the robot has moved
        ``update_min_d`` or turned ``update_min_a``; the estimate is the belief's mean."""
        odom = np.asarray(odom, dtype=np.float64)
        if self._last_odom is not None and self._last is not None:
            d = relative(self._last_odom, odom)
            if math.hypot(d[0], d[1]) < self.update_min_d and abs(d[2]) < self.update_min_a:
                return dataclasses.replace(self._last, updated=False, log_likelihood=float("nan"))
            t0 = time.perf_counter()
            self.predict(odometry_controls(self._last_odom, odom))
            self.timings["predict"] += time.perf_counter() - t0
        t0 = time.perf_counter()
        ll = self.correct(ranges)
        t1 = time.perf_counter()
        self._last_odom = odom
        mode, mean = self.estimate()
        self._last = Estimate(mean, self.covariance(mean), int(self.free.sum()) * self.headings, float("nan"), ll,
                              False, True, mode=mode)
        self.timings["correct"] += t1 - t0
        self.timings["estimate"] += time.perf_counter() - t1
        return self._last

    def predict(self, u: F64) -> None:
        """The motion update for odometry control u = (rot1, trans, rot2)."""
        rot1, trans, rot2 = (float(v) for v in u)
        a1, a2, a3, a4 = self.alpha
        sd_rot = math.sqrt(a1 * (rot1 * rot1 + rot2 * rot2) + 2 * a2 * trans * trans)
        sd_trans = math.sqrt(a3 * trans * trans + a4 * (rot1 * rot1 + rot2 * rot2))
        step = 2 * np.pi / self.headings
        sig_xy = max(sd_trans / self.resolution, 1e-3)
        sig_th = max(sd_rot / step, 1e-3)
        # How far belief can leave the box: the shift, a cell more for the bilinear spread, the
        # blur's kernel radius as scipy cuts it, and a cell to spare.
        reach = math.ceil(abs(trans) / self.resolution) + 1 + int(TRUNCATE * sig_xy + 0.5) + 1
        r0, r1, c0, c1 = self.box()
        h, w = self.free.shape
        r0, r1, c0, c1 = max(0, r0 - reach), min(h, r1 + reach), max(0, c0 - reach), min(w, c1 + reach)
        th = self.heading_of()
        dx = trans * np.cos(th + rot1) / self.resolution
        dy = trans * np.sin(th + rot1) / self.resolution
        turn = (rot1 + rot2) / step
        lo = math.floor(turn)
        out = np.zeros((r1 - r0, c1 - c0, self.headings), dtype=np.float32)
        with _threads_for(out.size):
            shift_and_turn(self.bel[r0:r1, c0:c1], dx, dy, lo % self.headings, turn - lo, out)
        out = ndimage.gaussian_filter(out, (sig_xy, sig_xy, 0), mode="constant", truncate=TRUNCATE)
        out = ndimage.gaussian_filter1d(out, sig_th, axis=2, mode="wrap", truncate=TRUNCATE)
        out[~self.free[r0:r1, c0:c1]] = 0.0
        total = float(out.sum(dtype=np.float64))
        if not total > 0:
            raise BadConfigError("the histogram belief vanished in the motion update")
        out /= np.float32(total)
        self.bel[r0:r1, c0:c1] = out  # the box grown holds the old one: nothing outside to clear
        self._box = (r0, r1, c0, c1)
        self._prune_and_box()

    def correct(self, ranges: NDArray[np.floating]) -> float:
        """The measurement update; returns log p(z | belief)."""
        r0, r1, c0, c1 = self.box()
        sub = self.bel[r0:r1, c0:c1]
        ri, ci, ki = np.nonzero(sub)
        poses = np.empty((ri.shape[0], 3))
        poses[:, :2] = self._centres(ri + r0, ci + c0)
        poses[:, 2] = self.heading_of()[ki]
        beams = select_beams(self.angles.shape[0], self.max_beams)
        r = np.asarray(ranges, dtype=np.float64)[beams]
        with _threads_for(poses.shape[0]):
            ll = self.field.log_likelihood(poses, r, self.angles[beams], mount=self.mount, range_min=self.range_min)
        lb = np.log(sub[ri, ci, ki].astype(np.float64)) + ll
        m = float(lb.max())
        p = np.exp(lb - m)
        total = float(p.sum())
        sub[ri, ci, ki] = p / total
        self._prune_and_box()
        return m + math.log(total)

    def _weights(self) -> tuple[F64, Box]:
        r0, r1, c0, c1 = self.box()
        return self.bel[r0:r1, c0:c1].astype(np.float64), (r0, r1, c0, c1)

    def covariance(self, mean: F64) -> F64:
        """The belief's covariance about ``mean`` (heading differences wrapped)."""
        p, (r0, _, c0, _) = self._weights()
        ox, oy, _ = self.grid.origin
        ys, xs, ks = np.nonzero(p)
        w = p[ys, xs, ks]
        d = np.column_stack(
            [
                ox + (xs + c0 + 0.5) * self.resolution - mean[0],
                oy + (ys + r0 + 0.5) * self.resolution - mean[1],
                (self.heading_of()[ks] - mean[2] + np.pi) % (2 * np.pi) - np.pi,
            ]
        )
        return np.asarray((d * w[:, None]).T @ d / w.sum())

    def estimate(self) -> tuple[F64, F64]:
        """(mode, mean) poses."""
        p, (r0, _, c0, _) = self._weights()
        r, c, k = np.unravel_index(int(np.argmax(p)), p.shape)
        ox, oy, _ = self.grid.origin
        th = self.heading_of()
        mode = np.array([ox + (c + c0 + 0.5) * self.resolution, oy + (r + r0 + 0.5) * self.resolution, th[k]])
        p /= p.sum()
        pr = p.sum(axis=2)
        ys, xs = np.indices(pr.shape)
        mx = ox + (float((pr * (xs + c0)).sum()) + 0.5) * self.resolution
        my = oy + (float((pr * (ys + r0)).sum()) + 0.5) * self.resolution
        pt = p.sum(axis=(0, 1))
        mth = math.atan2(float(pt @ np.sin(th)), float(pt @ np.cos(th)))
        return mode, np.array([mx, my, mth])

    def marginal_xy(self) -> F64:
        """log of the belief over (x, y), headings summed (-inf where it holds none)."""
        p, (r0, r1, c0, c1) = self._weights()
        out = np.full(self.free.shape, -np.inf)
        with np.errstate(divide="ignore"):
            out[r0:r1, c0:c1] = np.log(p.sum(axis=2))
        return out


@contextmanager
def _threads_for(states: int) -> Iterator[None]:
    """The numba kernels inside run on one thread when ``states`` is small (PARALLEL_MIN_STATES)."""
    if states >= PARALLEL_MIN_STATES:
        yield
        return
    before = numba.get_num_threads()
    numba.set_num_threads(1)
    try:
        yield
    finally:
        numba.set_num_threads(before)


@numba.njit(parallel=True, cache=True, fastmath=True)
def shift_and_turn(src, dx, dy, lo, f, out):
    """Add to ``out`` (H, W, T) each heading slice k of ``src`` moved by (dy[k], dx[k]) cells
    (bilinear, zero beyond the edges), into heading k + lo with weight 1 - f and k + lo + 1
    with weight f (headings wrap): scipy's ndimage.shift(order=1, mode="grid-constant") per slice,
    then a fractional roll. (The filter before used mode="constant", which also drops what lies
    within a cell of the grid's edge; a map's edge cells are seldom free.)"""
    h, w, t = src.shape
    for r in numba.prange(h):
        for k in range(t):
            y = r - dy[k]
            y0 = math.floor(y)
            fy = y - y0
            k0 = (k + lo) % t
            k1 = (k0 + 1) % t
            for c in range(w):
                x = c - dx[k]
                x0 = math.floor(x)
                fx = x - x0
                v = 0.0
                if 0 <= y0 < h:
                    if 0 <= x0 < w:
                        v += (1 - fy) * (1 - fx) * src[y0, x0, k]
                    if 0 <= x0 + 1 < w:
                        v += (1 - fy) * fx * src[y0, x0 + 1, k]
                if 0 <= y0 + 1 < h:
                    if 0 <= x0 < w:
                        v += fy * (1 - fx) * src[y0 + 1, x0, k]
                    if 0 <= x0 + 1 < w:
                        v += fy * fx * src[y0 + 1, x0 + 1, k]
                out[r, c, k0] += (1 - f) * v
                out[r, c, k1] += f * v
