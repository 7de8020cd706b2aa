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

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from pipeline.filters.driver import Estimate, Events, drive
from pipeline.filters.mcl import Mcl
from pipeline.filters.smoothing import FixedLagSmoother, SmoothedPair
from pipeline.geometry import relative
from pipeline.motion.odometry import odometry_controls, sideways_step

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

    def keep(row: int, scan: int, est: Estimate) -> None:
        if not est.updated or mcl.last_update is None:
            return
        k_rows.append(scan)
        confident.append(not mcl.hold and not est.lost)
        ll.append(est.log_likelihood)
        agreement.append(est.agreement)
        smoothed.update(smoother.push(*mcl.last_update))

    events = Events.empty()
    drive(mcl, odom, ranges, rows, observers=[keep, events])
    smoothed.update(smoother.flush())
    lost = len(events.lost)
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
        if sideways_step(u):  # the filter moved it by the omni model: no sample of table 5.6's
            continue
        us.append(np.broadcast_to(u, (pair.weight.shape[0], 3)))
        truths.append(relative(pair.before, pair.after))
        ws.append(pair.weight)
    if not us:
        return np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0)
    return np.concatenate(us), np.concatenate(truths), np.concatenate(ws)


#: The EM limit's safeguards: a ratio of successive steps above MAX_RATIO is taken as MAX_RATIO
#: (a step at most 1 / (1 - MAX_RATIO) = 5 times the last), and no jump beyond MAX_JUMP in log.
MAX_RATIO = 0.8
MAX_JUMP = math.log(3.0)


def em_limit(theta0: F64, theta1: F64, theta2: F64, *, noise: float = 0.0) -> tuple[F64, F64]:
    """The limit of an EM sequence from three successive iterates (theta1 = M(theta0), theta2 =
    M(theta1); per component, in log space), and how far each component is from it.

    Near its fixed point EM moves geometrically (each step the last times the fraction of missing
    information; Dempster, Laird and Rubin 1977), and where one scan says little about one step's
    motion that fraction is near 1: alpha2 crept 0.143, 0.076, 0.044, 0.030, 0.022, 0.0165 over
    rounds on a simulated log whose truth is 0.01, each round moving less. Where the last two steps
    point the same way and shrink (ratio rho in (0, 1)), the component's limit is theta2 + d2 rho
    / (1 - rho) (Aitken's delta-squared), rho at most MAX_RATIO and the jump at most MAX_JUMP;
    elsewhere (a step that turned back: Monte Carlo noise about the fixed point) it is theta2.
    The distance is |d2| rho / (1 - rho) with the unclipped rho where the steps shrink, |d2|
    where they turned back, and |d2| MAX_RATIO / (1 - MAX_RATIO) where they grow (no jump: a
    step that grows is noise or a start far from the fixed point, not a geometric tail). A last
    step smaller than ``noise`` is taken for Monte Carlo noise (the ratio of two such steps says
    nothing): no jump, distance |d2|."""
    t0, t1, t2 = (np.asarray(t, dtype=np.float64) for t in (theta0, theta1, theta2))
    d1, d2 = t1 - t0, t2 - t1
    with np.errstate(divide="ignore", invalid="ignore"):
        rho = np.where(d1 != 0, d2 / d1, 0.0)
    signal = np.abs(d2) >= noise
    shrinking = (rho > 0) & (rho < 1) & signal
    r = np.clip(rho, 0.0, MAX_RATIO)
    jump = np.clip(np.where(shrinking, d2 * r / (1 - r), 0.0), -MAX_JUMP, MAX_JUMP)
    with np.errstate(divide="ignore", invalid="ignore"):
        factor = np.where(shrinking, rho / (1 - rho),
                          np.where((rho >= 1) & signal, MAX_RATIO / (1 - MAX_RATIO), 1.0))
    return t2 + jump, np.abs(d2) * factor
