"""Resampling schemes, one signature each: ``(weights, n, rng) -> indices`` (sorted).

``low_variance`` is table 4.4 (the book's low-variance sampler, one random offset and N
evenly spaced pointers), the same as ``systematic``; ``stratified`` draws one uniform per
stratum; ``multinomial`` N independent draws; ``residual`` keeps floor(N w) copies and draws
the rest multinomially. The registry refuses names it does not know.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numba import njit
from numpy.typing import ArrayLike, NDArray

from pipeline.errors import BadConfigError

Indices = NDArray[np.int64]


def _normalised(weights: ArrayLike) -> NDArray[np.float64]:
    w = np.asarray(weights, dtype=np.float64)
    total = w.sum()
    if not np.isfinite(total) or total <= 0 or (w < 0).any():
        raise ValueError("weights must be non-negative with a positive finite sum")
    return w / total


def _search(cdf: NDArray[np.float64], u: NDArray[np.float64]) -> Indices:
    """For each of the ascending pointers ``u``, the first index whose cumulative weight exceeds
    it (the last where rounding leaves the total below a pointer): one merge of the two sorted
    sequences, not a binary search per pointer."""
    out = np.empty(u.shape[0], dtype=np.int64)
    _merge_kernel(np.ascontiguousarray(cdf), np.ascontiguousarray(u, dtype=np.float64), out)
    return out


@njit(cache=True)
def _merge_kernel(cdf, u, out):
    j, last = 0, cdf.shape[0] - 1
    for m in range(u.shape[0]):
        while j < last and cdf[j] <= u[m]:
            j += 1
        out[m] = j


def multinomial_resample(weights: ArrayLike, n: int, rng: np.random.Generator) -> Indices:
    w = _normalised(weights)
    return _search(np.cumsum(w), np.sort(rng.uniform(size=n)))


def stratified_resample(weights: ArrayLike, n: int, rng: np.random.Generator) -> Indices:
    w = _normalised(weights)
    return _search(np.cumsum(w), (np.arange(n) + rng.uniform(size=n)) / n)


def low_variance_resample(weights: ArrayLike, n: int, rng: np.random.Generator) -> Indices:
    """Table 4.4: r ~ U(0, 1/N); the m-th pointer at r + m/N."""
    w = _normalised(weights)
    return _search(np.cumsum(w), (np.arange(n) + rng.uniform()) / n)


def residual_resample(weights: ArrayLike, n: int, rng: np.random.Generator) -> Indices:
    w = _normalised(weights)
    counts = np.floor(n * w).astype(np.int64)
    rest = n - int(counts.sum())
    if rest > 0:
        r = n * w - counts
        counts += np.bincount(_search(np.cumsum(r / r.sum()), np.sort(rng.uniform(size=rest))), minlength=w.shape[0])
    return np.repeat(np.arange(w.shape[0], dtype=np.int64), counts)


Resampler = Callable[[ArrayLike, int, np.random.Generator], Indices]

RESAMPLERS: dict[str, Resampler] = {
    "low_variance": low_variance_resample,
    "systematic": low_variance_resample,
    "stratified": stratified_resample,
    "multinomial": multinomial_resample,
    "residual": residual_resample,
}


def resampler(name: str) -> Resampler:
    try:
        return RESAMPLERS[name]
    except KeyError:
        raise BadConfigError(
            f"unknown resampling scheme {name!r}; expected one of {', '.join(RESAMPLERS)}"
        ) from None


def effective_sample_size(weights: ArrayLike) -> float:
    """1 / sum w^2 of the normalised weights."""
    w = _normalised(weights)
    return float(1.0 / np.sum(w * w))
