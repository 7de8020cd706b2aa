"""The heaviest cluster of a particle set, by brute force against the kernel's two paths (a
dense histogram for a compact set, a hash table of occupied cells for one spread over a map)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pipeline.filters.moments import DENSE_CELLS, heaviest_cluster


def brute_force(p: np.ndarray, w: np.ndarray, r: float, a: float) -> np.ndarray:
    """The same rule written plainly: bin, the heaviest bin (smallest key on a tie), its
    weighted mean with a circular heading, every particle within r and a of that mean."""
    cells: dict[tuple[int, int, int], float] = {}
    keys = [(math.floor(x / r), math.floor(y / r), math.floor((math.remainder(t, math.tau) + math.pi) / a)) for x, y, t in p]
    for k, wi in zip(keys, w, strict=True):
        cells[k] = cells.get(k, 0.0) + wi
    top = min(cells, key=lambda k: (-cells[k], k))
    near = np.array([k == top for k in keys])
    mx, my = np.average(p[near, 0], weights=w[near]), np.average(p[near, 1], weights=w[near])
    mth = math.atan2(np.sum(w[near] * np.sin(p[near, 2])), np.sum(w[near] * np.cos(p[near, 2])))
    dth = np.abs(np.remainder(p[:, 2] - mth + np.pi, 2 * np.pi) - np.pi)
    return (np.hypot(p[:, 0] - mx, p[:, 1] - my) <= r) & (dth <= a)


@pytest.mark.parametrize("spread", [3.0, 80.0])  # 3 m: the dense histogram; 80 m: the hash table
def test_heaviest_cluster_is_the_brute_force_one(spread: float) -> None:
    rng = np.random.default_rng(4)
    n = 4000
    p = np.column_stack([rng.uniform(0, spread, n), rng.uniform(0, spread, n), rng.uniform(-np.pi, np.pi, n)])
    # a place holding a fifth of the weight among particles spread over the rest
    p[:40] = [spread / 2, spread / 3, 1.0] + rng.normal(0, [0.05, 0.05, 0.02], (40, 3))
    w = rng.exponential(1.0, n)
    w[:40] = 0.25 * w[40:].sum() / 40
    w /= w.sum()
    cells = (spread / 0.5 + 1) ** 2 * (2 * math.pi / 0.5 + 1)
    assert (cells > min(DENSE_CELLS, 16 * n)) == (spread > 10)  # each path is the one meant
    got = heaviest_cluster(p, w, 0.5, 0.5)
    assert got[:40].all() and np.array_equal(got, brute_force(p, w, 0.5, 0.5))


def test_a_tie_goes_to_the_smallest_cell_on_both_paths() -> None:
    # equal weights: cells (0, 0) and (100, 100) hold two particles each, every other one one
    for far in (2.0, 100.0):
        p = np.array([[far + 0.1, far + 0.1, 0.0], [far + 0.2, far + 0.2, 0.0], [0.1, 0.1, 0.0], [0.2, 0.2, 0.0],
                      [far / 2, 0.3, 0.0]])
        got = heaviest_cluster(p, np.full(5, 0.2), 0.5, 0.5)
        assert got.tolist() == [False, False, True, True, False], far
