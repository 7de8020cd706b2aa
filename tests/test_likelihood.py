"""Likelihood maps: where a simulated scan could have been taken."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from cli.main import app
from pipeline.maps.draw import office_floor
from pipeline.simulate import simulate_log
from pipeline.stages.convert import write_log
from pipeline.stages.ingest import ingest

runner = CliRunner()


@pytest.mark.slow
def test_the_true_pose_is_at_the_maximum(tmp_path: Path) -> None:
    g = office_floor(resolution=0.1)
    write_log(simulate_log(g, np.random.default_rng(5), steps=200), tmp_path / "s.mcap", "mcap")
    ingest(tmp_path / "s.mcap", tmp_path / "run")
    scans = [a for i in range(10, 200, 20) for a in ("--scan", str(i))]
    # The beam model: every one of 10 scans has its true pose within two cells of the maximum.
    r = runner.invoke(
        app, ["likelihood", str(tmp_path / "run"), "--model", "beam", "--max-beams", "60", "--json", *scans]
    )
    assert r.exit_code == 0, r.output
    errors = np.array([s["error_m"] for s in json.loads(r.stdout)["scans"]])
    assert (errors <= 2 * g.resolution).all(), errors
    # The likelihood field, blind to what lies between laser and endpoint, confuses rooms that
    # look alike: measured, 8 of the 10 within two cells, the other two over 10 m away.
    r = runner.invoke(
        app, ["likelihood", str(tmp_path / "run"), "--model", "likelihood_field", "--max-beams", "120", "--json", *scans]
    )
    assert r.exit_code == 0, r.output
    errors = np.array([s["error_m"] for s in json.loads(r.stdout)["scans"]])
    assert (errors <= 2 * g.resolution).sum() >= 8
    # No model named: the beam model, as its range table fits, and the command says why.
    r = runner.invoke(app, ["likelihood", str(tmp_path / "run"), "--max-beams", "60", "--json", "--scan", "10"])
    assert r.exit_code == 0, r.output
    meta = json.loads(r.stdout)
    assert meta["model"] == "beam" and "range table fits" in meta["model_why"]
    assert "likelihood with the beam model" in r.stderr
    assert meta["scans"][0]["error_m"] <= 2 * g.resolution
    folder = tmp_path / "run" / "likelihood"
    lmap = np.load(folder / "scan_00010.npy")
    assert lmap.shape == g.occupancy.shape and np.isnan(lmap[g.occupancy == 1]).all()
    assert (folder / "scan_00010.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    field = np.load(folder / "field.npy")
    assert field.shape == g.occupancy.shape and field[g.occupancy == 1].max() == field.max()


def test_bad_scan_index_exits_2(tmp_path: Path) -> None:
    write_log(
        simulate_log(office_floor(resolution=0.1), np.random.default_rng(0), steps=10),
        tmp_path / "s.mcap",
        "mcap",
    )
    ingest(tmp_path / "s.mcap", tmp_path / "run")
    r = runner.invoke(app, ["likelihood", str(tmp_path / "run"), "--scan", "99"])
    assert r.exit_code == 2 and "--scan 99: the run has scans 0..10" in r.stderr
    assert not (tmp_path / "run" / "likelihood").exists()


def test_the_field_scores_headings_in_batches_as_it_would_one_at_a_time_and_the_coarse_grid_is_placed(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    import pipeline.stages.likelihood as lk
    from pipeline.maps.grid import cell_centres, free_mask
    from pipeline.sensors.likelihood_field import LikelihoodField
    from pipeline.sensors.params import FieldParams

    g = office_floor(resolution=0.1)
    d = simulate_log(g, np.random.default_rng(2), steps=5)
    field = LikelihoodField.build(g, FieldParams(), z_max=d.scans.range_max)
    kw = {"model": "field", "headings": 12, "max_beams": 40, "field": field}
    batched, info = lk.scan_likelihood(g, d.scans, 3, **kw)
    monkeypatch.setattr(lk, "FIELD_POSES_PER_CALL", 1)  # one heading a call
    single, info1 = lk.scan_likelihood(g, d.scans, 3, **kw)
    assert np.array_equal(batched, single, equal_nan=True) and info == info1
    # the coarse grid: 3 x 3 blocks scored at their middle cell, cropped to those with a free one
    free = free_mask(g)
    mask, coarse, window = lk.coarse_grid(g, free, 3)
    assert coarse.resolution == pytest.approx(0.3) and mask.sum() == free[1::3, 1::3].sum()
    values, _ = lk.coarse_scan_likelihood(g, d.scans, 3, field, mask, window, headings=12, max_beams=40, weight=0.5)
    assert values.shape == coarse.occupancy.shape
    full, _ = lk.scan_likelihood(g, d.scans, 3, model="field", headings=12, max_beams=40, field=field, free_cells=mask)
    assert np.allclose(values, 0.5 * full[window], equal_nan=True)
    # each coarse cell holds the map cell at its middle: same place in the world, within a map cell
    r, c = np.argwhere(np.isfinite(values))[0]
    fine_r, fine_c = np.arange(g.height)[window[0]][r], np.arange(g.width)[window[1]][c]
    assert np.allclose(cell_centres(coarse, r, c), cell_centres(g, fine_r, fine_c), atol=0.1)


def test_the_users_sensor_keys_win_over_the_runs_fit(tmp_path: Path) -> None:
    """RUN/sensor/params.toml (what `sensor fit` wrote) scores the maps unless the user's own
    --set says otherwise (it was ignored whenever the file existed); the map of the field shows it."""
    write_log(simulate_log(office_floor(resolution=0.1), np.random.default_rng(0), steps=10), tmp_path / "s.mcap", "mcap")
    run = tmp_path / "run"
    ingest(tmp_path / "s.mcap", run)
    (run / "sensor").mkdir()
    (run / "sensor" / "params.toml").write_text("[sensor]\nfield_sigma_hit = 0.05\nfield_z_hit = 0.8\nfield_z_rand = 0.2\n")
    fields = {}
    for name, extra in (("fitted", []), ("set", ["--set", "sensor.field_sigma_hit=0.3"])):
        r = runner.invoke(app, ["likelihood", str(run), "--model", "likelihood_field", "--json", *extra])
        assert r.exit_code == 0, r.output
        fields[name] = (json.loads(r.stdout)["sensor"], np.load(run / "likelihood" / "field.npy"))
    assert fields["fitted"][0] == pytest.approx({"z_hit": 0.8, "z_rand": 0.2, "sigma_hit": 0.05, "max_dist": 2.0})
    assert fields["set"][0] == pytest.approx({"z_hit": 0.8, "z_rand": 0.2, "sigma_hit": 0.3, "max_dist": 2.0})
    # on a wall: log(0.8 * 2 N(0; 0, sigma) + 0.2 / 2): the sharper sigma scores it higher
    top = {k: float(np.nanmax(v[1])) for k, v in fields.items()}
    for k, sigma in (("fitted", 0.05), ("set", 0.3)):
        assert top[k] == pytest.approx(np.log(0.8 * 2 / (sigma * np.sqrt(2 * np.pi)) + 0.1), abs=1e-4)
