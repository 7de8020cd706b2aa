"""Fixed-lag smoothing from a particle filter's genealogy (Kitagawa 1996; Doucet and Johansen's
tutorial, section 4.3): the particles of update k + L, traced back through their ancestors to
update k and weighted as at k + L, are a sample of p(x_k | z_1..k+L). The pose at k then uses
L later scans, and lacks the filter's lag (the filtered mean at k knows only z_1..k).

Path degeneracy bounds the lag: after many resamplings few ancestors of k remain, so the
smoothed mean rests on fewer distinct poses. A lag of about ten updates (a metre of travel at
nav2's update_min_d) keeps enough of them for a filter that resamples every update.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]


def weighted_pose_mean(poses: F64, w: F64) -> F64:
    """The weighted mean pose, heading as a circular mean (``w`` normalised, or all 0: NaN)."""
    total = float(w.sum())
    if not total > 0:
        return np.full(3, np.nan)
    w = w / total
    th = math.atan2(float(w @ np.sin(poses[:, 2])), float(w @ np.cos(poses[:, 2])))
    return np.array([float(w @ poses[:, 0]), float(w @ poses[:, 1]), th])


def trace_back(weights: F64, ancestors: list[I64 | None], poses: list[F64]) -> list[F64]:
    """Smoothed means of ``poses[j]`` for every j, under the weights of the last set: the last
    set's particles traced back through ``ancestors[m]`` (indices of set m's particles into set
    m - 1; -1: none, that particle's weight is dropped from the earlier sets). Returns one mean
    per set, in order."""
    idx = np.arange(poses[-1].shape[0])
    w = weights
    out = [weighted_pose_mean(poses[-1], w)]
    for m in range(len(poses) - 1, 0, -1):
        a = ancestors[m]
        assert a is not None
        keep = idx >= 0
        idx = np.where(keep, a[np.where(keep, idx, 0)], -1)
        w = np.where(idx >= 0, w, 0.0)
        out.append(weighted_pose_mean(poses[m - 1][np.maximum(idx, 0)], w))
    return out[::-1]


@dataclass
class FixedLagSmoother:
    """Stepped once per filter update with that update's particles (their states at that
    update), normalised log weights after its measurement, and their ancestors in the previous
    update's set (None: no lineage, e.g. a global start again); yields (update, smoothed pose)
    once an update has ``lag`` later ones, or its lineage ends."""

    lag: int
    _poses: deque[F64] = field(default_factory=deque)
    _ancestors: deque[I64 | None] = field(default_factory=deque)
    _first: int = 0  # the update number of the oldest held set
    _count: int = 0
    _last_w: F64 = field(default_factory=lambda: np.zeros(0))

    def push(self, particles: F64, logw: F64, ancestors: I64 | None) -> list[tuple[int, F64]]:
        done: list[tuple[int, F64]] = []
        if ancestors is None and self._poses:
            done = self.flush()
        if not self._poses:
            self._first = self._count
        self._poses.append(particles)
        self._ancestors.append(ancestors)
        self._count += 1
        w = np.exp(logw - logw.max())
        self._last_w = w / w.sum()
        if len(self._poses) > self.lag:
            means = trace_back(self._last_w, list(self._ancestors), list(self._poses))
            done.append((self._first, means[0]))
            self._poses.popleft()
            self._ancestors.popleft()
            self._ancestors[0] = None  # the oldest held set's lineage before it is not needed
            self._first += 1
        return done

    def flush(self) -> list[tuple[int, F64]]:
        """The held updates, smoothed under the last set's weights (shorter lags)."""
        if not self._poses:
            return []
        means = trace_back(self._last_w, list(self._ancestors), list(self._poses))
        out = [(self._first + k, m) for k, m in enumerate(means)]
        self._poses.clear()
        self._ancestors.clear()
        return out
