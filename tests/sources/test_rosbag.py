"""ROS 1 / ROS 2 / MCAP ingest, on bags written message by message with rosbags' writers."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from pipeline.errors import AmbiguousTopicError, BadInputError
from pipeline.sources.base import ReadOptions
from pipeline.sources.mcap_stream import RecordWalk, walk_records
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


def _whole_before(full: Path, cut: int) -> dict[str, int]:
    """Per topic, the messages of the uncut MCAP ``full`` whose records end by byte ``cut``.

    Counted apart from the reader under test: mcap's own reader gives each message, and as
    uncompressed chunks hold a message's bytes verbatim, at the end of its record, finding
    them in the file gives where the record ends.
    """
    from mcap.reader import make_reader

    raw = full.read_bytes()
    counts: dict[str, int] = {}
    at = 0
    with open(full, "rb") as f:
        for _schema, channel, message in make_reader(f).iter_messages(log_time_order=False):
            found = raw.find(message.data, at)
            assert found >= 0
            at = found + len(message.data)
            if at <= cut:
                counts[channel.topic] = counts.get(channel.topic, 0) + 1
    return counts


@pytest.fixture(scope="module")
def simulated_mcap(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A simulated office run as a bare MCAP, written by the project's writer (one uncompressed chunk)."""
    from pipeline.maps.mapserver import load_map
    from pipeline.simulate import simulate_log
    from pipeline.stages.convert import write_log
    from pipeline.stages.simulate import OFFICE_MAP

    path = tmp_path_factory.mktemp("sim") / "sim.mcap"
    write_log(simulate_log(load_map(OFFICE_MAP), np.random.default_rng(3), steps=245), path, "mcap")
    return path


@pytest.mark.parametrize("fraction", [0.5, 0.9])
def test_a_cut_mcap_keeps_exactly_the_messages_that_end_before_the_cut(
    simulated_mcap: Path, fraction: float, tmp_path: Path
) -> None:
    raw = simulated_mcap.read_bytes()
    at = int(len(raw) * fraction)
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(raw[:at])
    expected = _whole_before(simulated_mcap, at)
    n = sum(expected.values())
    assert 0 < expected["/scan"] < 246
    with pytest.raises(BadInputError) as err:
        read_log(cut)
    text = str(err.value)
    assert text.startswith(f"{cut}: chunk at byte ") and "--skip-bad" in text and "\n" not in text
    loaded = read_log(cut, options=ReadOptions(skip_bad=True))
    assert loaded.report.extra["messages_read"] == n
    assert loaded.report.extra["message_counts"] == expected
    s = loaded.data.scans
    assert s is not None and len(s) == expected["/scan"]
    whole = read_log(simulated_mcap).data.scans
    assert whole is not None
    np.testing.assert_array_equal(s.ranges, whole.ranges[: len(s)])
    assert loaded.skip_counts == {"truncated": 1}
    reason = loaded.skipped[0]["reason"]
    # the only chunk is the cut one: every message came out of it
    assert f"{n} whole messages in it before the cut" in reason and "0 of them chunks" in reason
    assert f"{len(s)} scans" in reason


def test_a_cut_ros2_mcap_bag_counts_the_loss_from_its_metadata(tmp_path: Path) -> None:
    from pipeline.maps.mapserver import load_map
    from pipeline.simulate import simulate_log
    from pipeline.stages.convert import write_log
    from pipeline.stages.simulate import OFFICE_MAP

    bag = tmp_path / "bag"
    write_log(simulate_log(load_map(OFFICE_MAP), np.random.default_rng(4), steps=120), bag, "ros2-mcap")
    (file,) = bag.glob("*.mcap")
    full = tmp_path / "full.mcap"
    full.write_bytes(file.read_bytes())
    total = sum(read_log(bag).report.extra["message_counts"].values())
    at = int(full.stat().st_size * 0.9)
    file.write_bytes(full.read_bytes()[:at])
    expected = sum(_whole_before(full, at).values())
    with pytest.raises(BadInputError) as err:
        read_log(bag)
    assert str(err.value).startswith(f"{bag}: {file.name}, chunk at byte ")
    loaded = read_log(bag, options=ReadOptions(skip_bad=True))
    assert 0 < loaded.report.extra["messages_read"] == expected < total
    assert f"{expected} of the {total} messages in metadata.yaml read, {total - expected} lost" in (
        loaded.skipped[0]["reason"]
    )


def _repack(src: Path, out: Path, compression: str) -> Path:
    """``src`` rewritten by mcap's own writer in chunks compressed with ``compression``."""
    from mcap.reader import make_reader
    from mcap.writer import CompressionType, Writer

    with open(src, "rb") as f, open(out, "wb") as o:
        # chunks of several zstd blocks (128 kB at most) and lz4 blocks (64 kB), as recorders write them
        w = Writer(o, chunk_size=400_000, compression=CompressionType[compression.upper()])
        w.start()
        schemas: dict[int, int] = {}
        channels: dict[int, int] = {}
        for schema, channel, message in make_reader(f).iter_messages(log_time_order=False):
            assert schema is not None
            if schema.id not in schemas:
                schemas[schema.id] = w.register_schema(schema.name, schema.encoding, schema.data)
            if channel.id not in channels:
                channels[channel.id] = w.register_channel(channel.topic, channel.message_encoding,
                                                          schemas[schema.id])
            w.add_message(channels[channel.id], message.log_time, message.data, message.publish_time)
        w.finish()
    return out


