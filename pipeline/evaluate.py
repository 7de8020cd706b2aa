"""Trajectory metrics: absolute and relative pose error (as evo computes them, in SE(2)),
and the localization metrics evo lacks (convergence, NEES, beam agreement)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from pipeline.errors import BadInputError
from pipeline.geometry import relative, wrap_angle

F64 = NDArray[np.float64]


def associate(t_est: F64, t_ref: F64, *, max_diff: float = 0.01) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Index pairs (est, ref) of stamps within ``max_diff`` s: for each estimate the nearest
    reference stamp, each reference used once (evo's nearest-time association)."""
    t_ref = np.asarray(t_ref, dtype=np.float64)
    j = np.clip(np.searchsorted(t_ref, t_est), 1, max(1, t_ref.shape[0] - 1))
    left = np.abs(t_est - t_ref[j - 1])
    right = np.abs(t_est - t_ref[np.minimum(j, t_ref.shape[0] - 1)])
    near = np.where(left <= right, j - 1, np.minimum(j, t_ref.shape[0] - 1))
    ok = np.abs(t_est - t_ref[near]) <= max_diff
    i = np.flatnonzero(ok)
    _, first = np.unique(near[ok], return_index=True)
    i = i[np.sort(first)]
    return i.astype(np.int64), near[i].astype(np.int64)


def scan_rows(t_est: F64, t_scan: F64, candidates: NDArray[np.bool_] | None = None) -> NDArray[np.int64] | None:
    """For each estimated pose, the row of the scan it was estimated at; None if the
    estimates are not the scans (or the ``candidates`` among them) in order.

    A filter writes one pose per scan it used, with the scan's own stamp, in scan order: the
    estimates are the candidate scans (those with odometry) or all of them, else any in-order
    subsequence whose stamps are the scans' exactly. This holds when stamps repeat, where a
    search by time cannot tell the scans apart.
    """
    t_est = np.asarray(t_est, dtype=np.float64)
    t_scan = np.asarray(t_scan, dtype=np.float64)
    if candidates is not None:
        rows = np.flatnonzero(candidates)
        if rows.shape[0] == t_est.shape[0] and np.array_equal(t_scan[rows], t_est):
            return rows.astype(np.int64)
    if t_scan.shape[0] == t_est.shape[0] and np.array_equal(t_scan, t_est):
        return np.arange(t_est.shape[0], dtype=np.int64)
    out = np.empty(t_est.shape[0], dtype=np.int64)
    j, n = 0, t_scan.shape[0]
    scan = t_scan.tolist()
    for k, t in enumerate(t_est.tolist()):
        while j < n and scan[j] != t:
            j += 1
        if j == n:
            return None
        out[k] = j
        j += 1
    return out


def associate_rows(
    rows: NDArray[np.int64], ref_at_scan: F64
) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Index pairs (est, scan row) of the estimates whose scan has a reference pose: the
    pairing for a reference that comes from the scans' own log lines."""
    ok = np.isfinite(np.asarray(ref_at_scan)[rows]).all(axis=1)
    i = np.flatnonzero(ok).astype(np.int64)
    return i, rows[i]


def align_se2(est: F64, ref: F64) -> F64:
    """The rigid SE(2) motion (x, y, theta) that best maps est's positions onto ref's
    (least squares, Umeyama without scale)."""
    pe, pr = est[:, :2], ref[:, :2]
    me, mr = pe.mean(axis=0), pr.mean(axis=0)
    h = (pe - me).T @ (pr - mr)
    th = math.atan2(h[0, 1] - h[1, 0], h[0, 0] + h[1, 1])
    c, s = math.cos(th), math.sin(th)
    t = mr - np.array([[c, -s], [s, c]]) @ me
    return np.array([t[0], t[1], th])


def apply_se2(g: F64, poses: F64) -> F64:
    c, s = math.cos(g[2]), math.sin(g[2])
    x = g[0] + c * poses[:, 0] - s * poses[:, 1]
    y = g[1] + s * poses[:, 0] + c * poses[:, 1]
    return np.column_stack([x, y, wrap_angle(poses[:, 2] + g[2])])


def stats(e: F64) -> dict[str, float]:
    e = np.asarray(e, dtype=np.float64)
    return {
        "rmse": float(np.sqrt(np.mean(e * e))), "mean": float(np.mean(e)), "median": float(np.median(e)),
        "std": float(np.std(e)), "min": float(np.min(e)), "max": float(np.max(e)),
    }


@dataclass(frozen=True)
class PoseErrors:
    translation: F64
    heading: F64  # radians, wrapped


def ape(est: F64, ref: F64, *, align: bool = False) -> PoseErrors:
    """Absolute pose error of associated poses (N, 3), optionally after an SE(2) alignment."""
    if est.shape != ref.shape or est.shape[0] == 0:
        raise BadInputError(None, None, f"need matched, non-empty pose lists; got {est.shape} and {ref.shape}")
    e = apply_se2(align_se2(est, ref), est) if align else est
    return PoseErrors(np.hypot(e[:, 0] - ref[:, 0], e[:, 1] - ref[:, 1]), np.abs(wrap_angle(e[:, 2] - ref[:, 2])))


