"""``bayeslog batch``: logs x sweeps on a local process pool and on a real Dask cluster
(a ``dask scheduler`` and ``dask worker`` processes on 127.0.0.1, one of them killed mid-batch)."""

from __future__ import annotations

import contextlib
import csv
import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import pytest
from typer.testing import CliRunner

from cli.main import app
from pipeline.stages.simulate import OFFICE_MAP, simulate

runner = CliRunner()
DASK = Path(sys.executable).with_name("dask")
# short runs: a small global start, no pass from the end (tests/filters/test_reverse.py), place check or
# stretch check (tests/filters/test_placement.py), no recording
FAST = ["--set", "filter.global_particles=5000", "--set", "filter.reverse_pass=false",
        "--set", "filter.place_check=false", "--set", "filter.stretch_check=false", "--set", "review.enabled=false"]
SWEEP = ["--sweep", "filter.max_particles=1000,2000"]


@pytest.fixture(scope="module")
def logs(tmp_path_factory: pytest.TempPathFactory) -> list[Path]:
    d = tmp_path_factory.mktemp("logs")
    for i in range(2):
        simulate(OFFICE_MAP, d / f"log{i}.mcap", seed=i, steps=60)
    return [d / "log0.mcap", d / "log1.mcap"]


def _batch(logs: list[Path], runs: Path, *extra: str) -> list[str]:
    return ["batch", *map(str, logs), "-o", str(runs), "--map", str(OFFICE_MAP), *FAST, *extra]


def _csv(path: Path) -> list[dict[str, str]]:
    with path.open(newline="") as f:
        return list(csv.DictReader(f))


def _table(stdout: str) -> tuple[list[str], list[list[str]]]:
    lines = [line.split() for line in stdout.strip().splitlines()]
    return lines[0], lines[1:]


def _metas(runs: Path) -> dict[Path, int]:
    return {p: p.stat().st_mtime_ns for p in runs.glob("*/*/*/meta.json")}


EXPECTED = {f"log{i}/filter.max_particles-{p}" for i in range(2) for p in (1000, 2000)}


def _check_four_runs(runs: Path, stdout: str) -> list[dict[str, str]]:
    """Four run directories with metrics, a four-row table with the sweep, batch.csv."""
    assert {str(p.parent.parent.relative_to(runs)) for p in runs.glob("*/*/evaluate/metrics.json")} == EXPECTED
    header, rows = _table(stdout)
    assert header[:3] == ["run", "status", "filter.max_particles"] and "ate_rmse_m" in header and "worker" in header
    assert len(rows) == 4 and all(r[1] == "ok" for r in rows)
    assert sorted(r[2] for r in rows) == ["1000", "1000", "2000", "2000"]
    saved = _csv(runs / "batch.csv")
    assert len(saved) == 4 and {r["status"] for r in saved} == {"ok"}
    assert {Path(r["run"]).relative_to(runs).as_posix() for r in saved} == EXPECTED
    assert all(r["ate_rmse_m"] for r in saved)  # the metrics came along
    return saved


@pytest.mark.slow
def test_local_batch_two_logs_two_point_sweep_then_resumes(logs: list[Path], tmp_path: Path) -> None:
    runs = tmp_path / "runs"
    r = runner.invoke(app, _batch(logs, runs, *SWEEP))
    assert r.exit_code == 0, r.output + r.stderr
    saved = _check_four_runs(runs, r.stdout)
    assert all(row["ran"].split()[:2] == ["ingest", "map"] for row in saved)
    assert len({row["pid"] for row in saved}) == 2  # two local processes shared the work
    before = _metas(runs)
    assert len(before) == 4 * 5  # ingest map motion filter evaluate

    again = runner.invoke(app, [*_batch(logs, runs, *SWEEP), "--json"])
    assert again.exit_code == 0, again.stderr
    rows = json.loads(again.stdout)
    assert len(rows) == 4 and all(row["status"] == "ok" and row["ran"] == "" for row in rows)
    assert _metas(runs) == before  # no stage re-stamped its meta.json: every one was up to date


def test_bad_usage_is_exit_2_naming_it(logs: list[Path], tmp_path: Path) -> None:
    import dask
    import distributed  # noqa: F401  (its config defaults first: leaving the set below would drop them)

    assert runner.invoke(app, ["batch", "--help"], env={"TYPER_USE_RICH": "1"}).exit_code == 0
    runs = tmp_path / "runs"
    r = runner.invoke(app, _batch(logs, runs, "--sweep", "filter.alpha1=0.1,0.2"))
    assert r.exit_code == 2
    assert "--sweep filter.alpha1: unknown key" in r.stderr and "motion.alpha1" in r.stderr
    r = runner.invoke(app, _batch(logs, runs, "--sweep", "filter.max_particles=1000,0"))
    assert r.exit_code == 2 and "filter.max_particles = 0" in r.stderr
    r = runner.invoke(app, _batch([*logs, tmp_path / "nope.mcap"], runs))
    assert r.exit_code == 2 and "nope.mcap: no such log" in r.stderr
    assert not runs.exists()  # nothing ran

    address = f"tcp://127.0.0.1:{_free_port()}"
    with dask.config.set({"distributed.comm.timeouts.connect": "1s"}):
        r = runner.invoke(app, _batch(logs, runs, "--scheduler", address))
    assert r.exit_code == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and f"--scheduler {address}: cannot reach the Dask scheduler" in lines[0]


