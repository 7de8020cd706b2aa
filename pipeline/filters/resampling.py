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

#: A scheme over each row of (K, N) weights at once -> (K, n) indices: the same indices, from the
#: same draws in the same order, as K calls of its scheme (one call, not K: the hypotheses'
#: small sets are thinned together).
RowResampler = Callable[[ArrayLike, int, np.random.Generator], NDArray[np.int64]]

RESAMPLERS: dict[str, Resampler] = {
    "low_variance": low_variance_resample,
    "systematic": low_variance_resample,
    "stratified": stratified_resample,
    "multinomial": multinomial_resample,
    "residual": residual_resample,
}


def _normalised_rows(weights: ArrayLike) -> NDArray[np.float64]:
    w = np.asarray(weights, dtype=np.float64)
    total = w.sum(axis=1, keepdims=True)
    if not np.isfinite(total).all() or (total <= 0).any() or (w < 0).any():
        raise ValueError("each row of weights must be non-negative with a positive finite sum")
    return w / total


def _search_rows(cdf: NDArray[np.float64], u: NDArray[np.float64]) -> NDArray[np.int64]:
    out = np.empty(u.shape, dtype=np.int64)
    _merge_rows_kernel(np.ascontiguousarray(cdf), np.ascontiguousarray(u, dtype=np.float64), out)
    return out


@njit(cache=True)
def _merge_rows_kernel(cdf, u, out):
    for k in range(u.shape[0]):
        _merge_kernel(cdf[k], u[k], out[k])


def low_variance_resample_rows(weights: ArrayLike, n: int, rng: np.random.Generator) -> NDArray[np.int64]:
    w = _normalised_rows(weights)
    return _search_rows(np.cumsum(w, axis=1), (np.arange(n) + rng.uniform(size=(w.shape[0], 1))) / n)


def stratified_resample_rows(weights: ArrayLike, n: int, rng: np.random.Generator) -> NDArray[np.int64]:
    w = _normalised_rows(weights)
    return _search_rows(np.cumsum(w, axis=1), (np.arange(n) + rng.uniform(size=(w.shape[0], n))) / n)


def multinomial_resample_rows(weights: ArrayLike, n: int, rng: np.random.Generator) -> NDArray[np.int64]:
    w = _normalised_rows(weights)
    return _search_rows(np.cumsum(w, axis=1), np.sort(rng.uniform(size=(w.shape[0], n)), axis=1))


ROW_RESAMPLERS: dict[str, RowResampler] = {
    "low_variance": low_variance_resample_rows,
    "systematic": low_variance_resample_rows,
    "stratified": stratified_resample_rows,
    "multinomial": multinomial_resample_rows,
}


def row_resampler(name: str) -> RowResampler:
    """The scheme ``name`` over rows (:data:`RowResampler`); a scheme without a row form (its
    draws per row depend on the row: ``residual``) is called row by row."""
    scheme = resampler(name)
    if name in ROW_RESAMPLERS:
        return ROW_RESAMPLERS[name]

    def by_row(weights: ArrayLike, n: int, rng: np.random.Generator) -> NDArray[np.int64]:
        w = np.asarray(weights, dtype=np.float64)
        return np.stack([scheme(row, n, rng) for row in w]) if w.shape[0] else np.empty((0, n), dtype=np.int64)

    return by_row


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
