"""Range tables kept on disk across processes (pipeline.cache): the same table back, never a
stale or broken one, and the folder held to its size."""

from __future__ import annotations

import os
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

import pipeline.maps.raycast as raycast
from pipeline.cache import TableCache, table_cache
from pipeline.errors import BadConfigError
from pipeline.maps.draw import office_floor
from pipeline.maps.grid import free_mask
from pipeline.maps.raycast import RangeTable, RayCaster


@pytest.fixture
def fresh(monkeypatch: pytest.MonkeyPatch) -> None:
    """No table kept by this process: every one comes from the store or is cast."""
    monkeypatch.setattr(raycast, "_SHARED", type(raycast._SHARED)())


def _tables(folder: Path) -> list[Path]:
    return sorted(p for p in folder.iterdir() if not p.name.startswith("."))


def test_a_table_cast_once_is_read_back_the_same(tmp_path: Path, fresh: None, monkeypatch: pytest.MonkeyPatch) -> None:
    g = office_floor(resolution=0.2)
    free = free_mask(g)
    store = TableCache(tmp_path / "tables", max_bytes=2**30)
    first = RangeTable.shared(g, free, directions=36, max_range=8.0, store=store)
    (kept,) = _tables(tmp_path / "tables")
    assert {p.name for p in kept.iterdir()} == {"index.npy", "steps.npy"}
    monkeypatch.setattr(raycast, "_SHARED", type(raycast._SHARED)())  # another process, as it were

    def no_cast(*args: object, **kwargs: object) -> None:
        raise AssertionError("cast again")

    monkeypatch.setattr(RangeTable, "build", no_cast)
    again = RangeTable.shared(replace(g, occupancy=g.occupancy.copy()), free.copy(), directions=36, max_range=8.0,
                              store=store)
    assert again is not first and again.max_range == 8.0
    assert np.array_equal(again.index, first.index) and np.array_equal(again.steps, first.steps)
    assert again.steps.dtype == first.steps.dtype and not again.steps.flags.writeable
    monkeypatch.undo()
    # the cast it stands for, done here
    built = RangeTable.build(RayCaster.build(g), free, directions=36, max_range=8.0)
    assert np.array_equal(again.steps, built.steps)


