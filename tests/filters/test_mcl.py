"""Monte Carlo localization on simulated logs: tracking, global localization, outputs, bad input."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

from cli.main import app
from pipeline.filters.mcl import MclConfig, kld_particles
from pipeline.maps.mapserver import load_map
from pipeline.sensors.params import FieldParams
from pipeline.simulate import simulate_log
from pipeline.stages.convert import write_log
from pipeline.stages.filter import position_errors
from pipeline.stages.ingest import ingest
from pipeline.stages.simulate import OFFICE_MAP

runner = CliRunner()
ALPHA = "0.1,0.05,0.05,0.01"


@pytest.fixture(scope="module")
def run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    tmp = tmp_path_factory.mktemp("mcl")
    d = simulate_log(
        load_map(OFFICE_MAP), np.random.default_rng(1), steps=300, alpha=(0.05, 0.01, 0.02, 0.002)
    )
    write_log(d, tmp / "s.mcap", "mcap")
    ingest(tmp / "s.mcap", tmp / "run")
    return tmp / "run"


def test_tracking_from_the_reference(run: Path) -> None:
    r = runner.invoke(
        app,
        [
            "filter",
            str(run),
            "--init",
            "reference",
            "--max-particles",
            "2000",
            "--alpha",
            ALPHA,
            "--update-min-d",
            "0.1",
            "--json",
        ],
    )
    assert r.exit_code == 0, r.output
    e = position_errors(run)
    rmse = float(np.sqrt(np.nanmean(e**2)))
    assert rmse <= 0.06, rmse  # measured 0.05 (target 0.05; see the note)
    t = pq.read_table(run / "filter" / "trajectory.parquet")
    assert t.num_rows == 301 and {
        "cov_xx",
        "cov_tt",
        "n_particles",
        "ess",
        "log_likelihood",
        "resampled",
    } <= set(t.column_names)
    assert (run / "filter" / "trajectory.tum").read_text().count("\n") == 302


def test_global_localization_converges(run: Path) -> None:
    r = runner.invoke(
        app, ["filter", str(run), "--init", "global", "--alpha", ALPHA, "--seed", "1", "--json"]
    )
    assert r.exit_code == 0, r.output
    e = position_errors(run)
    assert np.nanmax(e[30:]) < 0.3  # converged within 30 scans and stayed
    meta = json.loads((run / "filter" / "meta.json").read_text())
    assert meta["diverged"] is False and meta["counts"]["updates"] > 50


def test_same_seed_same_output(run: Path) -> None:
    args = [
        "filter",
        str(run),
        "--init",
        "global",
        "--alpha",
        ALPHA,
        "--seed",
        "4",
        "--json",
    ]
    assert runner.invoke(app, args).exit_code == 0
    a = (run / "filter" / "trajectory.parquet").read_bytes()
    assert runner.invoke(app, args).exit_code == 0
    assert (run / "filter" / "trajectory.parquet").read_bytes() == a


def test_bad_input(run: Path, tmp_path: Path) -> None:
    r = runner.invoke(app, ["filter", str(run), "--min-particles", "900", "--max-particles", "100"])
    assert r.exit_code == 2 and "min_particles" in r.stderr
    r = runner.invoke(app, ["filter", str(run), "--init", "pose", "--x", "-5", "--y", "1", "--theta", "0"])
    assert r.exit_code == 2 and "outside the map or inside a wall" in r.stderr
    r = runner.invoke(app, ["filter", str(tmp_path / "nothing")])
    assert r.exit_code == 2


def test_kld_bound() -> None:
    # Table 8.4 by hand for k = 10 bins, err 0.05, z(0.99) = 2.326.
    a = 2 / (9 * 9)
    assert kld_particles(10, 0.05, 0.99) == pytest.approx(
        9 / 0.1 * (1 - a + np.sqrt(a) * 2.3263478740408408) ** 3
    )
    assert kld_particles([0, 1, 10], 0.05, 0.99).tolist() == pytest.approx([1.0, 1.0, float(kld_particles(10, 0.05, 0.99))])
    with pytest.raises(Exception, match="min_particles"):
        MclConfig(min_particles=10, max_particles=5)


@pytest.fixture(scope="module")
def csail(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """FOLDER/a: csail.log (corrected poses as reference) with the map built from it; FOLDER/b:
    the raw mit-csail.clf on that map. The tests filter b, each its own way."""
    from tests.conftest import dataset

    folder = tmp_path_factory.mktemp("csail")
    corrected, raw = dataset("mit-csail/csail.log"), dataset("mit-csail/mit-csail.clf")
    a, b = folder / "a", folder / "b"
    assert runner.invoke(app, ["ingest", str(corrected), "-o", str(a), "--reference-from-laser", "-q"]).exit_code == 0
    assert runner.invoke(app, ["map", "build", str(a)]).exit_code == 0
    assert runner.invoke(app, ["ingest", str(raw), "-o", str(b), "-q"]).exit_code == 0
    assert runner.invoke(app, ["map", "load", str(a / "map" / "map.yaml"), str(b)]).exit_code == 0
    return folder


@pytest.mark.slow
def test_tracks_the_mit_csail_log_on_a_map_built_from_its_corrected_poses(csail: Path) -> None:
    from pipeline.sources.base import ReadOptions
    from pipeline.stages.ingest import read_log
    from tests.conftest import dataset

    corrected = dataset("mit-csail/csail.log")
    ref = read_log(corrected, options=ReadOptions(reference_from_laser=True)).data.reference
    assert ref is not None
    for init in (
        ["--init", "pose", "--x", "-0.204", "--y", "0.073", "--theta", "-0.768"],
        ["--init", "reference", "--reference", str(corrected)],
    ):
        r = runner.invoke(app, ["filter", str(csail / "b"), *init])  # the defaults a user gets
        assert r.exit_code == 0, r.output
        assert "DIVERGED" not in r.output
        t = pq.read_table(csail / "b" / "filter" / "trajectory.parquet")
        tt, x, y = (t.column(c).to_numpy() for c in ("t", "x", "y"))
        idx = np.searchsorted(tt, ref.t)
        assert np.array_equal(tt[idx], ref.t)  # the 686 corrected poses share the raw scans' stamps
        rmse = float(np.sqrt(np.mean((x[idx] - ref.x) ** 2 + (y[idx] - ref.y) ** 2)))
        assert rmse <= 0.06, (init[1], rmse)  # issue 11's target is 0.05 (the bench's median over 10 seeds: 0.045)


def test_histogram_agrees_with_mcl_within_its_resolution(run: Path) -> None:
    common = ["--alpha", ALPHA, "--init", "reference", "--json"]
    assert runner.invoke(app, ["filter", str(run), "--max-particles", "2000", *common]).exit_code == 0
    mcl = pq.read_table(run / "filter" / "trajectory.parquet")
    r = runner.invoke(
        app,
        [
            "filter",
            str(run),
            "--method",
            "histogram",
            "--resolution",
            "0.2",
            "--headings",
            "36",
            "--belief-every",
            "100",
            *common,
        ],
    )
    assert r.exit_code == 0, r.output
    hist = pq.read_table(run / "filter" / "trajectory.parquet")
    d = np.hypot(
        hist.column("x").to_numpy() - mcl.column("x").to_numpy(),
        hist.column("y").to_numpy() - mcl.column("y").to_numpy(),
    )
    assert np.median(d) <= 0.2 and np.percentile(d, 90) <= 0.3, (np.median(d), np.percentile(d, 90))
    assert (run / "filter" / "beliefs" / "belief_00000.png").exists() and np.load(
        run / "filter" / "beliefs" / "belief_00100.npy"
    ).ndim == 2


@pytest.mark.slow
def test_divergence_is_reported_and_can_fail_the_run(tmp_path: Path) -> None:
    from pipeline.maps.draw import random_building
    from pipeline.stages.map import write_run_map

    d = simulate_log(
        load_map(OFFICE_MAP), np.random.default_rng(2), steps=120, alpha=(0.05, 0.01, 0.02, 0.002)
    )
    write_log(d, tmp_path / "s.mcap", "mcap")
    ingest(tmp_path / "s.mcap", tmp_path / "run")
    # The wrong map: the scans never fit it.
    write_run_map(
        tmp_path / "run",
        random_building(150, 0.1, np.random.default_rng(0), rooms=0),
        {"how": "wrong on purpose"},
    )
    args = [
        "filter",
        str(tmp_path / "run"),
        "--init",
        "reference",
        "--max-particles",
        "500",
        "--update-min-d",
        "0.05",
    ]
    r = runner.invoke(app, [*args, "--json"])
    assert r.exit_code == 0 and json.loads(r.stdout)["diverged"] is True
    r = runner.invoke(app, [*args, "--fail-on-divergence"])
    assert r.exit_code == 1 and "lost track at scan" in r.stderr
    assert (tmp_path / "run" / "filter" / "trajectory.parquet").exists()


@pytest.mark.slow
# robotdata1 at two seeds (issue 11: a real CMU log with the defaults, two seeds), robotdata3 at one:
# its other starts are tests/filters/test_placement.py's, test_hypotheses.py's and test_reverse.py's,
# and bench/localization.py's ten seeds
@pytest.mark.parametrize("log, agreement_floor, seeds", [("robotdata1.log", 0.8, (0, 1)), ("robotdata3.log", 0.88, (1,))])
def test_wean_hall_global_localization_agrees_across_seeds(
    log: str, agreement_floor: float, seeds: tuple[int, ...], tmp_path: Path
) -> None:
    from pipeline.maps.mapping import endpoint_agreement
    from pipeline.stages.map import run_map
    from pipeline.store import load_ingest
    from tests.conftest import dataset

    run = tmp_path / "run"
    assert (
        runner.invoke(app, ["ingest", str(dataset(f"wean-hall/{log}")), "-o", str(run), "-q"]).exit_code == 0
    )
    assert runner.invoke(app, ["map", "load", str(dataset("wean-hall/wean.dat")), str(run)]).exit_code == 0
    s = load_ingest(run).scans
    assert s is not None
    grid = run_map(run)
    at_100 = []
    for seed in seeds:
        # the defaults a new user gets: no tuning for Wean Hall
        args = ["filter", str(run), "--init", "global", "--seed", str(seed)]
        assert runner.invoke(app, args).exit_code == 0
        t = pq.read_table(run / "filter" / "trajectory.parquet")
        poses = np.column_stack([t.column(c).to_numpy() for c in ("x", "y", "theta")])
        at_100.append(poses[100])
        # Converged within 100 scans: after that the map explains the scans.
        got = endpoint_agreement(
            grid, poses[100:], s.ranges[100:], s.angles, range_max=s.range_max, mount=s.mount, within=0.2
        )
        assert got >= agreement_floor, (seed, got)
        # in the right place: the independent consensus trajectory, after the first 30 % of the time
        from pipeline.geometry import interpolate_poses
        from pipeline.store import read_tum

        ref = read_tum(dataset(f"wean-hall-consensus/{log.replace('.log', '.tum')}"))
        tt = t.column("t").to_numpy()
        r_at, ok = interpolate_poses(ref.t, ref.xyt, tt)
        late = ok & (tt >= tt[0] + 0.3 * (tt[-1] - tt[0]))
        assert np.median(np.hypot(*(poses[late, :2] - r_at[late, :2]).T)) < 0.5
        # and right at the end: robotdata1 seed 0 slipped 1-2.3 m along its last corridor from scan
        # 496 to the end until the stretch check (filter.stretch_check) put it back
        end = ok & (tt >= tt[0] + 0.9 * (tt[-1] - tt[0]))
        assert np.median(np.hypot(*(poses[end, :2] - r_at[end, :2]).T)) < 0.5, seed
        if seed == 1:
            # evaluate and review on the real log: the reference-free score is the same number.
            r = runner.invoke(app, ["evaluate", str(run), "--beam-within", "0.2", "--json"])
            assert r.exit_code == 0, r.output
            whole = endpoint_agreement(grid, poses, s.ranges, s.angles, range_max=s.range_max, mount=s.mount, within=0.2)
            assert json.loads(r.stdout)["beam_agreement"]["share"] == pytest.approx(whole, abs=1e-12)
            # the scans and particles of every step (the likelihood layer, 10 of 14 s here, is test_review's)
            assert runner.invoke(app, ["review", str(run), "--max-particles", "2000", "--no-likelihood"]).exit_code == 0
            from rerun.chunk import RrdReader

            scan_rows = sum(
                c.num_rows for c in RrdReader(run / "review.rrd").store().stream().filter(content="/world/scan").to_chunks()
                if not c.is_static
            )
            assert scan_rows == poses.shape[0]
    assert all(np.hypot(*(at[:2] - at_100[0][:2])) < 0.5 for at in at_100)  # the same place, seed after seed


#: The raw MIT CSAIL log's first scans a global start is tested on: a log of its own (the
#: pass from its end starts where those scans end), with 141 of csail.log's corrected poses; the
#: whole log is the bench's (bench/localization.py, mit-csail-global, 10 seeds) and the tracking
#: test's above. Both seeds in one test: the beam model's range table is cast once (12 s).
CSAIL_PREFIX = 500


@pytest.mark.slow
def test_mit_csail_global_localization_with_the_beam_prior(csail: Path, tmp_path: Path) -> None:
    from pipeline.sources.base import ReadOptions
    from pipeline.stages.ingest import read_log
    from tests.conftest import dataset

    raw, corrected = dataset("mit-csail/mit-csail.clf"), dataset("mit-csail/csail.log")
    scans = [line for line in raw.read_text().splitlines(keepends=True) if line.startswith("FLASER")]
    (tmp_path / "prefix.clf").write_text("".join(scans[:CSAIL_PREFIX]))
    run = tmp_path / "run"
    assert runner.invoke(app, ["ingest", str(tmp_path / "prefix.clf"), "-o", str(run), "-q"]).exit_code == 0
    assert runner.invoke(app, ["map", "load", str(csail / "a" / "map" / "map.yaml"), str(run)]).exit_code == 0
    ref = read_log(corrected, options=ReadOptions(reference_from_laser=True)).data.reference
    assert ref is not None
    for seed in (1, 2):
        # the defaults a new user gets (a beam-model global start, tempered until one cluster dominates)
        r = runner.invoke(app, ["filter", str(run), "--init", "global", "--seed", str(seed), "--json"])
        assert r.exit_code == 0, r.output
        assert json.loads(r.stdout)["warnings"] == []
        t = pq.read_table(run / "filter" / "trajectory.parquet")
        tt, x, y = (t.column(c).to_numpy() for c in ("t", "x", "y"))
        within = ref.t <= tt[-1]
        assert within.sum() == 141
        idx = np.searchsorted(tt, ref.t[within])
        assert np.array_equal(tt[idx], ref.t[within])  # the corrected poses share the raw scans' stamps
        e = np.hypot(x[idx] - ref.x[within], y[idx] - ref.y[within])
        first = int(np.argmax(e < 0.3))
        assert first < 50 and np.median(e[first:]) < 0.15 and np.mean(e[first:] < 0.5) > 0.95, (
            seed, first, np.median(e[first:]), np.mean(e[first:] < 0.5))


def test_beam_model_measurement_tracks_too(run: Path) -> None:
    r = runner.invoke(
        app,
        [
            "filter",
            str(run),
            "--init",
            "reference",
            "--model",
            "beam",
            "--max-particles",
            "1000",
            "--alpha",
            ALPHA,
            "--update-min-d",
            "0.1",
            "--json",
        ],
    )
    assert r.exit_code == 0, r.output
    meta = json.loads(r.stdout)
    assert meta["config"]["measurement"] == "beam" and set(meta["timings"]["phases_s"]) >= {
        "motion",
        "measurement",
        "resampling",
    }
    e = position_errors(run)
    assert float(np.sqrt(np.nanmean(e**2))) <= 0.08


def test_a_beam_global_start_on_a_large_map_scores_a_lattice_and_still_localizes(
    run: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The office has 70,340 free cells; with room for 10,000 the range table holds every
    3rd cell (a 15 cm lattice) and the start still finds the robot: its heaviest place is the
    truth (measured: 0.06 m off; before the start's weights were tempered, all the weight was
    within 0.3 m of the truth, as without the lattice; tempered to keep half the particles
    effective, 0.08, 2.5 times those particles' share of the set)."""
    import pipeline.filters.mcl as mcl
    from pipeline.geometry import interpolate_poses
    from pipeline.maps.grid import free_mask
    from pipeline.store import load_ingest

    monkeypatch.setattr(mcl, "GLOBAL_BEAM_MAX_CELLS", 10_000)
    grid = load_map(OFFICE_MAP)
    s = load_ingest(run).scans
    assert s is not None and int(free_mask(grid, 0.15).sum()) == 70_340
    cfg = MclConfig(global_init="beam", global_particles=20_000, max_particles=2000, max_beams=120,
                    field=FieldParams(sigma_hit=0.05))
    f = mcl.Mcl.build(grid, cfg, angles=s.angles, range_max=s.range_max, range_min=s.range_min, mount=s.mount,
                      rng=np.random.default_rng(0))
    ref = load_ingest(run).reference
    assert ref is not None
    truth = interpolate_poses(ref.t, ref.xyt, s.t)[0][0]
    f.init_global_beam(s.ranges[0])
    w = np.exp(f.logw)
    near = np.hypot(f.particles[:, 0] - truth[0], f.particles[:, 1] - truth[1]) < 0.3
    # The heaviest place is the true start, weighted above its particles' share; the weights keep
    # half the set effective; particles fill the blocks, not only lattice points.
    est = f.estimate(updated=False).pose
    assert math.hypot(est[0] - truth[0], est[1] - truth[1]) < 0.3
    assert w[near].sum() > 2 * near.mean() and 1 / np.sum(w * w) >= 0.5 * w.size - 1
    cells = np.floor((f.particles[:, :2] - grid.origin[:2]) / grid.resolution).astype(int)
    assert ((cells % 3) != 0).any(axis=1).mean() > 0.5


