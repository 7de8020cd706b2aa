"""Line-by-line reading of text logs, plain or gzipped, with line numbers in every error."""

from __future__ import annotations

import gzip
import zlib
from collections.abc import Iterator
from pathlib import Path

from pipeline.errors import BadInputError

GZIP_MAGIC = b"\x1f\x8b"


def is_gzip(path: Path) -> bool:
    with open(path, "rb") as f:
        return f.read(2) == GZIP_MAGIC


def head_bytes(path: Path, n: int = 4096) -> bytes:
    """The first n bytes of the (decompressed) file."""
    try:
        if is_gzip(path):
            with gzip.open(path, "rb") as f:
                return f.read(n)
        with open(path, "rb") as f:
            return f.read(n)
    except (OSError, EOFError, zlib.error):
        return b""


def iter_lines(path: Path, *, on_truncation: list[str] | None = None) -> Iterator[tuple[int, str]]:
    """(line number from 1, text without the newline) for each line.

    A gzip stream that ends early raises :class:`BadInputError`, unless ``on_truncation``
    is given: then the reason is appended to it and the lines read so far stand.
    """
    opener = gzip.open if is_gzip(path) else open
    lineno = 0
    try:
        with opener(path, "rb") as f:
            for lineno, raw in enumerate(f, start=1):
                try:
                    text = raw.decode("ascii")
                except UnicodeDecodeError as err:
                    raise BadInputError(
                        path, f"line {lineno}", f"not ASCII text at byte {err.start}"
                    ) from err
                yield lineno, text.rstrip("\r\n")
    except (EOFError, zlib.error, gzip.BadGzipFile) as err:
        problem = f"compressed stream is damaged or cut short after line {lineno} ({err})"
        if on_truncation is None:
            raise BadInputError(path, f"line {lineno + 1}", problem) from err
        on_truncation.append(problem)
