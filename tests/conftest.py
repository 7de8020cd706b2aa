"""Shared fixtures: the real datasets beside the checkout, and rosbags-written bags."""

from __future__ import annotations

import os
from pathlib import Path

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


@pytest.fixture(autouse=True)
def _plain_typer(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("TYPER_USE_RICH", "0")
    monkeypatch.setenv("NO_COLOR", "1")


def simulated_run(folder: Path, *, seed: int, steps: int, with_map: bool = True) -> Path:
    """FOLDER/run: a log simulated on the office map (MCAP), ingested, with the map loaded."""
    import numpy as np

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
