"""Zero-centred noise laws parameterised by their variance ``b2``, as in the book (table 5.2).

Each law has a density, a log-density and a sampler; they live in :data:`NOISE_LAWS`, which
refuses names it does not know. A variance of 0 is a point mass: the sampler returns 0 and
the density is infinite within :data:`POINT_MASS_TOLERANCE` of 0 (floating-point error) and
0 elsewhere (the log-density +inf and -inf).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pipeline.errors import BadConfigError

F64 = NDArray[np.float64]


#: How far from 0 a deviation still hits a zero-variance point mass.
POINT_MASS_TOLERANCE = 1e-9


def _degenerate(a: F64, b2: F64, value: F64) -> F64:
    """Where b2 == 0 the law is a point mass at 0."""
    return np.where(b2 > 0, value, np.where(np.abs(a) <= POINT_MASS_TOLERANCE, np.inf, 0.0))


def prob_normal(a: ArrayLike, b2: ArrayLike) -> F64:
    """Density of a zero-mean normal with variance b2 at a."""
    a, b2 = np.asarray(a, dtype=np.float64), np.asarray(b2, dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        p = np.exp(-0.5 * a * a / b2) / np.sqrt(2.0 * np.pi * b2)
    return _degenerate(a, b2, p)


def log_prob_normal(a: ArrayLike, b2: ArrayLike) -> F64:
    a, b2 = np.asarray(a, dtype=np.float64), np.asarray(b2, dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        lp = -0.5 * a * a / b2 - 0.5 * np.log(2.0 * np.pi * b2)
    return np.where(b2 > 0, lp, np.where(np.abs(a) <= POINT_MASS_TOLERANCE, np.inf, -np.inf))


def prob_triangular(a: ArrayLike, b2: ArrayLike) -> F64:
    """Density of a zero-mean triangular law with variance b2: max(0, 1/sqrt(6 b2) - |a|/(6 b2))."""
    a, b2 = np.asarray(a, dtype=np.float64), np.asarray(b2, dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        p = np.maximum(0.0, 1.0 / np.sqrt(6.0 * b2) - np.abs(a) / (6.0 * b2))
    return _degenerate(a, b2, p)


def log_prob_triangular(a: ArrayLike, b2: ArrayLike) -> F64:
    with np.errstate(divide="ignore"):
        return np.log(prob_triangular(a, b2))


def sample_normal(b2: ArrayLike, rng: np.random.Generator) -> F64:
    """Zero-mean normal samples with variance b2 (one per element of b2)."""
    b2 = np.asarray(b2, dtype=np.float64)
    return rng.standard_normal(b2.shape) * np.sqrt(b2)


def sample_triangular(b2: ArrayLike, rng: np.random.Generator) -> F64:
    """Zero-mean triangular samples with variance b2: the book's sqrt(6)/2 (u1 + u2), u ~ U(-b, b)."""
    b2 = np.asarray(b2, dtype=np.float64)
    b = np.sqrt(b2)
    u = rng.uniform(-1.0, 1.0, size=(2, *b2.shape))
    return (np.sqrt(6.0) / 2.0) * b * (u[0] + u[1])


@dataclass(frozen=True)
class NoiseLaw:
    """A zero-centred law given by its variance."""

    name: str
    prob: Callable[[ArrayLike, ArrayLike], F64]
    log_prob: Callable[[ArrayLike, ArrayLike], F64]
    sample: Callable[[ArrayLike, np.random.Generator], F64]


NOISE_LAWS: dict[str, NoiseLaw] = {
    "normal": NoiseLaw("normal", prob_normal, log_prob_normal, sample_normal),
    "triangular": NoiseLaw("triangular", prob_triangular, log_prob_triangular, sample_triangular),
}


def noise_law(name: str | NoiseLaw) -> NoiseLaw:
    """The law called ``name``; an unknown name is a :class:`BadConfigError`."""
    if isinstance(name, NoiseLaw):
        return name
    try:
        return NOISE_LAWS[name]
    except KeyError:
        raise BadConfigError(f"unknown noise law {name!r}; expected one of {', '.join(NOISE_LAWS)}") from None
