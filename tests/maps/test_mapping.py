"""Mapping with known poses: a simulated map rebuilt, the CSAIL building from corrected poses."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from typer.testing import CliRunner

from cli.main import app
from pipeline.maps.draw import office_floor
from pipeline.maps.grid import occupied_mask, world_to_cell
from pipeline.maps.mapping import build_map
from pipeline.maps.raycast import RayCaster
from tests.conftest import dataset

runner = CliRunner()


def test_rebuilds_a_known_map_from_exact_scans() -> None:
    g = office_floor(resolution=0.1)
    rng = np.random.default_rng(0)
    free = np.argwhere(g.occupancy == 0)
    cells = free[rng.integers(0, len(free), 300)]
    poses = np.column_stack(
        [(cells[:, 1] + 0.5) * 0.1, (cells[:, 0] + 0.5) * 0.1, rng.uniform(-np.pi, np.pi, 300)]
    )
    angles = np.linspace(-np.pi, np.pi, 360, endpoint=False)
    ranges = RayCaster.build(g).cast_scan(poses, angles, max_range=8.0)
    built = build_map(poses, ranges, angles, range_max=8.0, resolution=0.1)
    # Every wall cell the scans saw is occupied in the built map, and no free cell is.
    occ = occupied_mask(built)
    walls = np.argwhere(g.occupancy == 1)
    xy = np.column_stack([(walls[:, 1] + 0.5) * 0.1, (walls[:, 0] + 0.5) * 0.1])
    r, c = world_to_cell(built, xy)
    seen = np.isfinite(built.occupancy[r, c])
    assert occ[r, c][seen].mean() > 0.9
    fr = np.column_stack([(free[:, 1] + 0.5) * 0.1, (free[:, 0] + 0.5) * 0.1])
    r, c = world_to_cell(built, fr)
    assert occ[r, c].mean() < 0.01


def test_csail_building_from_corrected_poses(tmp_path: Path) -> None:
    assert (
        runner.invoke(
            app,
            [
                "ingest",
                str(dataset("mit-csail/csail.log")),
                "-o",
                str(tmp_path / "run"),
                "--reference-from-laser",
                "-q",
            ],
        ).exit_code
        == 0
    )
    r = runner.invoke(app, ["map", "build", str(tmp_path / "run"), "--poses", "reference", "--json"])
    assert r.exit_code == 0, r.output
    corrected = json.loads(r.stdout)["endpoint_agreement"]
    # The same building from the raw odometry of the same robot: the walls smear.
    assert (
        runner.invoke(
            app, ["ingest", str(dataset("mit-csail/mit-csail.clf")), "-o", str(tmp_path / "raw"), "-q"]
        ).exit_code
        == 0
    )
    r = runner.invoke(app, ["map", "build", str(tmp_path / "raw"), "--poses", "odometry", "--json"])
    raw = json.loads(r.stdout)["endpoint_agreement"]
    # Measured: 0.815 corrected against 0.33 raw.
    assert corrected > 0.75 and raw < 0.5
    assert (tmp_path / "run" / "map" / "map.pgm").exists()


def test_radish_corrected_logs_build_clean_maps(tmp_path: Path) -> None:
    for name in ("intel", "aces"):
        run = tmp_path / name
        assert (
            runner.invoke(
                app,
                ["ingest", str(dataset(f"radish-corrected/{name}-corrected.log.gz")), "-o", str(run), "-q"],
            ).exit_code
            == 0
        )
        r = runner.invoke(app, ["map", "build", str(run), "--json"])
        assert r.exit_code == 0 and json.loads(r.stdout)["endpoint_agreement"] > 0.85  # measured 0.92 / 0.87
