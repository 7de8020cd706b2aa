"""The beam model's intrinsic parameters: the ``[sensor]`` config section's six keys."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields
from typing import Any

import numpy as np

from pipeline.errors import BadConfigError

#: Mixture weights must sum to 1 within this.
SUM_TOLERANCE = 1e-6


@dataclass(frozen=True)
class BeamParams:
    """z_hit + z_short + z_max + z_rand = 1; sigma_hit (m) and lambda_short (1/m) > 0.

    ``max_width`` (m) is the width of the max-range reading's point mass (a narrow uniform
    just below z_max, so that the density over [0, z_max] integrates to 1)."""

    z_hit: float = 0.85
    z_short: float = 0.05
    z_max: float = 0.05
    z_rand: float = 0.05
    sigma_hit: float = 0.2
    lambda_short: float = 0.1
    max_width: float = 0.05

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if not isinstance(v, (int, float)) or not math.isfinite(v):
                raise BadConfigError(f"sensor.{f.name} = {v!r}: must be a finite number")
        for k in ("z_hit", "z_short", "z_max", "z_rand"):
            if getattr(self, k) < 0:
                raise BadConfigError(f"sensor.{k} = {getattr(self, k)}: weights must be >= 0")
        total = self.z_hit + self.z_short + self.z_max + self.z_rand
        if abs(total - 1.0) > SUM_TOLERANCE:
            raise BadConfigError(
                f"sensor.z_hit + z_short + z_max + z_rand = {total:.6g}: the weights must sum to 1"
            )
        for k in ("sigma_hit", "lambda_short", "max_width"):
            if not getattr(self, k) > 0:
                raise BadConfigError(f"sensor.{k} = {getattr(self, k)}: must be > 0")

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> BeamParams:
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(d) - known)
        if unknown:
            raise BadConfigError(f"sensor.{unknown[0]}: unknown key; expected {', '.join(sorted(known))}")
        return cls(**{k: float(v) for k, v in d.items()})

    @classmethod
    def from_section(cls, sensor: dict[str, Any]) -> BeamParams:
        """The beam model's keys of a ``[sensor]`` config section (the others are ignored)."""
        return cls(**{f.name: float(sensor[f.name]) for f in fields(cls) if f.name in sensor})

    def to_dict(self) -> dict[str, float]:
        return asdict(self)


def field_log_density(dc: Any, z_hit: float, z_rand: float, sigma_hit: float, max_dist: float) -> Any:
    """:meth:`FieldParams.log_density` of distances ``dc`` already capped at ``max_dist``, from the
    mixture's numbers (no FieldParams built: the field fit calls it at every step of its search)."""
    hit = z_hit * 2.0 * np.exp(-0.5 * (dc / sigma_hit) ** 2) / (math.sqrt(2 * math.pi) * sigma_hit)
    with np.errstate(divide="ignore"):
        return np.log(hit + z_rand / max_dist)


@dataclass(frozen=True)
class FieldParams:
    """The likelihood field's mixture, a density over an endpoint's distance d to the nearest
    wall, capped at ``max_dist``: z_hit 2 N(d; 0, sigma_hit) (a half-normal: the endpoint is on
    the wall but for noise) + z_rand / max_dist (unexplained: anywhere within the cap).

    The book writes the random part as z_rand / z_max over the reading's range; that makes an
    unexplained beam of an 80 m SICK scanner cost ~8 nats against ~6 for an 8 m one, so the
    same clutter weighs differently by scanner. Over the capped distance (nav2's
    ``laser_likelihood_max_dist``) the cost of an unexplained beam is bounded by
    log(1 + z_hit 2 max_dist / (z_rand sqrt(2 pi) sigma_hit)), whatever the scanner."""

    z_hit: float = 0.95
    z_rand: float = 0.05
    sigma_hit: float = 0.2
    max_dist: float = 2.0

    def __post_init__(self) -> None:
        if self.z_hit < 0 or self.z_rand < 0 or abs(self.z_hit + self.z_rand - 1.0) > SUM_TOLERANCE:
            raise BadConfigError(
                f"sensor field z_hit = {self.z_hit}, z_rand = {self.z_rand}: must be >= 0 and sum to 1"
            )
        if not self.sigma_hit > 0:
            raise BadConfigError(f"sensor field sigma_hit = {self.sigma_hit}: must be > 0")
        if not self.max_dist > 0:
            raise BadConfigError(f"sensor field max_dist = {self.max_dist}: must be > 0")

    def log_density(self, d: Any) -> Any:
        """log p(d) for distances d (m; inf where no wall is near), elementwise."""
        dc = np.minimum(np.asarray(d, dtype=np.float64), self.max_dist)
        return field_log_density(dc, self.z_hit, self.z_rand, self.sigma_hit, self.max_dist)

    @property
    def floor(self) -> float:
        """log p of an unexplained endpoint (beyond the cap, in unknown space, off the map)."""
        return float(self.log_density(math.inf))

    @classmethod
    def from_section(cls, sensor: dict[str, Any]) -> FieldParams:
        """The ``field_*`` keys of a ``[sensor]`` config section."""
        return cls(**{f.name: float(sensor[f"field_{f.name}"]) for f in fields(cls) if f"field_{f.name}" in sensor})
