"""`bayeslog datasets` against a real HTTP server on 127.0.0.1 serving ../shared/datasets."""

from __future__ import annotations

import contextlib
import functools
import hashlib
import json
import shutil
import socket
import threading
from collections.abc import Iterator
from http.server import SimpleHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

import pytest
from typer.testing import CliRunner

from cli.main import app
from pipeline.datasets import cache_dir, fetch, find, is_fetched, load_manifest, local_path, map_path
from pipeline.errors import BadInputError
from tests.conftest import dataset

runner = CliRunner()
SMALL = "mit-csail-corrected"  # one 1.4 MB file
BAG = "turtlebot4-mac"  # a ROS 2 bag folder and a map_server map: four files, 4.9 MB


class _Server(ThreadingHTTPServer):
    requests: list[str]


class _Handler(SimpleHTTPRequestHandler):
    def do_GET(self) -> None:
        assert isinstance(self.server, _Server)
        self.server.requests.append(self.path)
        super().do_GET()

    def log_message(self, format: str, *args: object) -> None:  # keep pytest's output clean
        pass


@contextlib.contextmanager
def serve(root: Path) -> Iterator[_Server]:
    """A real HTTP server on 127.0.0.1 (a free port) serving ``root``, on a thread."""
    server = _Server(("127.0.0.1", 0), functools.partial(_Handler, directory=str(root)))
    server.requests = []
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        yield server
    finally:
        server.shutdown()
        server.server_close()
        thread.join()


def base_url(server: _Server) -> str:
    return f"http://127.0.0.1:{server.server_address[1]}"


def shared_root() -> Path:
    """../shared/datasets, through conftest's helper: missing under CI=true is a failure."""
    return dataset("README.md").parent


