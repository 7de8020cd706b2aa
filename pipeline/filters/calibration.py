"""Calibration without reference poses: an EM over the filter's own smoothed particle history.

A bootstrap particle filter moves every particle with a draw of the motion model, so a particle
of update k + 1 and its ancestor at update k are a pair (x_k, x_k+1) drawn from the motion model
and then weighted by the scans. Traced back from L updates later (fixed-lag smoothing), the
weighted pairs sample p(x_k, x_k+1 | z_1..k+1+L): the E-step. The alphas that maximise the
weighted log-likelihood of those pairs under the odometry model are the M-step (particle EM,
Schön, Wills and Ninness 2011, with a fixed-lag smoother in place of a forward-filter backward
simulator). The filter's own means would not do: they carry the filter's lag, and a mean hides
the posterior's spread, which EM needs to count.

The model is the filter's own: its sampler (table 5.6) sizes the noise by the odometry reading,
so the M-step fits the density in that direction (``reading_scaled``), which is also nav2's. The
book's density (table 5.5, what ``motion fit`` and ``simulate`` take) sizes it by the true motion;
the two agree while the noise is small beside the motion (simulated at alphas 0.05, 0.01, 0.02,
0.005, 800 steps, fitted at the truth: 0.051, 0.0103, 0.0187, 0.0025 against 0.055, 0.0101,
0.0194, 0.009), and part ways when it is not (0.1, 0.05, 0.1, 0.02: 0.127, 0.050, 0.103, 0.019
against 0.43, 0.027, 0.114, 0.36). Weighing the sampler's draws to the book's density instead
(importance weights p / q) did not recover the book's alphas even with the scans ignored.

The filter updates as configured (``filter.update_min_d``, ``update_min_a``), so that the alphas
are per update, as the filter and nav2 apply them; with both 0, per scan (as a simulator's per
step noise, or ``motion fit`` against a reference at every scan).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from pipeline.filters.mcl import Mcl
from pipeline.filters.smoothing import FixedLagSmoother, SmoothedPair
from pipeline.geometry import relative
from pipeline.motion.odometry import odometry_controls

F64 = NDArray[np.float64]


@dataclass(frozen=True)
class SmoothedPass:
    """One pass of the filter over a log."""

    rows: NDArray[np.int64]  # the scan of each update
    smoothed: F64  # (K, 3) the fixed-lag smoothed pose of each update (NaN: none)
    confident: NDArray[np.bool_]  # tracking one place there (no global start in progress, not lost)
    log_likelihood: F64  # log p(z_k | z_1..k-1) as the filter estimates it (its tempered scan weight)
    agreement: F64  # share of the beams the estimate explains
    pairs: list[SmoothedPair]
    lost: int  # updates the lost test fired at


def smoothed_pass(mcl: Mcl, odom: F64, ranges: NDArray[np.floating], rows: NDArray[np.int64], *,
                  lag: int) -> SmoothedPass:
    """Step ``mcl`` (its first belief set) over the scans ``rows`` of ``odom`` and ``ranges``,
    keeping each update's smoothed pose and smoothed pairs (of consecutive updates)."""
    smoother = FixedLagSmoother(max(1, lag), keep_pairs=True)
    k_rows: list[int] = []
    confident: list[bool] = []
    ll: list[float] = []
    agreement: list[float] = []
    smoothed: dict[int, F64] = {}
    lost = 0
    for i in rows:
        est = mcl.step(odom[i], ranges[i])
        if not est.updated or mcl.last_update is None:
            continue
        k_rows.append(int(i))
        confident.append(not mcl.hold and not est.lost)
        ll.append(est.log_likelihood)
        agreement.append(est.agreement)
        lost += int(est.lost)
        smoothed.update(smoother.push(*mcl.last_update))
    smoothed.update(smoother.flush())
    poses = np.full((len(k_rows), 3), np.nan)
    for k, pose in smoothed.items():
        poses[k] = pose
    return SmoothedPass(np.asarray(k_rows, dtype=np.int64), poses, np.asarray(confident, dtype=bool),
                        np.asarray(ll), np.asarray(agreement), smoother.pairs, lost)


def motion_samples(p: SmoothedPass, odom: F64) -> tuple[F64, F64, F64]:
    """The E-step's weighted samples for the alpha fit: (odometry controls, true relative motions
    in the robot frame, weights), from the pairs whose both updates are confident. Each update
    counts once (its pair's weights sum to 1)."""
    us, truths, ws = [], [], []
    for pair in p.pairs:
        k = pair.update
        if k + 1 >= p.rows.shape[0] or not (p.confident[k] and p.confident[k + 1]):
            continue
        u = odometry_controls(odom[p.rows[k]], odom[p.rows[k + 1]])
        us.append(np.broadcast_to(u, (pair.weight.shape[0], 3)))
        truths.append(relative(pair.before, pair.after))
        ws.append(pair.weight)
    if not us:
        return np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0)
    return np.concatenate(us), np.concatenate(truths), np.concatenate(ws)
