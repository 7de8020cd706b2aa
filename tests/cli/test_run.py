"""``bayeslog run``: every stage end to end, per log format; skipping what is up to date."""

from __future__ import annotations

import json
import math
import os
import tomllib
from pathlib import Path

import pytest
from typer.testing import CliRunner

from cli.main import app
from pipeline.config import SECTIONS, check_partial, defaults, describe_defaults, effective, parse_set
from pipeline.errors import BadConfigError
from pipeline.stages.run import STAGES as ALL_STAGES
from pipeline.stages.run import run_pipeline
from pipeline.stages.simulate import OFFICE_MAP, simulate

#: What a run does unless asked for more (calibrate.enabled is off by default).
STAGES = [s for s in ALL_STAGES if s != "calibrate"]

runner = CliRunner()

# Truth of the simulated logs (the demo's), and settings that localize on them quickly.
TRUTH = ["sensor.sigma_hit=0.05", "sensor.z_hit=0.75", "sensor.z_short=0.1", "sensor.z_rand=0.1",
         "motion.alpha1=0.05", "motion.alpha2=0.01", "motion.alpha3=0.02", "motion.alpha4=0.002"]
FAST = ["sensor.fit=true", "motion.fit=true", "sensor.max_beams=90", "filter.global_init=beam",
        "filter.global_particles=30000", "filter.max_particles=3000", "filter.update_min_d=0.1",
        "filter.update_min_a=0.1", "review.every=5", "review.max_particles=200",
        # the pipeline's plumbing is tested here; the offline checks each have tests of their own
        "filter.reverse_pass=false", "filter.place_check=false", "filter.stretch_check=false"]


def _log(folder: Path, fmt: str, *, seed: int = 3, steps: int = 150) -> Path:
    out = folder / {"ros1": "s.bag", "ros2": "s_ros2", "mcap": "s.mcap", "carmen": "s.clf"}[fmt]
    simulate(OFFICE_MAP, out, format=fmt, seed=seed, steps=steps, overrides=TRUTH)
    return out


def _run(log: Path, run: Path, *extra: str) -> dict:
    return run_pipeline(log, run, user=parse_set([*FAST, *extra]), map_path=OFFICE_MAP)


@pytest.mark.parametrize("fmt", ["ros1", "ros2", "mcap", "carmen"])
def test_run_end_to_end_in_every_format(tmp_path: Path, fmt: str) -> None:
    log = _log(tmp_path, fmt)
    r = runner.invoke(app, ["run", str(log), "-o", str(tmp_path / "run"), "--map", str(OFFICE_MAP),
                            "--json", *(a for s in FAST for a in ("--set", s))])
    assert r.exit_code == 0, r.output
    summary = json.loads(r.stdout)
    assert summary["ran"] == list(STAGES)
    m = summary["metrics"]
    # Global localization with the fitted models on a 30 s log: measured 0.02-0.03 m.
    assert m["converged"] is True
    assert m["ate_rmse_m"] < 0.08 and m["ate_heading_rmse_deg"] < 2.0
    assert m["beam_agreement"] > 0.6
    run = tmp_path / "run"
    for p in ("ingest/scans.parquet", "map/map.yaml", "motion/samples.parquet", "motion_fit/fit.toml",
              "sensor/params.toml", "filter/trajectory.tum", "evaluate/metrics.json", "review.rrd"):
        assert (run / p).exists(), p
    # The fits found the simulator's truth, and the filter used them (the user set none of them).
    fit = tomllib.loads((run / "sensor" / "params.toml").read_text())["sensor"]
    assert fit["sigma_hit"] == pytest.approx(0.05, rel=0.15)
    used = json.loads((run / "filter" / "meta.json").read_text())["pipeline"]["config"]
    assert used["sensor"]["field_sigma_hit"] == fit["field_sigma_hit"]
    motion = tomllib.loads((run / "motion_fit" / "fit.toml").read_text())["motion"]
    assert used["motion"]["alpha3"] == motion["alpha3"]


