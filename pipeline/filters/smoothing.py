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


def trace_indices(n: int, ancestors: list[I64 | None]) -> list[I64]:
    """For every held set j, the index into set j of the ancestor there of each of the last
    set's ``n`` particles (-1: that lineage ends before j), traced back through ``ancestors[m]``
    (indices of set m's particles into set m - 1; -1: none)."""
    idx = np.arange(n)
    out = [idx]
    for m in range(len(ancestors) - 1, 0, -1):
        a = ancestors[m]
        assert a is not None
        idx = np.where(idx >= 0, a[np.maximum(idx, 0)], -1)
        out.append(idx)
    return out[::-1]


def trace_back(weights: F64, ancestors: list[I64 | None], poses: list[F64]) -> list[F64]:
    """Smoothed means of ``poses[j]`` for every j, under the weights of the last set (see
    :func:`trace_indices`; a particle whose lineage ends is dropped from the earlier sets).
    Returns one mean per set, in order."""
    idx = trace_indices(poses[-1].shape[0], ancestors)
    return [_traced_mean(p, i, weights) for p, i in zip(poses, idx, strict=True)]


def _traced_mean(poses: F64, idx: I64, weights: F64) -> F64:
    """The mean of ``poses`` at the traced indices ``idx``, under the last set's ``weights``."""
    return weighted_pose_mean(poses[np.maximum(idx, 0)], np.where(idx >= 0, weights, 0.0))


@dataclass(frozen=True)
class SmoothedPair:
    """Samples of p(x_k, x_k+1 | z_1..k+1+L): the poses at update k and k + 1 of the last set's
    particles' ancestors, with their weights (normalised; duplicates merged)."""

    update: int
    before: F64
    after: F64
    weight: F64


def _pair(update: int, weights: F64, idx: list[I64], poses: list[F64]) -> SmoothedPair | None:
    """Update ``update``'s pair from the traced indices of its set (0) and the next (1)."""
    ok = (idx[0] >= 0) & (idx[1] >= 0) & (weights > 0)
    if not ok.any():
        return None
    key = idx[0][ok] * (poses[1].shape[0] + 1) + idx[1][ok]
    uniq, inv = np.unique(key, return_inverse=True)
    w = np.bincount(inv, weights=weights[ok])
    i0, i1 = uniq // (poses[1].shape[0] + 1), uniq % (poses[1].shape[0] + 1)
    return SmoothedPair(update, poses[0][i0], poses[1][i1], w / w.sum())


@dataclass
class FixedLagSmoother:
    """Stepped once per filter update with that update's particles (their states at that
    update), normalised log weights after its measurement, and their ancestors in the previous
    update's set (None: no lineage, e.g. a global start again); yields (update, smoothed pose)
    once an update has ``lag`` later ones, or its lineage ends."""

    lag: int
    #: also keep each emitted update's :class:`SmoothedPair` with the next (in ``pairs``)
    keep_pairs: bool = False
    pairs: list[SmoothedPair] = field(default_factory=list)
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
            poses = list(self._poses)
            # only the oldest set is emitted: its mean, and its pair with the next
            idx = trace_indices(poses[-1].shape[0], list(self._ancestors))
            done.append((self._first, _traced_mean(poses[0], idx[0], self._last_w)))
            if self.keep_pairs and len(poses) > 1:
                pair = _pair(self._first, self._last_w, idx[:2], poses[:2])
                if pair is not None:
                    self.pairs.append(pair)
            self._poses.popleft()
            self._ancestors.popleft()
            self._ancestors[0] = None  # the oldest held set's lineage before it is not needed
            self._first += 1
        return done

    def flush(self) -> list[tuple[int, F64]]:
        """The held updates, smoothed under the last set's weights (shorter lags)."""
        if not self._poses:
            return []
        poses = list(self._poses)
        idx = trace_indices(poses[-1].shape[0], list(self._ancestors))
        out = [(self._first + k, _traced_mean(p, i, self._last_w)) for k, (p, i) in enumerate(zip(poses, idx, strict=True))]
        if self.keep_pairs and len(poses) > 1:
            for k in range(len(poses) - 1):
                pair = _pair(self._first + k, self._last_w, idx[k:k + 2], poses[k:k + 2])
                if pair is not None:
                    self.pairs.append(pair)
        self._poses.clear()
        self._ancestors.clear()
        return out


def decided_by_lag(undecided: list[bool], lag: int) -> list[int]:
    """The updates of an undecided global start (``undecided[k]``: the set still held every
    place at update k) whose smoothed pose comes from a decided set: the one ``lag`` updates
    later (or the last) had settled on one place. Their smoothed pose is that place's, traced
    back through the genealogy; the filter's own was then the heaviest of several places."""
    n = len(undecided)
    return [k for k in range(n) if undecided[k] and not undecided[min(k + lag, n - 1)]]
