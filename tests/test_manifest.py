"""The dataset manifest names real files with the right digests, and every log in it ingests."""

from __future__ import annotations

import hashlib
import tomllib
from pathlib import Path

import pytest

from pipeline.sources.registry import guess_format
from tests.conftest import ROOT, dataset

MANIFEST = tomllib.loads((ROOT / "datasets" / "manifest.toml").read_text())["dataset"]


def test_names_are_unique() -> None:
    names = [d["name"] for d in MANIFEST]
    assert len(names) == len(set(names))


@pytest.mark.parametrize("entry", MANIFEST, ids=lambda d: d["name"])
def test_digest_and_format(entry: dict[str, str]) -> None:
    path = dataset(entry["path"])
    target = next(path.glob("*.db3")) if path.is_dir() else path
    assert hashlib.sha256(target.read_bytes()).hexdigest() == entry["sha256"]
    if entry["format"] != "motions":  # motion files are inputs of `motion fit`, not logs
        assert guess_format(path) == entry["format"]


def test_manifest_covers_every_log_in_the_shared_folder() -> None:
    root = dataset("README.md").parent
    listed = {str(Path(d["path"])) for d in MANIFEST}
    logs = {
        str(p.relative_to(root))
        for p in root.rglob("*")
        if p.suffix in (".log", ".clf", ".bag", ".gz", ".dat")
    }
    logs -= {"wean-hall/wean.dat"}  # a map, not a log
    assert logs <= listed