def test_second_run_skips_and_one_key_reruns_only_what_follows(tmp_path: Path) -> None:
    log = _log(tmp_path, "mcap", steps=100)
    run = tmp_path / "run"
    first = _run(log, run)
    assert first["ran"] == list(STAGES)
    stamps = {p: p.stat().st_mtime_ns for p in run.rglob("*") if p.is_file()}
    again = _run(log, run)
    assert again["ran"] == [] and again["skipped"] == list(STAGES)
    assert {p: p.stat().st_mtime_ns for p in run.rglob("*") if p.is_file()} == stamps
    assert again["metrics"] == first["metrics"]
    # A filter key: the filter and what reads its output.
    assert _run(log, run, "filter.max_particles=2000")["ran"] == ["filter", "evaluate", "review"]
    # A review key: the review alone.
    assert _run(log, run, "filter.max_particles=2000", "review.every=3")["ran"] == ["review"]
    # An evaluation key: the evaluation alone (the review does not read it).
    assert _run(log, run, "filter.max_particles=2000", "review.every=3", "evaluate.max_diff=0.02")["ran"] == ["evaluate"]
    # A motion key the user sets over the fit: motion sampling, the filter and after.
    last = ("filter.max_particles=2000", "review.every=3", "evaluate.max_diff=0.02", "motion.alpha1=0.1")
    r = _run(log, run, *last)
    assert r["ran"] == ["motion", "filter", "evaluate", "review"]
    used = json.loads((run / "filter" / "meta.json").read_text())["pipeline"]["config"]["motion"]
    assert used["alpha1"] == 0.1
    # An input file touched, its content the same: nothing (inputs are compared by content).
    os.utime(log)
    assert _run(log, run, *last)["ran"] == []
    # The run copied elsewhere (times not kept) and the log given by another path: still up to date.
    import shutil

    moved = tmp_path / "moved"
    moved.mkdir()
    shutil.copy(log, moved / log.name)
    shutil.copytree(run, tmp_path / "copy", copy_function=shutil.copy)
    assert _run(moved / log.name, tmp_path / "copy", *last)["ran"] == []
    # The log's content changed (another simulator seed): everything from there on.
    (tmp_path / "other").mkdir()
    shutil.copy(_log(tmp_path / "other", "mcap", seed=4, steps=100), log)
    r = _run(log, run, *last)
    assert r["ran"] == list(STAGES) and next(s for s in r["stages"] if s["stage"] == "ingest")["why"] == f"{log.resolve()} changed"
    # --force reruns all, up to date or not.
    r = run_pipeline(log, run, user=parse_set(FAST), map_path=OFFICE_MAP, force=True)
    assert r["ran"] == list(STAGES) and all(s["why"] == "--force" for s in r["stages"] if s["status"] == "ran")


