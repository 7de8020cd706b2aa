"""Learning sensor-model parameters from scans taken at known poses.

:func:`fit_beam_model` is the EM algorithm of table 6.2 with the mixture weights in the
E-step's responsibilities (e_hit = eta z_hit p_hit, ...): the book prints them without, which
is not EM and does not converge to the maximum-likelihood weights. The hit component's M-step
ignores its truncation to [0, z_max], as the book does (exact when z* is a few sigma inside);
lambda_short's honours the short readings' truncation to [0, z*], which the book's does not.
:func:`fit_likelihood_field` maximises the field's likelihood over sigma_hit and z_hit, by EM too.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import optimize

from pipeline.errors import BadInputError
from pipeline.sensors.beam import beam_components, beam_density
from pipeline.sensors.params import BeamParams, FieldParams, field_log_density

F64 = NDArray[np.float64]


#: The beam fit's floors for sigma_hit and lambda_short: a parameter that ends on one is not
#: estimated, only bounded (say so: a nav2 user would paste it as a measurement).
SIGMA_FLOOR = 1e-4
LAMBDA_FLOOR = 1e-4
#: The field fit's EM: at most FIELD_FIT_STEPS steps, until no parameter moves by more than
#: FIELD_FIT_TOLERANCE of itself; sigma_hit never below FIELD_SIGMA_FLOOR [m] (a micron: with
#: no floor given, endpoints exactly on walls would take it to 0).
FIELD_FIT_STEPS = 5000
FIELD_FIT_TOLERANCE = 1e-10
FIELD_SIGMA_FLOOR = 1e-6


@dataclass(frozen=True)
class BeamFit:
    params: BeamParams
    log_likelihood_before: float
    log_likelihood_after: float
    iterations: int
    n_readings: int

    @property
    def at_bounds(self) -> list[str]:
        """What a user must hear about the fit: the parameters that ended on their floors."""
        out = []
        if self.params.lambda_short <= LAMBDA_FLOOR * (1 + 1e-9):
            out.append(f"the beam model's lambda_short sits on its floor {LAMBDA_FLOOR:g} (not estimated): the short "
                       f"readings (z_short {self.params.z_short:.3g}) are spread evenly up to the expected range, "
                       "not piled up in front of the laser; nav2 takes it as it is, but it is a bound, not a fit")
        if self.params.sigma_hit <= SIGMA_FLOOR * (1 + 1e-9):
            out.append(f"the beam model's sigma_hit sits on its floor {SIGMA_FLOOR:g} (not estimated)")
        return out


def _log_likelihood(z: F64, z_exp: F64, z_max: float, p: BeamParams) -> float:
    with np.errstate(divide="ignore"):
        return float(np.log(beam_density(z, z_exp, z_max, p)).sum())


def fit_beam_model(
    z: ArrayLike,
    z_exp: ArrayLike,
    z_max: float,
    *,
    start: BeamParams | None = None,
    max_iterations: int = 200,
    tolerance: float = 1e-7,
) -> BeamFit:
    """EM for z_hit, z_short, z_max, z_rand, sigma_hit, lambda_short from readings z and
    their expected ranges z* (flat arrays; readings beyond z_max count as max-range)."""
    z_all = np.asarray(z, dtype=np.float64).reshape(-1)
    ze_all = np.asarray(z_exp, dtype=np.float64).reshape(-1)
    ok = ~np.isnan(z_all) & np.isfinite(ze_all)
    zr: F64 = np.minimum(np.where(np.isinf(z_all), z_max, z_all), z_max)[ok]
    ze: F64 = ze_all[ok]
    if zr.shape[0] < 50:
        raise BadInputError(
            None, None, f"only {zr.shape[0]} usable readings; the beam model fit needs at least 50"
        )
    p = start or BeamParams()
    ll0 = _log_likelihood(zr, ze, z_max, p)
    ll = ll0
    best, best_ll = p, ll0  # the hit M-step ignores truncation: keep the best, not the last
    it = 0
    for it in range(1, max_iterations + 1):  # noqa: B007
        hit, short, mx, rand = beam_components(zr, ze, z_max, p)
        e = np.stack([p.z_hit * hit, p.z_short * short, p.z_max * mx, p.z_rand * rand])
        total = e.sum(axis=0)
        total[total <= 0] = 1e-300
        e /= total
        w = e.sum(axis=1) / zr.shape[0]
        w = w / w.sum()
        sh = e[0].sum()
        sigma = math.sqrt(float((e[0] * (zr - ze) ** 2).sum() / sh)) if sh > 0 else p.sigma_hit
        lam = _lambda_step(e[1], zr, np.maximum(ze, p.max_width), p.lambda_short)
        p = BeamParams(
            z_hit=float(w[0]),
            z_short=float(w[1]),
            z_max=float(w[2]),
            z_rand=float(1.0 - w[0] - w[1] - w[2]),
            sigma_hit=max(sigma, SIGMA_FLOOR),
            lambda_short=max(lam, LAMBDA_FLOOR),
            max_width=p.max_width,
        )
        new = _log_likelihood(zr, ze, z_max, p)
        if new > best_ll:
            best, best_ll = p, new
        if abs(new - ll) <= tolerance * max(1.0, abs(ll)):
            break
        ll = new
    return BeamFit(best, ll0, best_ll, it, int(zr.shape[0]))


def _lambda_step(e: F64, z: F64, z_exp: F64, current: float) -> float:
    """The M-step for lambda_short with the exponential truncated to [0, z*], as the model
    has it (the book's sum e / sum e z is the untruncated one): the root of
    sum e (1/lambda - z - z* exp(-lambda z*) / (1 - exp(-lambda z*))) = 0."""
    if e.sum() <= 0:
        return current

    def score(lam: float) -> float:
        with np.errstate(over="ignore"):
            tail = z_exp / np.expm1(lam * z_exp)  # z* e^{-t} / (1 - e^{-t}); 0 where t is large
        return float((e * (1.0 / lam - z - tail)).sum())

    lo, hi = 1e-6, 1e3
    if score(lo) <= 0:
        return lo
    if score(hi) >= 0:
        return hi
    return float(optimize.brentq(score, lo, hi, xtol=1e-10))


@dataclass(frozen=True)
class FieldFit:
    params: FieldParams
    log_likelihood: float
    n_endpoints: int


def fit_likelihood_field(distances: ArrayLike, *, max_dist: float = 2.0, min_sigma: float = 0.0) -> FieldFit:
    """sigma_hit and z_hit (z_rand = 1 - z_hit) maximising sum log p(d) of the field's density
    (:meth:`FieldParams.log_density`, distances capped at ``max_dist``) over endpoint-to-obstacle
    distances d (of the non-max-range beams); sigma_hit at least ``min_sigma`` (distances
    between cell centres are quantized: most hits are 0, and sigma would go to 0).

    By EM, as the beam model's: the density is a two-part mixture (a half-normal and a uniform
    over the cap), whose M-step is closed-form: z_hit the hits' share of responsibility,
    sigma_hit^2 their responsibility-weighted mean d^2, clamped to the floor (the expected
    log-likelihood is unimodal in sigma, so the clamp is the constrained maximum). Each step
    raises the likelihood; it runs until neither parameter moves by more than FIELD_FIT_TOLERANCE
    (relative), a few dozen steps of a few hundred values, where a simplex search took ~230
    evaluations (60x the time, the filter's refits 10-15 % of a run)."""
    d_all = np.asarray(distances, dtype=np.float64).reshape(-1)
    d: F64 = np.minimum(d_all[~np.isnan(d_all)], max_dist)
    if d.shape[0] < 50:
        raise BadInputError(
            None, None, f"only {d.shape[0]} usable endpoints; the field fit needs at least 50"
        )
    # The distances come from a distance transform (whole-cell offsets, then capped): a few
    # hundred values repeat over thousands of endpoints, so the sums run over the distinct
    # ones, each times its count (the same sums, an order of magnitude fewer terms).
    values, n_each = np.unique(d, return_counts=True)
    counts = n_each.astype(np.float64)
    v2 = values * values
    floor = max(min_sigma, FIELD_SIGMA_FLOOR)
    sigma = max(float(np.sqrt(np.mean(np.minimum(d, 1.0) ** 2))), floor)
    z_hit = 0.9
    unexplained = 1.0 / max_dist
    for _ in range(FIELD_FIT_STEPS):
        hit = z_hit * 2.0 * np.exp(-0.5 * v2 / sigma**2) / (math.sqrt(2 * math.pi) * sigma)
        resp = counts * hit / (hit + (1.0 - z_hit) * unexplained)
        share = float(resp.sum())
        if share <= 0:  # nothing near a wall: all clutter
            z_new, s_new = 0.0, sigma
        else:
            z_new = share / float(counts.sum())
            s_new = max(math.sqrt(float(np.dot(resp, v2)) / share), floor)
        done = abs(z_new - z_hit) <= FIELD_FIT_TOLERANCE * max(z_hit, 1e-3) and \
            abs(s_new - sigma) <= FIELD_FIT_TOLERANCE * sigma
        z_hit, sigma = z_new, s_new
        if done:
            break
    ll = float(np.dot(counts, field_log_density(values, z_hit, 1.0 - z_hit, sigma, max_dist)))
    return FieldFit(FieldParams(z_hit=z_hit, z_rand=1.0 - z_hit, sigma_hit=sigma, max_dist=max_dist), ll,
                    int(d.shape[0]))
