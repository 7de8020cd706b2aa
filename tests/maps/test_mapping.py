"""Mapping with known poses: a simulated map rebuilt, the CSAIL building from corrected poses."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from typer.testing import CliRunner

from cli.main import app
from pipeline.maps.draw import office_floor
from pipeline.maps.grid import occupied_mask, world_to_cell
from pipeline.maps.mapping import (
    RESTORE_BELOW,
    build_map,
    range_noise,
    scan_agreement,
    unexplained_scans,
)
from pipeline.maps.raycast import RayCaster
from pipeline.types import GridMap
from tests.conftest import dataset

runner = CliRunner()


def _state(grid: GridMap, xs: np.ndarray, y: float) -> list[str]:
    """'occ' (p >= 0.65), 'free' (p < 0.5: free evidence outweighs occupied), '?' or 'unknown'
    of the cells holding the points (x, y) for x in xs."""
    r, c = world_to_cell(grid, np.column_stack([xs, np.full(len(xs), y)]))
    p = grid.occupancy[r, c]
    return ["unknown" if np.isnan(v) else "occ" if v >= 0.65 else "free" if v < 0.5 else "?" for v in p]


def test_one_beam_onto_a_wall_marks_the_band_and_clears_before_it() -> None:
    # Cells of 0.1 m; the robot at the centre of a cell, one beam along +x returning at 1.0 m:
    # the endpoint x = 1.05 is the centre of its cell. Band sigma = 0.15 m: the cells whose
    # centres are within 0.15 m of it (x = 0.95, 1.05, 1.15) are occupied, x = 0.85 and 1.25
    # are not; free evidence only for cells the beam leaves more than 2 sigma = 0.3 m before
    # the return (x <= 0.75 from the origin at 0.05: the cells centred 0.05 .. 0.65).
    # (margin 0.95 m plus the band's two cells puts the grid's cell edges on multiples of 0.1 m.)
    g = build_map(np.array([[0.05, 0.05, 0.0]]), np.array([[1.0]]), np.array([0.0]),
                  range_max=8.0, resolution=0.1, hit_band=0.15, margin=0.95)
    xs = np.round(np.arange(0.05, 1.4, 0.1), 2)
    got = dict(zip(xs.tolist(), _state(g, xs, 0.05), strict=True))
    assert [x for x, v in got.items() if v == "occ"] == [0.95, 1.05, 1.15]
    assert [x for x, v in got.items() if v == "free"] == [0.05, 0.15, 0.25, 0.35, 0.45, 0.55, 0.65]
    assert got[0.75] == got[0.85] == got[1.25] == "unknown"
    # the rows beside the beam are untouched
    assert set(_state(g, xs, 0.15)) == {"unknown"}
    # A band under half a cell is the endpoint's cell alone, and the beam clears up to it.
    g = build_map(np.array([[0.05, 0.05, 0.0]]), np.array([[1.0]]), np.array([0.0]),
                  range_max=8.0, resolution=0.1, hit_band=0.01, margin=0.95)
    got = dict(zip(xs.tolist(), _state(g, xs, 0.05), strict=True))
    assert [x for x, v in got.items() if v == "occ"] == [1.05]
    assert all(got[x] == "free" for x in xs if x < 0.95)
    # A beam with no return (max range) clears up to clear_range and marks nothing.
    g = build_map(np.array([[0.05, 0.05, 0.0]]), np.array([[8.0]]), np.array([0.0]),
                  range_max=8.0, resolution=0.1, hit_band=0.15, clear_range=1.0, margin=0.95)
    st = _state(g, xs, 0.05)
    assert "occ" not in st and st[:10] == ["free"] * 10


def _grazing_scans() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A wall whose face is the line y = 0.02 (inside the row of cells y in [0, 0.05)):
    three scans look straight at it from 0.5 m away, one scan looks along it from
    (0, 0.52), its beams meeting the wall 2.8 to 8 m away at incidences of 10 to 3.6 deg."""
    face = 0.02
    poses, rows = [], []
    steep = np.radians(np.linspace(-135, -45, 361))  # 0.25 deg apart
    graze = np.radians(np.linspace(-10, -3.6, 361))
    angles = np.concatenate([steep, graze])
    for x in (2.0, 4.5, 7.0):
        poses.append([x, face + 0.5, 0.0])
        r = 0.5 / np.abs(np.sin(steep))
        rows.append(np.concatenate([r, np.full(graze.size, np.nan)]))  # NaN: no such beam
    poses.append([0.0, face + 0.5, 0.0])
    rows.append(np.concatenate([np.full(steep.size, np.nan), 0.5 / np.abs(np.sin(graze))]))
    return np.array(poses), np.array(rows), angles


