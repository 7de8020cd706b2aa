"""The log builder: streaming scans to a sink gives exactly the tables of an in-memory read."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

import pipeline.sources.builder as builder_mod
from pipeline.sources.builder import BeamGeometry, LogBuilder
from pipeline.sources.synthetic import box_room_log
from pipeline.stages.convert import write_log
from pipeline.stages.ingest import ingest, read_log
from pipeline.store import ScanTableWriter, scans_table


class RecordingSink:
    def __init__(self) -> None:
        self.rows: list[np.ndarray] = []
        self.odom: list[np.ndarray] = []
        self.closed = self.aborted = False

    def write(self, t, ranges, odom, ref) -> None:  # type: ignore[no-untyped-def]
        self.rows.append(np.asarray(t).copy())
        self.odom.append(np.asarray(odom).copy())

    def close(self) -> None:
        self.closed = True

    def abort(self) -> None:
        self.aborted = True


def test_streamed_scans_table_equals_the_in_memory_one(tmp_path: Path) -> None:
    data = box_room_log(np.random.default_rng(5), n_scans=3000, n_beams=60)
    log = tmp_path / "room.mcap"
    write_log(data, log, "mcap")
    meta = ingest(log, tmp_path / "run")
    assert meta["scans_streamed"] is True
    streamed = pq.read_table(tmp_path / "run" / "ingest" / "scans.parquet")
    assert (
        streamed.num_rows == 3000
        and len(
            pq.ParquetFile(tmp_path / "run" / "ingest" / "scans.parquet").metadata.to_dict()["row_groups"]
        )
        > 1
    )
    loaded = read_log(log)
    assert loaded.data.scans is not None
    expected = scans_table(loaded.data.scans, loaded.data.reference)
    assert streamed.equals(expected)


def test_a_late_sample_that_changes_a_streamed_pose_forces_a_rewrite(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(builder_mod, "SINK_BATCH", 2)
    monkeypatch.setattr(builder_mod, "SINK_CHECK_EVERY", 1)
    b = LogBuilder("x", reorder_tolerance=1.0)
    b.reference_expected = False
    sink = RecordingSink()
    b.attach_sink(sink)
    g = BeamGeometry(0.0, 0.1, 3, 0.0, 10.0)
    b.add_odometry(9.0, 0.0, 0.0, 0.0, where="a")
    b.add_odometry(12.0, 3.0, 0.0, 0.0, where="b")
    b.add_odometry(14.0, 5.0, 0.0, 0.0, where="c")
    for t in (10.0, 10.5, 13.5, 14.0):
        b.add_scan(t, np.ones(3, np.float32), g, where=str(t))
    assert sink.rows and sink.rows[0].tolist() == [10.0, 10.5]  # 12.0 is settled: they are final
    # Within the tolerance of the newest, so accepted; it does not fall inside a settled bracket.
    b.add_odometry(13.2, 4.2, 0.0, 0.0, where="late")
    data, stats = b.finish(time_base="log_start")
    assert stats["streamed"] is True and sink.closed and data.scans is None
    assert np.concatenate(sink.rows).tolist() == [10.0, 10.5, 13.5, 14.0]
    np.testing.assert_allclose(np.concatenate(sink.odom)[:, 0], [1.0, 1.5, 4.5, 5.0])


def test_broken_promise_is_caught(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(builder_mod, "SINK_BATCH", 1)
    monkeypatch.setattr(builder_mod, "SINK_CHECK_EVERY", 1)
    b = LogBuilder("x", reorder_tolerance=1.0)
    b.reference_expected = False
    sink = RecordingSink()
    b.attach_sink(sink)
    g = BeamGeometry(0.0, 0.1, 3, 0.0, 10.0)
    for t, x in ((9.0, 0.0), (11.0, 2.0), (12.0, 3.0)):
        b.add_odometry(t, x, 0.0, 0.0, where=str(t))
    for t in (10.0, 11.0, 12.0):
        b.add_scan(t, np.ones(3, np.float32), g, where=str(t))
    assert [r.tolist() for r in sink.rows] == [[10.0], [11.0]]
    # Exactly the tolerance late, so accepted; it lands on the settled sample the scan at
    # 11 s was an exact hit on, and the later of two equal stamps wins.
    b.add_odometry(11.0, 2.5, 0.0, 0.0, where="dup")
    _, stats = b.finish(time_base="log_start")
    assert stats["streamed"] is False and sink.aborted and not sink.closed


def test_ingest_reads_again_when_streaming_is_refused(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    data = box_room_log(np.random.default_rng(2), n_scans=1500, n_beams=30)
    log = tmp_path / "room.bag"
    write_log(data, log, "ros1")
    monkeypatch.setattr(LogBuilder, "_finish_sink", lambda self, *a: (self._sink.abort(), False)[1])
    meta = ingest(log, tmp_path / "run")
    assert meta["scans_streamed"] is False
    table = pq.read_table(tmp_path / "run" / "ingest" / "scans.parquet")
    assert table.num_rows == 1500
    assert not [p for p in (tmp_path / "run" / "ingest").iterdir() if p.suffix == ".part"]


def test_scan_writer_abort_leaves_nothing(tmp_path: Path) -> None:
    w = ScanTableWriter(tmp_path / "scans.parquet")
    w.write(np.zeros(2), np.zeros((2, 3), np.float32), np.zeros((2, 3)), None)
    w.abort()
    assert list(tmp_path.iterdir()) == []
