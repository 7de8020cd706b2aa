"""Motion and maps: the straight path of a particle's motion is tested against occupied cells."""

from __future__ import annotations

import math

import numpy as np

from pipeline.filters.mcl import WALL_LOG_PENALTY, Mcl, MclConfig
from pipeline.motion.walls import path_blocked, wall_cells
from pipeline.types import GridMap


def _wall_grid(origin: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> GridMap:
    occ = np.zeros((20, 20))
    occ[:, 10] = 1.0  # a wall along the grid's column 10 (x in [1.0, 1.1) on an unrotated grid)
    occ[:5, :5] = np.nan  # unknown cells do not block
    return GridMap(occ, 0.1, origin)


def test_paths_through_a_wall_by_hand() -> None:
    g = _wall_grid()
    start = np.array([[0.5, 1.5, 0.0], [0.5, 1.5, 0.0], [1.05, 1.5, 0.0], [0.05, 0.05, 0.0], [0.95, 1.5, 0.0]])
    end = np.array([[1.5, 1.5, 0.0], [0.9, 0.6, 0.0], [1.5, 1.5, 0.0], [0.45, 0.45, 0.0], [1.15, 1.5, 0.0]])
    got = path_blocked(wall_cells(g), g, start, end)
    # across it; beside it; out of it (its start cell does not count); through unknown cells;
    # a 20 cm hop over the 10 cm wall (sampled every half cell, so it is caught)
    assert got.tolist() == [True, False, False, False, True]


def test_paths_on_a_rotated_grid() -> None:
    # The same wall on a grid turned by 90 degrees about the world origin: the grid's x axis is the
    # world's y, so the wall is at world y in [1.0, 1.1), x in [-2, 0].
    g = _wall_grid((0.0, 0.0, math.pi / 2))
    start = np.array([[-1.5, 0.5, 0.0], [-1.5, 0.5, 0.0]])
    end = np.array([[-1.5, 1.5, 0.0], [-0.6, 0.5, 0.0]])
    assert path_blocked(wall_cells(g), g, start, end).tolist() == [True, False]


def test_the_filter_all_but_rules_out_particles_that_crossed_a_wall() -> None:
    g = _wall_grid()
    m = Mcl.build(g, MclConfig(alpha=(0.0, 0.0, 0.0, 0.0), resample_ess=0.0), angles=np.zeros(1), range_max=5.0,
                  rng=np.random.default_rng(0))
    m.particles = np.array([[0.5, 1.5, 0.0], [0.5, 0.5, np.pi / 2]])  # facing the wall, facing along it
    m.logw = np.log([0.5, 0.5])
    m.last_odom = np.zeros(3)
    m.step(np.array([0.8, 0.0, 0.0]), np.array([np.nan]))  # 0.8 m straight ahead, no scan
    assert m.logw[0] - m.logw[1] == WALL_LOG_PENALTY
    off = Mcl.build(g, MclConfig(alpha=(0.0, 0.0, 0.0, 0.0), resample_ess=0.0, walls=False), angles=np.zeros(1), range_max=5.0,
                    rng=np.random.default_rng(0))
    off.particles, off.logw, off.last_odom = m.particles.copy(), np.log([0.5, 0.5]), np.zeros(3)
    off.step(np.array([0.8, 0.0, 0.0]), np.array([np.nan]))
    assert off.logw[0] == off.logw[1]