def test_the_histogram_filter_takes_the_fields_mixture_and_the_start_spread(tmp_path: Path) -> None:
    """field_z_hit, field_z_rand, field_sigma_hit and filter.std_xy / std_theta reach the histogram
    filter (before, only field_sigma_hit did, and a pose start was always 0.3 m / 20 deg): the first
    scan's log-likelihood under the belief changes with the mixture, the start's spread with std_xy."""
    write_log(simulate_log(load_map(OFFICE_MAP), np.random.default_rng(3), steps=12), tmp_path / "s.mcap", "mcap")
    run = tmp_path / "run"
    ingest(tmp_path / "s.mcap", run)
    out = {}
    for name, sets in (("defaults", []), ("set", ["sensor.field_z_hit=0.7", "sensor.field_z_rand=0.3",
                                                   "sensor.field_sigma_hit=0.1", "filter.std_xy=1.0",
                                                   "filter.std_theta=0.5"])):
        r = runner.invoke(app, ["filter", str(run), "--method", "histogram", "--init", "reference", "--json",
                                *[x for kv in sets for x in ("--set", kv)]])
        assert r.exit_code == 0, r.output
        meta = json.loads((run / "filter" / "meta.json").read_text())
        ll = pq.read_table(run / "filter" / "trajectory.parquet").column("log_likelihood").to_numpy()
        out[name] = (meta["config"], float(ll[0]))
    assert out["defaults"][0]["field"] == {"z_hit": 0.95, "z_rand": 0.05, "sigma_hit": 0.2, "max_dist": 2.0}
    assert out["set"][0]["field"] == {"z_hit": 0.7, "z_rand": 0.3, "sigma_hit": 0.1, "max_dist": 2.0}
    assert out["defaults"][0]["init_std"] == [0.25, 0.25, 0.26] and out["set"][0]["init_std"] == [1.0, 1.0, 0.5]
    assert abs(out["set"][1] - out["defaults"][1]) > 1.0, (out["set"][1], out["defaults"][1])


