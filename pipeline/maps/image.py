"""Grids as PNG pictures (Pillow): maps and likelihood maps, oriented as the map is seen
from above (the grid's row 0, the bottom, at the bottom of the picture)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from pipeline.store import atomic_path


def _hot(v: NDArray[np.float64]) -> NDArray[np.uint8]:
    """Black -> red -> yellow -> white for v in [0, 1]."""
    r = np.clip(3 * v, 0, 1)
    g = np.clip(3 * v - 1, 0, 1)
    b = np.clip(3 * v - 2, 0, 1)
    return (np.stack([r, g, b], axis=-1) * 255).astype(np.uint8)


def heat_rgb(
    values: NDArray[np.floating], *, background: NDArray[np.bool_] | None = None, span: float | None = None
) -> NDArray[np.uint8]:
    """NaN cells grey (dark where ``background`` is set, e.g. walls), the rest a heat scale up to
    the largest finite value, from the smallest or from ``span`` below the largest (for
    log-likelihoods: the values a posterior could tell apart), as an (H, W, 3) array in grid
    order (row 0 at the bottom)."""
    v = np.asarray(values, dtype=np.float64)
    finite = np.isfinite(v)
    img = np.full((*v.shape, 3), 128, dtype=np.uint8)
    if background is not None:
        img[background] = 40
    if finite.any():
        lo, hi = np.min(v[finite]), np.max(v[finite])
        if span is not None:
            lo = max(lo, hi - span)
        scaled = np.clip((v - lo) / (hi - lo), 0, 1) if hi > lo else np.ones_like(v)
        img[finite] = _hot(scaled[finite])
    return img


def save_npy(array: NDArray[np.floating], path: Path) -> None:
    with atomic_path(path) as tmp:
        np.save(tmp, array)
