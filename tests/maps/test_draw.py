"""The deliberately symmetric maps: a half turn maps each onto itself but for its one feature."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import pytest
from scipy import ndimage

from pipeline.maps.draw import (
    PRESETS,
    TWIN_ROOMS_FEATURE_BOX,
    corridor_feature_box,
    half_turn,
    symmetric_corridor,
    twin_rooms,
)
from pipeline.maps.grid import cell_centres, free_mask
from pipeline.maps.raycast import RayCaster
from pipeline.types import GridMap

ANGLES = np.linspace(-math.pi, math.pi, 360, endpoint=False)
MOUNT = (0.1, 0.0, 0.0)


def scans(grid: GridMap, poses: np.ndarray) -> np.ndarray:
    return RayCaster.build(grid).cast_scan(np.asarray(poses, float), ANGLES, max_range=8.0, mount=MOUNT)


@pytest.mark.parametrize(
    ("draw", "box"), [(symmetric_corridor, corridor_feature_box()), (twin_rooms, TWIN_ROOMS_FEATURE_BOX)]
)
def test_the_grid_is_half_turn_symmetric_but_for_the_feature(
    draw: Callable[..., GridMap], box: tuple[float, float, float, float]
) -> None:
    bare, full = draw(feature=False).occupancy, draw().occupancy
    np.testing.assert_array_equal(bare, bare[::-1, ::-1])
    differs = np.argwhere(full != bare)
    assert differs.shape[0] > 50  # the feature is there ...
    xy = cell_centres(draw(), differs[:, 0], differs[:, 1])
    x0, y0, x1, y1 = box  # ... and only there
    assert (xy[:, 0] > x0 - 0.05).all() and (xy[:, 0] < x1 + 0.05).all()
    assert (xy[:, 1] > y0 - 0.05).all() and (xy[:, 1] < y1 + 0.05).all()
    assert not np.array_equal(full, full[::-1, ::-1])


@pytest.mark.parametrize("draw", [symmetric_corridor, twin_rooms])
def test_scans_at_half_turned_poses_agree_on_the_map_without_its_feature(
    draw: Callable[..., GridMap],
) -> None:
    g = draw(feature=False)
    clear = ndimage.distance_transform_edt(free_mask(g)) * g.resolution >= 0.35
    rng = np.random.default_rng(0)
    cells = np.argwhere(clear)[rng.choice(int(clear.sum()), 200)]
    xy = cell_centres(g, cells[:, 0], cells[:, 1]) + rng.uniform(-0.02, 0.02, (200, 2))
    p = np.column_stack([xy, rng.uniform(-math.pi, math.pi, 200)])
    a, b = scans(g, p), scans(g, half_turn(g, p))
    assert np.abs(a - b).max() < 0.03
    # A pose and a different one (not its half turn) do not agree: the test could fail.
    assert np.abs(a - scans(g, p[::-1])).max() > 1.0


def test_the_corridor_repeats_and_its_pillar_breaks_the_symmetry() -> None:
    g = symmetric_corridor()
    p = np.array([[10.5, 4.0, 0.3], [13.5, 4.0, 0.3], [10.0, 4.2, -2.0]])
    a, b = scans(g, p), scans(g, half_turn(g, p))
    assert np.abs(a - b).max() < 0.03  # far from the pillar: the half turn looks the same
    assert np.abs(a[0] - a[1]).max() < 0.03  # ... and so does the pose 3 m along (no end in view)
    at_door = np.array([[28.5, 4.3, math.pi / 2]])  # looking through the last north door
    d = np.abs(scans(g, at_door) - scans(g, half_turn(g, at_door)))[0]
    assert (d > 0.3).sum() >= 5
    end = np.array([[27.0, 4.0, 0.0]])  # near the east end the ends break the 3 m repetition
    assert np.abs(scans(g, end) - scans(g, end - [3.0, 0, 0])).max() > 1.0


def test_the_twin_rooms_box_is_seen_only_near_the_east_closet() -> None:
    g = twin_rooms()
    room = np.array([[3.0, 3.5, 0.5], [11.0, 5.0, -1.0], [8.0, 3.5, 0.0]])  # west room, east room, corridor
    assert np.abs(scans(g, room) - scans(g, half_turn(g, room))).max() < 0.03
    closet = np.array([[14.6, 0.6, 0.0]])
    d = np.abs(scans(g, closet) - scans(g, half_turn(g, closet)))[0]
    assert (d > 0.3).sum() >= 10


@pytest.mark.parametrize("name", ["corridor", "twin-rooms"])
def test_preset_routes_lie_in_free_space(name: str) -> None:
    preset = PRESETS[name]
    g = preset.draw()
    assert preset.route is not None and preset.symmetric
    clear = ndimage.distance_transform_edt(free_mask(g)) * g.resolution >= 0.35
    for x, y in preset.route:
        assert clear[int(y / g.resolution), int(x / g.resolution)], (x, y)
