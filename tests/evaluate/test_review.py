"""``bayeslog review``: read the .rrd back with rerun's own reader and check what is in it."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
from rerun.chunk import RrdReader
from typer.testing import CliRunner

from cli.main import app
from tests.conftest import simulated_run

runner = CliRunner()


@pytest.fixture(scope="module")
def run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    run = simulated_run(tmp_path_factory.mktemp("review"), seed=5, steps=60)
    r = runner.invoke(
        app, ["filter", str(run), "--init", "reference", "--max-particles", "800", "--min-particles", "800", "--particles-every", "5"]
    )
    assert r.exit_code == 0, r.output
    r = runner.invoke(app, ["likelihood", str(run), "--scan", "0", "--scan", "30", "--headings", "8", "--max-beams", "20"])
    assert r.exit_code == 0, r.output
    return run


def _rows(path: Path) -> dict[tuple[str, bool], int]:
    """(entity, static) -> rows, from the recording's chunks."""
    out: dict[tuple[str, bool], int] = {}
    for ch in RrdReader(path).store().stream().to_chunks():
        key = (str(ch.entity_path), bool(ch.is_static))
        out[key] = out.get(key, 0) + ch.num_rows
    return out


def _content(path: Path) -> list[tuple[str, dict[str, list[object]]]]:
    """Every chunk's columns except rerun's time-based row ids (which no two files share)."""
    out = []
    for ch in RrdReader(path).store().stream().to_chunks():
        rb = ch.to_record_batch()
        cols = {n: rb.column(n).to_pylist() for n in rb.schema.names if "RowId" not in n}
        out.append((str(ch.entity_path), cols))
    return sorted(out, key=lambda e: (e[0], json.dumps(e[1], sort_keys=True, default=str)))


def test_recording_holds_the_whole_run(run: Path) -> None:
    r = runner.invoke(app, ["review", str(run), "--max-particles", "300", "--json"])
    assert r.exit_code == 0, r.output
    info = json.loads(r.stdout)
    path = run / "review.rrd"
    assert info["bytes"] == path.stat().st_size > 0
    assert not list(run.glob("*.tmp"))
    rows = _rows(path)
    n = pq.read_table(run / "filter" / "trajectory.parquet").num_rows
    assert n == 61
    for static in ("/world/map/occupancy", "/world/map"):
        assert rows[(static, True)] == 1
    for per_scan in ("/world/scan", "/world/estimate/pose", "/world/estimate/covariance", "/series/particles/ess",
                     "/series/error_m/position", "/series/error_deg/heading"):
        assert rows[(per_scan, False)] == n, per_scan
    ll = pq.read_table(run / "filter" / "trajectory.parquet").column("log_likelihood").to_numpy()
    assert rows[("/series/log_likelihood/log_likelihood", False)] == np.isfinite(ll).sum() == 32  # the updates'

    # one time-series view a quantity, each on its own entities
    from pipeline.stages.review import SERIES_VIEWS

    origins = {o for o, _ in SERIES_VIEWS}
    assert origins == {"/series/error_m", "/series/error_deg", "/series/particles", "/series/log_likelihood"}
    for entity, _static in rows:
        if entity.startswith("/series/"):
            assert any(entity.startswith(o + "/") for o in origins), entity
    assert info["counts"]["flags"] == {"lost": 0, "collapsed": 0}  # tracking from the reference: none
    assert rows[("/world/trajectory/estimate", False)] == n - 1  # the first step has no segment yet
    kept = np.unique(pq.read_table(run / "filter" / "particles.parquet").column("step").to_numpy())
    # the kept steps, and the scan after each one, where the cloud is cleared (12: not after scan 60)
    assert kept.size == 13 and rows[("/world/particles", False)] == 13 + 12
    # 800 particles a kept step, thinned to 300; none at the scan after it
    ch = RrdReader(path).store().stream().filter(content="/world/particles").to_chunks()
    by_scan: dict[int, int] = {}
    for c in ch:
        if c.is_static:
            continue
        rb = c.to_record_batch()
        for k, pts in zip(rb.column("scan").to_pylist(), rb.column("Points2D:positions").to_pylist(), strict=True):
            by_scan[k] = len(pts or [])
    assert {k: by_scan[int(k)] for k in kept} == {int(k): 300 for k in kept}
    assert all(by_scan[int(k) + 1] == 0 for k in kept if k + 1 < n)
    assert RrdReader(path).blueprints(), "the default blueprint is in the file"
    # a legend: each trajectory's name drawn at its line, and a text document of colours
    for name in ("estimate", "reference", "odometry"):
        st = [c for c in RrdReader(path).store().stream().filter(content=f"/world/trajectory/{name}").to_chunks()
              if c.is_static]
        rb = st[0].to_record_batch()
        assert rb.column("LineStrips2D:labels").to_pylist() == [[name]], name
        assert rb.column("LineStrips2D:show_labels").to_pylist() == [[True]], name
    doc = [c for c in RrdReader(path).store().stream().filter(content="/legend").to_chunks() if c.is_static]
    text = doc[0].to_record_batch().column("TextDocument:text").to_pylist()[0][0]
    assert "| estimate | rgb(220, 40, 40) |" in text and "| reference | rgb(30, 120, 230) |" in text
    # The field is a static layer; each scan's likelihood map sits on the timeline at its scan.
    assert rows[("/world/likelihood/field", True)] == 1
    lk = [c for c in RrdReader(path).store().stream().filter(content="/world/likelihood/scan").to_chunks() if not c.is_static]
    assert sorted(v for c in lk for v in c.to_record_batch().column("scan").to_pylist()) == [0, 30]


