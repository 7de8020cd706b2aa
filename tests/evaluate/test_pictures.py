"""RUN/evaluate/trajectories.png: what a person needs to read it is there (axes in metres, a
legend, start and end marks, the error panel with units and the convergence time), and the map's
walls, free and unknown cells are told apart."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
from matplotlib.figure import Figure
from PIL import Image
from typer.testing import CliRunner

from cli.main import app
from pipeline.maps.picture import FREE, UNKNOWN, WALL, map_rgb
from pipeline.maps.trajectory_png import trajectory_figure
from pipeline.types import GridMap
from tests.conftest import simulated_run

runner = CliRunner()


def test_walls_free_and_unknown_are_three_colours_and_row_0_is_at_the_top() -> None:
    occ = np.array([[0.0, 1.0], [np.nan, 0.5]])  # row 0 is y = 0 (the map's bottom)
    rgb = map_rgb(GridMap(occ, 1.0, (0.0, 0.0, 0.0)))
    # flipped for imshow: the top row of the picture is the map's last row
    assert tuple(rgb[0, 0]) == UNKNOWN and tuple(rgb[0, 1]) == (0.5, 0.5, 0.5)
    assert tuple(rgb[1, 0]) == FREE and tuple(rgb[1, 1]) == WALL
    assert len({FREE, WALL, UNKNOWN}) == 3


def test_the_figure_has_axes_legend_marks_and_the_error_panel() -> None:
    t = np.linspace(0, 20, 101)
    ref = np.column_stack([t * 0.1, np.sin(t / 5), np.zeros_like(t)])
    est = ref + [0.05, -0.02, 0.0]
    err = np.full(t.shape, np.hypot(0.05, 0.02))
    grid = GridMap(np.zeros((40, 60)), 0.05, (-0.5, -1.0, 0.0))
    fig = trajectory_figure(est=est, ref=ref, error=err, t=t, grid=grid, converged_at=3.0, title="ATE")
    top, bottom = fig.axes
    assert (top.get_xlabel(), top.get_ylabel()) == ("x [m]", "y [m]")
    labels = [x.get_text() for x in top.get_legend().get_texts()]
    assert labels == ["reference", "reference start", "reference end", "estimate", "estimate start", "estimate end"]
    assert top.get_aspect() == 1.0  # metres the same both ways
    assert bottom.get_ylabel() == "error [m]" and "[s]" in bottom.get_xlabel()
    assert "converged at 3.0 s" in [x.get_text() for x in bottom.get_legend().get_texts()]
    # the map's extent is the axes' data: the picture is in the map's metres
    img = top.get_images()[0]
    assert tuple(img.get_extent()) == (-0.5, -0.5 + 60 * 0.05, -1.0, -1.0 + 40 * 0.05)
    # no reference: no error panel, and the legend has only the estimate
    alone = trajectory_figure(est=est, ref=None, error=None, t=t, grid=None)
    assert len(alone.axes) == 1
    assert [x.get_text() for x in alone.axes[0].get_legend().get_texts()] == ["estimate", "estimate start", "estimate end"]


def test_evaluate_writes_the_picture_a_person_can_read(tmp_path: Path) -> None:
    run = simulated_run(tmp_path, seed=3, steps=60)
    r = runner.invoke(app, ["filter", str(run), "--init", "reference"])
    assert r.exit_code == 0, r.output
    r = runner.invoke(app, ["evaluate", str(run), "--json"])
    assert r.exit_code == 0, r.output
    rmse = json.loads(r.stdout)["ate"]["rmse"]
    png = run / "evaluate" / "trajectories.png"
    with Image.open(png) as im:
        w, h = im.size
        pixels = np.asarray(im.convert("RGB"))
    assert w >= 800 and h >= 900  # two panels at 110 dpi
    # the estimate's red is drawn (not hidden under the map or the reference)
    red = (pixels[..., 0] > 180) & (pixels[..., 1] < 90) & (pixels[..., 2] < 90)
    assert red.sum() > 200
    assert rmse < 0.2
    assert (run / "evaluate" / "report.png").stat().st_size > 5000
    assert not list((run / "evaluate").glob(".*tmp*"))


def test_a_likelihood_map_has_its_colour_bar_in_nats_and_the_poses_marked() -> None:
    from pipeline.maps.picture import likelihood_figure

    occ = np.zeros((20, 30))
    occ[0, :] = 1.0  # a wall along the bottom
    grid = GridMap(occ, 0.1, (0.0, 0.0, 0.0))
    v = np.full(occ.shape, np.nan)
    v[5:15, 5:25] = -np.arange(200, dtype=float).reshape(10, 20)  # best 0 ... worst -199
    v += 7.0  # absolute log-likelihoods: the picture shows them relative to the best
    fig = likelihood_figure(v, grid, span=60.0, best=(0.5, 0.5, 0.0), truth=(0.6, 0.5, 0.1), title="t")
    ax = fig.axes[0]
    shown = ax.get_images()[1]
    assert shown.get_clim() == (-60.0, 0.0)  # the colour bar's range is the span below the best
    assert "nats" in fig.axes[1].get_ylabel()
    data = shown.get_array()
    assert np.ma.count(data) == 61  # cells within 60 nats of the best: the rest shows the map
    assert [x.get_text() for x in ax.get_legend().get_texts()] == ["true pose", "best cell"]


def test_the_report_page_tables_the_metrics_with_their_units() -> None:
    from pipeline.maps.trajectory_png import metrics_rows, report_figure

    metrics = {
        "poses": 10, "matched": 9,
        "ate": {"rmse": 0.1234, "median": 0.1, "max": 0.5, "heading_rmse_deg": 1.5, "heading_max_deg": 4.0},
        "rpe": {"delta": 1.0, "unit": "m", "pairs": 3, "rmse": 0.05},
        "convergence": {"within_m": 0.3, "within_heading_deg": 10.0, "converged": True, "time_to_converge_s": 2.5,
                        "fraction_converged": 0.9},
        "nees": 3.2, "nees_detail": {"median": 2.9, "singular_covariances": 2},
        "beam_agreement": {"within_m": 0.1, "share": 0.876},
    }
    rows = dict(metrics_rows(metrics))
    assert rows["poses (matched to the reference)"] == "10 (9)"
    assert rows["ATE RMSE / median / max"] == "0.123 / 0.100 / 0.500 m"
    assert rows["converged (within 0.3 m, 10 deg)"] == "yes, after 2.5 s"
    assert rows["share of the time within bounds"] == "90.0%"
    assert rows["NEES mean / median (3 is consistent)"] == "3.20 / 2.90; 2 singular left out"
    table = report_figure(metrics).axes[0].tables[0]
    texts = {c.get_text().get_text() for c in table.get_celld().values()}
    assert {"metric", "value", "0.123 / 0.100 / 0.500 m", "0.876"} <= texts
    # no reference: only what there is
    assert [r[0] for r in metrics_rows({"poses": 5, "ate": None, "beam_agreement": {"share": 0.5}})] == [
        "poses (matched to the reference)", "beam agreement (endpoints within 0.1 m of a wall)"]


def _png(path: Path) -> np.ndarray:
    with Image.open(path) as im:
        return np.asarray(im.convert("RGB"))


def _not_blank(pixels: np.ndarray, path: Path) -> None:
    colours = np.unique(pixels.reshape(-1, 3), axis=0).shape[0]
    not_white = (pixels < 250).any(axis=-1).mean()
    assert colours >= 2 and not_white > 0.02, (path, colours, not_white)


def _data_axes_are_drawn(fig: Figure, path: Path) -> None:
    """Every axes that is not a colour bar holds a non-empty image, a line with finite points, or a table."""
    bars = {im.colorbar.ax for ax in fig.axes for im in ax.get_images() if im.colorbar is not None}
    for ax in fig.axes:
        if ax in bars:
            continue
        lines = [ln for ln in ax.get_lines() if np.isfinite(np.asarray(ln.get_xydata(), dtype=float)).all(axis=1).any()]
        images = [im for im in ax.get_images() if np.asarray(im.get_array()).size]
        assert lines or images or ax.tables, (path, ax.get_title())
        if ax.axison:
            # the axes say what they measure, with a unit
            assert ax.get_xlabel().endswith("]") and ax.get_ylabel().endswith("]"), (path, ax.get_xlabel(), ax.get_ylabel())


def test_every_picture_of_the_demo_run_is_readable(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The demo (on a short log) and `bayeslog likelihood` on its run: every PNG, and the figure
    behind each one (caught as it is saved): its size, that each axes shows data, the legends'
    entries, the colour bars' ranges against the data, units on the axes."""
    import pipeline.maps.picture as picture
    import pipeline.stages.likelihood as likelihood_stage
    from pipeline.stages.demo import run_demo
    from pipeline.stages.map import run_map

    saved: dict[str, Figure] = {}
    real = picture.save_figure

    def spy(fig: Figure, path: Path) -> None:
        saved[path.name] = fig
        real(fig, path)

    monkeypatch.setattr(picture, "save_figure", spy)
    monkeypatch.setattr(likelihood_stage, "save_figure", spy)
    run_demo(tmp_path, steps=60)
    run = tmp_path / "run"
    likelihood_stage.likelihood_maps(run, scans=[0], model="field", headings=36, max_beams=30)  # the beam table: 3 s more
    pngs = sorted(p.relative_to(run).as_posix() for p in run.rglob("*.png"))
    assert pngs == ["evaluate/report.png", "evaluate/trajectories.png", "likelihood/field.png",
                    "likelihood/scan_00000.png", "map/map.png"]
    assert sorted(saved) == ["field.png", "report.png", "scan_00000.png", "trajectories.png"]

    for rel in pngs:
        pixels = _png(run / rel)
        _not_blank(pixels, run / rel)
        name = rel.split("/")[-1]
        if name in saved:
            fig = saved[name]
            w, h = fig.get_size_inches() * fig.dpi
            # the figure's size at its dpi (Agg truncates to whole pixels)
            assert abs(pixels.shape[0] - h) < 1 and abs(pixels.shape[1] - w) < 1 and w >= 800, (rel, pixels.shape, w, h)
            _data_axes_are_drawn(fig, run / rel)

    # map.png: one pixel a cell, the map's own colours (walls, free; the office map has no unknown)
    grid = run_map(run)
    pixels = _png(run / "map" / "map.png")
    assert pixels.shape[:2] == (grid.height, grid.width)
    assert np.array_equal(pixels, np.round(map_rgb(grid) * 255).astype(np.uint8))
    assert {tuple(c) for c in np.unique(pixels.reshape(-1, 3), axis=0)} >= {(0, 0, 0), (255, 255, 255)}

    # trajectories.png: the estimate over the reference, the whole run in each, starts and ends, the error panel
    top, bottom = saved["trajectories.png"].axes
    assert [t.get_text() for t in top.get_legend().get_texts()] == [
        "reference", "reference start", "reference end", "estimate", "estimate start", "estimate end"]
    n = pq.read_table(run / "filter" / "trajectory.parquet").num_rows
    by_label = {ln.get_label(): ln for ln in top.get_lines()}
    assert len(by_label["estimate"].get_xdata()) == len(by_label["reference"].get_xdata()) == n == 61
    metrics = json.loads((run / "evaluate" / "metrics.json").read_text())
    conv = metrics["convergence"]["time_to_converge_s"]
    assert [t.get_text() for t in bottom.get_legend().get_texts()] == ["translation error", f"converged at {conv:.1f} s"]
    err = bottom.get_lines()[0].get_ydata()
    assert np.nanmax(err) == pytest.approx(metrics["ate"]["max"], rel=1e-6)  # the panel is the metric's data

    # report.png: a row a metric, each value with its unit
    from pipeline.maps.trajectory_png import metrics_rows

    cells = {c.get_text().get_text() for c in saved["report.png"].axes[0].tables[0].get_celld().values()}
    rows = metrics_rows(metrics)
    assert len(rows) >= 6 and {s for r in rows for s in r} <= cells
    assert any(v.endswith(" m") for _, v in rows) and any(v.endswith(" deg") for _, v in rows)

    # the likelihood pictures: the colour bar's range is the data's, in nats
    from pipeline.maps.grid import free_mask

    field = np.load(run / "likelihood" / "field.npy").astype(float)
    for name, npy, span, legend in (("field.png", None, None, None),
                                    ("scan_00000.png", "scan_00000.npy", 60.0, ["true pose", "best cell"])):
        fig = saved[name]
        ax = fig.axes[0]
        shown = ax.get_images()[1]
        bar = shown.colorbar
        assert bar is not None and "[nats]" in bar.ax.get_ylabel()
        values = np.asarray(np.ma.filled(shown.get_array().astype(float), np.nan))
        if npy is None:
            # the field as it is (log p, not relative), over the free cells only, row 0 at the top
            free = free_mask(grid)
            assert np.array_equal(np.isfinite(values[::-1]), free)
            assert np.allclose(values[::-1][free], field[free], rtol=1e-6)
            expected = (float(field[free].min()), float(field[free].max()))
        else:
            raw = np.load(run / "likelihood" / npy).astype(float)
            rel = raw - np.nanmax(raw)  # relative to the best cell, down to the span
            expected = (max(float(np.nanmin(rel)), -span), 0.0)
            assert np.nanmax(values) == 0.0 and np.nanmin(values) >= expected[0]
        assert shown.get_clim() == pytest.approx(expected)
        assert bar.ax.get_ylim() == pytest.approx(expected)
        got = ax.get_legend()
        assert ([t.get_text() for t in got.get_texts()] if got else None) == legend
