"""One driver for every Bayes filter of the package: a localizer is stepped once per scan with
the odometry pose at the scan's time (it decides itself whether the motion since its last update
is enough for another, as nav2_amcl's update_min_d / update_min_a do), and between its updates the
pose it reports is its last update's, carried by the odometry since.

``Mcl`` and ``HistogramFilter`` are both localizers; the stages drive them with ``drive`` and
collect what they need (particles, beliefs, lost and switched scans) with observers beside it.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from pipeline.geometry import compose, relative

F64 = NDArray[np.float64]


@dataclass
class Estimate:
    """What a filter says after a scan: its pose, covariance, and how the update went."""

    pose: F64
    cov: F64
    n_particles: int  # particles (MCL) or belief cells (the histogram filter)
    ess: float
    log_likelihood: float  # log p(z | belief) of an update's scan; NaN without an update
    resampled: bool
    updated: bool
    agreement: float = float("nan")  # share of beams the estimate explains (updates only)
    lost: bool = False  # this update found the filter lost
    relocalized: bool = False  # ... and started a global localization again
    doubted: bool = False  # the agreement dropped, but no other place explains the scan better
    switched: bool = False  # another hypothesis explained the scans so far better, and took over
    mode: F64 | None = None  # the belief's most likely pose (the histogram filter's cell)


class Localizer(Protocol):
    """A Bayes filter stepped scan by scan."""

    def step(self, odom: F64, ranges: NDArray[np.floating]) -> Estimate:
        """One scan with the odometry pose at its time."""
        ...


#: Called after each step with (the step's row, the scan's index, the estimate).
Observer = Callable[[int, int, Estimate], None]


@dataclass
class Track:
    """A driven log: the pose of each step (the last update's, carried by odometry between
    updates) and each step's estimate."""

    poses: F64
    estimates: list[Estimate]

    def updated(self) -> NDArray[np.bool_]:
        return np.array([e.updated for e in self.estimates], dtype=bool)

    def covariances(self) -> F64:
        """Each step's covariance, (N, 3, 3)."""
        return np.stack([e.cov for e in self.estimates])

    def position_spread(self) -> F64:
        """Each step's position standard deviation [m]: sqrt(var x + var y) of its covariance."""
        c = self.covariances()
        return np.sqrt(c[:, 0, 0] + c[:, 1, 1])


def drive(
    localizer: Localizer,
    odom: F64,
    ranges: NDArray[np.floating],
    scans: NDArray[np.integer],
    *,
    observers: Sequence[Observer] = (),
    until: Callable[[int, Estimate], bool] | None = None,
) -> Track:
    """Step ``localizer`` over the scans ``scans`` (indices into ``odom`` (N, 3) and ``ranges``
    (N, B)), calling each observer after each step; ``until`` (row, estimate) True stops after
    that step (the track then holds the rows stepped)."""
    poses = np.empty((scans.shape[0], 3))
    estimates: list[Estimate] = []
    last: tuple[F64, F64] | None = None  # the last update's pose and the odometry at it
    for row, i in enumerate(scans):
        est = localizer.step(odom[i], ranges[i])
        if est.updated or last is None:
            last = (est.pose, odom[i])
            poses[row] = est.pose
        else:
            poses[row] = compose(last[0], relative(last[1], odom[i]))
        estimates.append(est)
        for observe in observers:
            observe(row, int(i), est)
        if until is not None and until(row, est):
            break
    return Track(poses[:len(estimates)], estimates)


def retrace(track: Track, odom: F64, scans: NDArray[np.integer], poses: dict[int, tuple[F64, F64]]) -> list[int]:
    """Replace the pose and covariance of updates (by their number: the k-th update) with
    ``poses`` (an offline decision, e.g. ``Mcl.retraced``), carrying each by odometry to the
    rows after it as ``drive`` does; ``odom`` and ``scans`` as ``drive`` was given them.
    Returns the rows replaced."""
    rows = np.flatnonzero(track.updated())
    changed: list[int] = []
    for k, r in enumerate(rows):
        if k not in poses:
            continue
        pose, cov = poses[k]
        e = track.estimates[r]
        e.pose, e.cov = pose, cov
        end = rows[k + 1] if k + 1 < rows.shape[0] else scans.shape[0]
        changed.extend(range(int(r), int(end)))
        for q in range(r, end):
            track.poses[q] = compose(pose, relative(odom[scans[r]], odom[scans[q]]))
    return changed


@dataclass
class Events:
    """An observer: the scans at which the filter found itself lost, re-localized, doubted a drop
    in agreement, or let another hypothesis take over, and each update's beam agreement."""

    lost: list[int]
    relocalized: list[int]
    doubted: list[int]
    switched: list[int]
    agreement: list[float]

    @classmethod
    def empty(cls) -> Events:
        return cls([], [], [], [], [])

    def __call__(self, row: int, scan: int, est: Estimate) -> None:
        if est.updated:
            self.agreement.append(est.agreement)
        for flag, scans in ((est.lost, self.lost), (est.relocalized, self.relocalized),
                            (est.doubted, self.doubted), (est.switched, self.switched)):
            if flag:
                scans.append(scan)


def jumps(poses: F64, odom: F64, *, beyond: float, skip: NDArray[np.bool_] | None = None,
          spread: F64 | None = None) -> list[tuple[int, float, float]]:
    """Where a trajectory jumps: the rows k whose pose (``poses`` (N, 3)) is farther than ``beyond``
    [m] from the pose before it carried by the odometry between them (``odom`` (N, 3), the
    odometry pose at each row), as (k, that distance, how far the odometry moved) each. A robot does
    not jump: such a row is where the trajectory passes from one place to another (a filter changing
    its mind, one offline pass's line joined to another's), or where it was carried. Rows ``skip``
    (at either end of the step) are left out, and so is a step within ``spread`` [m, (N,)] of
    either of its rows (what the filter was unsure of there: a set still settling)."""
    pred = compose(poses[:-1], relative(odom[:-1], odom[1:]))
    gap = np.hypot(poses[1:, 0] - pred[:, 0], poses[1:, 1] - pred[:, 1])
    moved = np.hypot(*(odom[1:, :2] - odom[:-1, :2]).T)
    hit = gap > beyond
    if skip is not None:
        hit &= ~skip[1:] & ~skip[:-1]
    if spread is not None:
        hit &= gap > np.maximum(spread[1:], spread[:-1])
    return [(int(k) + 1, float(gap[k]), float(moved[k])) for k in np.flatnonzero(hit)]