def test_same_seed_same_content_and_every_thins(run: Path, tmp_path: Path) -> None:
    a, b, c = tmp_path / "a.rrd", tmp_path / "b.rrd", tmp_path / "c.rrd"
    for p in (a, b):
        assert runner.invoke(app, ["review", str(run), "-o", str(p), "--seed", "3", "--max-particles", "300"]).exit_code == 0
    assert _content(a) == _content(b)
    env = {**os.environ, "CI": "true"}
    rerun_cli = Path(sys.executable).parent / "rerun"  # the rerun-sdk wheel ships it
    assert subprocess.run([str(rerun_cli), "rrd", "compare", str(a), str(b)], env=env, capture_output=True).returncode == 0
    assert runner.invoke(app, ["review", str(run), "-o", str(c), "--seed", "4", "--max-particles", "300"]).exit_code == 0
    assert _content(a) != _content(c)  # another thinning of the particles
    # and rerun's own comparison tells them apart: the README's claim, both ways
    assert subprocess.run([str(rerun_cli), "rrd", "compare", str(a), str(c)], env=env, capture_output=True).returncode != 0
    assert runner.invoke(app, ["review", str(run), "-o", str(c), "--every", "10"]).exit_code == 0
    assert _rows(c)[("/world/scan", False)] == 7  # scans 0, 10, ..., 60


def test_where_the_filter_lost_track_is_marked_on_its_series(run: Path, tmp_path: Path) -> None:
    import shutil

    copy = tmp_path / "run"
    shutil.copytree(run, copy)
    meta = json.loads((copy / "filter" / "meta.json").read_text())
    ll = pq.read_table(copy / "filter" / "trajectory.parquet").column("log_likelihood").to_numpy()
    lost = [int(k) for k in np.flatnonzero(np.isfinite(ll))[[3, 10]]]  # two updates, as the lost test flags them
    meta["lost_at_scans"] = lost
    (copy / "filter" / "meta.json").write_text(json.dumps(meta))
    r = runner.invoke(app, ["review", str(copy), "--json"])
    assert r.exit_code == 0, r.output
    assert json.loads(r.stdout)["counts"]["flags"]["lost"] == 2
    ch = [c for c in RrdReader(copy / "review.rrd").store().stream().filter(content="/series/log_likelihood/lost").to_chunks()
          if not c.is_static]
    assert sorted(v for c in ch for v in c.to_record_batch().column("scan").to_pylist()) == lost


def test_motion_samples_follow_the_estimate_on_the_timeline(run: Path, tmp_path: Path) -> None:
    import shutil

    copy = tmp_path / "run"
    shutil.copytree(run, copy)
    assert runner.invoke(app, ["motion", "sample", str(copy), "--particles", "500", "-q"]).exit_code == 0
    r = runner.invoke(app, ["review", str(copy), "--every", "10", "--json"])
    assert r.exit_code == 0, r.output
    c = json.loads(r.stdout)["counts"]
    assert c["motion_sample_rows"] == 7 and c["motion_samples"] == 7 * 200  # scans 0, 10, ..., 60; 200 of 500
    est = pq.read_table(copy / "filter" / "trajectory.parquet")
    ex, ey = est.column("x").to_numpy(), est.column("y").to_numpy()
    ch = [c for c in RrdReader(copy / "review.rrd").store().stream().filter(content="/world/motion/samples").to_chunks()
          if not c.is_static]
    for c in ch:
        rb = c.to_record_batch()
        for k, pts in zip(rb.column("scan").to_pylist(), rb.column("Points2D:positions").to_pylist(), strict=True):
            p = np.asarray(pts)
            # each cloud is carried onto the estimate at its scan (in the map, not the odometry frame)
            assert np.hypot(np.median(p[:, 0]) - ex[k], np.median(p[:, 1]) - ey[k]) < 0.5, k