def test_a_bad_log_fails_alone(logs: list[Path], tmp_path: Path) -> None:
    bad = tmp_path / "broken.mcap"
    bad.write_bytes(b"\x89MCAP0\r\n" + b"not an mcap file" * 8)
    runs = tmp_path / "runs"
    r = runner.invoke(app, _batch([logs[0], bad, logs[1]], runs))
    assert r.exit_code == 1
    _, table = _table(r.stdout)
    assert [(row[0], row[1]) for row in table] == [
        (str(runs / "log0"), "ok"), (str(runs / "broken"), "failed"), (str(runs / "log1"), "ok")]
    assert f"failed: {runs / 'broken'}: {bad}" in r.stderr
    saved = _csv(runs / "batch.csv")
    assert [row["status"] for row in saved] == ["ok", "failed", "ok"]
    # a pipeline error is the run's result, reported once, not a crash to retry
    assert saved[1]["error"].startswith(str(bad)) and "attempt" not in saved[1]["error"]
    assert (runs / "log0" / "evaluate" / "metrics.json").exists()
    assert (runs / "log1" / "evaluate" / "metrics.json").exists()


def test_a_crashing_task_is_retried_then_reported(logs: list[Path], tmp_path: Path) -> None:
    runs = tmp_path / "runs"
    runs.mkdir()
    # a dangling link where the run directory goes: an OSError (FileExistsError), not a pipeline error
    # (a plain file there is the user's mistake, a clear pipeline error, and not retried)
    (runs / "log1").symlink_to(tmp_path / "nowhere")
    r = runner.invoke(app, [*_batch(logs, runs), "--retries", "1", "--json"])
    assert r.exit_code == 1
    rows = json.loads(r.stdout)
    assert [row["status"] for row in rows] == ["ok", "failed"]
    assert rows[1]["error"].startswith("FileExistsError") and rows[1]["error"].endswith("(after 2 attempts)")


# ---- a real Dask cluster -------------------------------------------------------------


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@dataclass
class Cluster:
    address: str
    workers: list[subprocess.Popen[bytes]]  # each its own process group: the nanny and its worker


@contextmanager
def dask_cluster(folder: Path, n_workers: int) -> Iterator[Cluster]:
    """``dask scheduler`` and ``n_workers`` ``dask worker`` processes on 127.0.0.1."""
    from distributed import Client

    folder.mkdir(parents=True, exist_ok=True)
    procs: list[subprocess.Popen[bytes]] = []

    def start(*args: str, log: str) -> subprocess.Popen[bytes]:
        with (folder / log).open("wb") as out:
            p = subprocess.Popen([str(DASK), *args], cwd=folder, stdout=out, stderr=subprocess.STDOUT,
                                 start_new_session=True)
        procs.append(p)
        return p

    try:
        port = _free_port()
        address = f"tcp://127.0.0.1:{port}"
        start("scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard", log="scheduler.log")
        workers = [
            start("worker", address, "--nthreads", "1", "--nworkers", "1", "--no-dashboard",
                  "--local-directory", str(folder / f"w{i}"), log=f"worker{i}.log")
            for i in range(n_workers)
        ]
        with Client(address, timeout=30, set_as_default=False) as client:
            client.wait_for_workers(n_workers, timeout=60)
        yield Cluster(address, workers)
    finally:
        for p in reversed(procs):
            if p.poll() is None:
                with _gone():
                    os.killpg(p.pid, signal.SIGTERM)
        for p in reversed(procs):
            try:
                p.wait(timeout=10)
            except subprocess.TimeoutExpired:
                with _gone():
                    os.killpg(p.pid, signal.SIGKILL)
                p.wait(timeout=10)


def _gone() -> contextlib.suppress:
    return contextlib.suppress(ProcessLookupError)  # it has already exited


def _worker_pids(address: str) -> dict[str, int]:
    from distributed import Client

    with Client(address, timeout=30, set_as_default=False) as client:
        return dict(client.run(os.getpid))


@pytest.mark.slow
def test_dask_batch_two_logs_two_point_sweep(logs: list[Path], tmp_path: Path) -> None:
    with dask_cluster(tmp_path / "cluster", 2) as cluster:
        pids = _worker_pids(cluster.address)
        runs = tmp_path / "runs"
        r = runner.invoke(app, _batch(logs, runs, *SWEEP, "--scheduler", cluster.address))
        assert r.exit_code == 0, r.output + r.stderr
        saved = _check_four_runs(runs, r.stdout)
    # the runs were done by the two dask workers, not here, and both took some
    assert {int(row["pid"]) for row in saved} == set(pids.values())
    assert os.getpid() not in {int(row["pid"]) for row in saved}