def rpe_pairs(xy: F64, *, delta: float, unit: str = "frames") -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Index pairs (i, j) for the relative pose error, chained as evo does without all_pairs:
    ``delta`` frames apart, or the first j whose path length from i reaches ``delta`` metres."""
    n = xy.shape[0]
    if unit == "frames":
        d = int(delta)
        if d < 1 or d != delta:
            raise BadInputError(None, None, f"RPE delta {delta}: expected a whole number of frames >= 1")
        i = np.arange(0, n - d, d, dtype=np.int64)
        return i, i + d
    if unit != "m":
        raise BadInputError(None, None, f"RPE unit {unit!r}: expected 'frames' or 'm'")
    if not delta > 0:
        raise BadInputError(None, None, f"RPE delta {delta} m: expected > 0")
    s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(xy[:, :2], axis=0).T))])
    if not np.isfinite(s[-1]):  # a path length of NaN would pair no pose with any (and never end)
        bad = int(np.flatnonzero(~np.isfinite(xy[:, :2]).all(axis=1))[0])
        raise BadInputError(None, None, f"pose {bad} of {n} is not finite: the path length to pair poses over is undefined")
    first: list[int] = []
    second: list[int] = []
    k = 0
    while True:
        j = int(np.searchsorted(s, s[k] + delta, side="left"))
        if j >= n:
            break
        first.append(k)
        second.append(j)
        k = j
    return np.asarray(first, dtype=np.int64), np.asarray(second, dtype=np.int64)


def rpe(
    est: F64, ref: F64, *, delta: float = 1, unit: str = "frames", pairs_from_reference: bool = False
) -> PoseErrors:
    """Relative pose error of pose pairs: (ref_i^-1 ref_j)^-1 (est_i^-1 est_j), pairs chosen
    over ``delta`` frames or ``delta`` metres of path (the estimate's, as evo's default)."""
    i, j = rpe_pairs(ref if pairs_from_reference else est, delta=delta, unit=unit)
    if i.size == 0:
        raise BadInputError(None, None, f"no pose pair is {delta} {unit} apart in {est.shape[0]} poses")
    err = relative(relative(ref[i], ref[j]), relative(est[i], est[j]))
    return PoseErrors(np.hypot(err[:, 0], err[:, 1]), np.abs(wrap_angle(err[:, 2])))


def convergence(t: F64, errors: F64, heading: F64, *, max_error: float = 0.3, max_heading: float = math.radians(10)) -> dict[str, float | bool | None]:
    """When the estimate first came within bounds and stayed (time since the start), and the
    share of the time within bounds."""
    ok = (errors <= max_error) & (heading <= max_heading)
    stayed = np.flatnonzero(~ok)
    first = 0 if stayed.size == 0 else int(stayed[-1] + 1)
    converged = first < ok.shape[0]
    return {
        "converged": bool(converged),
        "time_to_converge_s": float(t[first] - t[0]) if converged else None,
        "fraction_converged": float(ok.mean()),
    }


def singular_covariances(cov: F64, *, max_condition: float = 1e10) -> NDArray[np.bool_]:
    """Which 3 x 3 covariances (N, 3, 3) are singular: not positive definite, or a condition
    number above ``max_condition``."""
    c = 0.5 * (cov + np.swapaxes(cov, 1, 2))
    ev = np.linalg.eigvalsh(c)
    return ~((ev[:, 0] > 0) & (ev[:, 2] <= max_condition * ev[:, 0]))


def nees_values(est: F64, ref: F64, cov: F64, *, max_condition: float = 1e10) -> tuple[F64, int]:
    """Normalised estimation error squared e^T P^-1 e per pose, and how many poses were left out
    because P was singular (condition number above ``max_condition``): a particle set collapsed
    onto a few distinct particles has a rank-deficient covariance, whose NEES says nothing."""
    e = np.column_stack([est[:, 0] - ref[:, 0], est[:, 1] - ref[:, 1], wrap_angle(est[:, 2] - ref[:, 2])])
    c = 0.5 * (cov + np.swapaxes(cov, 1, 2))
    ok = ~singular_covariances(c, max_condition=max_condition)
    vals = np.einsum("ni,ni->n", e[ok], np.linalg.solve(c[ok], e[ok][:, :, None])[:, :, 0]) if ok.any() else np.empty(0)
    return vals, int((~ok).sum())


def nees(est: F64, ref: F64, cov: F64) -> float:
    """Mean normalised estimation error squared over the poses with a regular covariance
    (3-D: 3 for a consistent filter; NaN when none is regular)."""
    vals, _ = nees_values(est, ref, cov)
    return float(np.mean(vals)) if vals.size else float("nan")
