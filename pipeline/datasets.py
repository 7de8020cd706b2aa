"""The dataset manifest (``datasets/manifest.toml``) and a local cache of the public logs it names.

A dataset is a set of files, each with a path relative to a dataset root, a size, a sha256 and
a public URL; ``Dataset.path`` names the log among them (one file, or the folder of a ROS 2
bag). ``fetch`` downloads the files into a cache laid out like the root, so a cache, or
``../shared/datasets``, can itself serve as a mirror, and keeps a file only when its digest
is the manifest's.
"""

from __future__ import annotations

import contextlib
import hashlib
import http.client
import os
import re
import tempfile
import tomllib
import urllib.error
import urllib.parse
import urllib.request
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, BinaryIO

from pipeline.cache import user_cache
from pipeline.errors import BadConfigError, BadInputError
from pipeline.resources import datasets_dir

MANIFEST = datasets_dir() / "manifest.toml"
ENV_DIR = "BAYESLOG_DATA"
ENV_MIRROR = "BAYESLOG_DATASETS_MIRROR"
TIMEOUT_S = 60.0
_CHUNK = 1 << 20
_SHA256 = re.compile(r"[0-9a-f]{64}")
_URL_SCHEMES = ("http", "https", "file")

# key -> (type, required); the log's own sha256/size/url are required together or not at all.
_ENTRY_KEYS: dict[str, tuple[type, bool]] = {
    "name": (str, True),
    "format": (str, True),
    "path": (str, True),
    "origin": (str, True),
    "sha256": (str, False),
    "size": (int, False),
    "url": (str, False),
    "files": (list, False),
    "map": (str, False),
    "reference": (str, False),
    "ingest": (list, False),
    "config": (dict, False),
    "notes": (str, False),
}
_FILE_KEYS: dict[str, type] = {"path": str, "sha256": str, "size": int, "url": str}


@dataclass(frozen=True)
class DataFile:
    """One file of a dataset: where it goes under a dataset root, and how to get and check it."""

    path: str
    sha256: str
    size: int
    url: str


@dataclass(frozen=True)
class Dataset:
    """One [[dataset]] of the manifest; ``files`` holds every file it needs (log, bag, map)."""

    name: str
    format: str
    path: str
    origin: str
    files: tuple[DataFile, ...]
    map: str | None = None
    reference: str | None = None
    ingest: tuple[str, ...] = ()
    notes: str | None = None
    config: dict[str, dict[str, Any]] = field(default_factory=dict)  # a partial bayeslog config: what suits it

    @property
    def size(self) -> int:
        """Bytes of all its files."""
        return sum(f.size for f in self.files)


def load_manifest(path: Path | None = None) -> list[Dataset]:
    """Every dataset of the manifest, checked (default: $BAYESLOG_MANIFEST, else the project's
    ``datasets/manifest.toml``: a lab keeps its own logs in a manifest of the same form)."""
    env = os.environ.get("BAYESLOG_MANIFEST")
    source = path if path is not None else Path(env) if env else MANIFEST
    try:
        raw = tomllib.loads(source.read_text(encoding="utf-8"))
    except OSError as err:
        raise BadInputError(source, None, f"cannot read the dataset manifest: {err.strerror}") from err
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as err:
        raise BadInputError(source, None, f"not valid TOML: {err}") from err
    extra = sorted(set(raw) - {"dataset"})
    if extra:
        raise BadInputError(
            source, None, f"unknown top-level key {extra[0]!r}; expected [[dataset]] tables only"
        )
    entries = raw.get("dataset", [])
    if not isinstance(entries, list):
        raise BadInputError(source, "dataset", "expected [[dataset]] tables")
    datasets = [_dataset(e, i, source) for i, e in enumerate(entries)]
    seen: set[str] = set()
    for d in datasets:
        if d.name in seen:
            raise BadInputError(source, f"dataset {d.name!r}", "the name is used twice")
        seen.add(d.name)
    for d in datasets:
        if d.reference is not None and d.reference not in seen:
            raise BadInputError(
                source, f"dataset {d.name!r}", f"reference {d.reference!r} is not a dataset here"
            )
    return datasets


def find(name: str, *, manifest: Path | None = None) -> Dataset:
    """The dataset called ``name``; an unknown name is an error that lists the known ones."""
    datasets = load_manifest(manifest)
    for d in datasets:
        if d.name == name:
            return d
    known = ", ".join(d.name for d in datasets)
    raise BadInputError(None, None, f"unknown dataset {name!r}; known datasets: {known}")


