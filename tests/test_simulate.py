"""The simulator: the shipped map, a path in free space, truth through the writers, config."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from cli.main import app
from pipeline.errors import BadConfigError
from pipeline.geometry import wrap_angle
from pipeline.maps.draw import PRESETS, half_turn, office_floor
from pipeline.maps.grid import free_mask, world_to_cell
from pipeline.maps.mapserver import load_map_server
from pipeline.sensors.params import BeamParams
from pipeline.simulate import sample_beam_readings, simulate_log, simulate_scenario, symmetry_breaks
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


def test_a_beam_with_nothing_within_range_reads_the_maximum() -> None:
    # The hit of a beam whose ray reaches z_max is a max reading (what a scanner reports), not a
    # normal around z_max truncated below it: that drew a wall at 7.6-8.0 m of an 8 m scanner
    # wherever it saw nothing, and on a corridor a pose whose end wall lay 7.5 m behind explained
    # those readings better than the truth. Left: the random and short readings in the band.
    p = BeamParams()
    z = sample_beam_readings(np.full(200_000, 8.0), 8.0, p, np.random.default_rng(0)).astype(float)
    assert (z == 8.0).mean() == pytest.approx(p.z_hit + p.z_max, abs=0.005)
    band = (z >= 7.4) & (z < 8.0)
    short = (np.exp(-p.lambda_short * 7.4) - np.exp(-p.lambda_short * 8.0)) / -np.expm1(-p.lambda_short * 8.0)
    assert band.mean() == pytest.approx(p.z_rand * 0.6 / 8.0 + p.z_short * short, abs=0.001)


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


# --- Hard scenarios (issue 11): routes on the symmetric maps, kidnapping, reverse driving ---

LOW_NOISE = (0.05, 0.01, 0.02, 0.01)
MOTION = ["--set", "motion.alpha1=0.05", "--set", "motion.alpha2=0.01"]
MOTION += ["--set", "motion.alpha3=0.02", "--set", "motion.alpha4=0.01"]


def _passes_in_order(xy: np.ndarray, waypoints: list[tuple[float, float]], within: float) -> list[int]:
    """The first step after the previous waypoint's at which ``xy`` comes within ``within``."""
    steps, k = [], 0
    for w in waypoints:
        near = np.flatnonzero(np.hypot(*(xy[k:] - w).T) < within)
        assert near.size, f"waypoint {w} not reached after step {k}"
        k += int(near[0])
        steps.append(k)
    return steps


@pytest.mark.parametrize("name", ["corridor", "twin-rooms"])
def test_preset_route_is_driven_in_order_and_the_feature_comes_late(name: str) -> None:
    preset = PRESETS[name]
    g = preset.draw()
    assert preset.route is not None
    sim = simulate_scenario(g, np.random.default_rng(0), steps=300, waypoints=preset.route)
    truth = sim.log.reference.xyt  # type: ignore[union-attr]
    r, c = world_to_cell(g, truth[:, :2])
    assert free_mask(g)[r, c].all()
    route = list(preset.route)
    steps = _passes_in_order(truth[:, :2], route, 0.3)
    assert steps == sorted(steps) and steps[-1] > steps[0]
    assert sim.facts["waypoint_steps"][1:] == sorted(sim.facts["waypoint_steps"][1:])
    # The half-turn twin of the truth sees the same scans until the feature is in view, late.
    seen = symmetry_breaks(g, truth, lambda p: half_turn(g, p))
    first = int(np.argmax(seen))
    assert seen.any() and first > 150 and not seen[:first].any()
    assert first <= steps[-1] + 5  # ... and it is the route's end that shows it
    # On the map without the feature the twin is never told apart.
    bare = preset.draw(feature=False)
    assert not symmetry_breaks(bare, truth, lambda p: half_turn(bare, p)).any()


