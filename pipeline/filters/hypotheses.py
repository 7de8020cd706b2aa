"""Other hypotheses beside the tracked one: a mixture of particle filters (Vermaak, Doucet and
Pérez 2003, "Maintaining multi-modality through mixture tracking").

When a global localization is decided (one cluster holds most of the weight), the places that
lost are not thrown away: up to K of them keep a small particle set of their own, moved by the
same odometry and weighed by the same scans. Each keeps its log odds against the tracked set,
which every update changes by the difference of the two sets' scan likelihoods
(log sum_i w_i p(z | x_i), the evidence each hypothesis gives the scan). A corridor's doors and
its two directions alias for tens of scans; the place that explains the log's later scans
better then takes over, however few particles it had kept, and one that falls far behind is
dropped.

The functions here are pure: arrays in, arrays out; the engine (``pipeline.filters.mcl``) holds
the hypotheses and steps them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import NDArray

from pipeline.filters.moments import heaviest_cluster, weighted_covariance, weighted_covariances
from pipeline.filters.resampling import Resampler, RowResampler

F64 = NDArray[np.float64]


@dataclass
class Hypothesis:
    """One other place: its particles, their normalised log weights, and its log odds against
    the tracked set (0: as likely; > 0: more)."""

    particles: F64
    logw: F64
    log_odds: float
    ident: int = -1  # its place in the engine's Lineage

    def centre(self) -> F64:
        """The weighted mean pose."""
        return weighted_covariance(self.particles, np.exp(self.logw))[0]


@dataclass
class Lineage:
    """Where each place the filter has held (the tracked set and every hypothesis, by ident) was
    at each update, and which place each was born from: what the log's end decided can then be
    traced back. A hypothesis that takes over late was, all along, the place the later scans
    prefer; the poses it was tracked at before then are that place's trajectory."""

    parent: dict[int, int | None] = field(default_factory=lambda: {0: None})  # place 0: the first set
    born: dict[int, int] = field(default_factory=lambda: {0: 0})
    poses: dict[int, dict[int, tuple[F64, F64]]] = field(default_factory=dict)
    tracked: dict[int, int] = field(default_factory=dict)  # update -> the place tracked then

    def birth(self, parent: int, update: int) -> int:
        """A new place, split off ``parent`` at ``update``: its ident."""
        ident = len(self.parent)
        self.parent[ident], self.born[ident] = parent, update
        return ident

    def record(self, ident: int, update: int, pose: F64, cov: F64) -> None:
        """Place ``ident``'s pose and covariance at ``update``."""
        self.poses.setdefault(ident, {})[update] = (np.array(pose, dtype=np.float64), np.array(cov, dtype=np.float64))

    def retraced(self, ident: int) -> dict[int, tuple[F64, F64]]:
        """Update -> (pose, covariance) where ``ident``'s line (:meth:`trace`) was not the place
        tracked then."""
        return {u: (pose, cov) for u, (pose, cov, at) in self.trace(ident).items() if self.tracked.get(u) != at}

    def trace(self, ident: int) -> dict[int, tuple[F64, F64, int]]:
        """Update -> (pose, covariance, place) along ``ident``'s line: its own poses, and before
        its birth its parent's (and so on back to the first place)."""
        out: dict[int, tuple[F64, F64, int]] = {}
        upto: float = math.inf  # updates from here on are taken by a descendant
        at: int | None = ident
        while at is not None:
            for u, (pose, cov) in self.poses.get(at, {}).items():
                if u < upto:
                    out[u] = (pose, cov, at)
            upto = self.born[at]  # a place is born no later than the places split off it
            at = self.parent[at]
        return out


def distinct_modes(
    particles: F64,
    logw: F64,
    *,
    radius: float,
    angle: float,
    separation: tuple[float, float],
    most: int,
    min_log_share: float,
    skip_heaviest: bool = True,
    away_from: list[F64] | None = None,
) -> list[tuple[NDArray[np.bool_], float]]:
    """The heaviest clusters of a set (``logw`` normalised): each as (its particles' mask, log of
    its share of the weight), heaviest first, at most ``most``. A cluster counts when its centre
    is farther than ``separation`` (metres, or radians of heading) from the poses ``away_from``,
    from the heaviest cluster's when ``skip_heaviest`` (the place already decided) and from each
    one taken before it, and its share is at least exp(``min_log_share``); a cluster is within
    ``radius`` and ``angle`` of its place (the engine's dominant cluster)."""
    w = np.exp(logw)
    left = w.copy()
    taken: list[F64] = list(away_from or [])
    out: list[tuple[NDArray[np.bool_], float]] = []
    first = skip_heaviest
    for _ in range(4 * most + 8):  # the clusters near the taken ones are skipped, not searched for ever
        if len(out) >= most:
            break
        total = float(left.sum())
        if not total > 0 or math.log(total) < min_log_share:
            break
        mask = heaviest_cluster(particles, left, radius, angle)
        if not mask.any():
            break
        share = float(w[mask].sum())
        centre = weighted_covariance(particles[mask], w[mask] / share)[0]
        left[mask] = 0.0
        if share <= 0 or math.log(share) < min_log_share:
            continue
        if first:
            first = False
        elif not all(apart(centre, c, separation) for c in taken):
            continue
        else:
            out.append((mask, math.log(share)))
        taken.append(centre)
    return out


