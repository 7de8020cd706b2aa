"""Histogram (grid) localization (Probabilistic Robotics, table 8.1) over (x, y, theta).

The belief lives on a coarse grid over the map's free space (``resolution`` metres by
``headings`` heading bins), kept in log space and normalised. The motion update is a
per-heading shift and blur, not an exact convolution: every heading slice moves by the
control's translation along its own direction (bilinear), the headings turn by rot1 + rot2
(linear between bins), and a Gaussian blur whose widths are the odometry model's standard
deviations at this control spreads it. The measurement update adds the likelihood field's
log-likelihood of the scan at every cell centre and heading.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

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


@dataclass
class HistogramFilter:
    grid: GridMap
    field: LikelihoodField
    resolution: float
    headings: int
    free: NDArray[np.bool_]  # (H, W) coarse cells that are free
    log_bel: F64  # (H, W, T)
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
        log_bel = np.where(free[:, :, None], 0.0, -np.inf) * np.ones(headings)
        log_bel -= _logsum(log_bel)
        return cls(
            grid,
            field,
            k * grid.resolution,
            headings,
            free,
            log_bel,
            alpha,
            np.asarray(angles),
            mount,
            max_beams,
            range_min,
            update_min_d,
            update_min_a,
        )

    def cell_poses(self) -> tuple[NDArray[np.int64], F64]:
        rc = np.argwhere(self.free)
        ox, oy, _ = self.grid.origin
        xy = np.column_stack(
            [ox + (rc[:, 1] + 0.5) * self.resolution, oy + (rc[:, 0] + 0.5) * self.resolution]
        )
        return rc, xy

    def heading_of(self) -> F64:
        return np.asarray(
            -np.pi + (np.arange(self.headings) + 0.5) * (2 * np.pi / self.headings), dtype=np.float64
        )

    def init_pose(self, pose: F64, std: tuple[float, float, float] = (0.3, 0.3, math.radians(20))) -> None:
        rc, xy = self.cell_poses()
        th = self.heading_of()
        d2 = ((xy[:, 0] - pose[0]) / std[0]) ** 2 + ((xy[:, 1] - pose[1]) / std[1]) ** 2
        dth = (th - pose[2] + np.pi) % (2 * np.pi) - np.pi
        lb = np.full(self.log_bel.shape, -np.inf)
        lb[rc[:, 0], rc[:, 1], :] = -0.5 * d2[:, None] - 0.5 * (dth[None, :] / std[2]) ** 2
        self.log_bel = lb - _logsum(lb)

    def step(self, odom: F64, ranges: NDArray[np.floating]) -> Estimate:
        """One scan with the odometry pose at its time: the motion update since the last update
        and the scan's (the first scan: the scan's alone), once the robot has moved
        ``update_min_d`` or turned ``update_min_a``; the estimate is the belief's mean."""
        odom = np.asarray(odom, dtype=np.float64)
        if self._last_odom is not None and self._last is not None:
            d = relative(self._last_odom, odom)
            if math.hypot(d[0], d[1]) < self.update_min_d and abs(d[2]) < self.update_min_a:
                return dataclasses.replace(self._last, updated=False, log_likelihood=float("nan"))
            self.predict(odometry_controls(self._last_odom, odom))
        ll = self.correct(ranges)
        self._last_odom = odom
        mode, mean = self.estimate()
        self._last = Estimate(mean, self.covariance(mean), int(self.free.sum()) * self.headings, float("nan"), ll,
                              False, True, mode=mode)
        return self._last

    def predict(self, u: F64) -> None:
        """The motion update for odometry control u = (rot1, trans, rot2)."""
        rot1, trans, rot2 = (float(v) for v in u)
        a1, a2, a3, a4 = self.alpha
        sd_rot = math.sqrt(a1 * (rot1 * rot1 + rot2 * rot2) + 2 * a2 * trans * trans)
        sd_trans = math.sqrt(a3 * trans * trans + a4 * (rot1 * rot1 + rot2 * rot2))
        bel = np.exp(self.log_bel - np.max(self.log_bel))
        out = np.empty_like(bel)
        for k, th in enumerate(self.heading_of()):
            dx = trans * math.cos(th + rot1) / self.resolution
            dy = trans * math.sin(th + rot1) / self.resolution
            out[:, :, k] = ndimage.shift(bel[:, :, k], (dy, dx), order=1, mode="constant", cval=0.0)
        step = 2 * np.pi / self.headings
        out = _roll_fractional(out, (rot1 + rot2) / step)
        sig_xy = max(sd_trans / self.resolution, 1e-3)
        sig_th = max(sd_rot / step, 1e-3)
        out = ndimage.gaussian_filter(out, (sig_xy, sig_xy, 0), mode="constant")
        out = ndimage.gaussian_filter1d(out, sig_th, axis=2, mode="wrap")
        out[~self.free] = 0.0
        total = out.sum()
        if total <= 0:
            raise BadConfigError("the histogram belief vanished in the motion update")
        with np.errstate(divide="ignore"):
            self.log_bel = np.log(out / total)

    def correct(self, ranges: NDArray[np.floating]) -> float:
        """The measurement update; returns log p(z | belief)."""
        rc, xy = self.cell_poses()
        beams = select_beams(self.angles.shape[0], self.max_beams)
        th = self.heading_of()
        ll = np.empty((rc.shape[0], self.headings))
        r = np.asarray(ranges, dtype=np.float64)[beams]
        for k, t in enumerate(th):
            poses = np.column_stack([xy, np.full(rc.shape[0], t)])
            ll[:, k] = self.field.log_likelihood(
                poses, r, self.angles[beams], mount=self.mount, range_min=self.range_min
            )
        lb = self.log_bel.copy()
        lb[rc[:, 0], rc[:, 1], :] += ll
        total = _logsum(lb)
        self.log_bel = lb - total
        return float(total)

    def covariance(self, mean: F64) -> F64:
        """The belief's covariance about ``mean`` (heading differences wrapped)."""
        p = np.exp(self.log_bel)
        ox, oy, _ = self.grid.origin
        ys, xs, ks = np.nonzero(p > 0)
        w = p[ys, xs, ks]
        d = np.column_stack(
            [
                ox + (xs + 0.5) * self.resolution - mean[0],
                oy + (ys + 0.5) * self.resolution - mean[1],
                (self.heading_of()[ks] - mean[2] + np.pi) % (2 * np.pi) - np.pi,
            ]
        )
        return (d * w[:, None]).T @ d / w.sum()

    def estimate(self) -> tuple[F64, F64]:
        """(mode, mean) poses."""
        p = np.exp(self.log_bel)
        r, c, k = np.unravel_index(int(np.argmax(self.log_bel)), self.log_bel.shape)
        ox, oy, _ = self.grid.origin
        th = self.heading_of()
        mode = np.array([ox + (c + 0.5) * self.resolution, oy + (r + 0.5) * self.resolution, th[k]])
        pr = p.sum(axis=2)
        ys, xs = np.indices(pr.shape)
        mx = ox + (float((pr * xs).sum()) + 0.5) * self.resolution
        my = oy + (float((pr * ys).sum()) + 0.5) * self.resolution
        pt = p.sum(axis=(0, 1))
        mth = math.atan2(float(pt @ np.sin(th)), float(pt @ np.cos(th)))
        return mode, np.array([mx, my, mth])

    def marginal_xy(self) -> F64:
        with np.errstate(divide="ignore"):
            return np.log(np.exp(self.log_bel).sum(axis=2))


def _logsum(a: F64) -> float:
    m = float(np.max(a))
    return m + math.log(float(np.sum(np.exp(a - m))))


def _roll_fractional(a: F64, shift: float) -> F64:
    """Roll along the last (heading) axis by a fractional number of bins, linear between."""
    lo = math.floor(shift)
    f = shift - lo
    return (1 - f) * np.roll(a, lo, axis=2) + f * np.roll(a, lo + 1, axis=2)