def test_a_given_route_on_the_office_and_bad_waypoints() -> None:
    g = office_floor()
    route = [(2.0, 6.0), (8.0, 6.6), (8.0, 9.5), (13.5, 6.0)]
    truth = simulate_log(g, np.random.default_rng(0), steps=350, waypoints=route).reference.xyt  # type: ignore[union-attr]
    _passes_in_order(truth[:, :2], route, 0.3)
    # A farthest-point tour from the same seed is another path: the route was used.
    tour = simulate_log(g, np.random.default_rng(0), steps=300).reference.xyt  # type: ignore[union-attr]
    assert np.hypot(*(tour[:, :2] - route[1]).T).min() > 0.3 or np.abs(tour[0, :2] - route[0]).max() > 0.5
    with pytest.raises(BadConfigError, match=r"waypoint 1 .*not in free space"):
        simulate_log(g, np.random.default_rng(0), steps=10, waypoints=[(2.0, 6.0), (0.02, 0.02)])


def test_kidnapping_jumps_the_truth_but_not_the_odometry() -> None:
    g = office_floor()
    dt, speed = 0.2, 0.4
    sim = simulate_scenario(
        g, np.random.default_rng(3), steps=250, alpha=LOW_NOISE, kidnap_at=150, kidnap_distance=10.0
    )
    truth, odom = sim.log.reference.xyt, sim.log.odometry.xyt  # type: ignore[union-attr]
    step = np.hypot(*np.diff(truth[:, :2], axis=0).T)
    assert step[150] == pytest.approx(10.0, abs=speed * dt)  # the jump, at step 150 ...
    assert np.delete(step, 150).max() < speed * dt * 1.01  # ... and only there
    odo = np.hypot(*np.diff(odom[:, :2], axis=0).T)
    assert odo.max() < speed * dt * 2  # the odometry goes on as if nothing happened
    k = sim.facts["kidnap"]
    assert k["step"] == 150 and k["distance"] == pytest.approx(10.0)
    np.testing.assert_allclose(k["to"], truth[151], atol=1e-12)
    r, c = world_to_cell(g, truth[:, :2])
    assert free_mask(g)[r, c].all()
    # Without the kidnapping the same seed drives on from where the robot was.
    plain = simulate_log(g, np.random.default_rng(3), steps=250, alpha=LOW_NOISE).reference.xyt  # type: ignore[union-attr]
    np.testing.assert_array_equal(plain[:151], truth[:151])
    assert np.hypot(*(plain[151, :2] - truth[151, :2])) > 9.0


def test_kidnapping_from_the_cli_is_in_the_truth_sidecar_and_the_reference(tmp_path: Path) -> None:
    log = tmp_path / "k.mcap"
    args = [
        "simulate",
        "office",
        "-o",
        str(log),
        "--steps",
        "120",
        "--kidnap-at",
        "80",
        "--kidnap-distance",
        "8",
    ]
    r = runner.invoke(app, [*args, *MOTION, "--set", "sensor.sigma_hit=0.2"])
    assert r.exit_code == 0, r.output
    truth = json.loads((tmp_path / "k.mcap.truth.json").read_text())
    assert truth["kidnapped_at_step"] == 80 and truth["kidnap"]["first_scan_after"] == 81
    assert truth["sensor"]["sigma_hit"] == 0.2 and truth["map"] == "office"
    ingest(log, tmp_path / "run")
    back = load_ingest(tmp_path / "run")
    assert back.reference is not None
    jump = np.hypot(*np.diff(back.reference.xyt[:, :2], axis=0).T)
    assert int(np.argmax(jump)) == 80 and jump[80] == pytest.approx(8.0, abs=0.1)
    assert np.hypot(*np.diff(back.odometry.xyt[:, :2], axis=0).T).max() < 0.4 * 0.2 * 2
    assert (tmp_path / "run" / "map" / "map.yaml").exists()  # the log carries its map
    np.testing.assert_array_equal(
        load_map_server(tmp_path / "k.mcap.map.yaml").occupancy, office_floor().occupancy
    )