@pytest.fixture(scope="module")
def long_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    log = tmp_path_factory.mktemp("long") / "long.mcap"
    simulate(OFFICE_MAP, log, seed=3, steps=120)
    return log


def _long_batch(log: Path, runs: Path) -> list[str]:
    # each run takes seconds (ingest to evaluate's picture), the kill comes milliseconds into one
    return [sys.executable, "-m", "cli.main", "batch", str(log), "-o", str(runs), "--map", str(OFFICE_MAP),
            *FAST, "--sweep", "filter.seed=0,1,2", "--quiet"]


def _children(pid: int) -> dict[int, str]:
    """The child processes of ``pid`` and their command lines (Linux /proc)."""
    out = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
            if int(fields[1]) == pid:
                out[int(stat.parent.name)] = (stat.parent / "cmdline").read_bytes().replace(b"\0", b" ").decode()
        except (OSError, IndexError, ValueError):  # gone meanwhile
            continue
    return out


@pytest.mark.slow
def test_local_batch_survives_a_killed_process(long_log: Path, tmp_path: Path) -> None:
    runs = tmp_path / "runs"
    batch = subprocess.Popen(_long_batch(long_log, runs), cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + 60
        while not list(runs.glob("long/*/ingest")) and time.monotonic() < deadline and batch.poll() is None:
            time.sleep(0.02)
        pool = [pid for pid, cmd in _children(batch.pid).items() if "spawn_main" in cmd]
        assert len(pool) == 2, _children(batch.pid)
        os.kill(pool[0], signal.SIGKILL)  # breaks the pool: the batch must start a new one
        _, err = batch.communicate(timeout=120)
    finally:
        if batch.poll() is None:
            batch.kill()
            batch.wait()
    assert batch.returncode == 0, err.decode()
    saved = _csv(runs / "batch.csv")
    assert [row["status"] for row in saved] == ["ok"] * 3
    assert pool[0] not in {int(row["pid"]) for row in saved}


@pytest.mark.slow
def test_dask_batch_survives_a_killed_worker(long_log: Path, tmp_path: Path) -> None:
    runs = tmp_path / "runs"
    cmd = _long_batch(long_log, runs)
    with dask_cluster(tmp_path / "cluster", 2) as cluster:
        from distributed import Client

        pids = _worker_pids(cluster.address)
        victim_group = cluster.workers[0].pid
        victim = next(a for a, pid in pids.items() if os.getpgid(pid) == victim_group)
        batch = subprocess.Popen([*cmd, "--scheduler", cluster.address], cwd=tmp_path,
                                 stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        try:
            with Client(cluster.address, timeout=30, set_as_default=False) as client:
                deadline = time.monotonic() + 60
                busy: list[str] = []
                while not busy and time.monotonic() < deadline and batch.poll() is None:
                    busy = client.run(lambda dask_worker: [ts.key for ts in dask_worker.state.executing],
                                      workers=[victim])[victim]
                    time.sleep(0.05)
                assert busy, "the batch never started a task on the worker to kill"
                lost = int(busy[0].rsplit("-", 1)[1])  # keys end in the task's index
                started = runs / "long" / f"filter.seed-{lost}"
                while not started.exists() and time.monotonic() < deadline:  # inside run_pipeline
                    time.sleep(0.01)
                os.killpg(victim_group, signal.SIGKILL)
            _, err = batch.communicate(timeout=120)
        finally:
            if batch.poll() is None:
                batch.kill()
                batch.wait()
    assert batch.returncode == 0, err.decode()
    saved = _csv(runs / "batch.csv")
    assert [row["status"] for row in saved] == ["ok"] * 3
    assert all((Path(row["run"]) / "evaluate" / "metrics.json").exists() for row in saved)
    # the task that lost its worker was run again, to the end, by the one left
    assert int(saved[lost]["pid"]) == pids[next(a for a in pids if a != victim)]


def test_a_worker_of_two_uses_its_share_of_the_cores() -> None:
    """share_cores(k) in a fresh process: numba's parallel regions get cpu_count // k threads
    (at least 1), however many cores numba's pool was started with."""
    code = (
        "import numba; from pipeline.batch import share_cores; "
        "share_cores(2); a = numba.get_num_threads(); share_cores(10_000); print(a, numba.get_num_threads())"
    )
    root = Path(__file__).resolve().parents[2]
    out = subprocess.run([sys.executable, "-c", code], cwd=root, capture_output=True, text=True, check=True)
    assert out.stdout.split() == [str(max(1, (os.cpu_count() or 1) // 2)), "1"]
