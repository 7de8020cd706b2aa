"""Writers: every output format read back gives the same tables."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from pipeline.geometry import wrap_angle
from pipeline.sources.synthetic import box_room_log
from pipeline.stages.convert import convert, write_log
from pipeline.stages.ingest import ingest
from pipeline.store import load_ingest
from pipeline.types import LogData
from tests.conftest import dataset


def _pose_diff(a: np.ndarray, b: np.ndarray) -> float:
    d = np.concatenate([a[:, :2] - b[:, :2], wrap_angle(a[:, 2:] - b[:, 2:])], axis=1)
    return float(np.abs(d).max()) if d.size else 0.0


def assert_same_tables(a: LogData, b: LogData, *, angle_tol: float = 1e-6) -> None:
    assert a.scans is not None and b.scans is not None
    np.testing.assert_array_equal(a.scans.ranges, b.scans.ranges)
    np.testing.assert_allclose(a.scans.t, b.scans.t, atol=1e-6)
    assert _pose_diff(a.scans.odom, b.scans.odom) < 1e-9
    np.testing.assert_allclose(a.scans.angles, b.scans.angles, atol=angle_tol)
    np.testing.assert_allclose(a.scans.mount, b.scans.mount, atol=1e-9)
    assert a.scans.range_max == pytest.approx(b.scans.range_max, rel=1e-6)
    np.testing.assert_allclose(a.odometry.t, b.odometry.t, atol=1e-6)
    assert _pose_diff(a.odometry.xyt, b.odometry.xyt) < 1e-9
    assert (a.reference is None) == (b.reference is None)
    if a.reference is not None and b.reference is not None:
        assert _pose_diff(a.reference.xyt, b.reference.xyt) < 1e-9


def test_carmen_to_mcap_and_back_gives_the_same_tables(tmp_path: Path) -> None:
    src = dataset("mit-csail/mit-csail.clf")
    ingest(src, tmp_path / "r0")
    convert(src, tmp_path / "a.mcap")
    ingest(tmp_path / "a.mcap", tmp_path / "r1")
    assert_same_tables(load_ingest(tmp_path / "r0"), load_ingest(tmp_path / "r1"))


@pytest.mark.parametrize(
    "fmt, name",
    [
        ("ros1", "x.bag"),
        ("ros2-sqlite3", "x_sql"),
        ("ros2-mcap", "x_mcap"),
        ("mcap", "x.mcap"),
        ("carmen", "x.clf"),
    ],
)
def test_every_writer_round_trips(fmt: str, name: str, tmp_path: Path) -> None:
    data = box_room_log(np.random.default_rng(3), n_scans=40)
    write_log(data, tmp_path / name, fmt)
    ingest(tmp_path / name, tmp_path / "run")
    back = load_ingest(tmp_path / "run")
    assert_same_tables(data, back)
    assert back.cmd_vel is not None and data.cmd_vel is not None
    np.testing.assert_allclose(back.cmd_vel.v, data.cmd_vel.v)
    np.testing.assert_allclose(back.cmd_vel.w, data.cmd_vel.w)


def test_gmapping_log_round_trips_through_carmen_writer(tmp_path: Path) -> None:
    src = dataset("intel/intel.gfs.log")
    ingest(src, tmp_path / "r0")
    for i, out in enumerate(["a.mcap", "b.clf"]):
        convert(src if i == 0 else tmp_path / "a.mcap", tmp_path / out)
    ingest(tmp_path / "b.clf", tmp_path / "r1")
    assert_same_tables(load_ingest(tmp_path / "r0"), load_ingest(tmp_path / "r1"))
