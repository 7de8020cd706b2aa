"""``bayeslog motion sample|fit`` end to end on generated runs and the real motion files."""

from __future__ import annotations

import itertools
import json
import tomllib
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

from cli.main import app
from pipeline.motion.deadreckoning import integrate_odometry
from pipeline.sources.synthetic import box_room_log
from pipeline.stages.convert import write_log
from pipeline.stages.ingest import ingest
from pipeline.store import load_scan_poses
from tests.conftest import dataset

runner = CliRunner()


@pytest.fixture
def run(tmp_path: Path) -> Path:
    log = tmp_path / "room.mcap"
    write_log(box_room_log(np.random.default_rng(0), n_scans=60), log, "mcap")
    ingest(log, tmp_path / "run")
    return tmp_path / "run"


def test_sample_writes_controls_and_a_growing_cloud(run: Path) -> None:
    r = runner.invoke(
        app,
        [
            "motion",
            "sample",
            str(run),
            "-n",
            "500",
            "--sample-every",
            "10",
            "--json",
            "--alpha",
            "0.05,0.05,0.05,0.05",
        ],
    )
    assert r.exit_code == 0, r.output
    spread = json.loads(r.stdout)["spread"]
    assert [s["step"] for s in spread] == [0, 10, 20, 30, 40, 50, 59]
    stds = [s["std_x"] + s["std_y"] for s in spread]
    assert stds[0] == 0 and all(b > a for a, b in itertools.pairwise(stds[1:]))
    samples = pq.read_table(run / "motion" / "samples.parquet")
    assert samples.num_rows == 7 * 500
    controls = pq.read_table(run / "motion" / "controls.parquet").to_pydict()
    assert len(controls["rot1"]) == 59


def test_zero_noise_cloud_is_dead_reckoning(run: Path) -> None:
    r = runner.invoke(app, ["motion", "sample", str(run), "-n", "3", "--alpha", "0,0,0,0", "-q"])
    assert r.exit_code == 0, r.output
    _, odom, _ = load_scan_poses(run)
    c = pq.read_table(run / "motion" / "controls.parquet").to_pydict()
    trail = integrate_odometry(odom[0], np.column_stack([c["rot1"], c["trans"], c["rot2"]]))
    np.testing.assert_allclose(trail[:, :2], odom[:, :2], atol=1e-9)
    s = pq.read_table(run / "motion" / "samples.parquet").to_pandas()
    last = s[s.step == s.step.max()]
    np.testing.assert_allclose(last[["x", "y"]].to_numpy(), np.repeat(odom[-1:, :2], 3, axis=0), atol=1e-9)


def test_same_seed_same_samples_and_velocity_model(run: Path) -> None:
    for _ in range(2):
        assert (
            runner.invoke(
                app, ["motion", "sample", str(run), "--motion-model", "velocity", "--seed", "5", "-q"]
            ).exit_code
            == 0
        )
        a = (run / "motion" / "samples.parquet").read_bytes()
    assert (
        runner.invoke(
            app, ["motion", "sample", str(run), "--motion-model", "velocity", "--seed", "5", "-q"]
        ).exit_code
        == 0
    )
    assert (run / "motion" / "samples.parquet").read_bytes() == a
    r = runner.invoke(
        app, ["motion", "sample", str(run), "--motion-model", "velocity", "--velocity-source", "cmd_vel", "-q"]
    )
    assert r.exit_code == 0, r.output


@pytest.mark.parametrize(
    "args, words",
    [
        (["--alpha", "0.1,-0.2,0.1,0.1"], "alpha2 = -0.2: must be a finite number >= 0"),
        (["--alpha", "0.1,nan,0.1,0.1"], "alpha2 = nan"),
        (["--alpha", "0.1,0.1"], "alpha: expected 4 values, got 2"),
        (["--noise", "cauchy"], "--noise cauchy: expected one of normal, triangular"),
        (["--motion-model", "ackermann"], "--motion-model ackermann: expected one of odometry, velocity"),
    ],
)
def test_bad_options_exit_2_and_write_nothing(run: Path, args: list[str], words: str) -> None:
    r = runner.invoke(app, ["motion", "sample", str(run), *args])
    assert r.exit_code == 2 and words in r.stderr
    assert not (run / "motion").exists()