def test_reverse_driving_backs_out_and_the_ingested_odometry_goes_backwards(tmp_path: Path) -> None:
    log = tmp_path / "r.bag"
    r = runner.invoke(
        app,
        [
            "simulate",
            "twin-rooms",
            "-o",
            str(log),
            "--steps",
            "150",
            "--reverse-at",
            "60:90",
            *MOTION,
            "--json",
        ],
    )
    assert r.exit_code == 0, r.output
    out = json.loads(r.stdout)
    assert out["reverse_segments"] == [[60, 90]]
    ingest(log, tmp_path / "run")
    back = load_ingest(tmp_path / "run")
    assert back.reference is not None and back.cmd_vel is not None

    def along(p: np.ndarray) -> np.ndarray:  # each step's motion along the heading
        d = np.diff(p[:, :2], axis=0)
        return d[:, 0] * np.cos(p[:-1, 2]) + d[:, 1] * np.sin(p[:-1, 2])

    rev = np.zeros(150, dtype=bool)
    rev[60:90] = True
    truth, odo = along(back.reference.xyt), along(back.odometry.xyt)
    assert (truth[rev] < 0).all() and (truth[~rev] > 0).all()
    assert (back.cmd_vel.v[rev] < 0).all() and (back.cmd_vel.v[~rev] > 0).all()
    assert (odo[rev] < 0).mean() > 0.95 and (odo[~rev] > 0).mean() > 0.95
    # The robot backs along the way it came: 30 steps back undo about 30 half-speed steps.
    xy = back.reference.xyt[:, :2]
    assert np.hypot(*(xy[90] - xy[60])) > 0.8


def test_reverse_flag_and_scenario_errors_exit_2(tmp_path: Path) -> None:
    r = runner.invoke(
        app, ["simulate", "office", "-o", str(tmp_path / "a.mcap"), "--steps", "260", "--reverse", "--json"]
    )
    assert r.exit_code == 0, r.output
    assert json.loads(r.stdout)["reverse_segments"] == [[100, 125], [250, 260]]
    for extra, message in [
        (["--kidnap-at", "400"], "--kidnap-at 400: expected a step in [0, 299]"),
        (["--reverse-at", "5"], "--reverse-at 5: expected START:STOP"),
        (["--waypoint", "1;2"], "--waypoint 1;2: expected X,Y"),
        (["--kidnap-distance", "0"], "--kidnap-distance 0"),
    ]:
        r = runner.invoke(
            app, ["simulate", "corridor", "-o", str(tmp_path / "b.mcap"), "--steps", "300", *extra]
        )
        assert r.exit_code == 2 and message in r.stderr, (extra, r.stderr)
    r = runner.invoke(app, ["simulate", "corridors", "-o", str(tmp_path / "b.mcap")])
    assert r.exit_code == 2 and "nor a built-in map (one of office, corridor, twin-rooms)" in r.stderr
    assert not (tmp_path / "b.mcap").exists() and not (tmp_path / "b.mcap.truth.json").exists()


def test_hard_logs_are_written_with_their_truth(tmp_path: Path) -> None:
    from pipeline.stages.scenarios import write_hard_logs

    rows = write_hard_logs(tmp_path, [4], steps=60)
    names = [r["name"] for r in rows]
    assert names == ["corridor", "twin-rooms", "office-kidnap", "office-reverse", "office-noisy"]
    by = {r["name"]: r for r in rows}
    assert by["office-kidnap"]["kidnapped_at_step"] == 30
    assert by["office-noisy"]["sensor"]["sigma_hit"] == 0.2 and by["office-noisy"]["sensor"]["z_rand"] == 0.2
    assert by["office-reverse"]["reverse_segments"] == [[20, 26]]  # scaled to a short log
    for r in rows:
        assert Path(r["file"]).exists() and Path(r["truth"]).exists()
    assert write_hard_logs(tmp_path, [4], steps=60)[2]["kidnap"] == by["office-kidnap"]["kidnap"]  # kept