@pytest.mark.parametrize("compression", ["zstd", "lz4"])
def test_a_cut_compressed_chunk_gives_its_whole_blocks_messages(
    simulated_mcap: Path, compression: str, tmp_path: Path
) -> None:
    from mcap.reader import make_reader

    packed = _repack(simulated_mcap, tmp_path / "packed.mcap", compression)
    with open(packed, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None and len(summary.chunk_indexes) >= 3
        every = [m.data for _s, _c, m in reader.iter_messages(log_time_order=False)]
    middle = summary.chunk_indexes[len(summary.chunk_indexes) // 2]
    assert middle.compression == compression
    at = middle.chunk_start_offset + middle.chunk_length * 2 // 3
    (tmp_path / "cut.mcap").write_bytes(packed.read_bytes()[:at])
    whole_chunks = [c for c in summary.chunk_indexes if c.chunk_start_offset + c.chunk_length <= at]
    in_whole_chunks = _messages_in_first_chunks(packed, len(whole_chunks))
    loaded = read_log(tmp_path / "cut.mcap", options=ReadOptions(skip_bad=True))
    extra = loaded.report.extra
    assert extra["chunks_read"] == len(whole_chunks) > 0
    # the cut chunk's blocks that arrived whole hold more messages
    assert extra["messages_read"] > in_whole_chunks
    assert extra["messages_from_cut_chunk"] == extra["messages_read"] - in_whole_chunks
    assert f"({compression}): {extra['messages_from_cut_chunk']} whole messages" in loaded.skipped[0]["reason"]
    recovered = [m.data for m in walk_records(tmp_path / "cut.mcap", RecordWalk())]
    assert recovered == every[: len(recovered)]


def test_a_damaged_chunk_is_skipped_and_the_chunks_after_it_read(simulated_mcap: Path, tmp_path: Path) -> None:
    from mcap.reader import make_reader

    packed = _repack(simulated_mcap, tmp_path / "packed.mcap", "zstd")
    with open(packed, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None and len(summary.chunk_indexes) == 3
    second = summary.chunk_indexes[1]
    raw = bytearray(packed.read_bytes())
    garbled = second.chunk_start_offset + second.chunk_length // 2
    raw[garbled : garbled + 50] = bytes(50)
    # and no footer, so that rosbags cannot open it and the records are walked
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(raw[:-20]))
    with pytest.raises(BadInputError) as err:
        read_log(bad)
    assert str(err.value).startswith(f"{bad}: chunk at byte {second.chunk_start_offset}: file is cut short or damaged")
    loaded = read_log(bad, options=ReadOptions(skip_bad=True))
    extra = loaded.report.extra
    assert extra["chunks_read"] == 2 and extra["chunks_lost"] == 1
    first_two, all_three = _messages_in_first_chunks(packed, 2), _messages_in_first_chunks(packed, 3)
    in_first = _messages_in_first_chunks(packed, 1)
    assert 0 < in_first < first_two < all_three
    assert extra["messages_read"] == in_first + all_three - first_two
    assert loaded.skip_counts == {"damaged log": 1}
    assert f"chunk at byte {second.chunk_start_offset} cannot be read: its zstd data cannot be decompressed" in (
        loaded.skipped[0]["reason"]
    )


def _messages_in_first_chunks(path: Path, k: int) -> int:
    """How many messages the first ``k`` chunks of an MCAP file hold, by mcap's own chunk reader."""
    from mcap.records import Chunk, Message
    from mcap.stream_reader import StreamReader, breakup_chunk

    n = seen = 0
    with open(path, "rb") as f:
        for record in StreamReader(f, emit_chunks=True).records:
            if isinstance(record, Chunk):
                if seen == k:
                    break
                n += sum(isinstance(r, Message) for r in breakup_chunk(record))
                seen += 1
    return n


def test_an_mcap_cut_only_in_its_summary_reads_whole(simulated_mcap: Path, tmp_path: Path) -> None:
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(simulated_mcap.read_bytes()[:-20])
    loaded = read_log(cut)
    s = loaded.data.scans
    assert s is not None and len(s) == 246 and loaded.skip_counts == {}
    assert any("read by streaming its records" in n for n in loaded.report.notes)
    assert "its data section is whole, up to its end record: no message is missing" in loaded.report.notes


def test_the_cut_turtlebot_mcap_recovers_its_scans(tmp_path: Path) -> None:
    from typer.testing import CliRunner

    from cli.main import app
    from pipeline.stages.convert import convert
    from tests.conftest import dataset

    full = tmp_path / "tb.mcap"
    convert(dataset("turtlebot4-mac/bags/macfirst_floor_take_2"), full)
    # where issue 15 cut it: inside the first of its two chunks
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(full.read_bytes()[:902205])
    expected = _whole_before(full, 902205)
    runner = CliRunner()
    r = runner.invoke(app, ["ingest", str(cut), "-o", str(tmp_path / "run")])
    assert r.exit_code == 2
    (line,) = r.stderr.strip().splitlines()
    assert line.startswith(f"bayeslog: error: {cut}: chunk at byte 43: file is cut short")
    assert line.endswith("--skip-bad recovers the messages before the damage")
    assert not (tmp_path / "run" / "ingest").exists()
    r = runner.invoke(app, ["ingest", str(cut), "-o", str(tmp_path / "run"), "--skip-bad"])
    assert r.exit_code == 0, r.output
    meta = json.loads((tmp_path / "run" / "ingest" / "meta.json").read_text())
    assert 0 < meta["counts"]["scans"]["count"] == expected["/scan"] < 357
    assert meta["reader"]["messages_read"] == sum(expected.values())
    assert meta["skipped"]["by_kind"] == {"truncated": 1}
    assert "skipped 1 items" in r.stderr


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
