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
