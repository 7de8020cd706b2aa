"""Correlative placement (pipeline.sensors.correlative): known scores by hand, the search finding
a cloud's pose on a map from anywhere, and a symmetric map's two placements."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pipeline.maps.grid import cell_centres, free_mask, occupied_mask
from pipeline.sensors.correlative import _coarse, cloud_in_frame, correlative_search, score_placements
from pipeline.sensors.likelihood_field import LikelihoodField
from pipeline.sensors.params import FieldParams
from pipeline.types import GridMap

RES = 0.05
PARAMS = FieldParams(z_hit=0.9, z_rand=0.1, sigma_hit=0.15, max_dist=2.0)


def _room(*, twin: bool = False) -> GridMap:
    """A 12 x 8 m room with walls all round and two blocks; ``twin``: the blocks placed so that
    the room is the same turned by half a turn about its centre."""
    h, w = round(8 / RES), round(12 / RES)
    occ = np.zeros((h, w))
    occ[:2], occ[-2:], occ[:, :2], occ[:, -2:] = 1.0, 1.0, 1.0, 1.0
    occ[40:60, 50:90] = 1.0  # a 2 x 1 m block, lower left
    if twin:
        occ = np.maximum(occ, occ[::-1, ::-1])
    else:
        occ[100:140, 170:180] = 1.0  # a 0.5 x 2 m block, upper right: nothing else like it
    return GridMap(occ, RES, (0.0, 0.0, 0.0))


def _seen_from(grid: GridMap, pose: np.ndarray, radius: float = 5.0) -> np.ndarray:
    """The occupied cells' centres within ``radius`` of ``pose`` (as a perfect scan would see walls),
    in the pose's frame."""
    rows, cols = np.nonzero(occupied_mask(grid))
    xy = cell_centres(grid, rows, cols)
    xy = xy[np.hypot(*(xy - pose[:2]).T) <= radius]
    return cloud_in_frame([xy], pose)


def _field(grid: GridMap) -> LikelihoodField:
    return LikelihoodField.build(grid, PARAMS, z_max=30.0)


def test_the_score_is_the_field_summed_over_the_points() -> None:
    grid = _room()
    field = _field(grid)
    pose = np.array([4.0, 3.0, 0.3])
    cloud = _seen_from(grid, pose)
    # every point on an occupied cell: each scores the field's peak, the half-normal's at d = 0:
    # log(0.9 x 2 N(0; 0.15) + 0.1 / 2)
    peak = math.log(0.9 * 2 / (math.sqrt(2 * math.pi) * 0.15) + 0.1 / 2.0)
    assert score_placements(field, cloud, pose[None])[0] == pytest.approx(cloud.shape[0] * peak, rel=1e-5)
    # moved 3 cells along x, a point on the left or right wall is 3 cells from it
    moved = score_placements(field, cloud, (pose + [3 * RES, 0.0, 0.0])[None])[0]
    assert moved < cloud.shape[0] * peak - 1.0


def test_the_coarse_field_bounds_the_fine_one() -> None:
    field = _field(_room())
    lc = _coarse(field, 8)
    fine = field.log_p.astype(np.float64) - field.outside
    for i, j in [(0, 0), (5, 7), (10, 20), (lc.shape[0] - 1, lc.shape[1] - 1)]:
        block = fine[8 * i:8 * i + 8, 8 * j:8 * j + 8]
        assert lc[i, j] == pytest.approx(block.max(), abs=1e-6)  # float32 field, float64 sums


@pytest.mark.parametrize("pose", [(4.0, 3.0, 0.3), (8.5, 5.5, -2.0), (2.5, 6.0, 3.0)])
def test_the_search_finds_the_cloud_s_pose_from_anywhere(pose: tuple[float, float, float]) -> None:
    grid = _room()
    truth = np.array(pose)
    cloud = _seen_from(grid, truth)
    found = correlative_search(_field(grid), cloud, free_mask(grid))
    best = found[0].pose
    assert math.hypot(*(best[:2] - truth[:2])) < 0.1
    assert abs(math.remainder(best[2] - truth[2], 2 * math.pi)) < math.radians(1.0)
    # the best placement elsewhere explains it far worse: the room has one of each block
    assert found[1].score < found[0].score - 100


def test_a_half_turn_symmetric_room_has_two_placements_as_good() -> None:
    grid = _room(twin=True)
    truth = np.array([4.0, 3.0, 0.3])
    cloud = _seen_from(grid, truth)
    found = correlative_search(_field(grid), cloud, free_mask(grid))
    twin = np.array([12.0 - truth[0], 8.0 - truth[1], truth[2] - math.pi])
    places = [p.pose for p in found[:2]]
    for q in (truth, twin):
        assert any(math.hypot(*(p[:2] - q[:2])) < 0.1 and abs(math.remainder(p[2] - q[2], 2 * math.pi)) < 0.02
                   for p in places), f"no placement near {q}: {places}"
    assert found[1].score == pytest.approx(found[0].score, abs=1.0)