def cache_dir(dir: Path | None = None) -> Path:
    """The cache root: ``dir`` if given, else $BAYESLOG_DATA, else ~/.cache/bayeslog/datasets.

    ($XDG_CACHE_HOME, when set, stands in for ~/.cache, as it does for every other tool.)
    """
    if dir is not None:
        return dir.expanduser()
    if env := os.environ.get(ENV_DIR):
        return Path(env).expanduser()
    return user_cache() / "datasets"


def local_path(ds: Dataset, dir: Path | None = None) -> Path:
    """Where the dataset's log is, or would be once fetched."""
    return cache_dir(dir) / ds.path


def map_path(ds: Dataset, dir: Path | None = None) -> Path | None:
    """Where the dataset's map is or would be; None when it has none."""
    return None if ds.map is None else cache_dir(dir) / ds.map


def is_fetched(ds: Dataset, dir: Path | None = None) -> bool:
    """Every file is in the cache with the right size (digests are checked by ``fetch`` only:
    hashing megabytes on every ``list`` or ``path`` would make them slow)."""
    root = cache_dir(dir)
    return all(_has_size(root / f.path, f.size) for f in ds.files)


def fetch(
    ds: Dataset,
    dir: Path | None = None,
    *,
    mirror: str | None = None,
    progress: Callable[[int], None] | None = None,
) -> Path:
    """Download and verify every file of ``ds`` into the cache; returns the log's local path.

    ``mirror`` (default $BAYESLOG_DATASETS_MIRROR): a base URL (http, https, file) or a folder
    laid out like a dataset root; each file then comes from ``mirror/<file path>`` instead of
    its own URL. Files already in the cache with the right digest are not downloaded again.
    ``progress`` is called with the bytes done so far, out of ``ds.size``.
    """
    root = cache_dir(dir)
    base = mirror if mirror is not None else os.environ.get(ENV_MIRROR) or None
    done = 0
    for f in ds.files:
        target = root / f.path
        if not _is_verified(target, f):
            url = f.url if base is None else mirror_url(base, f.path)
            _download(url, target, f, ds.name, _offset(progress, done))
        done += f.size
        if progress is not None:
            progress(done)
    return root / ds.path


def mirror_url(base: str, rel: str) -> str:
    """The URL of ``rel`` on a mirror given as a base URL or a local folder."""
    scheme = urllib.parse.urlsplit(base).scheme
    if len(scheme) <= 1:  # no scheme (or a Windows drive letter): a folder on this machine
        base = Path(base).expanduser().resolve().as_uri()
    elif scheme not in _URL_SCHEMES:
        raise BadConfigError(f"mirror {base!r}: expected an http://, https:// or file:// URL, or a folder")
    return base.rstrip("/") + "/" + urllib.parse.quote(rel)


def _offset(progress: Callable[[int], None] | None, start: int) -> Callable[[int], None] | None:
    """A file's own byte count as the dataset's: ``start`` bytes were done before it."""
    if progress is None:
        return None
    report = progress
    return lambda n: report(start + n)


# --- manifest checks ---------------------------------------------------------------------


