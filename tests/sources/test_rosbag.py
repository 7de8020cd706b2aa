"""ROS 1 / ROS 2 / MCAP ingest, on bags written message by message with rosbags' writers."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from pipeline.errors import AmbiguousTopicError, BadInputError
from pipeline.sources.base import ReadOptions
from pipeline.stages.ingest import ingest, read_log
from pipeline.store import load_ingest
from tests.bagfixtures import KINDS, BagFixture, suffix

N_BEAMS = 90
A0, DA = -math.pi / 2, math.pi / 89


def straight_run(
    kind: str,
    *,
    odom: bool = True,
    tf_odom: bool = False,
    scan_topics: tuple[str, ...] = ("/scan",),
    mount_q=None,
) -> BagFixture:
    """Robot at x = 0.5 t, y = 0.1 t, heading 0.2 rad, odometry at 10 Hz for 2 s; scans at 0.05 + k/5 s."""
    b = BagFixture(kind)
    for i in range(21):
        t = 100.0 + i * 0.1
        x, y = 0.5 * (t - 100), 0.1 * (t - 100)
        if odom:
            b.odom("/odom", t, x, y, 0.2, v=0.51, w=0.0)
        if tf_odom:
            b.tf("/tf", t, [("odom", "base_link", (x, y, 0.0), b.quat(0.2))])
    q = mount_q if mount_q is not None else b.quat(0.1)
    b.tf(
        "/tf_static",
        100.0,
        [
            ("base_link", "laser_mount", (0.2, 0.0, 0.3), b.quat(0.0)),
            ("laser_mount", "laser", (0.0, 0.05, 0.0), q),
        ],
    )
    for k in range(10):
        t = 100.05 + k * 0.2
        for topic in scan_topics:
            b.scan(topic, t, np.arange(N_BEAMS, dtype=np.float32) * 0.01 + k, A0, DA)
    return b


@pytest.mark.parametrize("kind", KINDS)
def test_info_names_the_frames_and_the_laser_mount_from_tf(kind: str, tmp_path: Path) -> None:
    from pipeline.sources.registry import guess_format, open_reader

    bag = straight_run(kind).write(tmp_path / suffix(kind))
    info = open_reader(bag, guess_format(bag)).info(ReadOptions())
    assert info.frames == {"laser": "laser", "odom": "odom", "base": "base_link"}
    # base_link -> laser_mount (0.2, 0, 0.3) -> laser (0, 0.05, 0) turned 0.1 rad: what ingest takes
    assert info.laser_mount is not None
    np.testing.assert_allclose(info.laser_mount, (0.2, 0.05, 0.1), atol=1e-9)
    np.testing.assert_allclose(info.laser_mount, read_log(bag, options=ReadOptions()).data.scans.mount, atol=1e-9)


@pytest.mark.parametrize("kind", KINDS)
def test_ingest_values_round_trip(kind: str, tmp_path: Path) -> None:
    bag = straight_run(kind).write(tmp_path / suffix(kind))
    meta = ingest(bag, tmp_path / "run")
    data = load_ingest(tmp_path / "run")
    o = data.odometry
    assert len(o) == 21
    np.testing.assert_allclose(o.t, 100.0 + np.arange(21) * 0.1, atol=1e-9)
    np.testing.assert_allclose(o.x, 0.5 * (o.t - 100), atol=1e-9)
    np.testing.assert_allclose(o.y, 0.1 * (o.t - 100), atol=1e-9)
    np.testing.assert_allclose(o.theta, 0.2, atol=1e-12)
    assert o.v is not None and o.w is not None
    np.testing.assert_allclose(o.v, 0.51)
    s = data.scans
    assert s is not None and len(s) == 10 and s.n_beams == N_BEAMS
    for k in range(10):
        np.testing.assert_array_equal(s.ranges[k], np.arange(N_BEAMS, dtype=np.float32) * 0.01 + k)
    assert s.ranges.dtype == np.float32
    # Straight motion at constant heading: SE(2) interpolation is linear here.
    np.testing.assert_allclose(s.odom[:, 0], 0.5 * (s.t - 100), atol=1e-9)
    np.testing.assert_allclose(s.odom[:, 1], 0.1 * (s.t - 100), atol=1e-9)
    np.testing.assert_allclose(s.odom[:, 2], 0.2, atol=1e-12)
    np.testing.assert_allclose(s.mount, (0.2, 0.05, 0.1), atol=1e-9)
    np.testing.assert_allclose(s.angles, A0 + DA * np.arange(N_BEAMS), atol=1e-6)
    assert meta["frames"] == {"laser": "laser", "odom": "odom", "base": "base_link"}
    assert meta["counts"]["scans"]["odometry_interpolated"] == 10
    assert meta["time_base"] == "log_start"  # t = 100 s is not an epoch stamp
    on_disk = json.loads((tmp_path / "run" / "ingest" / "meta.json").read_text())
    assert on_disk["laser"]["n_beams"] == N_BEAMS and on_disk["sha256"] == meta["sha256"]


def test_odometry_from_tf_when_no_odometry_topic(tmp_path: Path) -> None:
    bag = straight_run("ros2-sqlite3", odom=False, tf_odom=True).write(tmp_path / "tf_db")
    loaded = read_log(bag)
    o = loaded.data.odometry
    assert len(o) == 21
    np.testing.assert_allclose(o.x, 0.5 * (o.t - 100), atol=1e-9)
    np.testing.assert_allclose(o.theta, 0.2, atol=1e-12)
    assert loaded.report.topics["odometry"] == "/tf odom->base_link"
    assert loaded.data.scans is not None
    np.testing.assert_allclose(loaded.data.scans.odom[:, 0], 0.5 * (loaded.data.scans.t - 100), atol=1e-9)


def test_two_scan_topics_is_an_error_until_one_is_chosen(tmp_path: Path) -> None:
    bag = straight_run("mcap", scan_topics=("/scan", "/scan_rear")).write(tmp_path / "two.mcap")
    with pytest.raises(AmbiguousTopicError) as err:
        read_log(bag)
    assert "/scan, /scan_rear" in str(err.value) and "--scan-topic" in str(err.value)
    loaded = read_log(bag, options=ReadOptions(scan_topic="/scan_rear"))
    assert loaded.data.scans is not None and len(loaded.data.scans) == 10


def test_upside_down_laser_mirrors_beams(tmp_path: Path) -> None:
    b = BagFixture("ros1")
    flipped = b.T["geometry_msgs/msg/Quaternion"](x=1.0, y=0.0, z=0.0, w=0.0)  # roll = pi
    bag = straight_run("ros1", mount_q=flipped).write(tmp_path / "flip.bag")
    s = read_log(bag).data.scans
    assert s is not None
    np.testing.assert_allclose(s.angles, -(A0 + DA * np.arange(N_BEAMS)), atol=1e-6)


def test_bag_without_scans_ingests_odometry_and_says_so(tmp_path: Path) -> None:
    b = BagFixture("ros2-mcap")
    for i in range(5):
        b.odom("/odom", 10.0 + i, float(i), 0.0, 0.0)
    bag = b.write(tmp_path / "noscan")
    meta = ingest(bag, tmp_path / "run")
    assert meta["laser"] is None and meta["files"] == {"odometry": "odometry.parquet"}
    assert any("no laser scans" in n for n in meta["notes"])
    with pytest.raises(BadInputError, match="--scan-topic /scan: no such topic"):
        read_log(bag, options=ReadOptions(scan_topic="/scan"))


def test_truncated_ros1_bag_is_an_error_and_skip_bad_recovers(tmp_path: Path) -> None:
    full = straight_run("ros1").write(tmp_path / "full.bag")
    data = full.read_bytes()
    cut = tmp_path / "cut.bag"
    cut.write_bytes(data[: len(data) * 2 // 3])
    with pytest.raises(BadInputError) as err:
        read_log(cut)
    assert str(cut) in str(err.value) and "--skip-bad" in str(err.value)
    loaded = read_log(cut, options=ReadOptions(skip_bad=True))
    assert loaded.skip_counts.get("truncated") == 1
    s = loaded.data.scans
    assert s is not None and 0 < len(s) < 10
    # What was recovered is exactly what was written.
    for k in range(len(s)):
        np.testing.assert_array_equal(s.ranges[k], np.arange(N_BEAMS, dtype=np.float32) * 0.01 + k)


@pytest.mark.parametrize("kind", ["ros2-mcap", "mcap", "ros2-sqlite3"])
def test_truncated_ros2_and_mcap_are_clear_errors(kind: str, tmp_path: Path) -> None:
    bag = straight_run(kind).write(tmp_path / suffix(kind))
    files = sorted(p for p in (bag.rglob("*") if bag.is_dir() else [bag]) if p.suffix in (".mcap", ".db3"))
    target = files[0]
    raw = target.read_bytes()
    target.write_bytes(raw[: len(raw) // 2])
    with pytest.raises(BadInputError) as err:
        ingest(bag, tmp_path / "run")
    assert str(bag) in str(err.value)
    assert not (tmp_path / "run" / "ingest").exists()


def test_a_ros2_bag_whose_metadata_is_not_utf8_names_that_file(tmp_path: Path) -> None:
    bag = straight_run("ros2-sqlite3").write(tmp_path / "bag")
    (bag / "metadata.yaml").write_bytes(b"\xff\xfe rosbag2_bagfile_information")
    with pytest.raises(BadInputError, match=r"metadata\.yaml: byte 0: not UTF-8 text"):
        ingest(bag, tmp_path / "run")
    assert not (tmp_path / "run" / "ingest").exists()


def test_corrupt_chunk_names_the_message(tmp_path: Path) -> None:
    bag = straight_run("ros1").write(tmp_path / "ok.bag")
    raw = bytearray(bag.read_bytes())
    i = raw.find(b"sensor_msgs/LaserScan")
    # Garble the serialized scan data well inside the first chunk.
    j = raw.find(b"laser", i + 2000)
    raw[j - 40 : j + 40] = b"\xff" * 80
    bad = tmp_path / "bad.bag"
    bad.write_bytes(bytes(raw))
    with pytest.raises(BadInputError) as err:
        read_log(bad)
    assert str(bad) in str(err.value)


def test_truncated_mcap_skip_bad_recovers_messages_before_the_cut(tmp_path: Path) -> None:
    from pipeline.sources.synthetic import box_room_log
    from pipeline.stages.convert import write_log

    data = box_room_log(np.random.default_rng(1), n_scans=800, n_beams=720)
    write_log(data, tmp_path / "a.mcap", "mcap")
    raw = (tmp_path / "a.mcap").read_bytes()
    (tmp_path / "cut.mcap").write_bytes(raw[: len(raw) // 2])
    with pytest.raises(BadInputError, match="cut short or damaged"):
        read_log(tmp_path / "cut.mcap")
    loaded = read_log(tmp_path / "cut.mcap", options=ReadOptions(skip_bad=True))
    s = loaded.data.scans
    assert s is not None and 100 < len(s) < 800
    np.testing.assert_array_equal(s.ranges, data.scans.ranges[: len(s)])
    assert loaded.skip_counts == {"truncated": 1}
    assert f"{len(s)} scans" in loaded.skipped[0]["reason"]


@pytest.mark.parametrize("kind", ["ros1", "ros2-sqlite3"])
def test_pose_stamped_reference_and_twist_stamped_cmd_vel(kind: str, tmp_path: Path) -> None:
    from tests.bagfixtures import pose_stamped, twist_stamped

    b = straight_run(kind)
    for i in range(5):
        pose_stamped(b, "/vicon", 100.0 + 0.5 * i, 1.0 + i, 2.0, 0.1 * i)
        twist_stamped(b, "/cmd_vel_stamped", 100.0 + 0.4 * i, 0.3, -0.1 * i)
    bag = b.write(tmp_path / suffix(kind))
    loaded = read_log(bag)
    assert loaded.data.reference is None  # /vicon is not a name taken as ground truth unasked
    loaded = read_log(bag, options=ReadOptions(reference_topic="/vicon"))
    ref = loaded.data.reference
    assert ref is not None
    np.testing.assert_allclose(ref.x, 1.0 + np.arange(5))
    np.testing.assert_allclose(ref.theta, 0.1 * np.arange(5), atol=1e-12)
    c = loaded.data.cmd_vel
    assert c is not None
    np.testing.assert_allclose(c.t, 100.0 + 0.4 * np.arange(5), atol=1e-9)
    np.testing.assert_allclose(c.w, -0.1 * np.arange(5))
    with pytest.raises(BadInputError, match="reference must be"):
        read_log(bag, options=ReadOptions(reference_topic="/scan"))


def test_occupancy_grid_becomes_the_runs_map(tmp_path: Path) -> None:
    from pipeline.maps.mapserver import read_pgm
    from tests.bagfixtures import occupancy_grid

    b = straight_run("ros2-mcap")
    cells = np.full((4, 6), -1)
    cells[0, :] = 100  # bottom row (row 0 of an OccupancyGrid) occupied
    cells[1:3, 1:5] = 0
    occupancy_grid(b, "/map", 100.0, cells, 0.05, (-1.0, -2.0))
    bag = b.write(tmp_path / "withmap")
    ingest(bag, tmp_path / "run")
    yaml = (tmp_path / "run" / "map" / "map.yaml").read_text()
    assert "resolution: 0.05" in yaml and "origin: [-1, -2, 0]" in yaml and "image: map.pgm" in yaml
    img = read_pgm(tmp_path / "run" / "map" / "map.pgm")
    assert img.shape == (4, 6)
    assert (img[-1] == 0).all()  # the PGM's last row is the map's bottom
    assert (img[1:3, 1:5] == 254).all() and img[0, 0] == 205


def test_time_going_backwards_in_a_bag_names_the_message(tmp_path: Path) -> None:
    b = BagFixture("ros2-sqlite3")
    for i, t in enumerate([10.0, 11.0, 12.0, 5.0, 13.0]):
        b.odom("/odom", 10.0 + i, float(i), 0.0, 0.0)
        # the header stamp goes back by 7 s at the fourth message
        b.items[-1][3].header.stamp.sec = int(t)
    bag = b.write(tmp_path / "back")
    with pytest.raises(BadInputError) as err:
        read_log(bag)
    assert "message 3 on /odom: odometry: time goes backwards by 7 s" in str(err.value)
    loaded = read_log(bag, options=ReadOptions(skip_bad=True))
    assert len(loaded.data.odometry) == 4 and loaded.skipped[0]["where"] == "message 3 on /odom"


def test_bare_db3_file(tmp_path: Path) -> None:
    bag = straight_run("ros2-sqlite3").write(tmp_path / "dir")
    (db3,) = bag.glob("*.db3")
    bare = tmp_path / "bare.db3"
    bare.write_bytes(db3.read_bytes())
    loaded = read_log(bare)
    assert loaded.format == "ros2"
    assert loaded.data.scans is not None and len(loaded.data.scans) == 10 and len(loaded.data.odometry) == 21


@pytest.mark.parametrize("kind", ["ros1", "mcap"])
def test_joint_state_wheel_odometry(kind: str, tmp_path: Path) -> None:
    from tests.bagfixtures import joint_state

    b = BagFixture(kind)
    names = ["caster", "wheel_left_joint", "wheel_right_joint"]
    # Both wheels turn 1 rad per step (0.1 m wheels): 0.1 m straight per step, 5 steps.
    for i in range(6):
        joint_state(b, "/joint_states", 50.0 + 0.1 * i, names, [0.0, float(i), float(i)])
    # Then the right wheel alone: a turn of 0.1 / 0.4 rad per step.
    for i in range(1, 4):
        joint_state(b, "/joint_states", 50.5 + 0.1 * i, names, [0.0, 5.0, 5.0 + i])
    bag = b.write(tmp_path / suffix(kind))
    with pytest.raises(BadInputError, match="needs both --wheel-radius and --wheel-separation"):
        read_log(bag, options=ReadOptions(wheel_radius=0.1))
    loaded = read_log(bag, options=ReadOptions(wheel_radius=0.1, wheel_separation=0.4))
    o = loaded.data.odometry
    assert len(o) == 9
    np.testing.assert_allclose(o.x[:6], 0.1 * np.arange(6), atol=1e-12)
    np.testing.assert_allclose(o.theta[5:], 0.25 * np.arange(4), atol=1e-12)
    assert loaded.report.extra["wheel_encoders"]["samples"] == 9
    with pytest.raises(BadInputError, match="no joint 'left'"):
        read_log(bag, options=ReadOptions(wheel_radius=0.1, wheel_separation=0.4, left_joint="left"))


@pytest.mark.parametrize("kind", ["ros1", "ros2-mcap"])
def test_a_recorded_amcl_pose_is_kept_and_scored_as_an_estimate(kind: str, tmp_path: Path) -> None:
    """issue 12: nav2's /amcl_pose in a bag is another localizer's estimate, not the reference: kept
    by ``ingest --estimate-topic`` and scored by ``evaluate --estimate-topic`` against /ground_truth."""
    import pyarrow.parquet as pq
    from typer.testing import CliRunner

    from cli.main import app
    from tests.bagfixtures import pose_stamped, pose_with_covariance_stamped

    b = straight_run(kind)
    for i in range(21):
        t = 100.0 + 0.1 * i
        x, y = 0.5 * (t - 100), 0.1 * (t - 100)
        pose_stamped(b, "/ground_truth", t, x, y, 0.2)
        if i % 2 == 0:  # amcl at 5 Hz, 0.3 m off along y
            pose_with_covariance_stamped(b, "/amcl_pose", t + 0.01, x + 0.005, y + 0.3, 0.2)
    bag = b.write(tmp_path / suffix(kind))
    runner = CliRunner()
    run = tmp_path / "run"
    r = runner.invoke(app, ["ingest", str(bag), "-o", str(run), "--estimate-topic", "/amcl_pose", "-q"])
    assert r.exit_code == 0, r.output
    est = pq.read_table(run / "ingest" / "estimate.parquet").to_pandas()
    assert len(est) == 11 and np.allclose(est.y - 0.1 * (est.t - 100), 0.3, atol=1e-3)
    assert (run / "ingest" / "estimate.tum").exists() and (run / "ingest" / "reference.tum").exists()
    r = runner.invoke(app, ["evaluate", str(run), "--estimate-topic", "/amcl_pose", "--max-diff", "0.05", "--json"])
    assert r.exit_code == 0, r.output
    m = json.loads(r.stdout)
    # paired with the reference 0.01 s earlier: the robot's 0.0051 m over it, and the 0.3 m offset
    assert m["matched"] == 11 and m["ate"]["rmse"] == pytest.approx(0.3, abs=0.002)
    assert (run / "evaluate-amcl_pose" / "metrics.json").exists()
    r = runner.invoke(app, ["evaluate", str(run), "--estimate-topic", "/other"])
    assert r.exit_code == 2 and "/amcl_pose" in r.output
    with pytest.raises(BadInputError, match="no such topic"):
        read_log(bag, options=ReadOptions(estimate_topic="/nope"))