def weigh(logw: F64, ll: F64) -> tuple[F64, F64, F64]:
    """K sets of equal size weighed by one scan, at once: their normalised log weights and each
    particle's scan log-likelihood (both (K, N)) -> each set's evidence log sum_i w_i p(z | x_i)
    (K; not finite where no particle explains the scan), its new normalised log weights (K, N;
    those rows undefined) and its effective sample size (K; NaN there). Row by row the arithmetic
    of one set's (``pipeline.filters.mcl.logsumexp``, ``log_ess``), bit for bit."""
    lw = logw + ll
    total = _row_logsumexp(lw)
    ok = np.isfinite(total)
    out = np.full_like(lw, np.nan)
    out[ok] = lw[ok] - total[ok, None]
    ess = np.full(total.shape, np.nan)
    ess[ok] = [1.0 / float(np.exp(t)) for t in _row_logsumexp(2 * out[ok])]
    return total, out, ess


def _row_logsumexp(a: F64) -> F64:
    """log sum exp of each row of ``a`` (K, N); a row's maximum where it is not finite."""
    m = a.max(axis=1)
    out = m.copy()
    ok = np.isfinite(m)
    if ok.any():
        sums = np.exp(a[ok] - m[ok, None]).sum(axis=1)
        out[ok] = [float(mk) + math.log(float(sk)) for mk, sk in zip(m[ok], sums, strict=True)]
    return out


def hypothesis_moments(hypotheses: list[Hypothesis]) -> tuple[F64, F64]:
    """Every hypothesis's weighted mean pose and covariance ((K, 3), (K, 3, 3); their sets are of
    one size): :meth:`Hypothesis.centre` of them all in one call."""
    return weighted_covariances(np.stack([h.particles for h in hypotheses]),
                                np.exp(np.stack([h.logw for h in hypotheses])))


def merge_same_places(hypotheses: list[Hypothesis], centres: list[F64],
                      separation: tuple[float, float]) -> list[Hypothesis]:
    """One hypothesis a place: one whose centre (``centres``, in the same order) is within
    ``separation`` of a likelier one's is the same place, tracked twice. Its odds join that one's
    (the weights of a mixture's components at one place add) and its particles go. Copies drift
    together as their particles follow one place's scans; kept apart, each copy's log odds is
    its own noisy walk, and the likeliest of several reaches a switch sooner than the place's
    own evidence would. Those kept keep their order; a merged one is a new Hypothesis."""
    kept: dict[int, float] = {}  # index -> its odds with its copies', likeliest first
    for k in sorted(range(len(hypotheses)), key=lambda k: -hypotheses[k].log_odds):
        same = next((j for j in kept if not apart(centres[k], centres[j], separation)), None)
        if same is None:
            kept[k] = hypotheses[k].log_odds
        else:
            kept[same] = float(np.logaddexp(kept[same], hypotheses[k].log_odds))
    return [h if kept[k] == h.log_odds else replace(h, log_odds=kept[k])
            for k, h in enumerate(hypotheses) if k in kept]


def apart(a: F64, b: F64, separation: tuple[float, float]) -> bool:
    """Poses ``a`` and ``b`` farther apart than ``separation`` (metres) in position or
    (radians) in heading."""
    return bool(math.hypot(a[0] - b[0], a[1] - b[1]) > separation[0]
                or abs(math.remainder(a[2] - b[2], math.tau)) > separation[1])


def thin_rows(particles: F64, logw: F64, n: int, scheme: RowResampler,
              rng: np.random.Generator) -> tuple[F64, F64]:
    """:func:`thin` of K sets of one size at once: particles (K, N, 3) and their log weights
    (K, N) -> (K, n, 3) and (K, n), by ``scheme`` (a row resampler: the same draws as K calls)."""
    idx = scheme(np.exp(logw - logw.max(axis=1, keepdims=True)), n, rng)
    return (np.take_along_axis(particles, idx[:, :, None], axis=1),
            np.full(idx.shape, -math.log(n)))


def thin(particles: F64, logw: F64, n: int, scheme: Resampler, rng: np.random.Generator) -> tuple[F64, F64]:
    """``n`` particles drawn from the set by weight with ``scheme`` (a resampler of the
    registry), equally weighted: a hypothesis's own set, or the tracked set taken from one."""
    idx = scheme(np.exp(logw - float(np.max(logw))), n, rng)
    return np.ascontiguousarray(particles[idx]), np.full(n, -math.log(n))
