"""Ingest of the real logs in ../shared/datasets: counts and exact values read off the files."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from pipeline.errors import BadInputError
from pipeline.sources.base import ReadOptions
from pipeline.sources.registry import guess_format, open_reader
from pipeline.stages.ingest import ingest, read_log
from pipeline.store import load_ingest
from tests.conftest import dataset


def test_mit_csail_clf(tmp_path: Path) -> None:
    path = dataset("mit-csail/mit-csail.clf")
    meta = ingest(path, tmp_path / "run")
    data = load_ingest(tmp_path / "run")
    s = data.scans
    assert s is not None and s.ranges.shape == (1988, 361)
    assert meta["format"] == "carmen" and meta["time_base"] == "epoch"
    np.testing.assert_array_equal(s.ranges[0, :2], np.float32([1.40, 1.39]))
    assert s.ranges[0, -1] == np.float32(2.70)
    assert s.t[0] == 1134864629.895182
    np.testing.assert_allclose(s.odom[0], [576.536523, 0.106594, -2.255213])
    np.testing.assert_allclose([s.angles[0], s.angles[-1]], [-math.pi / 2, math.pi / 2])
    # 81.91 m readings are SICK "no return": beyond the 80 m maximum.
    assert meta["counts"]["scans"]["max_range_readings"] == int((s.ranges >= 80.0).sum()) > 0
    assert len(data.odometry) == 1988 and data.reference is None


def test_csail_log_robotlaser1_as_reference(tmp_path: Path) -> None:
    path = dataset("mit-csail/csail.log")
    loaded = read_log(path, options=ReadOptions(reference_from_laser=True))
    s = loaded.data.scans
    assert s is not None and s.ranges.shape == (686, 361)
    assert s.ranges[0, 0] == np.float32(81.91) and s.range_max == 80.0
    assert s.t[0] == 1134864642.914187
    np.testing.assert_allclose(s.angles[[0, -1]], [-1.570796, -1.570796 + 360 * 0.008727])
    assert loaded.data.reference is not None and len(loaded.data.reference) == 686
    # The same scans as in the raw log, at the same stamps.
    raw = read_log(dataset("mit-csail/mit-csail.clf")).data.scans
    assert raw is not None
    idx = np.searchsorted(raw.t, s.t)
    assert np.array_equal(raw.t[idx], s.t) and np.array_equal(raw.ranges[idx], s.ranges)


def test_intel_gfs_log(tmp_path: Path) -> None:
    meta = ingest(dataset("intel/intel.gfs.log"), tmp_path / "run")
    data = load_ingest(tmp_path / "run")
    s = data.scans
    assert s is not None and s.ranges.shape == (910, 180)
    assert meta["reader"]["dialect"] == "gmapping" and meta["reader"]["not_used"]["ODOM"] == 14541
    assert meta["time_base"] == "log_start"
    first = int(np.argmin(np.abs(s.t - 32.9068)))
    assert s.ranges[first, 0] == np.float32(1.09) and s.ranges[first, -1] == np.float32(1.23)
    np.testing.assert_allclose(s.odom[first], [0.600266, -0.0320327, -0.354665])
    assert data.reference is not None and len(data.reference) == 910
    assert meta["counts"]["scans"]["reordered"] == 4  # four scans logged slightly out of order


@pytest.mark.parametrize(
    "name, scans, beams",
    [("aces", 440, 180), ("csail", 406, 361), ("freiburg-079", 4791, 360), ("intel", 910, 180)],
)
def test_radish_corrected(name: str, scans: int, beams: int, tmp_path: Path) -> None:
    path = dataset(f"radish-corrected/{name}-corrected.log.gz")
    meta = ingest(path, tmp_path / "run")
    assert meta["counts"]["scans"]["count"] == scans and meta["counts"]["scans"]["beams"] == beams
    assert meta["counts"]["reference"]["count"] == scans
    assert meta["skipped"]["total"] == 0


def test_freiburg_laser_offset_from_param(tmp_path: Path) -> None:
    loaded = read_log(dataset("radish-corrected/freiburg-079-corrected.log.gz"))
    assert loaded.data.scans is not None and loaded.data.scans.mount == (-0.04, 0.0, 0.0)


def test_wean_hall_cmu_log(tmp_path: Path) -> None:
    path = dataset("wean-hall/robotdata1.log")
    assert guess_format(path) == "cmu"
    meta = ingest(path, tmp_path / "run")
    data = load_ingest(tmp_path / "run")
    s = data.scans
    assert s is not None and s.ranges.shape == (713, 180)
    np.testing.assert_allclose(s.odom[0], [-0.94234001, -1.39953995, -1.342158])
    assert s.ranges[0, 0] == np.float32(0.66) and s.ranges[0, -1] == np.float32(0.70)
    assert s.t[0] == 0.025466
    x, y, th = s.mount
    assert abs(x - 0.25) < 1e-3 and abs(y) < 1e-3 and th == 0.0
    assert meta["counts"]["odometry"]["count"] == 1505 + 713
    assert meta["time_base"] == "log_start"
    assert meta["stamps"]["clock"] == "ok" and meta["stamps"]["streams"]["L"]["count"] == 713


def test_a_cmu_log_whose_clock_is_rounded_goes_through_by_line_order(tmp_path: Path) -> None:
    # robotdata1.log with its stamps as a %g writer keeps them at an epoch offset (1.13486e+09 for
    # hundreds of lines in a row): the records are timed by line order, the scans at the log's
    # nominal rate (its own clock: 713 scans in 135.1 s, so the rate its steps' median gives),
    # the odometry between them, and the reader says so.
    lines = dataset("wean-hall/robotdata1.log").read_text().splitlines()
    good = ingest(dataset("wean-hall/robotdata1.log"), tmp_path / "good")
    t_good = load_ingest(tmp_path / "good").scans.t  # type: ignore[union-attr]
    rounded = []
    for line in lines:
        tok = line.split()
        if tok and tok[0] in ("O", "L"):
            tok[-1] = f"{1.13486e9 + float(tok[-1]):g}"
        rounded.append(" ".join(tok))
    path = tmp_path / "rounded.log"
    path.write_text("\n".join(rounded) + "\n")
    meta = ingest(path, tmp_path / "run")
    st = meta["stamps"]
    assert st["clock"] == "degenerate" and "repeats" in st["streams"]["L"]["degenerate"]
    assert st["anchor"] == "L" and st["retimed"] == 1505 + 713
    s = load_ingest(tmp_path / "run").scans
    assert s is not None and s.ranges.shape == (713, 180)
    np.testing.assert_array_equal(s.ranges, load_ingest(tmp_path / "good").scans.ranges)  # type: ignore[union-attr]
    # the rounded stamps say nothing of the rate: the default 10 Hz, scan k at k / 10 s from the first
    assert st["rate_hz"] == 10.0
    np.testing.assert_allclose(np.diff(s.t), 0.1, atol=1e-6)  # float64 at 1e9 s: 2.4e-7 s apart
    assert any(n.startswith("stamps: L:") or "line order" in n for n in meta["notes"])
    assert good["counts"]["odometry"]["count"] == meta["counts"]["odometry"]["count"]
    assert t_good.shape == s.t.shape
    # and `bayeslog run` completes on it (its first 150 scans, on the Wean Hall map), saying why
    from typer.testing import CliRunner

    from cli.main import app

    last = [k for k, line in enumerate(rounded) if line.startswith("L ")][149]
    short = tmp_path / "short.log"
    short.write_text("\n".join(rounded[: last + 1]) + "\n")
    r = CliRunner().invoke(app, ["run", str(short), "--map", str(dataset("wean-hall/wean.dat")), "-o",
                                 str(tmp_path / "short"), "--set", "review.enabled=false"])
    assert r.exit_code == 0, r.output
    assert "line order" in r.stderr
    assert (tmp_path / "short" / "filter" / "trajectory.parquet").is_file()


def test_wean_hall_second_log(tmp_path: Path) -> None:
    loaded = read_log(dataset("wean-hall/robotdata3.log"))
    assert loaded.data.scans is not None and len(loaded.data.scans) == 1241


def test_turtlebot4_ros2_bag(tmp_path: Path) -> None:
    path = dataset("turtlebot4-mac/bags/macfirst_floor_take_2")
    meta = ingest(path, tmp_path / "run")
    data = load_ingest(tmp_path / "run")
    s = data.scans
    assert s is not None and s.ranges.shape == (357, 720)
    assert meta["format"] == "ros2" and meta["topics"]["scans"] == "/scan"
    assert meta["frames"] == {"laser": "rplidar_link", "odom": "odom", "base": "base_link"}
    assert s.range_min == pytest.approx(0.15) and s.range_max == 12.0
    assert s.angles[0] == pytest.approx(-3.1241393089294434)
    assert s.t[0] == pytest.approx(1663967375.543606542, abs=1e-6)
    # inf readings (no return) are kept as they are and counted.
    assert meta["counts"]["scans"]["inf_ranges"] == int(np.isinf(s.ranges).sum()) > 0
    assert len(data.odometry) == 920 and data.cmd_vel is not None and len(data.cmd_vel) == 192
    # The laser sits on the robot's top, turned a quarter turn (from /tf_static).
    assert s.mount[2] == pytest.approx(math.pi / 2, abs=1e-6)
    # Scans outside the odometry's time span get no invented pose.
    refused = meta["counts"]["scans"]["odometry_extrapolation_refused"]
    assert refused == int(np.isnan(s.odom[:, 0]).sum()) and refused < 10


def test_turtlebot4_map_is_map_server_format() -> None:
    yaml = dataset("turtlebot4-mac/maps/mac_1st_floor_final.yaml").read_text()
    assert "resolution: 0.03" in yaml


def test_ros1_scan_demo_reads_by_chunk_walk(tmp_path: Path) -> None:
    path = dataset("ros1-scan-demo/laser_scan_matcher_demo.bag")
    info = open_reader(path).info(ReadOptions())
    assert info.roles == {"scans": "/scan"} and info.streams[0].count == 360
    assert any("chunk walk" in n for n in info.notes)
    meta = ingest(path, tmp_path / "run")
    assert meta["counts"]["scans"]["count"] == 360 and meta["counts"]["scans"]["beams"] == 681
    assert meta["reader"]["read_by"] == "chunk walk"
    assert meta["reader"]["chunks_read"] == meta["reader"]["chunk_count"] == 2
    assert meta["skipped"]["total"] == 0 and meta["counts"]["odometry"]["count"] == 0
    assert any("no odometry" in n for n in meta["notes"])


def test_every_dataset_log_has_a_reader() -> None:
    root = dataset("README.md").parent
    logs = [
        "mit-csail/mit-csail.clf",
        "mit-csail/csail.log",
        "intel/intel.gfs.log",
        "wean-hall/robotdata1.log",
        "turtlebot4-mac/bags/macfirst_floor_take_2",
        "ros1-scan-demo/laser_scan_matcher_demo.bag",
        *(f"radish-corrected/{n}-corrected.log.gz" for n in ("aces", "csail", "freiburg-079", "intel")),
    ]
    formats = {rel: guess_format(root / rel) for rel in logs}
    assert set(formats.values()) == {"carmen", "cmu", "ros2", "ros1"}


def test_map_picture_is_not_a_log() -> None:
    with pytest.raises(BadInputError, match="cannot tell the format"):
        guess_format(dataset("radish-corrected/aces-corrected.png"))
