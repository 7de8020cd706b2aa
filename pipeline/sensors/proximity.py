"""The discrete proximity model of Fox, Burgard and Thrun, "Markov localization for mobile
robots in dynamic environments" (JAIR 11, 1999), section 3.3: ranges in bins d_1..d_n along
the beam, with the cases depending on each other as a beam travels out.

At bin i a beam that got that far is stopped
  - by an unexpected obstacle (a person, a box), with probability c_u per bin, or
  - by the map's obstacle at the expected bin o, detected with probability c_d and spread
    over the bins around o by a Gaussian of sigma bins (P_m(i) = c_d N(i; o, sigma), summing to c_d).
The first detection is what the sensor reports:
  P(i) = (1 - sum_{j<i} P(j)) (1 - (1 - P_u(i)) (1 - P_m(i)))
and a beam that reaches the last bin without a detection reads the maximum. A share c_r of
readings are random, uniform over the bins. The lecture notes print a garbled version of the
first-detection product; this is the paper's. The model is a table over (expected bin,
measured bin), precomputed: evaluating it is a lookup, and every row sums to 1.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pipeline.errors import BadConfigError

F64 = NDArray[np.float64]


@dataclass(frozen=True)
class ProximityModel:
    """The precomputed table ``table[o, i]`` = P(measured bin i | expected bin o)."""

    z_max: float
    table: F64  # (n, n)

    @classmethod
    def build(
        cls,
        *,
        z_max: float,
        n_bins: int = 100,
        c_u: float = 0.005,
        c_d: float = 0.9,
        sigma_bins: float = 1.0,
        c_r: float = 0.02,
    ) -> ProximityModel:
        for name, v in (("c_u", c_u), ("c_d", c_d), ("c_r", c_r)):
            if not 0.0 <= v <= 1.0:
                raise BadConfigError(f"proximity.{name} = {v}: must be in [0, 1]")
        if not sigma_bins > 0:
            raise BadConfigError(f"proximity.sigma_bins = {sigma_bins}: must be > 0")
        if n_bins < 2 or not z_max > 0:
            raise BadConfigError(f"proximity: need n_bins >= 2 and z_max > 0, got {n_bins}, {z_max}")
        n = n_bins
        bins = np.arange(n)
        table = np.zeros((n, n))
        for o in range(n):
            g = np.exp(-0.5 * ((bins - o) / sigma_bins) ** 2)
            p_m = c_d * g / g.sum()  # the map obstacle's detections, summing to c_d
            hazard = 1.0 - (1.0 - c_u) * (1.0 - p_m)
            hazard[-1] = 1.0  # the last bin is the maximum range: every beam ends there at the latest
            survive = np.concatenate([[1.0], np.cumprod(1.0 - hazard[:-1])])
            first = survive * hazard
            table[o] = (1.0 - c_r) * first + c_r / n
        return cls(float(z_max), table)

    @property
    def n_bins(self) -> int:
        return int(self.table.shape[0])

    def bin_of(self, z: ArrayLike) -> NDArray[np.int64]:
        """The bin of a range (readings at or beyond z_max, and inf, in the last)."""
        z = np.asarray(z, dtype=np.float64)
        b = np.floor(np.where(np.isfinite(z), z, self.z_max) / self.z_max * self.n_bins).astype(np.int64)
        return np.clip(b, 0, self.n_bins - 1)

    def log_likelihood(self, z: ArrayLike, z_exp: ArrayLike) -> F64:
        """sum over beams of log P(bin(z) | bin(z*)): z (B,), z_exp (N, B) -> (N,)."""
        zb = self.bin_of(z)
        eb = self.bin_of(z_exp)
        with np.errstate(divide="ignore"):
            return np.log(self.table[eb, zb[None, :]]).sum(axis=-1)

    def probability(self, z: ArrayLike, z_exp: ArrayLike) -> F64:
        return self.table[self.bin_of(z_exp), self.bin_of(z)]
