"""Tempering a scan for a particle set that cannot take it in at once: the largest exponent
beta <= 1 on p(z | x) whose conditional effective sample size (Zhou, Johansen & Aston 2016)
keeps a given share of the set."""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from numpy.typing import NDArray
from scipy.optimize import brentq

F64 = NDArray[np.float64]

#: Widest spread of the prior's log weights [nats] for which exp(max - prior) is computed once per
#: solve (below the float64 overflow at 709, with room for the sums); a wider prior is summed with
#: two exponentials per particle and evaluation.
ONE_EXP_SPREAD = 600.0


def tempering_exponent(prior: F64, ll: F64, min_share: float, *, xtol: float = 1e-9) -> float:
    """The largest beta in [0, 1] whose incremental weights p^beta keep the conditional ESS
    (N (sum W_i w_i)^2 / sum W_i w_i^2, W the prior weights as given, so that weight the motion
    lost to walls counts against the share) at least ``min_share`` x N: how much of a scan a
    particle set can take in at once. The share falls as beta grows, so this is the root of
    log share(beta) = log min_share (Brent's method: about ten evaluations over the set, and from
    a global start every update pays for them)."""
    prior = np.ascontiguousarray(prior, dtype=np.float64)
    ll = np.ascontiguousarray(ll, dtype=np.float64)
    top = float(np.max(prior))
    # exp(top - prior) once: each evaluation then needs one exponential a particle, not two
    # (sum W w^2 = sum (W w)^2 / W).
    spread = top - float(np.min(prior))
    inverse = np.exp(top - prior) if math.isfinite(spread) and spread <= ONE_EXP_SPREAD else np.empty(0)
    target = math.log(min_share)

    def excess(beta: float) -> float:
        return _log_share(prior, ll, beta, inverse, top) - target

    if excess(1.0) >= 0:
        return 1.0
    if excess(0.0) < 0:  # the prior as given sums below min_share (weight lost to walls crossed)
        return 0.0
    beta = float(brentq(excess, 0.0, 1.0, xtol=xtol))
    # Brent's answer is within xtol of the root on either side: keep to the side that holds the share.
    return beta if excess(beta) >= 0 else max(0.0, beta - xtol)


@njit(cache=True)
def _log_share(prior, ll, beta, inverse, top):
    """log of (sum W w)^2 / sum W w^2 with W = exp(prior), w = exp(beta ll). Given ``inverse`` =
    exp(top - prior) (non-empty), sum W w^2 = max^2 e^-top sum e^2 inverse with e = W w / max(W w):
    one exponential a particle; else two."""
    n = prior.shape[0]
    one = inverse.shape[0] > 0
    m1 = -np.inf
    m2 = -np.inf
    for i in range(n):
        a = prior[i] + beta * ll[i]
        m1 = max(m1, a)
        if not one:
            m2 = max(m2, a + beta * ll[i])
    if m1 == -np.inf:
        return -np.inf
    s1 = 0.0
    s2 = 0.0
    for i in range(n):
        e = math.exp(prior[i] + beta * ll[i] - m1)
        s1 += e
        s2 += e * e * inverse[i] if one else math.exp(prior[i] + 2.0 * beta * ll[i] - m2)
    if one:
        return 2.0 * math.log(s1) - math.log(s2) + top
    return 2.0 * (m1 + math.log(s1)) - (m2 + math.log(s2))