def test_a_corrupt_log_exits_2_and_keeps_the_good_outputs(tmp_path: Path) -> None:
    log = _log(tmp_path, "mcap", steps=60)
    run = tmp_path / "run"
    _run(log, run, "review.enabled=false")
    before = {p: p.read_bytes() for p in run.rglob("*") if p.is_file()}
    data = log.read_bytes()
    log.write_bytes(data[: len(data) // 2] + b"\x00garbage" * 64)
    r = runner.invoke(app, ["run", str(log), "-o", str(run), "--map", str(OFFICE_MAP),
                            *(a for s in FAST for a in ("--set", s)), "--set", "review.enabled=false"])
    assert r.exit_code == 2, r.output
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and str(log) in lines[0] and "Traceback" not in r.output
    after = {p: p.read_bytes() for p in run.rglob("*") if p.is_file()}
    assert after == before


def test_without_a_map_or_reference_it_says_what_to_give(tmp_path: Path) -> None:
    log = _log(tmp_path, "carmen", steps=30)
    text = "\n".join(ln for ln in log.read_text().splitlines() if not ln.startswith("TRUEPOS"))
    log.write_text(text + "\n")
    r = runner.invoke(app, ["run", str(log), "-o", str(tmp_path / "run")])
    assert r.exit_code == 2
    assert "no map" in r.stderr and "--map" in r.stderr


def test_config_file_errors_name_the_key_and_the_range(tmp_path: Path) -> None:
    log = _log(tmp_path, "mcap", steps=30)
    cases = {
        "[filter]\nmax_particles = 0\n": "filter.max_particles = 0: expected an integer in [1, 100000000]",
        "[filter]\nparticels = 10\n": "filter.particels: unknown key; expected one of method,",
        "[filter]\nalpha1 = 0.1\n": "filter.alpha1: unknown key; the filter's motion noise is motion.alpha1",
        "[filtre]\nparticles = 10\n": "[filtre]: unknown section",
        "[motion]\nnoise = \"cauchy\"\n": "motion.noise = 'cauchy': expected one of normal, triangular",
        "[review]\nenabled = 1\n": "review.enabled = 1: expected true or false",
        "[sensor]\nsigma_hit = 0\n": "sensor.sigma_hit = 0: expected a number in (0, 100]",
        "particles = 3\n": "particles: a key outside any [section]",
        "[filter\n": "not valid TOML",
        "[sensor]\nz_hit = 0.5\n": "sensor.z_hit + z_short + z_max + z_rand = 0.65",
        "[filter]\nmin_particles = 900\nmax_particles = 800\n": "min_particles = 900, max_particles = 800",
    }
    for text, expected in cases.items():
        conf = tmp_path / "c.toml"
        conf.write_text(text)
        r = runner.invoke(app, ["run", str(log), "-o", str(tmp_path / "run"), "--config", str(conf)])
        assert r.exit_code == 2, text
        assert expected in r.stderr, (text, r.stderr)
        # a single key's mistake names the file; keys that disagree are named by their keys
        assert str(conf) in r.stderr or "+" in expected or "," in expected
    conf.write_bytes(b"[filter]\nseed = 1 # \xff\xfe\n")  # Latin-1, not UTF-8
    r = runner.invoke(app, ["run", str(log), "-o", str(tmp_path / "run"), "--config", str(conf)])
    assert r.exit_code == 2 and f"{conf}" in r.stderr and "not UTF-8 text" in r.stderr, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
    r = runner.invoke(app, ["run", str(log), "-o", str(tmp_path / "run"), "--set", "filter.seed=-1"])
    assert r.exit_code == 2 and "--set filter.seed = -1: expected an integer >= 0" in r.stderr
    assert not (tmp_path / "run").exists()  # nothing was started on a bad config


def test_config_checks_the_keys_that_must_agree_as_run_does() -> None:
    for sets, expected in (
        (["filter.min_particles=900", "filter.max_particles=800"], "min_particles = 900, max_particles = 800"),
        (["sensor.z_hit=0.9", "sensor.z_short=0.9", "sensor.z_max=0.9", "sensor.z_rand=0.9"],
         "sensor.z_hit + z_short + z_max + z_rand = 3.6"),
    ):
        r = runner.invoke(app, ["config", *[a for s in sets for a in ("--set", s)]])
        assert r.exit_code == 2 and expected in r.stderr, r.stderr
    assert runner.invoke(app, ["config", "--set", "filter.min_particles=800"]).exit_code == 0


def test_config_prints_defaults_that_read_back_as_the_defaults() -> None:
    r = runner.invoke(app, ["config"])
    assert r.exit_code == 0
    text = r.stdout
    assert text == describe_defaults()
    back = effective(check_partial(tomllib.loads(text)))
    same = json.dumps(back, sort_keys=True) == json.dumps(defaults(), sort_keys=True)
    assert same
    for section, keys in SECTIONS.items():
        assert f"[{section}]" in text
        for name, spec in keys.items():
            assert f"# {spec.help}" in text, name
    # --set shows the effective value
    r = runner.invoke(app, ["config", "--set", "filter.max_particles=1234"])
    assert "particles = 1234" in r.stdout


def test_set_values_are_read_as_toml_and_checked() -> None:
    p = parse_set(["filter.max_particles=2000", "filter.method=histogram", "map.file=/x/m.yaml",
                   "filter.x=nan", "review.enabled=false", "motion.alpha1=1"])
    assert p["filter"] == {"max_particles": 2000, "method": "histogram", "x": p["filter"]["x"]}
    assert math.isnan(p["filter"]["x"])
    assert p["map"]["file"] == "/x/m.yaml" and p["review"]["enabled"] is False
    assert p["motion"]["alpha1"] == 1.0 and isinstance(p["motion"]["alpha1"], float)
    for bad in ("filter.max_particles=1.5", "filter.max_particles", "particles=3", "filter.method=pf"):
        with pytest.raises(BadConfigError):
            parse_set([bad])


def test_diverging_with_fail_on_divergence_exits_1_after_writing_everything(tmp_path: Path) -> None:
    # The robot is carried 10 m mid-log; told not to re-localize, the filter stays lost.
    log = tmp_path / "k.mcap"
    r = runner.invoke(app, ["simulate", "office", "-o", str(log), "--steps", "160", "--seed", "3",
                            "--kidnap-at", "80"])
    assert r.exit_code == 0, r.output
    args = ["run", str(log), "-o", str(tmp_path / "run"), "--map", str(OFFICE_MAP), "--set", "filter.init=reference",
            "--set", "filter.relocalize=false", "--set", "filter.fail_on_divergence=true",
            "--set", "review.enabled=false"]
    r = runner.invoke(app, args)
    assert r.exit_code == 1, r.output
    assert "the filter lost track at scan" in r.stderr and "not re-localized" in r.stderr
    meta = json.loads((tmp_path / "run" / "filter" / "meta.json").read_text())
    assert 80 < meta["lost_at_scans"][0] <= 95 and meta["relocalized_at_scans"] == []
    assert (tmp_path / "run" / "evaluate" / "metrics.json").exists()


@pytest.mark.parametrize("command", [["ingest"], ["map", "build"], ["motion", "sample"], ["sensor", "fit"],
                                     ["likelihood"], ["filter"], ["evaluate"], ["review"], ["simulate"], ["run"],
                                     ["config"]])
def test_every_stage_command_takes_config_and_set(command: list[str]) -> None:
    r = runner.invoke(app, [*command, "--help"])
    assert r.exit_code == 0 and "--config" in r.stdout and "--set" in r.stdout


def test_a_stage_command_reads_the_config_and_its_own_flags_win(tmp_path: Path) -> None:
    from tests.conftest import simulated_run

    run = simulated_run(tmp_path, seed=2, steps=40)
    conf = tmp_path / "c.toml"
    conf.write_text("[filter]\nmax_particles = 700\nmin_particles = 100\ninit = \"reference\"\n[motion]\nalpha1 = 0.07\n")
    r = runner.invoke(app, ["filter", str(run), "--config", str(conf), "--set", "filter.seed=5", "--json"])
    assert r.exit_code == 0, r.output
    cfg = json.loads(r.stdout)["config"]
    assert cfg["max_particles"] == 700 and cfg["min_particles"] == 100 and cfg["alpha"][0] == 0.07
    r = runner.invoke(app, ["filter", str(run), "--config", str(conf), "--max-particles", "800", "--json"])
    assert json.loads(r.stdout)["config"]["max_particles"] == 800
    r = runner.invoke(app, ["evaluate", str(run), "--set", "evaluate.converged_within=0.01", "--json"])
    assert r.exit_code == 0, r.output
    assert json.loads(r.stdout)["convergence"]["within_m"] == 0.01


def test_the_readme_config_reference_lists_every_key_with_its_default() -> None:
    from pipeline.config import toml_value

    readme = (Path(__file__).resolve().parents[2] / "README.md").read_text()
    for section, keys in SECTIONS.items():
        for name, spec in keys.items():
            row = f"| `{section}.{name}` | `{toml_value(spec.default)}` | {spec.allowed()} |"
            assert row in readme, row


def test_a_killed_stage_s_temporary_folder_is_removed_by_the_next_run(tmp_path: Path) -> None:
    import socket
    import subprocess

    log = _log(tmp_path, "mcap", steps=30)
    run = tmp_path / "run"
    _run(log, run, "review.enabled=false")
    dead = subprocess.Popen(["true"])
    dead.wait()
    host = socket.gethostname()
    stale = run / f".filter.tmp-{host}-{dead.pid}-abc123"
    stale.mkdir()
    (stale / "trajectory.parquet").write_bytes(b"half")
    alive = run / f".filter.tmp-{host}-{os.getpid()}-def456"  # a live process's: kept
    alive.mkdir()
    other = run / f".filter.tmp-elsewhere-{dead.pid}-ghi789"  # another host's: cannot tell, kept
    other.mkdir()
    summary = _run(log, run, "review.enabled=false")
    assert summary["removed_temporaries"] == [str(stale)]
    assert not stale.exists() and alive.exists() and other.exists()


def test_a_key_renamed_to_nav2_s_name_is_exit_2_naming_the_new_one(tmp_path: Path) -> None:
    r = runner.invoke(app, ["config", "--set", "filter.particles=2000"])
    assert r.exit_code == 2 and "filter.max_particles" in r.output and "Traceback" not in r.output
    c = tmp_path / "old.toml"
    c.write_text("[filter]\nparticles = 2000\n")
    r = runner.invoke(app, ["config", "--config", str(c)])
    assert r.exit_code == 2 and "renamed filter.max_particles" in r.output
    # and the others renamed to nav2's: a key, and a value
    r = runner.invoke(app, ["config", "--set", "ingest.max_range=30"])
    assert r.exit_code == 2 and "renamed ingest.laser_max_range" in r.output
    r = runner.invoke(app, ["config", "--set", "sensor.model=field"])
    assert r.exit_code == 2 and "renamed likelihood_field" in r.output and "Traceback" not in r.output
    r = runner.invoke(app, ["config", "--set", "ingest.laser_max_range=30", "--set", "sensor.model=likelihood_field_prob"])
    assert r.exit_code == 0 and "laser_max_range = 30.0" in r.output


def test_beam_skipping_is_nav2_s_likelihood_field_prob() -> None:
    from pipeline.stages.filter import mcl_config

    with pytest.raises(BadConfigError, match="likelihood_field_prob"):
        mcl_config(effective(parse_set(["sensor.do_beamskip=true"])))
    cfg = mcl_config(effective(parse_set(["sensor.do_beamskip=true", "sensor.model=likelihood_field_prob"])))
    assert cfg.measurement == "field" and cfg.do_beamskip
    assert mcl_config(effective(parse_set(["sensor.model=beam"]))).measurement == "beam"


def test_every_stage_s_meta_json_says_where_its_time_went(tmp_path: Path) -> None:
    # One small run, calibrate on too (a round): each stage's timings.phases_s are its steps,
    # never more than its total_s and most of it (measured: 94-100 % of every stage's total).
    log = _log(tmp_path, "mcap", steps=60)
    run = tmp_path / "run"
    summary = _run(log, run, "calibrate.enabled=true", "calibrate.rounds=1", "filter.global_particles=5000")
    assert summary["ran"] == list(ALL_STAGES)
    for stage in ALL_STAGES:
        timings = json.loads((run / stage / "meta.json").read_text())["timings"]
        phases = timings["phases_s"]
        assert timings["total_s"] > 0 and phases and all(v >= 0 for v in phases.values()), stage
        assert 0.5 * timings["total_s"] < sum(phases.values()) <= timings["total_s"], (stage, timings)
        for name, work in timings.get("work", {}).items():
            assert name in phases and work["kernel"] in ("gather", "rng", "ray") and work["n"] > 0, (stage, work)
    meta = {s: json.loads((run / s / "meta.json").read_text())["timings"] for s in ("ingest", "motion", "filter")}
    # the keys other code reads are kept
    assert {"read_s", "write_s"} <= set(meta["ingest"]) and "sample_s" in meta["motion"]
    assert {"motion", "measurement", "resampling"} <= set(meta["filter"]["phases_s"]) and "per_update_ms" in meta["filter"]
    assert "fit" in meta["motion"]["phases_s"]  # the run's motion stage fitted the alphas too


def test_a_phase_timer_sums_phases_and_laps_within_its_total() -> None:
    from pipeline.timing import PhaseTimer

    timer = PhaseTimer()
    for _ in range(2):
        with timer.phase("a"):
            sum(range(1000))
    timer.lap("b")
    timer.work("a", "gather", 10)
    timer.work("a", "gather", 5)
    out = timer.timings(old_s=1.0)
    assert set(out["phases_s"]) == {"a", "b"} and out["old_s"] == 1.0
    assert sum(out["phases_s"].values()) <= out["total_s"]
    assert out["work"] == {"a": {"kernel": "gather", "n": 15}}
    with pytest.raises(ValueError):
        timer.work("a", "ray", 1)
    more = PhaseTimer()
    with more.phase("c"):
        pass
    ext = more.extend(out)
    assert set(ext["phases_s"]) == {"a", "b", "c"} and ext["total_s"] >= out["total_s"]
