"""How many independent readings a scan is worth: neighbouring beams see the same wall, the same
unmapped object and the same map error, so their errors are correlated, and a product over all
of them as if independent counts the same evidence many times (Probabilistic Robotics 6.3.4 and
6.4: the beam model's independence assumption; nav2_amcl cubes per-beam probabilities for it).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike


def effective_beams(per_beam: ArrayLike, *, max_lag: int | None = None) -> float:
    """The effective number of independent beams of scans whose per-beam values (S scans x B
    beams, in scan order, NaN: not scored) are ``per_beam``: B / (1 + 2 sum_k rho_k), rho_k the
    correlation of beams k apart (each scan centred on its own mean, pooled over the scans),
    summed while positive (Geyer's initial positive sequence, as for a Markov chain's effective
    sample size). Between 1 and B."""
    v = np.asarray(per_beam, dtype=np.float64)
    if v.ndim != 2 or v.shape[1] < 2:
        return float(v.shape[-1]) if v.ndim == 2 else 1.0
    n = v.shape[1]
    c = v - np.nanmean(v, axis=1, keepdims=True)
    var = np.nanmean(c * c)
    if not var > 0:
        return float(n)
    total = 0.0
    for k in range(1, max_lag or n // 2):
        with np.errstate(invalid="ignore"):
            rho = float(np.nanmean(c[:, :-k] * c[:, k:]) / var)
        if not rho > 0:
            break
        total += rho
    return float(min(n, max(1.0, n / (1.0 + 2.0 * total))))