def test_a_hard_log_on_wean_halls_map(tmp_path: Path) -> None:
    from pipeline.maps.grid import free_mask, world_to_cell
    from pipeline.maps.mapserver import load_cmu_map
    from pipeline.stages.ingest import ingest
    from pipeline.stages.scenarios import write_hard_logs
    from pipeline.store import load_ingest
    from tests.conftest import dataset

    wean = dataset("wean-hall/wean.dat")
    rows = write_hard_logs(tmp_path, [3], steps=40, wean_map=wean)
    by = {r["name"]: r for r in rows}
    assert [r["name"] for r in rows][-4:] == ["wean", "wean-kidnap", "wean-reverse", "wean-noisy"]
    assert by["wean-kidnap"]["kidnapped_at_step"] == 20 and "kidnapped 10.0 m at step 20" in by["wean-kidnap"]["hard"]
    assert by["wean-reverse"]["reverse_segments"] == by["office-reverse"]["reverse_segments"]
    assert by["wean-noisy"]["sensor"]["sigma_hit"] == 0.2 and "range noise" in by["wean-noisy"]["hard"]
    r = by["wean"]
    assert r["map_file"] == str(wean) and "Wean Hall" in r["hard"] and r["scans"] == 41
    ingest(Path(r["file"]), tmp_path / "run")
    ref = load_ingest(tmp_path / "run").reference
    assert ref is not None and len(ref.t) == 41
    grid = load_cmu_map(wean)
    rr, cc = world_to_cell(grid, np.column_stack([ref.x, ref.y]))
    assert free_mask(grid)[rr, cc].all()  # the simulated robot drove in the building's free space


def test_spinning_turns_a_whole_turn_in_place_and_the_odometry_says_so(tmp_path: Path) -> None:
    noise = ["--set", "motion.alpha1=0.05", "--set", "motion.alpha4=0.001"]  # 1.2 cm a spin step
    r = runner.invoke(app, ["simulate", "office", "-o", str(tmp_path / "s.mcap"), "--steps", "160", "--spin",
                            *noise, "--json"])
    assert r.exit_code == 0, r.output
    out = json.loads(r.stdout)
    assert out["spin_segments"] == [[50, 66], [150, 160]]
    ingest(tmp_path / "s.mcap", tmp_path / "run")
    log = load_ingest(tmp_path / "run")
    truth = log.reference.xyt
    # 16 steps of 2 pi / 3.2 s: one whole turn on the spot, left (the second segment turns right)
    np.testing.assert_allclose(truth[50:67, :2], np.repeat(truth[50:51, :2], 17, axis=0), atol=1e-12)
    turned = np.sum(wrap_angle(np.diff(truth[50:67, 2])))
    assert turned == pytest.approx(2 * np.pi, abs=1e-9)
    assert np.sum(wrap_angle(np.diff(truth[150:161, 2]))) == pytest.approx(-10 * 2 * np.pi / 16, abs=1e-9)
    # the odometry turns too, and hardly moves (translation noise from rotation only)
    o = log.odometry.xyt
    assert np.all(np.hypot(*np.diff(o[50:67, :2], axis=0).T) < 0.05)
    assert np.sum(wrap_angle(np.diff(o[50:67, 2]))) == pytest.approx(2 * np.pi, abs=1.0)  # 0.35 rad std
    r = runner.invoke(app, ["simulate", "office", "-o", str(tmp_path / "b.mcap"), "--steps", "100",
                            "--spin-at", "90:120"])
    assert r.exit_code == 2 and "--spin-at 90:120: expected 0 <= START < STOP <= 100" in r.stderr


def test_a_cmu_log_cropped_at_a_scan_starts_at_that_laser_line_and_a_crop_past_the_end_is_refused(
        tmp_path: Path) -> None:
    from pipeline.errors import BadInputError
    from pipeline.stages.scenarios import cmu_from_scan

    log = tmp_path / "r.log"
    log.write_text("O 1 2 0.1 0.5\nL a\nO 3 4 0.2 0.6\nL b\nL c\n")
    assert cmu_from_scan(log, 1, tmp_path / "out" / "c.log").read_text() == "L b\nL c\n"
    with pytest.raises(BadInputError, match=r"r\.log: has 3 scans, not 4"):
        cmu_from_scan(log, 3, tmp_path / "d.log")


