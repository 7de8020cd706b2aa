"""Which reader opens a log: guessed from the suffix, then the first bytes; ``--format`` wins."""

from __future__ import annotations

import re
from collections.abc import Callable
from pathlib import Path

from pipeline.errors import BadInputError
from pipeline.sources.base import LogReader
from pipeline.sources.carmen import CarmenReader
from pipeline.sources.cmu import CmuReader
from pipeline.sources.mines import MinesReader
from pipeline.sources.rosbag import RosbagReader
from pipeline.sources.textlog import head_bytes

ROS1_MAGIC = b"#ROSBAG V2.0"
MCAP_MAGIC = b"\x89MCAP0\r\n"
SQLITE_MAGIC = b"SQLite format 3\x00"

#: The formats with topics (read by rosbags).
BAG_FORMATS = ("ros1", "ros2", "mcap")

#: Every format name and how to open it; unknown names are refused.
READERS: dict[str, Callable[[Path], LogReader]] = {
    "ros1": lambda p: RosbagReader(p, "ros1"),
    "ros2": lambda p: RosbagReader(p, "ros2"),
    "mcap": lambda p: RosbagReader(p, "mcap"),
    "carmen": CarmenReader,
    "cmu": CmuReader,
    "mines": MinesReader,
}


def _sniff_text(head: bytes) -> str | None:
    for raw in head.splitlines():
        tok = raw.split()
        if not tok or tok[0].startswith(b"#"):
            continue
        if tok[0] in (b"O", b"L"):
            return "cmu"
        if re.match(rb"^[A-Z][A-Z0-9_]*$", tok[0]):
            return "carmen"
        return None
    return None


def guess_format(path: Path) -> str:
    """The format of a log, or :class:`BadInputError` saying what was expected."""
    if not path.exists():
        raise BadInputError(path, None, "no such file or directory")
    if path.is_dir():
        if (path / "metadata.yaml").exists():
            return "ros2"
        raise BadInputError(path, None, "a directory, but not a ROS 2 bag: expected metadata.yaml inside")
    name = path.name.lower()
    head = head_bytes(path, 4096)
    if not head:
        raise BadInputError(path, "byte 0", "the file is empty")
    if head.startswith(ROS1_MAGIC):
        return "ros1"
    if head.startswith(MCAP_MAGIC):
        return "mcap"
    if head.startswith(SQLITE_MAGIC):
        return "ros2"
    if name.endswith((".bag", ".mcap", ".db3")):
        kind = {".bag": "ROS 1 bag ('#ROSBAG V2.0')", ".mcap": "MCAP file", ".db3": "SQLite database"}
        suffix = path.suffix.lower()
        raise BadInputError(path, "byte 0", f"expected a {kind[suffix]}, the first bytes are {head[:16]!r}")
    text = _sniff_text(head)
    if text is not None:
        return text
    first = head.split(b"\n", 1)[0].split()
    if len(first) >= 706 and first[0].isdigit():
        return "mines"
    raise BadInputError(
        path,
        "byte 0",
        "cannot tell the format: expected a ROS 1 bag, a ROS 2 bag, MCAP, or a CARMEN/CMU text log "
        f"({', '.join(READERS)}; choose with --format)",
    )


def open_reader(path: Path, format: str | None = None) -> LogReader:
    """A reader for the log at ``path``."""
    fmt = format or guess_format(path)
    try:
        factory = READERS[fmt]
    except KeyError:
        raise BadInputError(
            path, f"--format {fmt}", f"unknown format; expected one of {', '.join(READERS)}"
        ) from None
    if not path.exists():
        raise BadInputError(path, None, "no such file or directory")
    return factory(path)