def test_fit_from_the_runs_reference(run: Path, tmp_path: Path) -> None:
    r = runner.invoke(
        app, ["motion", "fit", str(run), "--reference", "reference", "--json", "-o", str(tmp_path / "m.toml")]
    )
    assert r.exit_code == 0, r.output
    d = json.loads(r.stdout)
    assert set(d) >= {"alpha1", "alpha2", "alpha3", "alpha4", "noise", "log_likelihood"}
    conf = tomllib.loads((tmp_path / "m.toml").read_text())["motion"]
    assert conf["alpha1"] == d["alpha1"] and conf["noise"] == d["noise"]
    assert (run / "motion_fit" / "fit.toml").exists() and (run / "motion_fit" / "fit.json").exists()
    # Each command owns its folder: a later `motion sample` leaves the fit alone, and the fit the samples.
    assert runner.invoke(app, ["motion", "sample", str(run), "-q"]).exit_code == 0
    assert (run / "motion_fit" / "fit.toml").exists() and (run / "motion" / "samples.parquet").exists()
    assert not (run / "motion" / "fit.toml").exists()
    r = runner.invoke(app, ["motion", "fit", str(run), "--reference", "reference", "--json"])
    assert r.exit_code == 0 and (run / "motion" / "samples.parquet").exists()


def test_fit_from_motion_files() -> None:
    odo, ref = dataset("mit-csail/odom_motions.dat"), dataset("mit-csail/scanmatched_motions.dat")
    r = runner.invoke(app, ["motion", "fit", "--odometry", str(odo), "--reference", str(ref), "--json"])
    assert r.exit_code == 0, r.output
    d = json.loads(r.stdout)
    assert all(d[f"alpha{i}"] > 0 for i in range(1, 5)) and d["n_motions"] == 2000


def test_fit_bad_input(tmp_path: Path) -> None:
    a = tmp_path / "a.dat"
    b = tmp_path / "b.dat"
    a.write_text("0.1 0 0\n0.1 0 0\n")
    b.write_text("0.1 0 0\n")
    r = runner.invoke(app, ["motion", "fit", "--odometry", str(a), "--reference", str(b)])
    assert r.exit_code == 2 and "has 2 motions but" in r.stderr
    b.write_text("0.1 0 zero\n0.1 0 0\n")
    r = runner.invoke(app, ["motion", "fit", "--odometry", str(a), "--reference", str(b)])
    assert r.exit_code == 2 and f"{b}: line 1: expected numbers" in r.stderr
    r = runner.invoke(app, ["motion", "fit", "--odometry", str(a)])
    assert r.exit_code == 2 and "needs --reference" in r.stderr


def test_velocity_model_refuses_scans_at_the_same_time(tmp_path: Path) -> None:
    log = tmp_path / "same.clf"
    log.write_text(
        "FLASER 2 1 1 0 0 0 0 0 0 10.0 h 10.0\n"
        "FLASER 2 1 1 0.1 0 0 0.1 0 0 10.5 h 10.5\n"
        "FLASER 2 1 1 0.2 0 0 0.2 0 0 10.5 h 10.5\n"
    )
    ingest(log, tmp_path / "run")
    r = runner.invoke(app, ["motion", "sample", str(tmp_path / "run"), "--motion-model", "velocity"])
    assert r.exit_code == 2 and "scan 2: time 10.500000 does not follow 10.500000" in r.stderr
    assert not (tmp_path / "run" / "motion").exists()
    assert runner.invoke(app, ["motion", "sample", str(tmp_path / "run"), "-q"]).exit_code == 0


