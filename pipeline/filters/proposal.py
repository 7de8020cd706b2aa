"""A mixture proposal for a scan much sharper than the motion noise (Probabilistic Robotics,
section 8.3.7's remark on the proposal; the improved proposal of Grisetti et al., 2007).

When the robot moves far between scans (a corrected log keeps one scan a metre), the motion
model scatters the particles over a region the scan narrows to a few centimetres: one or two
particles carry the weight, and the estimate follows whichever lay nearest the truth. Here the
predicted belief is approximated by a Gaussian, the mode of (scan likelihood x that Gaussian)
is found by a local search, and a second set of samples is drawn from the Laplace approximation
there. Both sets are weighed by the balance heuristic of multiple importance sampling (Veach,
1997): a sample x from either technique gets f(x) / (N g(x) + M q(x)), with f the unnormalised
posterior, g the predicted belief, q the Gaussian around the mode, N and M the sets' sizes. An
estimate from the mixed set is consistent whichever of the two fits the posterior better.

Pure: arrays in, arrays out, an explicit Generator.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

from pipeline.geometry import wrap_angle

F64 = NDArray[np.float64]
Score = Callable[[F64], F64]

#: The 26 neighbours and the centre of a pose on a unit stencil (x, y, theta).
STENCIL = np.array(list(itertools.product((-1.0, 0.0, 1.0), repeat=3)))


def pose_difference(x: F64, mean: F64) -> F64:
    """x - mean for poses (N, 3), the heading wrapped to (-pi, pi]."""
    d = np.asarray(x, dtype=np.float64) - mean
    d[:, 2] = wrap_angle(d[:, 2])
    return d


def gaussian_log_density(x: F64, mean: F64, cov: F64) -> F64:
    """log N(x; mean, cov) for poses (N, 3) (heading differences wrapped)."""
    d = pose_difference(x, mean)
    chol = np.linalg.cholesky(cov)
    u = np.linalg.solve(chol, d.T)
    return -0.5 * np.sum(u * u, axis=0) - np.log(np.diag(chol)).sum() - 1.5 * np.log(2 * np.pi)


def local_mode(score: Score, start: F64, step: F64, *, min_step: float = 0.125, iterations: int = 20) -> tuple[F64, float]:
    """A pattern search for a local maximum of ``score`` (poses (N, 3) -> values (N,)) from
    ``start``: move to the best of the 26 stencil neighbours at ``step`` while one is better,
    else halve the step, until it is ``min_step`` of the first. Returns the pose and its value."""
    x = np.asarray(start, dtype=np.float64).copy()
    h = np.asarray(step, dtype=np.float64).copy()
    best = float(score(x[None, :])[0])
    for _ in range(iterations):
        cand = x + STENCIL * h
        v = score(cand)
        k = int(np.argmax(v))
        if v[k] > best:
            x, best = cand[k], float(v[k])
        else:
            h = h / 2
            if h[0] < min_step * step[0]:
                break
    x[2] = float(wrap_angle(np.array([x[2]]))[0])
    return x, best


def laplace_covariance(score: Score, mode: F64, h: F64) -> F64 | None:
    """The inverse of minus the Hessian of ``score`` at ``mode``, by central differences on the
    stencil at spacings ``h``; None where it is not positive definite (no peak at that scale)."""
    v = score(mode + STENCIL * h).reshape(3, 3, 3)
    hess = np.empty((3, 3))
    c = v[1, 1, 1]
    for i in range(3):
        idx_p, idx_m = [1, 1, 1], [1, 1, 1]
        idx_p[i], idx_m[i] = 2, 0
        hess[i, i] = (v[tuple(idx_p)] - 2 * c + v[tuple(idx_m)]) / h[i] ** 2
        for j in range(i + 1, 3):
            def at(a: int, b: int, i: int = i, j: int = j) -> float:
                idx = [1, 1, 1]
                idx[i], idx[j] = a, b
                return float(v[tuple(idx)])
            hess[i, j] = hess[j, i] = (at(2, 2) - at(2, 0) - at(0, 2) + at(0, 0)) / (4 * h[i] * h[j])
    precision = -hess
    try:
        np.linalg.cholesky(precision)
    except np.linalg.LinAlgError:
        return None
    cov = np.linalg.inv(precision)
    return 0.5 * (cov + cov.T)


def balance_log_weights(
    log_f: F64, log_g: F64, log_q: F64, *, n_prior: int, n_proposal: int, prior_log_weights: F64 | None = None
) -> F64:
    """Log weights (unnormalised) by the balance heuristic of samples from two techniques: the
    first ``n_prior`` of the predicted belief (weighted by ``prior_log_weights``, normalised, if
    given), the rest from the proposal q. ``log_f``: log of the unnormalised posterior at each
    sample, ``log_g`` and ``log_q``: the two densities there."""
    mix = np.logaddexp(np.log(n_prior) + log_g, np.log(n_proposal) + log_q)
    out = log_f - mix
    if prior_log_weights is not None:
        # a weighted prior set: each sample stands for n_prior w_i of the belief's mass
        out[:n_prior] += np.log(n_prior) + prior_log_weights
    return out