def _dataset(raw: Any, i: int, source: Path) -> Dataset:
    if not isinstance(raw, dict):
        raise BadInputError(source, f"[[dataset]] number {i + 1}", "expected a table")
    name = raw.get("name")
    where = f"dataset {name!r}" if isinstance(name, str) else f"[[dataset]] number {i + 1}"
    unknown = sorted(set(raw) - set(_ENTRY_KEYS))
    if unknown:
        raise BadInputError(
            source, where, f"unknown key {unknown[0]!r}; known keys: {', '.join(_ENTRY_KEYS)}"
        )
    for key, (kind, required) in _ENTRY_KEYS.items():
        if key not in raw:
            if required:
                raise BadInputError(source, where, f"missing key {key!r}")
            continue
        _check_type(raw[key], kind, source, f"{where}, {key}")
    path = _rel_path(raw["path"], source, f"{where}, path")

    files: list[DataFile] = []
    own = [k for k in ("sha256", "size", "url") if k in raw]
    if own:
        if len(own) < 3:
            missing = next(k for k in ("sha256", "size", "url") if k not in raw)
            raise BadInputError(
                source, where, f"the log's sha256, size and url go together; {missing!r} is missing"
            )
        files.append(_data_file({"path": path, **{k: raw[k] for k in own}}, source, where))
    for j, f in enumerate(raw.get("files", [])):
        files.append(_data_file(f, source, f"{where}, files[{j}]"))
    paths = [f.path for f in files]
    if len(set(paths)) < len(paths):
        dup = next(p for p in paths if paths.count(p) > 1)
        raise BadInputError(source, where, f"file {dup!r} is listed twice")
    if not own and not any(p.startswith(path + "/") for p in paths):
        raise BadInputError(
            source,
            where,
            f"path {path!r} is neither one file (give sha256, size, url) nor a folder of the listed files",
        )
    if own and any(p.startswith(path + "/") for p in paths):
        raise BadInputError(source, where, f"path {path!r} is one file, so no file can be inside it")
    map_ = raw.get("map")
    if map_ is not None and map_ not in paths:
        raise BadInputError(
            source,
            f"{where}, map",
            f"{map_!r} is not one of the dataset's files; list it in [[dataset.files]]",
        )
    ingest = raw.get("ingest", [])
    if not all(isinstance(a, str) for a in ingest):
        raise BadInputError(source, f"{where}, ingest", "expected a list of command-line options (strings)")
    return Dataset(
        name=raw["name"],
        format=raw["format"],
        path=path,
        origin=raw["origin"],
        files=tuple(files),
        map=map_,
        reference=raw.get("reference"),
        ingest=tuple(ingest),
        notes=raw.get("notes"),
        config=_config(raw.get("config", {}), source, f"{where}, config"),
    )


def _config(raw: dict[str, Any], source: Path, where: str) -> dict[str, dict[str, Any]]:
    from pipeline.config import check_partial

    try:
        return check_partial(raw)
    except BadConfigError as err:
        raise BadInputError(source, where, str(err)) from err


def run_config(ds: Dataset, dir: Path | None = None) -> dict[str, dict[str, Any]]:
    """The partial config ``bayeslog run`` needs for the dataset: its own ``config`` table,
    its ``ingest`` options as ``[ingest]`` keys, and its map's local path as ``map.file``."""
    from pipeline.config import check_value

    out = {section: dict(keys) for section, keys in ds.config.items()}
    for option in ds.ingest:
        key, _, value = option.removeprefix("--").partition("=")
        key = key.replace("-", "_")
        out.setdefault("ingest", {})[key] = check_value("ingest", key, value if value else True, f"dataset {ds.name!r}: ")
    m = map_path(ds, dir)
    if m is not None:
        out.setdefault("map", {}).setdefault("file", str(m.resolve()))
    return out


def _data_file(raw: Any, source: Path, where: str) -> DataFile:
    if not isinstance(raw, dict):
        raise BadInputError(source, where, "expected a table with path, sha256, size, url")
    unknown = sorted(set(raw) - set(_FILE_KEYS))
    if unknown:
        raise BadInputError(source, where, f"unknown key {unknown[0]!r}; known keys: {', '.join(_FILE_KEYS)}")
    for key, kind in _FILE_KEYS.items():
        if key not in raw:
            raise BadInputError(source, where, f"missing key {key!r}")
        _check_type(raw[key], kind, source, f"{where}, {key}")
    path = _rel_path(raw["path"], source, f"{where}, path")
    if not _SHA256.fullmatch(raw["sha256"]):
        raise BadInputError(source, f"{where}, sha256", "expected 64 lower-case hex digits")
    if raw["size"] < 0:
        raise BadInputError(source, f"{where}, size", "expected a size in bytes >= 0")
    if urllib.parse.urlsplit(raw["url"]).scheme not in _URL_SCHEMES:
        raise BadInputError(source, f"{where}, url", "expected an http://, https:// or file:// URL")
    return DataFile(path, raw["sha256"], raw["size"], raw["url"])


def _check_type(value: Any, kind: type, source: Path, where: str) -> None:
    # TOML booleans are Python ints; a size of `true` is a mistake, not 1.
    if not isinstance(value, kind) or (kind is int and isinstance(value, bool)):
        expected = {str: "a string", int: "an integer", list: "an array"}[kind]
        raise BadInputError(source, where, f"expected {expected}, got {value!r}")