def test_velocity_source_auto_prefers_commands(run: Path) -> None:
    r = runner.invoke(app, ["motion", "sample", str(run), "--motion-model", "velocity", "-q"])
    assert r.exit_code == 0
    meta = json.loads((run / "motion" / "meta.json").read_text())
    assert meta["config"]["velocity_source"] == "cmd_vel"
    for src in ("twist", "poses"):
        assert (
            runner.invoke(
                app, ["motion", "sample", str(run), "--motion-model", "velocity", "--velocity-source", src, "-q"]
            ).exit_code
            == 0
        )
        assert json.loads((run / "motion" / "meta.json").read_text())["config"]["velocity_source"] == src


def test_a_sparse_reference_is_paired_at_its_own_poses(tmp_path: Path) -> None:
    from pipeline.stages.motion import reference_at_scans
    from pipeline.store import load_ingest, write_tum
    from pipeline.types import Poses

    # by hand: poses at 0, 0.1 (a dense stretch) and 1.0 s (a gap); scans at 0.05, 0.5, 1.0
    at = reference_at_scans(np.array([0.0, 0.1, 1.0]), np.array([[0, 0, 0], [0.1, 0, 0], [1.0, 0, 0.0]]),
                            np.array([0.05, 0.5, 1.0]))
    np.testing.assert_allclose(at[0], [0.05, 0, 0], atol=1e-12)  # interpolated: 0.1 s apart
    assert np.isnan(at[1]).all()  # in a 0.9 s gap: not invented
    np.testing.assert_allclose(at[2], [1.0, 0, 0])  # its own pose
    # A simulated log's truth kept at every 4th scan (0.8 s apart), as a SLAM system's keyframes:
    # the fit pairs those scans (each pair over 4 scans of odometry), and finds the simulator's
    # alphas as the dense truth does, not the inflated ones interpolation made.
    r = runner.invoke(app, ["simulate", "office", "-o", str(tmp_path / "s.mcap"), "--steps", "800", "--seed", "2",
                            *(x for kv in ("motion.alpha1=0.05", "motion.alpha2=0.01", "motion.alpha3=0.02",
                                           "motion.alpha4=0.005") for x in ("--set", kv))])
    assert r.exit_code == 0, r.output
    ingest(tmp_path / "s.mcap", tmp_path / "run")
    ref = load_ingest(tmp_path / "run").reference
    write_tum(tmp_path / "key.tum", Poses(ref.t[::4], ref.x[::4], ref.y[::4], ref.theta[::4]))
    r = runner.invoke(app, ["motion", "fit", str(tmp_path / "run"), "--reference", str(tmp_path / "key.tum"),
                            "--noise", "normal", "--json"])
    assert r.exit_code == 0, r.output
    fit = json.loads(r.stdout)
    assert fit["n_motions"] == 200
    # Four steps' independent noise in one pair of four times the motion: a quarter of the
    # per-step alphas (a random walk). Measured: alpha1 0.0100, alpha3 0.00463 (the dense truth:
    # 0.0464, 0.0210); interpolated between the keyframes as before, alpha1 came out 0.550.
    assert fit["alpha3"] == pytest.approx(0.02 / 4, rel=0.3) and fit["alpha1"] < 0.05 / 2


def test_the_old_spellings_still_work_with_a_warning(run: Path) -> None:
    """--model and --every of `motion sample` are --motion-model and --sample-every now (--model is the
    sensor model's in filter and likelihood, --every the review's): the old ones work for a release."""
    import json

    r = runner.invoke(app, ["motion", "sample", str(run), "--model", "odometry", "--every", "7", "--json", "-q"])
    assert r.exit_code == 0, r.output
    assert "--model is now --motion-model" in r.stderr and "--every is now --sample-every" in r.stderr
    new = runner.invoke(app, ["motion", "sample", str(run), "--motion-model", "odometry", "--sample-every", "7",
                              "--json", "-q"])
    assert new.exit_code == 0 and "warning" not in new.stderr
    assert json.loads(r.stdout) == json.loads(new.stdout)