def test_another_map_range_or_direction_count_is_not_served_an_old_table(tmp_path: Path, fresh: None) -> None:
    g = office_floor(resolution=0.2)
    free = free_mask(g)
    store = TableCache(tmp_path, max_bytes=2**30)
    RangeTable.shared(g, free, directions=36, max_range=8.0, store=store)
    walled = g.occupancy.copy()
    r, c = np.argwhere(free)[len(np.argwhere(free)) // 2]
    walled[r, c] = 1.0  # one wall cell more: the same cells cast from, other ranges
    variants = [(replace(g, occupancy=walled), 36, 8.0), (replace(g, origin=(0.5, 0.0, 0.0)), 36, 8.0),
                (g, 36, 6.0), (g, 18, 8.0)]
    for grid, d, r_max in variants:
        t = RangeTable.shared(grid, free, directions=d, max_range=r_max, store=store)
        assert np.array_equal(t.steps, RangeTable.build(RayCaster.build(grid), free, directions=d, max_range=r_max).steps)
    assert len(_tables(tmp_path)) == 1 + len(variants)


def test_a_broken_file_is_cast_again_and_replaced(tmp_path: Path, fresh: None, monkeypatch: pytest.MonkeyPatch) -> None:
    g = office_floor(resolution=0.2)
    free = free_mask(g)
    store = TableCache(tmp_path, max_bytes=2**30)
    first = RangeTable.shared(g, free, directions=36, max_range=8.0, store=store)
    (kept,) = _tables(tmp_path)
    (kept / "steps.npy").write_bytes(b"\x93NUMPY broken")
    monkeypatch.setattr(raycast, "_SHARED", type(raycast._SHARED)())
    again = RangeTable.shared(g, free, directions=36, max_range=8.0, store=store)
    assert np.array_equal(again.steps, first.steps)
    assert np.array_equal(np.load(kept / "steps.npy"), first.steps)  # written whole again
    # a table of the wrong shape under the key (a hash collision, a hand-made file): cast, not used
    np.save(kept / "steps.npy", first.steps[:, :-1])
    monkeypatch.setattr(raycast, "_SHARED", type(raycast._SHARED)())
    assert np.array_equal(RangeTable.shared(g, free, directions=36, max_range=8.0, store=store).steps, first.steps)


def test_the_folder_keeps_the_most_recently_used_within_its_size(tmp_path: Path) -> None:
    store = TableCache(tmp_path, max_bytes=3 * 82_000)  # three of 81 kB (steps, index, two headers)
    index = np.zeros((10, 10), dtype=np.int64)
    for i in range(4):
        store.save(bytes([i]), index, np.full((40, 1000), i, dtype=np.uint16))  # 80 kB of steps each
        os.utime(store._path(bytes([i])), (1000 + i, 1000 + i))
    # four are over the size: the oldest went
    assert store.load(bytes([0])) is None
    assert [int(store.load(bytes([i]))[1][0, 0]) for i in (1, 2, 3)] == [1, 2, 3]  # type: ignore[index]
    # one larger than the whole folder is not kept at all
    store.save(b"big", index, np.zeros((400, 1000), dtype=np.uint16))
    assert store.load(b"big") is None and len(_tables(tmp_path)) == 3


def test_the_environment_chooses_the_folder_or_none(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("BAYESLOG_CACHE", str(tmp_path / "c"))
    cache = table_cache()
    assert cache is not None and cache.folder == tmp_path / "c" / "range-tables"
    monkeypatch.setenv("BAYESLOG_TABLE_CACHE_MB", "0")
    assert table_cache() is None
    monkeypatch.setenv("BAYESLOG_TABLE_CACHE_MB", "lots")
    with pytest.raises(BadConfigError, match=r"\$BAYESLOG_TABLE_CACHE_MB = 'lots': expected a number"):
        table_cache()
    monkeypatch.delenv("BAYESLOG_TABLE_CACHE_MB")
    monkeypatch.setenv("BAYESLOG_CACHE", "off")
    assert table_cache() is None
    monkeypatch.delenv("BAYESLOG_CACHE")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert table_cache().folder == tmp_path / "xdg" / "bayeslog" / "range-tables"  # type: ignore[union-attr]


def test_a_second_process_filtering_on_the_map_reads_the_table(tmp_path: Path) -> None:
    """Two `bayeslog filter` processes with a beam-model start on one map: the first casts the
    table into $BAYESLOG_CACHE, the second reads it, and both filter the same (same seed, same
    output: the table is the cast one)."""
    from typer.testing import CliRunner

    from cli.main import app
    from pipeline.stages.ingest import ingest
    from pipeline.stages.simulate import OFFICE_MAP, simulate

    simulate(OFFICE_MAP, tmp_path / "s.mcap", seed=1, steps=20)
    ingest(tmp_path / "s.mcap", tmp_path / "run")
    assert CliRunner().invoke(app, ["map", "load", str(OFFICE_MAP), str(tmp_path / "run")]).exit_code == 0
    env = {**os.environ, "BAYESLOG_CACHE": str(tmp_path / "cache"), "NUMBA_NUM_THREADS": "1"}
    cmd = [sys.executable, "-m", "cli.main", "filter", str(tmp_path / "run"), "--init", "global", "--seed", "3", "-q"]
    outs, kept = [], []
    for _ in range(2):
        r = subprocess.run(cmd, env=env, capture_output=True, text=True, cwd=Path(__file__).resolve().parents[2])
        assert r.returncode == 0, r.stderr
        outs.append((tmp_path / "run" / "filter" / "trajectory.parquet").read_bytes())
        (table,) = _tables(tmp_path / "cache" / "range-tables")
        kept.append(table.stat())
    # the second read it (and marked it used), it did not write it again (a new folder)
    assert kept[1].st_ino == kept[0].st_ino and kept[1].st_mtime_ns > kept[0].st_mtime_ns
    assert outs[0] == outs[1]
