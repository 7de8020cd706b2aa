"""Fitting the odometry model's alphas by maximum likelihood (scipy.optimize).

The data are pairs: an odometry reading ``u`` (rot1, trans, rot2) and the true motion it
stands for, from reference poses. The likelihood is table 5.5's density, whose variances are
functions of the *true* motion: the fit assumes odometry = true motion + noise scaled by
the true motion. (Data made the sampler's way, with noise scaled by the reading, fit with a
bias: measured on 4,000 motions, alpha4 off by about 150 %.)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import optimize

from pipeline.errors import BadInputError
from pipeline.geometry import wrap_angle
from pipeline.motion.noise import NOISE_LAWS, noise_law
from pipeline.motion.odometry import folded_controls, log_motion_model_odometry, odometry_controls
from pipeline.motion.omni import log_motion_model_omni

F64 = NDArray[np.float64]
ALPHA_FLOOR = 1e-9  # alphas are bounded below by this
#: Added to every model variance in the fit: (0.01 mm)^2 and (0.01 mrad)^2, below the precision of a
#: reference trajectory. Without it a pair with no motion has zero variance, and one
#: such pair makes the likelihood infinite.
MIN_VARIANCE = 1e-10


@dataclass(frozen=True)
class OdometryFit:
    """The maximum-likelihood alphas of one noise law."""

    noise: str
    alpha: tuple[float, ...]  # alpha1..4 (differential) or alpha1..5 (omni)
    log_likelihood: float
    n_motions: int
    converged: bool
    #: Pairs the law gives density 0 at these alphas (a bounded law's support is exceeded):
    #: then the log-likelihood is -inf, and says that this law cannot explain the data.
    unexplained: int = 0
    #: The motion model: ``differential`` or ``omni`` (nav2's ``robot_model_type``).
    model: str = "differential"


def motions_to_controls(relative: ArrayLike) -> F64:
    """Relative motions (dx, dy, dtheta) in the robot frame -> controls (rot1, trans, rot2)."""
    r = np.asarray(relative, dtype=np.float64).reshape(-1, 3)
    return odometry_controls(np.zeros_like(r), r)


def fit_odometry_alphas(
    u: ArrayLike,
    true_motion: ArrayLike,
    *,
    noise: str = "normal",
    backwards: bool = True,
    min_variance: float = MIN_VARIANCE,
    weights: ArrayLike | None = None,
    reading_scaled: bool = False,
    model: str = "differential",
) -> OdometryFit:
    """alpha1..4 (``model`` ``differential``) or alpha1..5 (``omni``, nav2's omni model, where
    ``backwards`` does not apply) maximising sum log p(true motion | u) under the odometry model (each pair's
    term times its ``weights`` entry, when given: samples of a posterior over the true motion,
    the M-step of an EM). ``reading_scaled``: the sampler's direction (see
    ``log_motion_model_odometry``), for motions the filter's own motion update drew.

    ``u``: odometry controls (M, 3); ``true_motion``: the same motions' true relative poses
    (dx, dy, dtheta) in the robot frame (M, 3). ``backwards``: nav2's differential model, which
    the filter uses by default (reverse driving folded, see ``log_motion_model_odometry``);
    False: the book's, where a step that the noise turned around costs a half turn of rotation.
    """
    law = noise_law(noise)
    u = np.asarray(u, dtype=np.float64).reshape(-1, 3)
    truth = np.asarray(true_motion, dtype=np.float64).reshape(-1, 3)
    if u.shape != truth.shape:
        raise BadInputError(
            None, None, f"{u.shape[0]} odometry motions but {truth.shape[0]} reference motions"
        )
    w = np.ones(u.shape[0]) if weights is None else np.asarray(weights, dtype=np.float64).reshape(-1)
    if w.shape[0] != u.shape[0] or not (np.isfinite(w) & (w >= 0)).all():
        raise BadInputError(None, None, f"{w.shape[0]} weights for {u.shape[0]} motions, or weights < 0")
    keep = np.isfinite(u).all(axis=1) & np.isfinite(truth).all(axis=1) & (w > 0)
    u, truth, w = u[keep], truth[keep], w[keep]
    n_alpha = 5 if model == "omni" else 4
    if u.shape[0] < 2 * n_alpha:
        raise BadInputError(
            None, None,
            f"only {u.shape[0]} usable motion pairs; at least {2 * n_alpha} are needed to fit {n_alpha} alphas",
        )
    origin = np.zeros_like(truth)

    def log_density(alpha: F64) -> F64:
        if model == "omni":
            return log_motion_model_omni(
                truth, u, origin, alpha, noise=law, min_variance=min_variance, reading_scaled=reading_scaled
            )
        return log_motion_model_odometry(
            truth, u, origin, alpha, noise=law, backwards=backwards, min_variance=min_variance,
            reading_scaled=reading_scaled,
        )

    def nll(log_alpha: F64) -> float:
        ll = log_density(np.exp(log_alpha))
        with np.errstate(invalid="ignore"):
            total = float(ll @ w)
        return 1e300 if not np.isfinite(total) else -total

    start = (_start_omni if model == "omni" else _start)(u, truth, law.name, backwards, w, reading_scaled)
    if law.name == "normal":
        res = optimize.minimize(
            nll, np.log(start), method="L-BFGS-B", bounds=[(np.log(ALPHA_FLOOR), 5.0)] * n_alpha
        )
        if not res.success:
            res = optimize.minimize(
                nll, res.x, method="Nelder-Mead", options={"maxiter": 4000, "xatol": 1e-6, "fatol": 1e-6}
            )
    else:
        # The triangular likelihood is -inf outside the support: start wide, and search
        # without gradients from there.
        x0 = np.log(start)
        while not np.isfinite(nll(x0)) and x0.max() < 5:
            x0 = x0 + np.log(2.0)
        res = optimize.minimize(
            nll, x0, method="Nelder-Mead", options={"maxiter": 8000, "xatol": 1e-6, "fatol": 1e-6}
        )
    alpha = tuple(float(a) for a in np.exp(res.x))
    per_pair = log_density(np.asarray(alpha))
    unexplained = int(np.isneginf(per_pair).sum())
    ll = -np.inf if unexplained else float(per_pair @ w)
    return OdometryFit(law.name, alpha, ll, int(u.shape[0]), bool(res.success), unexplained, model)


def _start(u: F64, truth: F64, noise: str, backwards: bool, w: F64, reading_scaled: bool = False) -> F64:
    """Method-of-moments alphas: least squares (weighted by ``w``) of squared residuals on the
    variance terms (the residuals the likelihood takes: folded with ``backwards``)."""
    hat = motions_to_controls(truth)
    turns = np.ones(u.shape[0], dtype=bool)  # the pairs whose rotations are compared one by one
    if backwards:
        u, hat, short = folded_controls(u, hat)
        turns = ~short
    res = np.stack([u[:, 0] - hat[:, 0], u[:, 1] - hat[:, 1], u[:, 2] - hat[:, 2]], axis=1)
    res[:, [0, 2]] = (res[:, [0, 2]] + np.pi) % (2 * np.pi) - np.pi
    sized = u if reading_scaled else hat  # what the variances scale with
    rot = np.abs(sized[:, [0, 2]])
    if backwards:  # the variances' rotation is folded too (a turn near pi is noise-wise near 0)
        rot = np.minimum(rot, np.pi - rot)
    r1, t, r2 = rot[:, 0] ** 2, sized[:, 1] ** 2, rot[:, 1] ** 2
    rows = np.vstack(
        [
            np.column_stack([r1, t, 0 * t, 0 * t])[turns],
            np.column_stack([0 * t, 0 * t, t, r1 + r2]),
            np.column_stack([r2, t, 0 * t, 0 * t])[turns],
        ]
    )
    target = np.concatenate([res[turns, 0] ** 2, res[:, 1] ** 2, res[turns, 2] ** 2])
    sw = np.sqrt(np.concatenate([w[turns], w, w[turns]]))
    sol = optimize.nnls(rows * sw[:, None], target * sw)[0]
    scale = 3.0 if noise == "triangular" else 1.0
    return np.maximum(sol * scale, 1e-6)


def _start_omni(u: F64, truth: F64, noise: str, backwards: bool, w: F64, reading_scaled: bool = False) -> F64:
    """Method-of-moments alpha1..5 of the omni model: least squares of the squared residuals
    along, across and in turn on their variance terms (``backwards`` does not apply)."""
    b = u[:, 0]
    c, s = np.cos(b), np.sin(b)
    along, across = truth[:, 0] * c + truth[:, 1] * s, truth[:, 0] * s - truth[:, 1] * c
    turn = wrap_angle(truth[:, 2])
    res_t, res_r = along - u[:, 1], wrap_angle(turn - u[:, 0] - u[:, 2])
    t = (u[:, 1] if reading_scaled else np.hypot(truth[:, 0], truth[:, 1])) ** 2
    r = (wrap_angle(u[:, 0] + u[:, 2]) if reading_scaled else turn) ** 2
    z = 0 * t
    rows = np.vstack(
        [np.column_stack([z, z, t, r, z]), np.column_stack([z, z, z, r, t]), np.column_stack([r, t, z, z, z])]
    )
    target = np.concatenate([res_t**2, across**2, res_r**2])
    sw = np.sqrt(np.concatenate([w, w, w]))
    sol = optimize.nnls(rows * sw[:, None], target * sw)[0]
    return np.maximum(sol * (3.0 if noise == "triangular" else 1.0), 1e-6)


def fit_all_noise_laws(
    u: ArrayLike, true_motion: ArrayLike, *, backwards: bool = True, model: str = "differential"
) -> list[OdometryFit]:
    """The fit for every noise law, best log-likelihood first."""
    fits = [fit_odometry_alphas(u, true_motion, noise=n, backwards=backwards, model=model) for n in NOISE_LAWS]
    return sorted(fits, key=lambda f: -f.log_likelihood)