@pytest.fixture(autouse=True)
def _hermetic(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    # Never the user's ~/.cache nor a mirror from the developer's shell.
    monkeypatch.setenv("BAYESLOG_DATA", str(tmp_path / "env-cache"))
    monkeypatch.delenv("BAYESLOG_DATASETS_MIRROR", raising=False)


@pytest.fixture(scope="module")
def shared_server() -> Iterator[_Server]:
    with serve(shared_root()) as server:
        yield server


def files_under(folder: Path) -> list[Path]:
    return sorted(p for p in folder.rglob("*") if p.is_file()) if folder.exists() else []


def test_fetch_via_the_cli_then_path_and_list_and_a_second_fetch_downloads_nothing(
    tmp_path: Path, shared_server: _Server
) -> None:
    cache = tmp_path / "cache"
    shared_server.requests.clear()
    args = ["datasets", "fetch", SMALL, "--dir", str(cache), "--mirror", base_url(shared_server), "--quiet"]
    r = runner.invoke(app, args)
    assert r.exit_code == 0, r.output
    log = cache / "mit-csail" / "csail.log"
    assert r.stdout.strip() == str(log)
    assert log.read_bytes() == dataset("mit-csail/csail.log").read_bytes()
    assert shared_server.requests == ["/mit-csail/csail.log"]
    assert files_under(cache) == [log]  # no temporary file left beside it

    r = runner.invoke(app, ["datasets", "path", SMALL, "--dir", str(cache)])
    assert r.exit_code == 0 and r.stdout.strip() == str(log)

    r = runner.invoke(app, ["datasets", "list", "--dir", str(cache), "--json"])
    assert r.exit_code == 0, r.output
    rows = {row["name"]: row for row in json.loads(r.stdout)}
    assert rows[SMALL]["fetched"] is True and rows[SMALL]["path"] == str(log)
    assert not any(row["fetched"] for name, row in rows.items() if name != SMALL)

    r = runner.invoke(app, args)
    assert r.exit_code == 0 and r.stdout.strip() == str(log)
    assert shared_server.requests == ["/mit-csail/csail.log"]  # verified in place, not downloaded


def test_the_library_fetches_every_file_of_a_bag_folder_and_its_map(
    tmp_path: Path, shared_server: _Server
) -> None:
    ds = find(BAG)
    shared_server.requests.clear()
    done: list[int] = []
    assert not is_fetched(ds, tmp_path)
    got = fetch(ds, tmp_path, mirror=base_url(shared_server), progress=done.append)
    assert got == local_path(ds, tmp_path) == tmp_path / ds.path and got.is_dir()
    for f in ds.files:
        assert (tmp_path / f.path).read_bytes() == dataset(f.path).read_bytes(), f.path
    assert sorted(shared_server.requests) == sorted("/" + f.path for f in ds.files)
    assert is_fetched(ds, tmp_path)
    assert done == sorted(done) and done[-1] == ds.size

    r = runner.invoke(app, ["datasets", "path", BAG, "--dir", str(tmp_path), "--map"])
    assert r.exit_code == 0 and r.stdout.strip() == str(map_path(ds, tmp_path))
    assert (tmp_path / "turtlebot4-mac/maps/mac_1st_floor_final.pgm").is_file()  # the image it names


def test_a_corrupted_copy_is_refused_and_nothing_is_kept(tmp_path: Path) -> None:
    source = dataset("mit-csail/csail.log").read_bytes()
    bad = bytearray(source)
    bad[len(bad) // 2] ^= 0x01
    served = tmp_path / "served"
    (served / "mit-csail").mkdir(parents=True)
    (served / "mit-csail" / "csail.log").write_bytes(bytes(bad))
    cache = tmp_path / "cache"
    with serve(served) as server:
        r = runner.invoke(
            app, ["datasets", "fetch", SMALL, "--dir", str(cache), "--mirror", base_url(server)]
        )
    assert r.exit_code == 2, r.output
    message = r.stderr.strip()
    assert len(message.splitlines()) == 1
    assert "mit-csail/csail.log" in message
    assert find(SMALL).files[0].sha256 in message
    assert hashlib.sha256(bytes(bad)).hexdigest() in message
    assert r.stdout == ""
    assert files_under(cache) == []  # neither the file nor a temporary one
    assert not cache.exists() or not any(cache.rglob("*"))  # nor the folders made for it


def test_a_cached_file_with_a_wrong_digest_is_downloaded_again(
    tmp_path: Path, shared_server: _Server
) -> None:
    ds = find(SMALL)
    target = tmp_path / ds.path
    target.parent.mkdir(parents=True)
    target.write_bytes(b"x" * ds.files[0].size)  # right size, wrong content
    assert is_fetched(ds, tmp_path)  # the cheap check only looks at sizes
    shared_server.requests.clear()
    fetch(ds, tmp_path, mirror=base_url(shared_server))
    assert target.read_bytes() == dataset(ds.path).read_bytes()
    assert shared_server.requests == ["/" + ds.path]


def test_file_mirrors_and_plain_folders_work(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    root = shared_root()
    ds = find(SMALL)
    assert fetch(ds, tmp_path / "a", mirror=root.as_uri()).read_bytes() == dataset(ds.path).read_bytes()
    assert fetch(ds, tmp_path / "b", mirror=str(root)).read_bytes() == dataset(ds.path).read_bytes()
    monkeypatch.setenv("BAYESLOG_DATASETS_MIRROR", root.as_uri())
    assert fetch(ds, tmp_path / "c").read_bytes() == dataset(ds.path).read_bytes()


def test_bayeslog_data_is_the_default_cache(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    env = tmp_path / "from-env"
    monkeypatch.setenv("BAYESLOG_DATA", str(env))
    assert cache_dir(None) == env
    assert cache_dir(tmp_path / "explicit") == tmp_path / "explicit"  # --dir wins
    r = runner.invoke(app, ["datasets", "fetch", SMALL, "--mirror", str(shared_root())])
    assert r.exit_code == 0, r.output
    assert r.stdout.strip() == str(env / "mit-csail" / "csail.log")
    r = runner.invoke(app, ["datasets", "path", SMALL])
    assert r.exit_code == 0 and r.stdout.strip() == str(env / "mit-csail" / "csail.log")
    monkeypatch.delenv("BAYESLOG_DATA")
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    monkeypatch.delenv("XDG_CACHE_HOME", raising=False)
    assert cache_dir(None) == tmp_path / "home" / ".cache" / "bayeslog" / "datasets"


def test_an_unknown_name_exits_2_listing_the_known_ones(tmp_path: Path) -> None:
    r = runner.invoke(app, ["datasets", "fetch", SMALL, "no-such-log", "--dir", str(tmp_path)])
    assert r.exit_code == 2
    message = r.stderr.strip()
    assert len(message.splitlines()) == 1 and "'no-such-log'" in message
    assert all(d.name in message for d in load_manifest())
    assert files_under(tmp_path) == []  # checked before anything was downloaded
    r = runner.invoke(app, ["datasets", "path", "no-such-log"])
    assert r.exit_code == 2 and BAG in r.stderr


def test_an_unreachable_mirror_exits_2_with_one_line(tmp_path: Path) -> None:
    with socket.socket() as s:  # a port that was just free, so nothing listens on it
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    r = runner.invoke(
        app, ["datasets", "fetch", SMALL, "--dir", str(tmp_path), "--mirror", f"http://127.0.0.1:{port}"]
    )
    assert r.exit_code == 2, r.output
    message = r.stderr.strip()
    assert len(message.splitlines()) == 1
    assert message.startswith(
        f"bayeslog: error: http://127.0.0.1:{port}/mit-csail/csail.log: cannot download:"
    )
    assert files_under(tmp_path) == []


def test_a_missing_file_on_the_server_names_the_url_and_the_status(tmp_path: Path) -> None:
    (tmp_path / "empty").mkdir()
    with serve(tmp_path / "empty") as server, pytest.raises(BadInputError, match="HTTP 404") as err:
        fetch(find(SMALL), tmp_path / "cache", mirror=base_url(server))
    assert f"{base_url(server)}/mit-csail/csail.log" in str(err.value)


def test_path_of_a_dataset_not_fetched_exits_2_suggesting_the_fetch(tmp_path: Path) -> None:
    r = runner.invoke(app, ["datasets", "path", SMALL, "--dir", str(tmp_path)])
    assert r.exit_code == 2 and r.stdout == ""
    assert f"run `bayeslog datasets fetch {SMALL} --dir {tmp_path}`" in r.stderr
    r = runner.invoke(app, ["datasets", "path", SMALL, "--map"])
    assert r.exit_code == 2 and "has no map" in r.stderr


def test_list_prints_a_table(tmp_path: Path) -> None:
    r = runner.invoke(app, ["datasets", "list", "--dir", str(tmp_path)])
    assert r.exit_code == 0, r.output
    lines = r.stdout.splitlines()
    assert lines[0].split() == ["name", "format", "size", "fetched", "map", "reference"]
    wean = next(line for line in lines if line.startswith("wean-hall-1 "))
    assert wean.split() == ["wean-hall-1", "cmu", "2.9", "MB", "no", "wean-hall/wean.dat", "-"]
    assert len(lines) == 1 + len(load_manifest())


def test_fetch_needs_names_or_all(tmp_path: Path) -> None:
    r = runner.invoke(app, ["datasets", "fetch", "--dir", str(tmp_path)])
    assert r.exit_code == 2 and "--all" in r.stderr
    r = runner.invoke(app, ["datasets", "fetch", SMALL, "--all", "--dir", str(tmp_path)])
    assert r.exit_code == 2 and "not both" in r.stderr


MINIMAL = """
[[dataset]]
name = "tiny"
path = "tiny/log.clf"
format = "carmen"
origin = "nowhere"
sha256 = "{sha}"
size = 3
url = "https://example.org/log.clf"
"""
SHA = "a" * 64


@pytest.mark.parametrize(
    ("extra", "expected"),
    [
        ('checksum = "abc"', "dataset 'tiny': unknown key 'checksum'"),
        ('map = "tiny/map.yaml"', "dataset 'tiny', map: 'tiny/map.yaml' is not one of the dataset's files"),
        ('reference = "elsewhere"', "reference 'elsewhere' is not a dataset here"),
        ('ingest = "--reference-from-laser"', "dataset 'tiny', ingest: expected an array"),
        (
            '[[dataset.files]]\npath = "tiny/map.dat"\nsha256 = "{sha}"\nsize = 1\nurl = "x"\nmirror = "y"',
            "dataset 'tiny', files[0]: unknown key 'mirror'",
        ),
        (
            '[[dataset.files]]\npath = "../map.dat"\nsha256 = "{sha}"\nsize = 1\nurl = "https://e.org/m"',
            "files[0], path: expected a relative path",
        ),
    ],
)
def test_manifest_mistakes_are_named(tmp_path: Path, extra: str, expected: str) -> None:
    manifest = tmp_path / "manifest.toml"
    manifest.write_text((MINIMAL + extra + "\n").replace("{sha}", SHA))
    with pytest.raises(BadInputError, match="^" + str(manifest).replace(".", r"\.")) as err:
        load_manifest(manifest)
    assert expected in str(err.value)


def test_a_manifest_without_mistakes_loads(tmp_path: Path) -> None:
    manifest = tmp_path / "manifest.toml"
    manifest.write_text(MINIMAL.replace("{sha}", SHA))
    (d,) = load_manifest(manifest)
    assert d.path == "tiny/log.clf" and d.size == 3 and d.files[0].url == "https://example.org/log.clf"
    assert find("tiny", manifest=manifest) == d


def test_a_copy_of_the_shared_folder_counts_as_fetched(tmp_path: Path) -> None:
    # The cache is laid out like ../shared/datasets, so either can be a mirror for the other.
    root = shared_root()
    shutil.copytree(root / "wean-hall", tmp_path / "wean-hall")
    assert is_fetched(find("wean-hall-1"), tmp_path) and is_fetched(find("wean-hall-3"), tmp_path)