def test_bad_input_is_exit_2(tmp_path: Path) -> None:
    r = runner.invoke(app, ["review", str(tmp_path)])
    assert r.exit_code == 2 and "not a run directory" in r.output
    r = runner.invoke(app, ["review", str(tmp_path), "--every", "0"])
    assert r.exit_code == 2 and "--every" in r.output


def _coarse_layer(path: Path) -> tuple[dict[int, np.ndarray], list[int], tuple[float, float, float, float]]:
    """world/likelihood/coarse read back: scan -> RGBA image, the scans it is cleared at, and its
    placement (translation x, y and scale x, y of pixel coordinates into the map)."""
    chunks = RrdReader(path).store().stream().filter(content="/world/likelihood/coarse").to_chunks()
    static = next(c for c in chunks if c.is_static).to_record_batch()
    fmt = static.column("Image:format").to_pylist()[0][0]
    (tx, ty, _), (sx, sy, _) = (static.column(f"Transform3D:{k}").to_pylist()[0][0] for k in ("translation", "scale"))
    images: dict[int, np.ndarray] = {}
    cleared: list[int] = []
    for c in chunks:
        rb = c.to_record_batch()
        if c.is_static:
            continue
        if "Image:buffer" in rb.schema.names:
            for k, buf in zip(rb.column("scan").to_pylist(), rb.column("Image:buffer").to_pylist(), strict=True):
                images[k] = np.asarray(buf[0], dtype=np.uint8).reshape(fmt["height"], fmt["width"], 4)
        if "Clear:is_recursive" in rb.schema.names:
            cleared += rb.column("scan").to_pylist()
    return images, sorted(cleared), (tx, ty, sx, sy)


def test_the_scan_likelihood_layer_is_at_the_kept_steps_and_peaks_at_the_estimate(run: Path, tmp_path: Path) -> None:
    out = tmp_path / "r.rrd"
    r = runner.invoke(app, ["review", str(run), "-o", str(out), "--max-particles", "50", "--json"])
    assert r.exit_code == 0, r.output
    counts = json.loads(r.stdout)["counts"]
    kept = sorted(int(k) for k in np.unique(pq.read_table(run / "filter" / "particles.parquet").column("step").to_numpy()))
    images, cleared, (tx, ty, sx, sy) = _coarse_layer(out)
    assert sorted(images) == kept and counts["likelihood_steps"] == len(kept) == 13
    assert cleared == [k + 1 for k in kept if k + 1 < 61]  # shown at its scan only, like the particles
    # 0.3 m cells over the office map's 0.05 m ones, row 0 of the picture at the map's top
    assert (sx, sy) == (pytest.approx(0.3), pytest.approx(-0.3))
    tr = pq.read_table(run / "filter" / "trajectory.parquet")
    ex, ey = tr.column("x").to_numpy(), tr.column("y").to_numpy()
    off = []
    for k, img in images.items():
        shown = img[..., 3] > 0
        assert 0 < shown.sum() < shown.size  # cells far below the best are left clear for the map
        # the heat scale runs black-red-yellow-white: the best cell is the brightest shown
        score = np.where(shown, img[..., :3].astype(int).sum(axis=-1), -1)
        v, u = np.unravel_index(int(np.argmax(score)), score.shape)
        off.append(np.hypot(tx + (u + 0.5) * sx - ex[k], ty + (v + 0.5) * sy - ey[k]))
        # and the estimate's own cell is shown: within the layer's span of the best
        ev, eu = int((ey[k] - ty) // sy), int((ex[k] - tx) // sx)
        assert shown[ev, eu], k
    # the sensor model alone finds the filter's pose again (a cell is 0.3 m; the office has look-alike rooms)
    assert np.median(off) < 0.25 and np.mean(np.asarray(off) < 0.5) >= 0.75, np.round(off, 2)
    # off: no layer
    r = runner.invoke(app, ["review", str(run), "-o", str(out), "--set", "review.likelihood=false", "--json"])
    assert r.exit_code == 0, r.output
    assert not RrdReader(out).store().stream().filter(content="/world/likelihood/coarse").to_chunks()
