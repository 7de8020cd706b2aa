"""Garbled inputs through the real command line: exit 2 and one line on stderr, no traceback.

Each input here made the command crash (exit 1 and a traceback) or print two lines before.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

from cli.main import app

runner = CliRunner()
ROOT = Path(__file__).resolve().parents[2]
GOOD_CARMEN = "ODOM 0 0 0 0 0 0 1.0 h 1.0\nFLASER 3 1 2 3 0 0 0 0 0 0 1.5 h 1.5\nODOM 0.1 0 0 0 0 0 2.0 h 2.0\n"


def _one_error_line(stderr: str) -> str:
    lines = stderr.splitlines()
    assert len(lines) == 1, stderr
    assert lines[0].startswith("bayeslog: error: ") and "Traceback" not in stderr, stderr
    return lines[0]


@pytest.mark.parametrize(
    ("log", "where"),
    [
        (GOOD_CARMEN + "FLASER 1 5 0 0 0 0 0 0 2.5 h 2.5\n", "line 4: FLASER: expected at least 2 readings"),
        ("PARAM robot_front_laser_max 5O nohost 0\n" + GOOD_CARMEN, "line 1: PARAM robot_front_laser_max"),
        (GOOD_CARMEN.replace("FLASER 3 1 2", "FLASER 3 1 \xe92"), "line 2: not ASCII text at byte 11"),
    ],
)
def test_a_garbled_carmen_log_is_exit_2_with_one_line(tmp_path: Path, log: str, where: str) -> None:
    path = tmp_path / "log.clf"
    path.write_bytes(log.encode("latin-1"))
    r = runner.invoke(app, ["ingest", str(path), "-o", str(tmp_path / "run")])
    assert r.exit_code == 2, (r.exit_code, r.output, r.exception)
    assert _one_error_line(r.stderr).startswith(f"bayeslog: error: {path}: {where}")
    assert not (tmp_path / "run" / "ingest").exists()


def test_a_garbled_config_and_set_are_exit_2_with_one_line(tmp_path: Path) -> None:
    log = tmp_path / "log.clf"
    log.write_text(GOOD_CARMEN)
    conf = tmp_path / "c.toml"
    conf.write_text("[ingest]\nformat = " + "[" * 5000 + "\n")
    r = runner.invoke(app, ["ingest", str(log), "-o", str(tmp_path / "run"), "--config", str(conf)])
    assert r.exit_code == 2, (r.output, r.exception)
    assert f"{conf}: not valid TOML" in _one_error_line(r.stderr)
    r = runner.invoke(app, ["ingest", str(log), "-o", str(tmp_path / "run"), "--set", "ingest.form\nat=carmen"])
    assert r.exit_code == 2, (r.output, r.exception)
    assert "--set ingest.'form\\nat': unknown key" in _one_error_line(r.stderr)


def test_a_garbled_map_is_exit_2_with_one_line(tmp_path: Path) -> None:
    log = tmp_path / "log.clf"
    log.write_text(GOOD_CARMEN)
    assert runner.invoke(app, ["ingest", str(log), "-o", str(tmp_path / "run")]).exit_code == 0
    for name, data in (("m.yaml", b"image: m.pgm\nresolution: \x00\n"), ("m.dat", b"0 1\n\xff\n")):
        path = tmp_path / name
        path.write_bytes(data)
        r = runner.invoke(app, ["map", "load", str(path), str(tmp_path / "run")])
        assert r.exit_code == 2, (r.output, r.exception)
        assert f"{path}: line 2: " in _one_error_line(r.stderr)


def test_a_garbled_log_through_the_real_process(tmp_path: Path) -> None:
    """The installed entry point's own process: exit 2, one stderr line, nothing else."""
    path = tmp_path / "log.clf"
    path.write_text(GOOD_CARMEN + "RLASER 0 0 0 0 0 0 0 2.5 h 2.5\n")
    p = subprocess.run(
        [sys.executable, "-c", "from cli.main import main; main()", "ingest", str(path), "-o", str(tmp_path / "run")],
        capture_output=True, text=True, timeout=120, cwd=ROOT,
    )
    assert p.returncode == 2, (p.returncode, p.stderr)
    assert p.stderr == f"bayeslog: error: {path}: line 4: RLASER: expected at least 2 readings over 180 degrees, got 0\n"