def _rel_path(value: str, source: Path, where: str) -> str:
    # Paths join onto the cache root: one that climbs out of it, or is absolute, would let a
    # manifest write anywhere.
    parts = value.split("/")
    if not value or value.startswith("/") or "\\" in value or any(p in ("", ".", "..") for p in parts):
        raise BadInputError(
            source, where, f"expected a relative path with '/' and no '.' or '..' parts, got {value!r}"
        )
    return value


# --- download ----------------------------------------------------------------------------


def _has_size(path: Path, size: int) -> bool:
    try:
        return path.is_file() and path.stat().st_size == size
    except OSError:
        return False


def _is_verified(path: Path, f: DataFile) -> bool:
    if not _has_size(path, f.size):
        return False
    from pipeline.store import sha256_of  # imported here: it brings pyarrow, which `list` never needs

    try:
        return sha256_of(path) == f.sha256
    except OSError:  # unreadable: download it again over it
        return False


def _download(url: str, target: Path, f: DataFile, name: str, progress: Callable[[int], None] | None) -> None:
    """``url`` into ``target`` through a temporary name beside it, kept only if the digest is right."""
    created = _make_dirs(target.parent)
    try:
        fd, tmp_name = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".part", dir=target.parent)
    except OSError as err:
        _remove_dirs(created)
        raise BadInputError(
            target.parent, None, f"cannot write to the dataset cache: {err.strerror}"
        ) from err
    tmp = Path(tmp_name)
    try:
        h = hashlib.sha256()
        with os.fdopen(fd, "wb") as out:
            n = _copy(url, out, h, tmp, progress)
        actual = h.hexdigest()
        if actual != f.sha256:
            got = "" if n == f.size else f" ({n} bytes, expected {f.size})"
            raise BadInputError(
                url,
                None,
                f"dataset {name!r} file {f.path}: wrong checksum: sha256 {actual}{got}, expected {f.sha256}; not kept",
            )
        umask = os.umask(0)  # mkstemp makes the file private; give it the usual permissions
        os.umask(umask)
        try:
            os.chmod(tmp, 0o666 & ~umask)
            os.replace(tmp, target)
        except OSError as err:
            raise BadInputError(target, None, f"cannot write to the dataset cache: {err.strerror}") from err
    except BaseException:
        tmp.unlink(missing_ok=True)
        _remove_dirs(created)
        raise


def _copy(url: str, out: BinaryIO, h: Any, tmp: Path, progress: Callable[[int], None] | None) -> int:
    """Stream ``url`` into ``out`` and the hash; the bytes copied. Network and disk errors differ."""
    request = urllib.request.Request(url, headers={"User-Agent": "bayeslog"})
    try:
        response = urllib.request.urlopen(request, timeout=TIMEOUT_S)
    except (OSError, http.client.HTTPException, ValueError) as err:
        raise _network_error(url, err) from err
    n = 0
    with response:
        while True:
            try:
                chunk = response.read(_CHUNK)
            except (OSError, http.client.HTTPException) as err:
                raise _network_error(url, err) from err
            if not chunk:
                return n
            try:
                out.write(chunk)
            except OSError as err:
                raise BadInputError(tmp, None, f"cannot write to the dataset cache: {err.strerror}") from err
            h.update(chunk)
            n += len(chunk)
            if progress is not None:
                progress(n)


def _network_error(url: str, err: BaseException) -> BadInputError:
    if isinstance(err, urllib.error.HTTPError):
        reason = f"HTTP {err.code} {err.reason}"
        err.close()
    elif isinstance(err, urllib.error.URLError):
        reason = str(err.reason)
    elif isinstance(err, TimeoutError):
        reason = f"no answer within {TIMEOUT_S:g} s"
    else:
        reason = str(err) or type(err).__name__
    return BadInputError(url, None, "cannot download: " + " ".join(reason.split()))


def _make_dirs(folder: Path) -> list[Path]:
    """Create ``folder`` and its missing parents; the ones created, deepest first."""
    created = []
    p = folder
    while not p.exists() and p != p.parent:
        created.append(p)
        p = p.parent
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise BadInputError(folder, None, f"cannot create the dataset cache folder: {err.strerror}") from err
    return created


def _remove_dirs(created: Sequence[Path]) -> None:
    # A failed fetch leaves the cache as it found it: no empty folders either.
    for d in created:
        with contextlib.suppress(OSError):
            d.rmdir()