def test_a_cmu_log_played_backwards_has_its_lines_reversed_at_mirrored_stamps_and_so_has_its_trajectory(
        tmp_path: Path) -> None:
    from pipeline.errors import BadInputError
    from pipeline.stages.scenarios import cmu_reversed, poses_reversed
    from pipeline.types import Poses

    log = tmp_path / "r.log"
    log.write_text("O 1 2 0.1 0.5\nL 1 2 0.1 0 0 0 7 0.6\n\nO 3 4 0.2 2.0\n")
    out, mirror = cmu_reversed(log, tmp_path / "out" / "b.log")
    assert mirror == 2.5  # 0.5 + 2.0: the first line's stamp becomes the last's
    assert out.read_text() == "O 3 4 0.2 0.500000\nL 1 2 0.1 0 0 0 7 1.900000\nO 1 2 0.1 2.000000\n"
    again, twice = cmu_reversed(out, tmp_path / "a.log")
    assert twice == 2.5 and again.read_text() == "O 1 2 0.1 0.500000\nL 1 2 0.1 0 0 0 7 0.600000\nO 3 4 0.2 2.000000\n"
    forth = Poses(np.array([0.5, 1.0, 2.0]), np.array([0.0, 1.0, 2.0]), np.zeros(3), np.array([0.0, 0.5, 1.0]))
    back = poses_reversed(forth, mirror)
    assert np.allclose(back.t, [0.5, 1.5, 2.0]) and np.allclose(back.x, [2.0, 1.0, 0.0])
    assert np.allclose(back.theta, [1.0, 0.5, 0.0])
    (tmp_path / "bad.log").write_text("O 1 2 0.1 x\n")
    with pytest.raises(BadInputError, match=r"bad\.log: expected a stamp at the end of every line"):
        cmu_reversed(tmp_path / "bad.log", tmp_path / "c.log")


def test_a_carmen_log_cropped_at_a_scan_keeps_its_header_and_drops_every_message_before_that_scan(
        tmp_path: Path) -> None:
    import gzip

    from pipeline.errors import BadInputError
    from pipeline.stages.scenarios import carmen_from_scan

    log = tmp_path / "r.log.gz"
    with gzip.open(log, "wt") as f:
        f.write("# a comment\nPARAM robot_front_laser_max 50\nODOM 0 0 0 0 0 0 1 h 1\nFLASER 1 5 0 0 0 0 0 0 1 h 1\n"
                "NEFF 1\nODOM 1 0 0 0 0 0 2 h 2\nPARAM late 1\nFLASER 1 6 1 0 0 1 0 0 2 h 2\nNEFF 1\n")
    out = carmen_from_scan(log, 1, tmp_path / "out" / "c.log")
    assert out.read_text() == ("# a comment\nPARAM robot_front_laser_max 50\nPARAM late 1\n"
                               "FLASER 1 6 1 0 0 1 0 0 2 h 2\nNEFF 1\n")
    with pytest.raises(BadInputError, match=r"r\.log\.gz: has 2 scans, not 3"):
        carmen_from_scan(log, 2, tmp_path / "d.log")


def test_a_carmen_log_scaled_is_the_same_building_larger(tmp_path: Path) -> None:
    import gzip

    from pipeline.errors import BadInputError
    from pipeline.sources.base import ReadOptions
    from pipeline.stages.ingest import read_log
    from pipeline.stages.scenarios import carmen_scaled

    log = tmp_path / "r.log.gz"
    with gzip.open(log, "wt") as f:
        f.write("# a comment\nODOM 1 2 0.5 0.3 0.1 0 1 h 1\nFLASER 3 5 81.83 30 1 2 0.5 1 2 0.5 1 h 1\n"
                "NEFF 1\nODOM 2 2 0.6 0.3 0.1 0 2 h 2\nFLASER 3 6 1.5 81.83 2 2 0.6 2 2 0.6 2 h 2\n")
    out = carmen_scaled(log, 3.0, tmp_path / "out" / "x3.log")
    # ranges x 3 but the no-return reading (the log's largest) kept, and 30 m x 3 beyond it one too;
    # positions and the speed x 3, headings, turn rates and stamps as they were
    assert out.read_text().splitlines() == [
        "# a comment", "ODOM 3.0000 6.0000 0.5 0.9000 0.1 0 1 h 1",
        "FLASER 3 15.000 81.83 81.830 3.0000 6.0000 0.5 3.0000 6.0000 0.5 1 h 1",
        "NEFF 1", "ODOM 6.0000 6.0000 0.6 0.9000 0.1 0 2 h 2",
        "FLASER 3 18.000 4.500 81.83 6.0000 6.0000 0.6 6.0000 6.0000 0.6 2 h 2"]
    scans = read_log(out, options=ReadOptions(reference_from_laser=True)).data
    assert scans.reference is not None and list(scans.reference.x) == [3.0, 6.0]
    bad = tmp_path / "bad.log"
    bad.write_text("FLASER 3 5 6\n")
    with pytest.raises(BadInputError, match=r"bad\.log: line 1: FLASER: expected at least 11 fields, got 4"):
        carmen_scaled(bad, 2.0, tmp_path / "b.log")
    (tmp_path / "rl.log").write_text("ROBOTLASER1 0 -1.57 3.14 0.01 80 0.01 0 1 5\n")
    with pytest.raises(BadInputError, match="has ROBOTLASER1 messages"):
        carmen_scaled(tmp_path / "rl.log", 2.0, tmp_path / "c.log")


