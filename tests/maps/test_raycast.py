"""Ray casting: hand-made geometry, and the fast caster against the exact traversal."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.maps.draw import office_floor, random_building
from pipeline.maps.grid import cell_centres, free_mask
from pipeline.maps.mapserver import load_map
from pipeline.maps.raycast import RayCaster, cast_exact
from pipeline.types import GridMap
from tests.conftest import dataset


def _room() -> GridMap:
    occ = np.zeros((40, 60))
    occ[:, 50] = 1.0  # a wall at x in [5.0, 5.1)
    occ[30, :] = 1.0  # a wall at y in [3.0, 3.1)
    return GridMap(occ, 0.1, (0.0, 0.0, 0.0))


@pytest.mark.parametrize("method", ["exact", "fast"])
def test_ranges_by_hand(method: str) -> None:
    g = _room()
    rc = RayCaster.build(g)
    cast = (
        (lambda x, y, t, m: cast_exact(g, x, y, t, max_range=m))
        if method == "exact"
        else (lambda x, y, t, m: rc.cast(x, y, t, max_range=m))
    )
    x = np.array([1.05, 1.05, 1.05, 1.05, 5.05, 1.05])
    y = np.array([1.05, 1.05, 1.05, 1.05, 1.05, 1.05])
    th = np.array([0.0, np.pi / 2, np.pi / 4, np.pi, 0.0, -np.pi / 2])
    r = cast(x, y, th, 10.0)
    # East to the wall at 5.0: 3.95. North to 3.0: 1.95. 45 deg: meets y = 3.0 first at 1.95 sqrt 2.
    # West: leaves the map at x = 0 -> max range. Inside a wall: 0. South: leaves the map.
    np.testing.assert_allclose(r, [3.95, 1.95, 1.95 * np.sqrt(2), 10.0, 0.0, 10.0], atol=1e-9)
    # A short max range caps the ray.
    np.testing.assert_allclose(cast(x[:1], y[:1], th[:1], 2.0), [2.0])


def test_rotated_map_origin() -> None:
    g = _room()
    rot = GridMap(g.occupancy, 0.1, (10.0, 20.0, np.pi / 2))
    # The map's +x axis points to world +y: a ray north from the origin's (1.05, 1.05) cell.
    x, y = 10.0 - 1.05, 20.0 + 1.05
    assert cast_exact(rot, [x], [y], [np.pi / 2], max_range=10.0)[0] == pytest.approx(3.95)
    assert RayCaster.build(rot).cast([x], [y], [np.pi / 2], max_range=10.0)[0] == pytest.approx(3.95)


def _agreement(g: GridMap, n: int, seed: int) -> float:
    rng = np.random.default_rng(seed)
    free = np.argwhere(free_mask(g))
    idx = free[rng.integers(0, len(free), n)]
    xy = cell_centres(g, idx[:, 0], idx[:, 1]) + rng.uniform(-0.49, 0.49, (n, 2)) * g.resolution
    th = rng.uniform(-np.pi, np.pi, n)
    exact = cast_exact(g, xy[:, 0], xy[:, 1], th, max_range=30.0)
    fast = RayCaster.build(g).cast(xy[:, 0], xy[:, 1], th, max_range=30.0)
    return float(np.mean(np.abs(exact - fast) <= g.resolution))


def test_fast_agrees_with_exact_on_a_real_map() -> None:
    g = load_map(dataset("turtlebot4-mac/maps/mac_1st_floor_final.yaml"))
    assert _agreement(g, 50_000, 1) >= 0.999


def test_fast_agrees_with_exact_on_drawn_maps() -> None:
    assert _agreement(random_building(800, 0.05, np.random.default_rng(3)), 50_000, 2) >= 0.999
    assert _agreement(office_floor(), 50_000, 4) >= 0.999


def test_scan_casting_uses_the_mount() -> None:
    g = _room()
    rc = RayCaster.build(g)
    r = rc.cast_scan([[1.05, 1.05, 0.0]], [0.0, np.pi / 2], max_range=10.0, mount=(0.5, 0.0, 0.0))
    np.testing.assert_allclose(r, [[3.45, 1.95]], atol=1e-9)


def test_axis_aligned_rays_from_cell_centres_finish_and_agree() -> None:
    # Rays that run along cell boundaries once made the march loop forever (a regression test).
    g = office_floor(resolution=0.1)
    free = np.argwhere(free_mask(g))[::7]
    xy = cell_centres(g, free[:, 0], free[:, 1])
    angles = np.arange(0, 360, 15) * np.pi / 180
    th = np.tile(angles, len(xy))
    x, y = np.repeat(xy[:, 0], len(angles)), np.repeat(xy[:, 1], len(angles))
    fast = RayCaster.build(g).cast(x, y, th, max_range=8.0)
    exact = cast_exact(g, x, y, th, max_range=8.0)
    # Rays through cell corners tie between two cells; the methods may break ties differently.
    assert np.mean(np.abs(fast - exact) <= g.resolution) >= 0.995
