"""``make -j2 -f datasets/batch.mk``: every dataset with a config through `bayeslog run`,
reruns only what changed, one report at the end. Driven on a manifest of two simulated logs
so that it takes seconds; the real manifest's runnable datasets are checked to be named."""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from pipeline.stages.simulate import OFFICE_MAP, simulate

ROOT = Path(__file__).resolve().parents[2]
BAYESLOG = Path(sys.executable).parent / "bayeslog"

CONFIG = """
[dataset.config.filter]
global_init = "beam"
global_particles = 20000
max_particles = 2000
update_min_d = 0.1
update_min_a = 0.1
reverse_pass = false
place_check = false
stretch_check = false

[dataset.config.sensor]
field_sigma_hit = 0.1
max_beams = 90

[dataset.config.review]
every = 5
max_particles = 100
likelihood = false
"""


def _file(data: Path, rel: str) -> str:
    p = data / rel
    digest = hashlib.sha256(p.read_bytes()).hexdigest()
    return f'path = "{rel}"\nsha256 = "{digest}"\nsize = {p.stat().st_size}\nurl = "https://example.org/{rel}"\n'


def _manifest(data: Path, *, extra: str = "") -> str:
    out = ""
    for name in ("sim-a", "sim-b"):
        out += f'[[dataset]]\nname = "{name}"\nformat = "mcap"\norigin = "simulated"\nmap = "sim/office.yaml"\n'
        out += _file(data, f"sim/{name}.mcap") + CONFIG + (extra if name == "sim-b" else "")
        for rel in ("sim/office.yaml", "sim/office.pgm"):
            out += "\n[[dataset.files]]\n" + _file(data, rel)
        out += "\n"
    return out


def _make(tmp: Path, *args: str) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "CI": ""}
    env.pop("BAYESLOG_MANIFEST", None)
    return subprocess.run(
        ["make", "-j2", "-f", "datasets/batch.mk", f"MANIFEST={tmp / 'manifest.toml'}", f"DATA={tmp / 'data'}",
         f"RUNS={tmp / 'runs'}", f"BAYESLOG={BAYESLOG}", *args],
        cwd=ROOT, env=env, capture_output=True, text=True, timeout=600,
    )


@pytest.mark.long
@pytest.mark.slow
def test_batch_make_runs_every_dataset_then_only_what_changed(tmp_path: Path) -> None:
    data = tmp_path / "data"
    (data / "sim").mkdir(parents=True)
    for name, seed in (("sim-a", 1), ("sim-b", 2)):
        simulate(OFFICE_MAP, data / "sim" / f"{name}.mcap", seed=seed, steps=80)
    shutil.copy(OFFICE_MAP, data / "sim" / "office.yaml")
    shutil.copy(OFFICE_MAP.with_suffix(".pgm"), data / "sim" / "office.pgm")
    manifest = tmp_path / "manifest.toml"
    manifest.write_text(_manifest(data))
    runs = tmp_path / "runs"

    r = _make(tmp_path)
    assert r.returncode == 0, r.stdout + r.stderr
    for name in ("sim-a", "sim-b"):
        assert (runs / name / "review.rrd").stat().st_size > 1000
        m = json.loads((runs / name / "evaluate" / "metrics.json").read_text())
        assert m["ate"]["rmse"] < 0.1  # global localization on the simulated office, beam-proposed start
    report = (runs / "report.txt").read_text().splitlines()
    assert len(report) == 3 and str(runs / "sim-a") in report[1] and str(runs / "sim-b") in report[2]
    assert "ate_rmse_m" in report[0]

    # Nothing changed: make has nothing to do.
    assert _make(tmp_path, "-q").returncode == 0

    # One dataset's config changes: the manifest is newer, so both configs are rewritten, but
    # `bayeslog run` reruns only the changed one's filter and what follows.
    filt = {n: (runs / n / "filter" / "meta.json").stat().st_mtime_ns for n in ("sim-a", "sim-b")}
    ingest = {n: (runs / n / "ingest" / "meta.json").stat().st_mtime_ns for n in ("sim-a", "sim-b")}
    manifest.write_text(_manifest(data, extra="\n[dataset.config.evaluate]\nmax_diff = 0.02\n"))
    r = _make(tmp_path)
    assert r.returncode == 0, r.stdout + r.stderr
    assert (runs / "sim-a" / "filter" / "meta.json").stat().st_mtime_ns == filt["sim-a"]
    assert (runs / "sim-b" / "filter" / "meta.json").stat().st_mtime_ns == filt["sim-b"]  # evaluate only
    stamped = json.loads((runs / "sim-b" / "evaluate" / "meta.json").read_text())["pipeline"]
    assert stamped["config"]["evaluate"]["max_diff"] == 0.02
    assert all((runs / n / "ingest" / "meta.json").stat().st_mtime_ns == ingest[n] for n in ingest)
    assert _make(tmp_path, "-q").returncode == 0

    # A log touched: make calls bayeslog run again, which finds every input's content the same and
    # reruns no stage (a dataset's content cannot change: its checksum is the manifest's; tests/cli/
    # test_run.py changes a log's content and sees every stage rerun)
    os.utime(data / "sim" / "sim-a.mcap")
    assert _make(tmp_path, "-q").returncode != 0
    r = _make(tmp_path)
    assert r.returncode == 0, r.stderr[-3000:]
    assert all((runs / n / "ingest" / "meta.json").stat().st_mtime_ns == ingest[n] for n in ingest)
    assert (runs / "sim-a" / "filter" / "meta.json").stat().st_mtime_ns == filt["sim-a"]


def test_the_real_manifest_names_its_runnable_datasets() -> None:
    r = subprocess.run([str(BAYESLOG), "datasets", "list", "--names"], capture_output=True, text=True,
                       env={k: v for k, v in os.environ.items() if k != "BAYESLOG_MANIFEST"})
    assert r.returncode == 0
    assert r.stdout.split() == ["mit-csail-corrected", "intel-gfs", "aces-corrected", "csail-corrected",
                                "freiburg-079-corrected", "intel-corrected", "wean-hall-1", "wean-hall-3",
                                "turtlebot4-mac"]
    # what describes the data (its map), never tuning: the defaults are for logs nobody tuned
    r = subprocess.run([str(BAYESLOG), "datasets", "config", "wean-hall-1"], capture_output=True, text=True)
    assert r.returncode == 0 and "wean.dat" in r.stdout
    assert "[filter]" not in r.stdout and "[sensor]" not in r.stdout and "[motion]" not in r.stdout
