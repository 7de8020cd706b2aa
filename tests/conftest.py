"""Shared fixtures: the real datasets beside the checkout, and rosbags-written bags."""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
DATASETS = Path(os.environ.get("BAYESLOG_SHARED_DATASETS", ROOT.parent / "shared" / "datasets"))


def dataset(rel: str) -> Path:
    """A file in ../shared/datasets; in CI a missing one fails the test, elsewhere skips it."""
    path = DATASETS / rel
    if not path.exists():
        if os.environ.get("CI"):
            pytest.fail(f"dataset {path} is missing (CI must have ../shared/datasets)")
        pytest.skip(f"dataset {path} not present")
    return path


def pytest_configure(config: pytest.Config) -> None:
    """One range-table cache (pipeline.cache) for the session's processes, the workers and the
    commands they start, in a folder of its own: the user's ~/.cache is not touched, and a table
    cast by one test is read by the next on that map (``make test`` spent ~1 min casting the same
    few maps again)."""
    if hasattr(config, "workerinput") or "BAYESLOG_CACHE" in os.environ:
        return  # a worker (it inherited the controller's), or the caller chose
    folder = tempfile.mkdtemp(prefix="bayeslog-test-cache-")
    os.environ["BAYESLOG_CACHE"] = folder
    config.add_cleanup(lambda: shutil.rmtree(folder, ignore_errors=True))


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """The modules holding a test marked slow first, each module's tests kept together and in
    order (its module-scoped fixtures are set up once): the two workers of `make test` then end
    on short tests, not one of them on a 40 s one while the other waits."""
    slow = {getattr(item, "module", None) for item in items if item.get_closest_marker("slow")}
    items.sort(key=lambda item: getattr(item, "module", None) not in slow)


@pytest.fixture(autouse=True)
def _plain_typer(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("TYPER_USE_RICH", "0")
    monkeypatch.setenv("NO_COLOR", "1")


def simulated_run(folder: Path, *, seed: int, steps: int, with_map: bool = True) -> Path:
    """FOLDER/run: a log simulated on the office map (MCAP), ingested, with the map loaded."""
    from pipeline.maps.mapserver import load_map
    from pipeline.simulate import simulate_log
    from pipeline.stages.convert import write_log
    from pipeline.stages.ingest import ingest
    from pipeline.stages.map import load_into_run
    from pipeline.stages.simulate import OFFICE_MAP

    d = simulate_log(load_map(OFFICE_MAP), np.random.default_rng(seed), steps=steps)
    write_log(d, folder / "s.mcap", "mcap")
    ingest(folder / "s.mcap", folder / "run")
    if with_map:
        load_into_run(OFFICE_MAP, folder / "run")
    return folder / "run"


def late_error(run: Path, consensus: Path) -> float:
    """Median distance of RUN/filter's trajectory to ``consensus`` after the first 30 % of the time
    (how bench/localization.py judges the Wean logs)."""
    import pyarrow.parquet as pq

    from pipeline.geometry import interpolate_poses
    from pipeline.store import read_tum

    t = pq.read_table(run / "filter" / "trajectory.parquet")
    tt = t.column("t").to_numpy()
    xy = np.column_stack([t.column("x").to_numpy(), t.column("y").to_numpy()])
    ref = read_tum(consensus)
    at, ok = interpolate_poses(ref.t, ref.xyt, tt)
    late = ok & (tt >= tt[0] + 0.3 * (tt[-1] - tt[0]))
    return float(np.median(np.hypot(*(xy[late] - at[late, :2]).T)))


def wean_from(runner: Any, tmp_path: Path, k: int, first: int) -> Path:
    """A run of robotdataK.log from its ``first``-th scan (0-based) on, on wean.dat."""
    from cli.main import app
    from pipeline.stages.scenarios import cmu_from_scan

    log = cmu_from_scan(dataset(f"wean-hall/robotdata{k}.log"), first, tmp_path / f"robotdata{k}-from-{first}.log")
    run = tmp_path / "run"
    assert runner.invoke(app, ["ingest", str(log), "-o", str(run), "-q"]).exit_code == 0
    assert runner.invoke(app, ["map", "load", str(dataset("wean-hall/wean.dat")), str(run)]).exit_code == 0
    return run


def filter_json(runner: Any, run: Path, seed: int, *options: str) -> tuple[Any, dict[str, Any]]:
    """``bayeslog filter RUN --init global --seed SEED --json OPTIONS...``: the result (exit code 0
    asserted) and the meta it printed."""
    import json

    from cli.main import app

    r = runner.invoke(app, ["filter", str(run), "--init", "global", "--seed", str(seed), "--json", *options])
    assert r.exit_code == 0, r.output
    return r, json.loads(r.stdout)