def test_a_corrected_carmen_log_given_wheel_odometry_keeps_its_poses_as_the_reference(tmp_path: Path) -> None:
    import gzip
    import math

    from pipeline.errors import BadInputError
    from pipeline.stages.ingest import read_log
    from pipeline.stages.scenarios import carmen_wheel_odometry

    log = tmp_path / "r.log.gz"
    # three laser poses: 1 m ahead, then 2 m ahead after a quarter turn on the spot, as GMapping writes them
    with gzip.open(log, "wt") as f:
        f.write("# a comment\nODOM 0 0 0 0 0 0 1 h 1\nFLASER 2 5 6 0 0 0 0 0 0 1 h 1\nNEFF 1\n"
                "FLASER 2 5 6 1 0 0 1 0 0 2 h 2\nNEFF 1\n"
                f"FLASER 2 5 6 1 2 {math.pi / 2} 1 2 {math.pi / 2} 3 h 3\nNEFF 1\n")
    out = carmen_wheel_odometry(log, tmp_path / "out" / "w.log", scale=1.1, turn_scale=0.9, noise=0.0)
    lines = out.read_text().splitlines()
    # ODOM and NEFF gone; each laser line followed by its TRUEPOS, the corrected pose first
    assert [ln.split()[0] for ln in lines] == ["#", "FLASER", "TRUEPOS", "FLASER", "TRUEPOS", "FLASER", "TRUEPOS"]
    data = read_log(out).data
    assert data.reference is not None and data.scans is not None
    assert np.allclose(data.reference.xyt, [[0, 0, 0], [1, 0, 0], [1, 2, math.pi / 2]], atol=1e-6)
    # by hand: 1.1 m ahead; then the turn of pi/2 read as 0.9 pi/2 while 2 m sideways in the robot's
    # frame (the step's own frame: (0, 2)) reads 2.2 m in that frame
    turn = 0.9 * math.pi / 2
    assert np.allclose(data.scans.odom, [[0, 0, 0], [1.1, 0, 0], [1.1, 2.2, turn]], atol=1e-6)
    # with noise, the same seed draws the same odometry, another seed another
    a = carmen_wheel_odometry(log, tmp_path / "a.log", scale=1.0, turn_scale=1.0, noise=0.05, seed=3).read_text()
    b = carmen_wheel_odometry(log, tmp_path / "b.log", scale=1.0, turn_scale=1.0, noise=0.05, seed=3).read_text()
    c = carmen_wheel_odometry(log, tmp_path / "c.log", scale=1.0, turn_scale=1.0, noise=0.05, seed=4).read_text()
    assert a == b and a != c
    bad = tmp_path / "bad.log"
    bad.write_text("FLASER 2 5 6 0 0\n")
    with pytest.raises(BadInputError, match=r"bad\.log: line 1: FLASER: expected the count, its ranges, two poses"):
        carmen_wheel_odometry(bad, tmp_path / "d.log", scale=1.0, turn_scale=1.0, noise=0.0)
    (tmp_path / "rl.log").write_text("ROBOTLASER1 0 -1.57 3.14 0.01 80 0.01 0 1 5\n")
    with pytest.raises(BadInputError, match="has ROBOTLASER1 messages"):
        carmen_wheel_odometry(tmp_path / "rl.log", tmp_path / "e.log", scale=1.0, turn_scale=1.0, noise=0.0)
    with pytest.raises(BadInputError, match="must be > 0"):
        carmen_wheel_odometry(log, tmp_path / "f.log", scale=0.0, turn_scale=1.0, noise=0.0)
