"""Tracing a re-localized place back in time: offline, was the robot carried, or was the filter wrong?

A filter that re-localizes was either carried elsewhere (a kidnapping) or in the wrong place
until then, which the scans only now showed. Online the two look the same; offline the scans
before the re-localization tell them apart. A tracker started from the belief at the end of the
log and stepped back over the scans (the odometry taken in reverse, as a robot backing up)
follows the robot back to the start when it was never carried, and is lost (the filter's own
reference-free test) where it was.

Each scan the forward filter updated on is then scored at both trajectories (the sensor model's
log-likelihood at the pose, beams weighted as the updates weigh them), and the trajectory from
scan k on becomes the backward one where that explains the scans from k on better (the largest
gain, if positive): from the start when the tracker was never lost (a wrong place before, no
kidnapping), else from a scan between the one where it was lost and the re-localization (the
robot was carried in between). A tracker lost before it reached back to the re-localization
says nothing about it, and changes nothing.

The functions here are pure: arrays and an engine in, arrays out.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from pipeline.filters.driver import Localizer
from pipeline.geometry import compose, relative

F64 = NDArray[np.float64]


@dataclass
class BackwardTrack:
    """Where a tracker stepped back in time was at each row (NaN before ``first``, the earliest row
    it reached: where it found itself lost, or 0), with each row's covariance."""

    poses: F64
    covs: F64
    first: int
    lost: bool


def track_backward(
    tracker: Localizer, odom: F64, ranges: NDArray[np.floating], scans: NDArray[np.integer]
) -> BackwardTrack:
    """Step ``tracker`` (an engine holding the belief at the last scan, which does not re-localize)
    over the scans ``scans`` (indices into ``odom`` and ``ranges``) from the last to the first;
    stop at the first it finds itself lost at. Rows between updates carry the last update's pose
    by odometry, as :func:`pipeline.filters.driver.drive` does."""
    n = scans.shape[0]
    poses = np.full((n, 3), np.nan)
    covs = np.full((n, 3, 3), np.nan)
    last: tuple[F64, F64, F64] | None = None  # the last update's pose, covariance and odometry
    first, lost = 0, False
    for row in range(n - 1, -1, -1):
        i = int(scans[row])
        est = tracker.step(odom[i], ranges[i])
        if est.updated or last is None:
            last = (est.pose, est.cov, odom[i])
        poses[row] = compose(last[0], relative(last[2], odom[i]))
        covs[row] = last[1]
        if est.lost:
            first, lost = row + 1, True
            poses[row], covs[row] = np.nan, np.nan
            break
    return BackwardTrack(poses, covs, first, lost)


def best_retrace(forward: F64, backward: F64, *, first: int, lost: bool, upto: int) -> tuple[int, float] | None:
    """The row from which the backward trajectory should replace the forward one, and the
    log-likelihood it gains: ``forward`` and ``backward`` are each row's score at the two
    trajectories (0 where a row is not scored), the backward one reaching back to ``first``;
    ``upto`` is the row where the forward filter re-localized (the last time). A tracker never lost
    replaces from ``first`` (the start) or not at all; one lost going back replaces from the row
    of the largest gain between ``first`` and ``upto`` (the robot was carried after the one and
    before the other). None when no replacement gains, or when the tracker was lost after
    ``upto``: it did not reach the re-localization it was to explain."""
    gain = np.cumsum((backward - forward)[::-1])[::-1]  # gain[k]: rows k.. replaced
    if first >= gain.size or (lost and first > upto):
        return None
    if not lost:
        return (first, float(gain[first])) if gain[first] > 0 else None
    k = first + int(np.argmax(gain[first : upto + 1]))
    return (k, float(gain[k])) if gain[k] > 0 else None
