"""Two-filter smoothing: the forward pass and the pass from the end fused where they agree.

Offline, after a global start, the log is localized twice (:mod:`pipeline.filters.reverse`): a
row's forward belief has seen the scans up to it, the reverse one the scans from it to the end.
Where both are settled at the same place, each is an estimate of the row's pose from (mostly)
other scans, and their fusion sees the whole log: p(x_t | z_1:T) is proportional to
p(x_t | z_1:t) p(z_t+1:T | x_t), the two-filter smoother (Kitagawa 1994; Briers, Doucet and Maskell
2010), here with each pass's particle set summarised by its mean and covariance. Along a corridor
whose scans hardly fix the position, the forward pass carries the drift it entered with and the
reverse one the drift it left with: their fusion halves what is independent in them.

The two passes are not independent: both score the row's own scan against the same map. The mean
is the fusion as if they were (the minimum-variance weights then); its covariance is a bound that
holds whatever their correlation (for x = A f + B r: (1 + 1/g) A Pf A' + (1 + g) B Pr B' for any
g > 0, g chosen to minimise its trace): two equal estimates fuse to the same covariance, not half
of it, and a pass that adds nothing leaves the other's.

A row is fused only where the two are one place: each pass settled (position standard deviation
at most APART_M), their poses within AGREE_M and AGREE_RAD, and their difference plausible under
the two covariances (Mahalanobis distance squared at most FUSE_GATE). Elsewhere the row keeps its
pose: a reverse pass at another place, or still spread over several, says nothing of it here.

Pure: arrays in, arrays out.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from pipeline.filters.reverse import APART_M, apart_near

F64 = NDArray[np.float64]

#: The chi-square 99 % point of 3 degrees of freedom: two estimates of one pose differ by more
#: than this (in units of their summed covariance) once in a hundred rows.
FUSE_GATE = 11.345
#: Covariances this ill-conditioned are a collapsed set's (a few distinct particles): not fused.
MAX_CONDITION = 1e10


@dataclass(frozen=True)
class Fusion:
    """Each row's pose (N, 3) and covariance (N, 3, 3) after fusion, and which rows were fused."""

    poses: F64
    covs: F64
    fused: NDArray[np.bool_]


def fuse_passes(forward: F64, forward_cov: F64, reverse: F64, reverse_cov: F64) -> Fusion:
    """The two passes' poses ((N, 3): x, y, theta) and covariances ((N, 3, 3)) fused row by row
    where they are one place (the module's rules); other rows keep the forward pass's."""
    f = np.asarray(forward, dtype=np.float64)
    r = np.asarray(reverse, dtype=np.float64)
    pf = np.asarray(forward_cov, dtype=np.float64)
    pr = np.asarray(reverse_cov, dtype=np.float64)
    poses, covs = f.copy(), pf.copy()
    _, near = apart_near(f, r)
    with np.errstate(invalid="ignore"):
        settled = (np.sqrt(pf[:, 0, 0] + pf[:, 1, 1]) <= APART_M) & (np.sqrt(pr[:, 0, 0] + pr[:, 1, 1]) <= APART_M)
    ok = near & settled & np.isfinite(pf).all(axis=(1, 2)) & np.isfinite(pr).all(axis=(1, 2))
    s = pf + pr
    if ok.any():
        ok[ok] = np.linalg.cond(s[ok]) < MAX_CONDITION
    rows = np.flatnonzero(ok)
    if rows.size == 0:
        return Fusion(poses, covs, ok)
    d = r[rows] - f[rows]
    d[:, 2] = np.remainder(d[:, 2] + np.pi, 2 * np.pi) - np.pi
    s_inv = np.linalg.inv(s[rows])
    m2 = np.einsum("ni,nij,nj->n", d, s_inv, d)
    keep = m2 <= FUSE_GATE
    rows, d, s_inv = rows[keep], d[keep], s_inv[keep]
    a = pf[rows] @ s_inv  # the forward pose's gain towards the reverse one: x = f + A (r - f)
    b = np.eye(3) - a  # x = b f + a r; the reverse pose's weight is a, the forward one's b
    x = f[rows] + np.einsum("nij,nj->ni", a, d)
    x[:, 2] = np.remainder(x[:, 2] + np.pi, 2 * np.pi) - np.pi
    from_f = b @ pf[rows] @ np.swapaxes(b, 1, 2)
    from_r = a @ pr[rows] @ np.swapaxes(a, 1, 2)
    tf = np.trace(from_f, axis1=1, axis2=2)
    tr = np.trace(from_r, axis1=1, axis2=2)
    g = np.sqrt(np.maximum(tf, 1e-300) / np.maximum(tr, 1e-300))[:, None, None]
    p = (1.0 + 1.0 / g) * from_f + (1.0 + g) * from_r
    poses[rows] = x
    covs[rows] = 0.5 * (p + np.swapaxes(p, 1, 2))
    fused = np.zeros(f.shape[0], dtype=bool)
    fused[rows] = True
    return Fusion(poses, covs, fused)
