"""The dataset manifest names real files with the right sizes and digests, and every log in it ingests."""

from __future__ import annotations

import hashlib
from pathlib import Path

import pytest

from pipeline.datasets import Dataset, load_manifest
from pipeline.sources.registry import guess_format
from tests.conftest import dataset

MANIFEST = load_manifest()


def test_names_are_unique() -> None:
    names = [d.name for d in MANIFEST]
    assert len(names) == len(set(names))


@pytest.mark.parametrize("entry", MANIFEST, ids=lambda d: d.name)
def test_digest_and_format(entry: Dataset) -> None:
    for f in entry.files:
        data = dataset(f.path).read_bytes()
        assert len(data) == f.size, f.path
        assert hashlib.sha256(data).hexdigest() == f.sha256, f.path
    path = dataset(entry.path)
    if entry.format != "motions":  # motion files are inputs of `motion fit`, not logs
        assert guess_format(path) == entry.format


@pytest.mark.parametrize("entry", MANIFEST, ids=lambda d: d.name)
def test_a_fetch_gets_everything_the_log_and_map_need(entry: Dataset) -> None:
    listed = {f.path for f in entry.files}
    log = dataset(entry.path)
    if log.is_dir():  # a bag folder: every file in it, so the fetched copy opens the same
        root = log.parents[len(Path(entry.path).parts) - 1]
        assert {p.relative_to(root).as_posix() for p in log.rglob("*") if p.is_file()} <= listed
    if entry.map is not None and entry.map.endswith(".yaml"):
        image = next(
            line.split(":", 1)[1].strip()
            for line in dataset(entry.map).read_text().splitlines()
            if line.startswith("image:")
        )
        assert (Path(entry.map).parent / image).as_posix() in listed


def test_every_url_is_public_and_pinned_or_explained() -> None:
    text = (Path(__file__).resolve().parents[1] / "datasets" / "manifest.toml").read_text()
    for d in MANIFEST:
        for f in d.files:
            assert f.url.startswith("https://raw.githubusercontent.com/"), f.url
            if "/HEAD/" in f.url:  # a guess: the manifest must say so right above it
                before = text[: text.index(f'url = "{f.url}"')].rstrip().splitlines()[-1]
                assert before.startswith("#"), f.url


def test_manifest_covers_every_log_in_the_shared_folder() -> None:
    root = dataset("README.md").parent
    listed = {d.path for d in MANIFEST}
    logs = {
        p.relative_to(root).as_posix()
        for p in root.rglob("*")
        if p.suffix in (".log", ".clf", ".bag", ".gz", ".dat")
    }
    logs -= {"wean-hall/wean.dat"}  # a map, not a log
    assert logs <= listed


def test_an_installed_bayeslog_finds_its_data_in_share(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    """A non-editable install has no checkout: the wheel's data-files hold what the code reads
    from datasets/ (measured: `pip wheel .` puts the four files in .data/data/share/...)."""
    import sys
    import tomllib

    import pipeline.resources as resources

    root = Path(__file__).resolve().parents[1]
    assert resources.datasets_dir() == root / "datasets"
    monkeypatch.setattr(resources, "_CHECKOUT", tmp_path / "no-checkout")
    assert resources.datasets_dir() == Path(sys.prefix) / "share" / "bayeslog" / "datasets"
    shipped = tomllib.loads((root / "pyproject.toml").read_text())["tool"]["setuptools"]["data-files"]
    files = shipped["share/bayeslog/datasets"]
    for name in ("manifest.toml", "office.yaml", "office.pgm", "batch.mk"):
        assert f"datasets/{name}" in files and (root / "datasets" / name).exists()