def test_grazing_beams_do_not_erase_the_wall_they_run_along() -> None:
    poses, ranges, angles = _grazing_scans()
    xs = np.arange(3.0, 7.0, 0.05) + 0.025  # the wall cells that both kinds of scans reach
    # (margin: the grid's rows are then [0, 0.05), [0.05, 0.1), ...; the face inside the first)
    g = build_map(poses, ranges, angles, range_max=20.0, resolution=0.05, hit_band=0.01, margin=0.97)
    st = _state(g, xs, 0.02)
    assert st.count("occ") == len(xs), st
    # and the row of cells right in front of it (y in [0.05, 0.1)) is free: the wall stays thin.
    assert _state(g, xs, 0.07).count("free") == len(xs)
    # Without the correction for incidence (free evidence stopping 2 sigma before every
    # endpoint, whatever the angle) the grazing beams clear most of that wall.
    g = build_map(poses, ranges, angles, range_max=20.0, resolution=0.05, hit_band=0.01, margin=0.97,
                  max_grazing=1.0)
    assert _state(g, xs, 0.02).count("occ") < 0.5 * len(xs)


def test_range_noise_is_measured_from_neighbouring_beams() -> None:
    rng = np.random.default_rng(1)
    angles = np.radians(np.linspace(-60, 60, 241))
    true = 3.0 / np.cos(angles)  # a flat wall 3 m ahead
    for sigma in (0.01, 0.05, 0.2):
        r = true + sigma * rng.standard_normal((200, angles.size))
        # stray readings (5 %) and max-range gaps do not count
        stray = rng.random(r.shape) < 0.05
        r[stray] = rng.uniform(0.1, 3.0, stray.sum())
        r[rng.random(r.shape) < 0.05] = 30.0
        got = range_noise(r, range_min=0.0, range_max=30.0)
        assert abs(got - sigma) < 0.15 * sigma, (sigma, got)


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
    # No free cell away from the walls is occupied. The band (half a cell here, the least) also
    # marks the cells a beam clips just before its endpoint: some free cells next to a wall
    # (measured: 9.8 % of all free cells; the endpoint-only mapper had none).
    from scipy import ndimage

    near_wall = ndimage.binary_dilation(g.occupancy == 1, structure=np.ones((3, 3), bool))
    for cells, limit in ((free[~near_wall[free[:, 0], free[:, 1]]], 0.001), (free, 0.12)):
        fr = np.column_stack([(cells[:, 1] + 0.5) * 0.1, (cells[:, 0] + 0.5) * 0.1])
        r, c = world_to_cell(built, fr)
        assert occ[r, c].mean() < limit


