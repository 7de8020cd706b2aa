"""The command line through typer's CliRunner: exit codes, one-line messages, JSON."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from cli.main import app
from pipeline.sources.synthetic import box_room_log
from pipeline.stages.convert import write_log
from tests.conftest import dataset

runner = CliRunner()


def _log(tmp_path: Path, name: str = "room.mcap", fmt: str = "mcap") -> Path:
    p = tmp_path / name
    write_log(box_room_log(np.random.default_rng(0), n_scans=30), p, fmt)
    return p


def test_info_json_lists_streams_and_roles(tmp_path: Path) -> None:
    r = runner.invoke(app, ["info", str(_log(tmp_path)), "--json"])
    assert r.exit_code == 0, r.output
    d = json.loads(r.stdout)
    assert d["format"] == "mcap"
    assert (
        d["roles"]["scans"] == "/scan"
        and d["roles"]["odometry"] == "/odom"
        and d["roles"]["reference"] == "/ground_truth"
    )
    counts = {s["name"]: s["count"] for s in d["streams"]}
    assert counts["/scan"] == 30 and counts["/odom"] == 121
    assert abs(d["duration"] - 6.0) < 1e-6


def test_info_text(tmp_path: Path) -> None:
    r = runner.invoke(app, ["info", str(_log(tmp_path, "room.bag", "ros1"))])
    assert r.exit_code == 0
    assert "format:    ros1" in r.stdout and "/scan" in r.stdout and "-> scans" in r.stdout
    assert "frames:" in r.stdout


def test_info_prints_the_turtlebot_s_laser_mount() -> None:
    r = runner.invoke(app, ["info", str(dataset("turtlebot4-mac/bags/macfirst_floor_take_2"))])
    assert r.exit_code == 0, r.output
    assert "frames:    odom -> base_link (odometry); laser rplidar_link" in r.stdout
    # the rplidar sits turned a quarter turn on the base (the TF ingest also reads)
    assert "laser:     mounted at x 0.004 m, y 0.000 m, yaw 90.0 deg on base_link" in r.stdout


def test_ingest_writes_the_run_directory(tmp_path: Path) -> None:
    run = tmp_path / "run"
    r = runner.invoke(app, ["ingest", str(_log(tmp_path)), "-o", str(run), "--json"])
    assert r.exit_code == 0, r.output
    out = json.loads(r.stdout)
    assert out["counts"]["scans"]["count"] == 30
    for name in ("odometry.parquet", "scans.parquet", "reference.parquet", "cmd_vel.parquet", "meta.json"):
        assert (run / "ingest" / name).exists()
    assert not [p for p in run.iterdir() if p.name.startswith(".")]


def test_missing_file_is_exit_2_with_one_line(tmp_path: Path) -> None:
    r = runner.invoke(app, ["ingest", str(tmp_path / "nope.bag"), "-o", str(tmp_path / "run")])
    assert r.exit_code == 2
    lines = r.stderr.strip().splitlines()
    assert lines == [f"bayeslog: error: {tmp_path / 'nope.bag'}: no such file or directory"]
    assert "Traceback" not in r.output


def test_malformed_carmen_line_is_exit_2_naming_the_line(tmp_path: Path) -> None:
    p = tmp_path / "bad.clf"
    p.write_text("ODOM 0 0 0 0 0 0 1.0 h 1\nODOM 0 0 zero 0 0 0 2.0 h 1\n")
    r = runner.invoke(app, ["ingest", str(p), "-o", str(tmp_path / "run")])
    assert r.exit_code == 2
    assert (
        r.stderr.strip()
        == f"bayeslog: error: {p}: line 2: ODOM: expected numbers, could not convert string to float: 'zero'"
    )
    assert not (tmp_path / "run" / "ingest").exists()
    ok = runner.invoke(app, ["ingest", str(p), "-o", str(tmp_path / "run"), "--skip-bad"])
    assert ok.exit_code == 0 and "skipped 1 items" in ok.stderr


def test_empty_log_is_exit_2(tmp_path: Path) -> None:
    p = tmp_path / "empty.clf"
    p.write_text("")
    r = runner.invoke(app, ["info", str(p)])
    assert r.exit_code == 2 and "the file is empty" in r.stderr
    p.write_text("# only a comment\n")
    r = runner.invoke(app, ["ingest", str(p), "-o", str(tmp_path / "run"), "--format", "carmen"])
    assert r.exit_code == 2 and "nothing to ingest" in r.stderr


def test_unknown_format_is_exit_2(tmp_path: Path) -> None:
    r = runner.invoke(app, ["ingest", str(_log(tmp_path)), "-o", str(tmp_path / "r"), "--format", "rosbag9"])
    assert r.exit_code == 2 and "--format rosbag9: expected one of auto, ros1, ros2, mcap, carmen, cmu" in r.stderr


def test_failed_ingest_keeps_the_last_good_output(tmp_path: Path) -> None:
    run = tmp_path / "run"
    assert runner.invoke(app, ["ingest", str(_log(tmp_path)), "-o", str(run)]).exit_code == 0
    before = (run / "ingest" / "scans.parquet").read_bytes()
    bad = tmp_path / "bad.clf"
    bad.write_text("ODOM 0 0 0 0 0 0 1.0 h 1\nFLASER 2 1\n")
    assert runner.invoke(app, ["ingest", str(bad), "-o", str(run)]).exit_code == 2
    assert (run / "ingest" / "scans.parquet").read_bytes() == before
    assert not [p for p in run.iterdir() if p.name.startswith(".")]


def test_ambiguous_topics_exit_2_lists_them(tmp_path: Path) -> None:
    from tests.sources.test_rosbag import straight_run

    bag = straight_run("ros1", scan_topics=("/front", "/rear")).write(tmp_path / "two.bag")
    r = runner.invoke(app, ["ingest", str(bag), "-o", str(tmp_path / "run")])
    assert r.exit_code == 2
    assert (
        r.stderr.strip()
        == f"bayeslog: error: {bag}: 2 candidate scan topics (/front, /rear); choose one with --scan-topic"
    )
    r = runner.invoke(app, ["ingest", str(bag), "-o", str(tmp_path / "run"), "--scan-topic", "/rear"])
    assert r.exit_code == 0


def test_convert_by_suffix_and_refuses_to_overwrite(tmp_path: Path) -> None:
    src = _log(tmp_path)
    for out in ("a.bag", "b.clf", "c_dir"):
        r = runner.invoke(app, ["convert", str(src), "-o", str(tmp_path / out), "--json"])
        assert r.exit_code == 0, r.output
        assert json.loads(r.stdout)["scans"] == 30
    r = runner.invoke(app, ["convert", str(src), "-o", str(tmp_path / "a.bag")])
    assert r.exit_code == 2 and "already exists" in r.stderr
    r = runner.invoke(app, ["convert", str(src), "-o", str(tmp_path / "x.txt")])
    assert r.exit_code == 2 and "cannot tell the output format" in r.stderr


def test_demo_runs_the_whole_pipeline_and_a_second_demo_skips_it(tmp_path: Path) -> None:
    r = runner.invoke(app, ["demo", "-o", str(tmp_path / "demo"), "--json"])
    assert r.exit_code == 0, r.output
    summary = json.loads(r.stdout)
    assert summary["ran"] == ["ingest", "map", "motion", "sensor", "filter", "evaluate", "review"]
    m = summary["metrics"]
    # Measured: ATE RMSE 0.026 m, heading 0.63 deg, converged from the first scan.
    assert m["converged"] and m["ate_rmse_m"] < 0.05 and m["ate_heading_rmse_deg"] < 1.5
    stages = {s["stage"]: s for s in summary["stages"]}
    # The fits find the simulator's truth again (sigma_hit 0.05, alpha3 0.02).
    assert stages["sensor"]["sensor"]["sigma_hit"] == pytest.approx(0.05, rel=0.1)
    assert stages["motion"]["fit"]["alpha3"] == pytest.approx(0.02, rel=0.25)
    assert Path(summary["review"]).stat().st_size > 10_000
    r = runner.invoke(app, ["demo", "-o", str(tmp_path / "demo")])
    assert r.exit_code == 0, r.output
    assert r.stdout.count("up to date") == 7 and "ATE RMSE 0.0" in r.stdout and "rerun " in r.stdout


def test_ingest_real_bag_through_cli(tmp_path: Path) -> None:
    bag = dataset("turtlebot4-mac/bags/macfirst_floor_take_2")
    r = runner.invoke(app, ["ingest", str(bag), "-o", str(tmp_path / "run"), "--quiet"])
    assert r.exit_code == 0 and r.stdout == ""
    meta = json.loads((tmp_path / "run" / "ingest" / "meta.json").read_text())
    assert meta["counts"]["scans"]["count"] == 357


def test_info_on_text_logs(tmp_path: Path) -> None:
    r = runner.invoke(app, ["info", str(dataset("wean-hall/robotdata1.log")), "--json"])
    assert r.exit_code == 0
    d = json.loads(r.stdout)
    assert d["format"] == "cmu" and {s["name"]: s["count"] for s in d["streams"]} == {"O": 1505, "L": 713}
    r = runner.invoke(app, ["info", str(dataset("radish-corrected/aces-corrected.log.gz"))])
    assert r.exit_code == 0 and "format:    carmen" in r.stdout and "FLASER" in r.stdout


def test_the_viewer_is_found_in_bayeslog_s_own_environment(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import sys

    from cli.common import rerun_viewer

    beside = Path(sys.executable).parent / "rerun"
    assert beside.is_file()  # rerun-sdk installs its viewer beside the Python it was installed for
    monkeypatch.setenv("PATH", str(tmp_path))  # not on PATH: still found
    monkeypatch.chdir(tmp_path)
    assert rerun_viewer() == beside
    monkeypatch.chdir(beside.parents[2])  # from the checkout, the short form
    assert rerun_viewer() == beside.relative_to(beside.parents[2])


def _main(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    """The console entry point (what the `bayeslog` script runs), its exit code and output."""
    from cli.main import main

    with pytest.raises(SystemExit) as exc:
        main(argv)
    out = capsys.readouterr()
    return int(exc.value.code or 0), out.out, out.err


def test_version_alone_prints_it(capsys: pytest.CaptureFixture[str]) -> None:
    from pipeline import __version__

    assert _main(["--version"], capsys) == (0, f"{__version__}\n", "")


def test_a_usage_error_is_one_line_and_exit_2(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, err = _main(["filter", "--bogus"], capsys)
    assert code == 2 and out == ""
    assert err == "bayeslog: error: No such option: --bogus (try 'bayeslog filter -h')\n", err
    code, _, err = _main(["calibrate", "x", "--rounds", "0"], capsys)
    assert code == 2 and err.count("\n") == 1 and err.startswith("bayeslog: error: Invalid value for '--rounds'"), err


def test_help_keeps_units_and_sections_and_takes_dash_h(capsys: pytest.CaptureFixture[str]) -> None:
    """Help texts hold "[m]" and "[filter]": rich markup took them for styles and dropped them."""
    code, out, _ = _main(["filter", "-h"], capsys)
    assert code == 0 and "Initial x [m]" in out and "([filter], [motion], [sensor]" in out, out
    code, out, _ = _main(["motion", "fit", "-h"], capsys)
    assert code == 0 and "[motion] config section" in out


def test_a_closed_pipe_ends_quietly_with_exit_0() -> None:
    """`bayeslog config | head -1`: the reader is gone before the command writes; exit 0, no
    traceback (typer's answer is exit 1; Python's own at exit, 120 and a traceback)."""
    import os
    import subprocess
    import sys

    r, w = os.pipe()
    os.close(r)
    try:
        p = subprocess.run([sys.executable, "-c", "from cli.main import main; main()", "config"], stdout=w,
                           stderr=subprocess.PIPE, text=True, timeout=120, cwd=Path(__file__).resolve().parents[2])
    finally:
        os.close(w)
    assert p.returncode == 0 and p.stderr == "", (p.returncode, p.stderr)


def test_help_shows_each_config_backed_options_key_and_default(capsys: pytest.CaptureFixture[str]) -> None:
    """An option the config decides when it is not given says which key and what default."""
    from pipeline.config import defaults

    d = defaults()
    code, out, _ = _main(["filter", "-h"], capsys)
    text = " ".join(out.replace("│", " ").split())
    assert code == 0
    for dotted, shown in (("filter.max_particles", "5000"), ("sensor.max_beams", "60"), ("filter.update_min_d", "0.1"),
                          ("filter.init", "global"), ("filter.x", "none"), ("filter.fail_on_divergence", "false")):
        section, key = dotted.split(".")
        assert str(d[section][key]).lower().startswith(shown) or shown == "none", (dotted, d[section][key])
        assert f"({dotted}, default {shown})" in text, dotted
    alphas = ",".join(f"{d['motion'][f'alpha{i}']:g}" for i in range(1, 5))
    assert f"motion.alpha1..4, default {alphas}" in text
    code, out, _ = _main(["calibrate", "-h"], capsys)
    text = " ".join(out.replace("│", " ").split())
    assert f"(calibrate.rounds, default {d['calibrate']['rounds']})" in text
    assert f"(calibrate.lag, default {d['calibrate']['lag']})" in text
