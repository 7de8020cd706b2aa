"""The simulator: the shipped map, a path in free space, truth through the writers, config."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from cli.main import app
from pipeline.maps.draw import office_floor
from pipeline.maps.grid import free_mask, world_to_cell
from pipeline.maps.mapserver import load_map_server
from pipeline.sensors.params import BeamParams
from pipeline.simulate import sample_beam_readings, simulate_log
from pipeline.stages.ingest import ingest
from pipeline.stages.simulate import OFFICE_MAP
from pipeline.store import load_ingest

runner = CliRunner()


def test_shipped_map_is_the_drawn_one() -> None:
    np.testing.assert_array_equal(load_map_server(OFFICE_MAP).occupancy, office_floor().occupancy)


def test_path_stays_in_free_space_and_visits_the_map() -> None:
    g = office_floor()
    d = simulate_log(g, np.random.default_rng(1), steps=400)
    assert d.reference is not None
    r, c = world_to_cell(g, d.reference.xyt[:, :2])
    assert free_mask(g)[r, c].all()
    span = np.ptp(d.reference.xyt[:, :2], axis=0)
    assert span[0] > 0.5 * 16.0 and span[1] > 0.4 * 12.0


def test_beam_readings_follow_the_mixture() -> None:
    p = BeamParams(z_hit=0.6, z_short=0.2, z_max=0.1, z_rand=0.1, sigma_hit=0.1, lambda_short=1.0)
    z = sample_beam_readings(np.full(200_000, 4.0), 8.0, p, np.random.default_rng(0)).astype(float)
    assert (z == 8.0).mean() == pytest.approx(0.1 + 0.1 * 0.0, abs=0.005)
    near = np.abs(z - 4.0) < 0.3
    assert near.mean() == pytest.approx(0.6 + 0.2 * 0.0 + 0.1 * 0.6 / 8 + 0.2 * 0.08, abs=0.02)
    assert (z < 4.0 - 0.3).mean() > 0.15  # the short readings sit in front of the obstacle


def test_simulated_log_ingests_with_the_truth_as_reference(tmp_path: Path) -> None:
    r = runner.invoke(
        app,
        [
            "simulate",
            str(OFFICE_MAP),
            "-o",
            str(tmp_path / "s.bag"),
            "--seed",
            "2",
            "--steps",
            "50",
            "--json",
        ],
    )
    assert r.exit_code == 0, r.output
    assert json.loads(r.stdout)["scans"] == 51
    ingest(tmp_path / "s.bag", tmp_path / "run")
    back = load_ingest(tmp_path / "run")
    truth = simulate_log(load_map_server(OFFICE_MAP), np.random.default_rng(2), steps=50)
    assert back.reference is not None and truth.reference is not None
    np.testing.assert_allclose(back.reference.xyt, truth.reference.xyt, atol=1e-9)
    assert (tmp_path / "run" / "map" / "map.yaml").exists()


def test_bad_sensor_settings_exit_2(tmp_path: Path) -> None:
    r = runner.invoke(
        app, ["simulate", str(OFFICE_MAP), "-o", str(tmp_path / "s.mcap"), "--set", "sensor.z_hit=0.5"]
    )
    assert r.exit_code == 2 and "must sum to 1" in r.stderr
    r = runner.invoke(
        app, ["simulate", str(OFFICE_MAP), "-o", str(tmp_path / "s.mcap"), "--set", "sensor.sigma=1"]
    )
    assert r.exit_code == 2 and "sensor.sigma: unknown key" in r.stderr
    assert not (tmp_path / "s.mcap").exists()


def test_sensor_fit_finds_the_simulated_parameters(tmp_path: Path) -> None:
    sets = [
        "sensor.z_hit=0.7",
        "sensor.z_short=0.12",
        "sensor.z_max=0.08",
        "sensor.z_rand=0.1",
        "sensor.sigma_hit=0.1",
    ]
    args = ["simulate", str(OFFICE_MAP), "-o", str(tmp_path / "s.mcap"), "--seed", "3", "--steps", "300"]
    assert runner.invoke(app, args + [a for s in sets for a in ("--set", s)]).exit_code == 0
    ingest(tmp_path / "s.mcap", tmp_path / "run")
    r = runner.invoke(app, ["sensor", "fit", str(tmp_path / "run"), "--json"])
    assert r.exit_code == 0, r.output
    got = json.loads(r.stdout)["sensor"]
    for k, v in {"z_hit": 0.7, "z_short": 0.12, "z_max": 0.08, "z_rand": 0.1}.items():
        assert got[k] == pytest.approx(v, abs=0.02), k
    assert got["sigma_hit"] == pytest.approx(0.1, rel=0.1)
    # The fitted section is a config the simulator reads back.
    params = tmp_path / "run" / "sensor" / "params.toml"
    assert (
        "[sensor]" in params.read_text()
        and "z_hit" in (tmp_path / "run" / "sensor" / "nav2_amcl.yaml").read_text()
    )
    r = runner.invoke(
        app,
        [
            "simulate",
            str(OFFICE_MAP),
            "-o",
            str(tmp_path / "again.mcap"),
            "--steps",
            "20",
            "--config",
            str(params),
            "--json",
        ],
    )
    assert r.exit_code == 0, r.output
    assert json.loads(r.stdout)["sensor"]["z_hit"] == pytest.approx(got["z_hit"])


def test_sensor_fit_needs_a_map_and_poses(tmp_path: Path) -> None:
    from pipeline.sources.synthetic import box_room_log
    from pipeline.stages.convert import write_log

    write_log(box_room_log(np.random.default_rng(0), n_scans=20), tmp_path / "b.mcap", "mcap")
    ingest(tmp_path / "b.mcap", tmp_path / "run")
    r = runner.invoke(app, ["sensor", "fit", str(tmp_path / "run")])
    assert r.exit_code == 2 and "map.yaml: no such map file" in r.stderr