def test_a_noisy_log_gets_a_band_from_its_scans_and_a_warning_when_the_map_cannot_explain_them(
    tmp_path: Path,
) -> None:
    from pipeline.config import parse_set
    from pipeline.stages.run import run_pipeline
    from pipeline.stages.simulate import OFFICE_MAP, simulate

    log = tmp_path / "noisy.mcap"
    simulate(OFFICE_MAP, log, format="mcap", seed=2, steps=120, overrides=["sensor.sigma_hit=0.2"])
    run = tmp_path / "run"
    assert runner.invoke(app, ["ingest", str(log), "-o", str(run), "-q"]).exit_code == 0
    # Defaults: the band is measured from the scans (about 0.2 m) and the map explains them.
    r = runner.invoke(app, ["map", "build", str(run), "--json"])
    assert r.exit_code == 0, r.output
    meta = json.loads(r.stdout)
    assert 0.15 < meta["hit_band"] < 0.35 and meta["hit_band_from"] == "scans"
    assert meta["endpoint_agreement"] > 0.85 and meta["warnings"] == []
    assert "warning" not in r.stderr
    # A band of 2.5 cm (half a cell) on 0.2 m noise: the map does not explain the scans, and says so.
    r = runner.invoke(app, ["map", "build", str(run), "--set", "map.hit_band=0.025"])
    assert r.exit_code == 0, r.output
    meta = json.loads((run / "map" / "meta.json").read_text())
    assert meta["hit_band"] == 0.025 and meta["endpoint_agreement"] < 0.8
    assert len(meta["warnings"]) == 1 and "map.hit_band" in meta["warnings"][0]
    lines = [ln for ln in r.stderr.splitlines() if "warning" in ln]
    assert len(lines) == 1 and lines[0].startswith("bayeslog: warning: ") and "explains only" in lines[0]
    # bayeslog run builds the map on its way and passes the warning on (every time it runs).
    conf = ["map.source=build", "map.hit_band=0.025", "review.enabled=false", "filter.init=reference",
            "filter.max_particles=200", "filter.min_particles=100", "sensor.max_beams=30"]
    summary = run_pipeline(log, tmp_path / "full", user=parse_set(conf))
    # (the filter's own warnings, on this map that explains little, come after the map's)
    assert sum("explains only" in w for w in summary["warnings"]) == 1 and "explains only" in summary["warnings"][0]
    again = run_pipeline(log, tmp_path / "full", user=parse_set(conf))
    assert "map" in again["skipped"] and again["warnings"] == summary["warnings"]
    ok = run_pipeline(log, tmp_path / "full", user=parse_set([c for c in conf if "hit_band" not in c]))
    assert "map" in ok["ran"] and ok["warnings"] == []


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
    meta = json.loads(r.stdout)
    corrected = meta["endpoint_agreement"]
    # Issue 11's targets: >= 95 % of the endpoints within 0.2 m of an occupied cell (measured
    # 0.961; 0.869 with the endpoint-only mapper), with occupied cells <= 5 % of the known ones
    # (measured 4.5 %: walls one or two cells thick, not a band smeared over everything).
    c = meta["counts"]
    known = c["width"] * c["height"] - c["unknown"]
    assert meta["endpoint_agreement_within_m"] == 0.2
    assert corrected >= 0.95, corrected
    assert c["occupied"] <= 0.05 * known, c["occupied"] / known
    assert meta["warnings"] == []
    # The same building from the raw odometry of the same robot: the walls smear.
    assert (
        runner.invoke(
            app, ["ingest", str(dataset("mit-csail/mit-csail.clf")), "-o", str(tmp_path / "raw"), "-q"]
        ).exit_code
        == 0
    )
    r = runner.invoke(app, ["map", "build", str(tmp_path / "raw"), "--poses", "odometry", "--json"])
    raw = json.loads(r.stdout)
    # and the map stage says so
    assert raw["endpoint_agreement"] < 0.6 and len(raw["warnings"]) == 1
    assert "bayeslog: warning: the map built from odometry poses explains only" in r.stderr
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
        assert r.exit_code == 0 and json.loads(r.stdout)["endpoint_agreement"] > 0.85  # within 0.2 m (0.92 / 0.87 within 0.1 m, endpoint-only mapper)


