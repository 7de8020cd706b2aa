"""Dead reckoning: controls integrated into a pose trail, exactly, without noise."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pipeline.geometry import wrap_angle

F64 = NDArray[np.float64]


def integrate_odometry(x0: ArrayLike, controls: ArrayLike) -> F64:
    """Poses (M+1, 3) reached from x0 by odometry controls (M, 3) of (rot1, trans, rot2)."""
    x0 = np.asarray(x0, dtype=np.float64)
    u = np.asarray(controls, dtype=np.float64).reshape(-1, 3)
    turns = np.concatenate([[0.0], np.cumsum(u[:, 0] + u[:, 2])])
    heading = x0[2] + turns[:-1] + u[:, 0]  # heading while translating in step k
    steps = np.column_stack([u[:, 1] * np.cos(heading), u[:, 1] * np.sin(heading)])
    xy = x0[:2] + np.vstack([np.zeros((1, 2)), np.cumsum(steps, axis=0)])
    return np.column_stack([xy, wrap_angle(x0[2] + turns)])


def integrate_velocity(
    x0: ArrayLike, v: ArrayLike, w: ArrayLike, dt: ArrayLike, gamma: ArrayLike | None = None
) -> F64:
    """Poses (M+1, 3) reached from x0 driving exact arcs at (v_k, w_k) for dt_k, then turning
    by gamma_k dt_k (the velocity model's final rotation; 0 if not given)."""
    x0 = np.asarray(x0, dtype=np.float64)
    v, w, dt = (np.asarray(a, dtype=np.float64).reshape(-1) for a in (v, w, dt))
    g = np.zeros_like(v) if gamma is None else np.asarray(gamma, dtype=np.float64).reshape(-1)
    turn = w * dt
    before = np.concatenate([[0.0], np.cumsum(turn + g * dt)])  # heading change before step k
    mid = x0[2] + before[:-1] + 0.5 * turn
    chord = v * dt * np.sinc(0.5 * turn / np.pi)
    steps = np.column_stack([chord * np.cos(mid), chord * np.sin(mid)])
    xy = x0[:2] + np.vstack([np.zeros((1, 2)), np.cumsum(steps, axis=0)])
    return np.column_stack([xy, wrap_angle(x0[2] + before)])
