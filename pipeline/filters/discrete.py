"""The discrete Bayes filter (Probabilistic Robotics, table 2.1) over a finite state set."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pipeline.errors import BadConfigError

F64 = NDArray[np.float64]


@dataclass(frozen=True)
class DiscreteModel:
    """``transition[u][x, x']`` = P(x | u, x'), ``sensor[z][x]`` = P(z | x)."""

    states: tuple[str, ...]
    transition: dict[str, F64]
    sensor: dict[str, F64]

    def __post_init__(self) -> None:
        n = len(self.states)
        for u, t in self.transition.items():
            t = np.asarray(t, dtype=np.float64)
            if t.shape != (n, n) or (t < 0).any() or not np.allclose(t.sum(axis=0), 1.0):
                raise BadConfigError(
                    f"transition {u!r}: must be {n} x {n}, non-negative, columns summing to 1"
                )
            self.transition[u] = t
        for z, p in self.sensor.items():
            p = np.asarray(p, dtype=np.float64)
            if p.shape != (n,) or (p < 0).any() or (p > 1).any():
                raise BadConfigError(f"sensor {z!r}: must be {n} probabilities in [0, 1]")
            self.sensor[z] = p


def predict(bel: ArrayLike, model: DiscreteModel, u: str) -> F64:
    """Bel'(x) = sum_x' P(x | u, x') Bel(x')."""
    if u not in model.transition:
        raise BadConfigError(f"unknown control {u!r}; the model knows {', '.join(model.transition)}")
    return model.transition[u] @ np.asarray(bel, dtype=np.float64)


def correct(bel: ArrayLike, model: DiscreteModel, z: str) -> F64:
    """Bel'(x) = eta P(z | x) Bel(x)."""
    if z not in model.sensor:
        raise BadConfigError(f"unknown measurement {z!r}; the model knows {', '.join(model.sensor)}")
    b = model.sensor[z] * np.asarray(bel, dtype=np.float64)
    total = b.sum()
    if total <= 0:
        raise BadConfigError(f"measurement {z!r} has probability 0 under the belief")
    return b / total


def bayes_filter(bel: ArrayLike, model: DiscreteModel, u: str | None, z: str | None) -> F64:
    """One step of table 2.1: the action update (if u), then the measurement update (if z)."""
    b = np.asarray(bel, dtype=np.float64)
    if u is not None:
        b = predict(b, model, u)
    if z is not None:
        b = correct(b, model, z)
    return b


def door_example() -> DiscreteModel:
    """The book's door (section 2.4.2): states open, closed; push or do nothing; sense open/closed."""
    return DiscreteModel(
        ("open", "closed"),
        {
            # columns: from open, from closed
            "push": np.array([[1.0, 0.8], [0.0, 0.2]]),
            "do_nothing": np.eye(2),
        },
        {"sense_open": np.array([0.6, 0.2]), "sense_closed": np.array([0.4, 0.8])},
    )