def _door_scans() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Two visits to one place: first 10 scans see a door shut (a wall at x = 3), then 40 see
    it open (the wall behind it at x = 5); beams over +-20 deg."""
    angles = np.radians(np.linspace(-20, 20, 81))
    ys = np.linspace(0.0, 1.0, 10)
    shut = [(np.array([1.0, y, 0.0]), 2.0 / np.cos(angles)) for y in ys]
    opened = [(np.array([1.0, y, 0.0]), 4.0 / np.cos(angles)) for y in np.tile(ys, 4)]
    poses, ranges = zip(*(shut + opened), strict=True)
    return np.array(poses), np.array(ranges), angles


def test_a_wall_one_visit_saw_is_restored_when_later_visits_erase_it() -> None:
    poses, ranges, angles = _door_scans()
    door = np.full(5, 3.0), np.linspace(0.2, 0.8, 5)  # cell centres on the shut door (edges at 0.025 + k 0.05)
    kw = dict(range_max=20.0, resolution=0.05, hit_band=0.01, margin=0.975)
    plain = build_map(poses, ranges, angles, restore_below=0.0, **kw)
    # The 40 beams through each door cell outweigh the 10 hits: the plain sum erases it, and the
    # scans of the first visit find hardly any wall where they hit one.
    assert all(_state(plain, np.array([x]), y) == ["free"] for x, y in zip(*door, strict=True))
    share = scan_agreement(plain, poses, ranges, angles, range_max=20.0)
    assert share[:10].max() < 0.2 and share[10:].min() > 0.9
    flagged = unexplained_scans(plain, poses, ranges, angles, range_max=20.0)
    assert flagged.tolist() == [True] * 10 + [False] * 40
    restored = np.zeros(len(poses), dtype=bool)
    grid = build_map(poses, ranges, angles, restored=restored, **kw)
    assert restored.tolist() == flagged.tolist()
    assert all(_state(grid, np.array([x]), y) == ["occ"] for x, y in zip(*door, strict=True))
    share = scan_agreement(grid, poses, ranges, angles, range_max=20.0)
    assert share.min() > 0.9  # both visits explained now
    # the far wall stays, and the floor before the door stays free
    assert _state(grid, np.array([5.0]), 0.5) == ["occ"]
    assert _state(grid, np.array([2.0]), 0.5) == ["free"]
    # the restored scans are those of stretches of RESTORE_MIN_SCANS or more: 9 alone are not
    few = np.zeros(len(poses) - 1, dtype=bool)
    short = build_map(poses[1:], ranges[1:], angles, restored=few, **kw)
    assert not few.any() and _state(short, np.array([3.0]), 0.5) == ["free"]


def test_restore_below_default_is_the_config_default() -> None:
    from pipeline.config import defaults

    assert defaults()["map"]["restore_below"] == RESTORE_BELOW


def test_freiburg_room_keeps_its_walls(tmp_path: Path) -> None:
    # Freiburg 079, scans 1130-1240: the robot in a room whose walls the beams of the next
    # visit (scans 1245-1400) cross. Measured at the log's own poses, within 0.1 m of a wall:
    # the plain sum explains 8-36 % of those scans' endpoints, the restored map 69-99 %.
    from pipeline.stages.map import run_map
    from pipeline.store import load_ingest, load_scan_poses

    run = tmp_path / "run"
    log = dataset("radish-corrected/freiburg-079-corrected.log.gz")
    assert runner.invoke(app, ["ingest", str(log), "-o", str(run), "-q"]).exit_code == 0
    s = load_ingest(run).scans
    assert s is not None
    _, _, ref = load_scan_poses(run)
    assert ref is not None
    room = slice(1130, 1241)
    medians = {}
    for below in ("0", "0.6"):
        r = runner.invoke(app, ["map", "build", str(run), "--json", "--set", f"map.restore_below={below}"])
        assert r.exit_code == 0, r.output
        meta = json.loads(r.stdout)
        share = scan_agreement(run_map(run), ref[room], s.ranges[room], s.angles, range_max=s.range_max, mount=s.mount)
        medians[below] = (float(np.median(share)), meta["scans_restored"], meta["counts"])
    assert medians["0"][0] < 0.4 and medians["0"][1] == 0, medians["0"]
    assert medians["0.6"][0] > 0.8 and 100 < medians["0.6"][1] < 400, medians["0.6"]
    # the walls come back without smearing the map: occupied cells grow by under a third
    assert medians["0.6"][2]["occupied"] < 1.35 * medians["0"][2]["occupied"]