def test_a_beam_global_start_scores_with_the_configured_mixture(run: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The start scored every candidate with the default mixture whatever the config (or a fit)
    said: the default mixture given explicitly gives the start no mixture gives, a sharper one
    another start, still at the truth (its sigma_hit held at the 15 cm lattice's spacing; measured:
    the heaviest place 0.01 and 0.02 m from the truth; before the start's weights were tempered
    0.95 and 0.96 of the weight was within 0.3 m of it)."""
    import pipeline.filters.mcl as mcl
    from pipeline.geometry import interpolate_poses
    from pipeline.sensors.params import BeamParams
    from pipeline.store import load_ingest

    monkeypatch.setattr(mcl, "GLOBAL_BEAM_MAX_CELLS", 10_000)
    grid = load_map(OFFICE_MAP)
    s, ref = load_ingest(run).scans, load_ingest(run).reference
    assert s is not None and ref is not None
    truth = interpolate_poses(ref.t, ref.xyt, s.t)[0][0]
    starts = {}
    for name, beam in (("none", None), ("default", BeamParams()), ("sharp", BeamParams(sigma_hit=0.05))):
        cfg = MclConfig(global_init="beam", global_particles=20_000, max_particles=2000, beam=beam)
        f = mcl.Mcl.build(grid, cfg, angles=s.angles, range_max=s.range_max, range_min=s.range_min, mount=s.mount,
                          rng=np.random.default_rng(0))
        f.init_global_beam(s.ranges[0])
        est = f.estimate(updated=False).pose
        starts[name] = (f.particles.copy(), f.logw.copy(), math.hypot(est[0] - truth[0], est[1] - truth[1]))
    assert np.array_equal(starts["none"][0], starts["default"][0]) and np.array_equal(starts["none"][1], starts["default"][1])
    assert not np.array_equal(starts["sharp"][1], starts["default"][1])
    assert starts["sharp"][2] < 0.3 and starts["default"][2] < 0.3


@pytest.mark.slow
def test_turtlebot4_bag_global_localization_with_the_defaults(tmp_path: Path) -> None:
    # The ROS 2 bag on its map_server map as a new user runs it: `bayeslog run BAG --map MAP`, no
    # config. No reference: two seeds must find the same place, the map must explain the scans as
    # issue 11 asks (beam agreement >= 0.80; the hand-tuned config had 0.806), and nothing is warned.
    from tests.conftest import dataset

    bag = dataset("turtlebot4-mac/bags/macfirst_floor_take_2")
    map_yaml = dataset("turtlebot4-mac/maps/mac_1st_floor_final.yaml")
    poses = []
    for seed in (1, 2):
        run = tmp_path / f"seed-{seed}"
        args = ["run", str(bag), "--map", str(map_yaml), "-o", str(run), "--set", f"filter.seed={seed}",
                "--set", "review.enabled=false", "-q"]
        r = runner.invoke(app, args)
        assert r.exit_code == 0, r.output
        meta = json.loads((run / "filter" / "meta.json").read_text())
        assert meta["warnings"] == [] and not meta["diverged"], meta["warnings"]
        metrics = json.loads((run / "evaluate" / "metrics.json").read_text())
        assert metrics["beam_agreement"]["share"] >= 0.80, metrics["beam_agreement"]
        t = pq.read_table(run / "filter" / "trajectory.parquet")
        poses.append(np.column_stack([t.column(c).to_numpy() for c in ("x", "y")]))
    late = slice(int(0.3 * poses[0].shape[0]), None)
    assert np.median(np.hypot(*(poses[0][late] - poses[1][late]).T)) < 0.1


def test_a_sideways_step_keeps_the_heading_it_had() -> None:
    # Table 5.6 reads freiburg-079-corrected's step at scan 4088 (15 cm, 55 degrees off the
    # heading, a 7.5 degree turn: a corrected log's jitter) as two turns of 55 and 47.5 degrees
    # and spreads the heading by their noise (33 degrees at alpha1 = 0.2); the engine samples such
    # a step by the omni model, whose heading noise is the step's own turn's (5 degrees).
    import pipeline.filters.mcl as mcl
    from pipeline.motion.fast import sample_odometry

    grid = load_map(OFFICE_MAP)
    f = mcl.Mcl.build(grid, MclConfig(robot_model="differential", walls=False), angles=np.linspace(-1.5, 1.5, 60),
                      range_max=8.0, range_min=0.1, mount=(0.0, 0.0, 0.0), rng=np.random.default_rng(0))
    start = np.tile([4.366, 1.594, 2.839], (4000, 1))
    u = mcl.odometry_controls(start[0], np.array([4.247, 1.500, 2.971]))
    moved, _ = f._move(start, np.zeros(4000), u)
    book = sample_odometry(start, u, f.cfg.alpha, np.random.default_rng(1), backwards=True)
    from pipeline.geometry import wrap_angle

    off_book, off = wrap_angle(book[:, 2] - 2.971), wrap_angle(moved[:, 2] - 2.971)  # near pi: wrapped
    assert np.degrees(np.std(off_book)) > 25.0
    assert np.degrees(np.std(off)) < 7.0 and abs(np.degrees(np.mean(off))) < 0.5
    # where the step ends: the odometry's own displacement, within the omni noise
    assert np.hypot(*(moved[:, :2].mean(axis=0) - [4.247, 1.500])) < 0.01
