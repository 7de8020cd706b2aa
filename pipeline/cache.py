"""The user's cache folder, and the beam model's range tables kept there across processes.

A range table is a pure function of the map, the cells cast from, the directions and the range
(:meth:`pipeline.maps.raycast.RangeTable.shared` keys it so); casting one is most of a beam-model
global start's setup (Wean Hall 4 s, MIT CSAIL's lattice 12 s on one core), paid again by every
process that filters on the map: each `bayeslog filter` of a tuning session, each seed of a bench.
Kept on disk, the next process reads it (0.1 s) instead. The key also covers the source of the
modules that cast it, so a changed caster never serves an old table.

    $BAYESLOG_CACHE           the cache root (default $XDG_CACHE_HOME/bayeslog, else ~/.cache/bayeslog);
                              "off": no range tables kept on disk
    $BAYESLOG_TABLE_CACHE_MB  most megabytes of range tables kept (default 2048), the least recently
                              used removed first
"""

from __future__ import annotations

import hashlib
import os
import shutil
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from pipeline.errors import BadConfigError

ENV_ROOT = "BAYESLOG_CACHE"
ENV_TABLE_MB = "BAYESLOG_TABLE_CACHE_MB"
TABLE_CACHE_MB = 2048
#: Bumped when the files' layout changes (the casting code is covered by its source's digest).
TABLE_FORMAT = 1


def user_cache() -> Path:
    """$XDG_CACHE_HOME/bayeslog, else ~/.cache/bayeslog (the datasets' default home too)."""
    xdg = os.environ.get("XDG_CACHE_HOME")
    return (Path(xdg) if xdg else Path.home() / ".cache") / "bayeslog"


def cache_root() -> Path | None:
    """$BAYESLOG_CACHE, else :func:`user_cache`; None when $BAYESLOG_CACHE is "off"."""
    if env := os.environ.get(ENV_ROOT):
        return None if env.strip().lower() == "off" else Path(env).expanduser()
    return user_cache()


def _code_digest() -> bytes:
    """The source of the modules a table's content depends on (the caster, the grid's cell
    centres and masks)."""
    from pipeline.maps import grid, raycast

    h = hashlib.blake2b(repr(TABLE_FORMAT).encode(), digest_size=16)
    for module in (raycast, grid):
        h.update(Path(str(module.__file__)).read_bytes())
    return h.digest()


class TableCache:
    """Range tables in ``folder``, one subfolder a key (``index.npy``, ``steps.npy``), written
    under a temporary name and renamed, so a reader sees a whole table or none; at most
    ``max_bytes`` of them, the least recently used removed first. Every failure to read or write
    is a miss: the table is cast as it would be without the cache."""

    def __init__(self, folder: Path, *, max_bytes: int) -> None:
        self.folder = folder
        self.max_bytes = max_bytes
        self._code = _code_digest()

    def _path(self, key: bytes) -> Path:
        return self.folder / hashlib.blake2b(key + self._code, digest_size=16).hexdigest()

    def load(self, key: bytes) -> tuple[NDArray[np.int64], NDArray[np.unsignedinteger]] | None:
        path = self._path(key)
        try:
            index, steps = np.load(path / "index.npy"), np.load(path / "steps.npy")
            os.utime(path)  # recently used
        except (OSError, ValueError):
            return None
        return index, steps

    def save(self, key: bytes, index: NDArray[np.int64], steps: NDArray[np.unsignedinteger]) -> None:
        if index.nbytes + steps.nbytes > self.max_bytes:
            return
        path = self._path(key)
        tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
        try:
            tmp.mkdir(parents=True, exist_ok=True)
            np.save(tmp / "index.npy", index)
            np.save(tmp / "steps.npy", steps)
            if path.exists():  # a corrupt one (load failed), or another process's just now
                shutil.rmtree(path, ignore_errors=True)
            os.replace(tmp, path)
        except OSError:
            pass  # a full or read-only disk: the table serves this process only
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
        self._trim(keep=path)

    def _trim(self, *, keep: Path) -> None:
        try:
            tables = [p for p in self.folder.iterdir() if p.is_dir() and not p.name.startswith(".")]
            sized = [(p.stat().st_mtime, sum(f.stat().st_size for f in p.iterdir()), p) for p in tables]
        except OSError:
            return
        total = sum(size for _, size, _ in sized)
        for _, size, p in sorted(sized):
            if total <= self.max_bytes:
                break
            if p != keep:
                shutil.rmtree(p, ignore_errors=True)
                total -= size


def table_cache() -> TableCache | None:
    """The range-table cache the environment asks for (module docstring), or None."""
    root = cache_root()
    if root is None:
        return None
    value = os.environ.get(ENV_TABLE_MB, str(TABLE_CACHE_MB))
    try:
        mb = float(value)
    except ValueError:
        raise BadConfigError(f"${ENV_TABLE_MB} = {value!r}: expected a number of megabytes (0: none kept)") from None
    return TableCache(root / "range-tables", max_bytes=int(mb * 2**20)) if mb > 0 else None
