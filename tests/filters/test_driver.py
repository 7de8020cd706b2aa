"""The one driver of the filters (pipeline.filters.driver): poses between updates, observers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pipeline.filters.driver import Estimate, Events, drive


class EveryOther:
    """A localizer of our own protocol: it updates at every other scan, at the poses it is given."""

    def __init__(self, at: list[tuple[float, float, float]]) -> None:
        self.at, self.k = at, 0

    def step(self, odom: np.ndarray, ranges: np.ndarray) -> Estimate:
        updated = self.k % 2 == 0
        pose = np.array(self.at[self.k // 2]) if updated else np.full(3, np.nan)
        self.k += 1
        return Estimate(pose, np.eye(3), 1, 1.0, 0.0, False, updated, agreement=0.5 * self.k,
                        lost=self.k == 2, switched=self.k == 4)


def test_between_updates_the_pose_is_the_last_update_s_carried_by_odometry() -> None:
    odom = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [2.0, 0.0, math.pi / 2], [2.0, 1.0, math.pi / 2]])
    ranges = np.zeros((4, 3))
    events = Events.empty()
    seen: list[tuple[int, int]] = []
    track = drive(EveryOther([(10.0, 0.0, 0.0), (20.0, 5.0, math.pi / 2)]), odom, ranges, np.arange(4),
                  observers=[events, lambda row, scan, est: seen.append((row, scan))])
    # by hand: 1 m ahead of (10, 0, 0); then 1 m along the heading pi/2 from (20, 5)
    assert track.poses == pytest.approx(np.array([[10, 0, 0], [11, 0, 0], [20, 5, math.pi / 2], [20, 6, math.pi / 2]]))
    assert track.updated().tolist() == [True, False, True, False]
    assert seen == [(0, 0), (1, 1), (2, 2), (3, 3)]
    # the flags' scans, and the agreement of the updates only
    assert events.lost == [1] and events.switched == [3] and events.relocalized == [] == events.doubted
    assert events.agreement == [0.5, 1.5]


def test_scans_without_odometry_are_not_driven_and_rows_count_the_driven_ones() -> None:
    odom = np.array([[0.0, 0.0, 0.0], [np.nan] * 3, [1.0, 0.0, 0.0]])
    rows: list[tuple[int, int]] = []
    track = drive(EveryOther([(0.0, 0.0, 0.0)] * 2), odom, np.zeros((3, 2)), np.array([0, 2]),
                  observers=[lambda row, scan, est: rows.append((row, scan))])
    assert rows == [(0, 0), (1, 2)] and track.poses.shape == (2, 3)
    assert track.poses[1] == pytest.approx([1.0, 0.0, 0.0])


def test_until_stops_the_drive_after_the_step_it_says_so_and_the_track_holds_the_rows_stepped() -> None:
    odom = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [2.0, 0.0, 0.0], [3.0, 0.0, 0.0]])
    asked: list[int] = []

    def until(row: int, est: Estimate) -> bool:
        asked.append(row)
        return row == 1

    track = drive(EveryOther([(10.0, 0.0, 0.0), (20.0, 0.0, 0.0)]), odom, np.zeros((4, 3)), np.arange(4), until=until)
    assert asked == [0, 1] and track.poses == pytest.approx(np.array([[10, 0, 0], [11, 0, 0]]))
    assert len(track.estimates) == 2 and track.updated().tolist() == [True, False]
    # never True: every row
    whole = drive(EveryOther([(10.0, 0.0, 0.0), (20.0, 0.0, 0.0)]), odom, np.zeros((4, 3)), np.arange(4),
                  until=lambda row, est: False)
    assert whole.poses.shape == (4, 3)


def test_retrace_replaces_the_updates_given_and_carries_them_to_the_rows_after() -> None:
    from pipeline.filters.driver import retrace

    odom = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [2.0, 0.0, math.pi / 2], [2.0, 1.0, math.pi / 2]])
    track = drive(EveryOther([(10.0, 0.0, 0.0), (20.0, 5.0, math.pi / 2)]), odom, np.zeros((4, 3)), np.arange(4))
    cov = np.diag([4.0, 4.0, 1.0])
    # the second update (row 2) came from another place: (0, 0) facing -x
    rows = retrace(track, odom, np.arange(4), {1: (np.array([0.0, 0.0, math.pi]), cov)})
    assert rows == [2, 3]
    # by hand: row 3 is 1 m along the robot's heading from row 2 (headings wrapped to [-pi, pi))
    assert track.poses == pytest.approx(np.array([[10, 0, 0], [11, 0, 0], [0, 0, -math.pi], [-1, 0, -math.pi]]))
    assert track.estimates[2].cov is cov and track.estimates[0].pose == pytest.approx([10, 0, 0])
    assert retrace(track, odom, np.arange(4), {}) == []


def test_a_trajectory_jumps_where_its_pose_leaves_what_the_odometry_carried_it_to() -> None:
    """By hand: odometry driving +x at 0.1 m a row while turning; the trajectory follows it in
    another frame (rotated by 90 deg: a robot going +y), then passes 2.5 m sideways at row 4 (two
    places joined), and 0.6 m at row 7 (one place's noise, under the bound). Rows skipped at
    either end of a step are left out."""
    from pipeline.filters.driver import jumps
    from pipeline.geometry import compose, relative

    odom = np.array([[0.1 * k, 0.0, 0.05 * k] for k in range(10)])
    poses = np.empty_like(odom)
    poses[0] = [5.0, 5.0, math.pi / 2]
    for k in range(1, 10):
        poses[k] = compose(poses[k - 1], relative(odom[k - 1], odom[k]))
        if k == 4:
            poses[k, 0] += 2.5
        if k == 7:
            poses[k, 1] += 0.6
    got = jumps(poses, odom, beyond=1.0)
    assert [k for k, _, _ in got] == [4]
    assert got[0][1] == pytest.approx(2.5) and got[0][2] == pytest.approx(0.1)
    assert [k for k, _, _ in jumps(poses, odom, beyond=0.5)] == [4, 7]
    skip = np.zeros(10, dtype=bool)
    skip[3] = True  # the step 3 -> 4 starts at a skipped row
    assert jumps(poses, odom, beyond=1.0, skip=skip) == []
    assert jumps(poses[:1], odom[:1], beyond=1.0) == []
    # a step within what the filter was unsure of at either of its rows is a set settling
    spread = np.full(10, 0.3)
    assert [k for k, _, _ in jumps(poses, odom, beyond=1.0, spread=spread)] == [4]
    spread[4] = 3.0
    assert jumps(poses, odom, beyond=1.0, spread=spread) == []
