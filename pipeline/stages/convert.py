"""``bayeslog convert``: any supported log to a ROS 1 bag, ROS 2 bag, bare MCAP or CARMEN log."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from pipeline.errors import BadInputError
from pipeline.sources.base import ReadOptions
from pipeline.sources.carmen import write_carmen
from pipeline.sources.rosbag_writer import write_bag
from pipeline.stages.ingest import read_log
from pipeline.types import LogData

#: Output format names; ``ros2`` is a ROS 2 bag directory with sqlite3 storage.
OUTPUT_FORMATS = ("ros1", "ros2", "ros2-sqlite3", "ros2-mcap", "mcap", "carmen")


def output_format(path: Path, format: str | None) -> str:
    """The output format named by ``--format`` or guessed from the output's suffix."""
    if format is not None:
        if format not in OUTPUT_FORMATS:
            raise BadInputError(
                path,
                f"--format {format}",
                f"unknown output format; expected one of {', '.join(OUTPUT_FORMATS)}",
            )
        return "ros2-sqlite3" if format == "ros2" else format
    suffix = path.suffix.lower()
    by_suffix = {".bag": "ros1", ".mcap": "mcap", ".clf": "carmen", ".log": "carmen", "": "ros2-sqlite3"}
    if suffix not in by_suffix:
        raise BadInputError(
            path,
            None,
            "cannot tell the output format from the suffix: "
            "use .bag, .mcap, .clf, a directory name, or --format",
        )
    return by_suffix[suffix]


def write_log(data: LogData, out: Path, fmt: str) -> None:
    """Write ``data`` in format ``fmt`` (one of :data:`OUTPUT_FORMATS`)."""
    if out.exists():
        raise BadInputError(out, None, "already exists; refusing to overwrite")
    if fmt == "carmen":
        write_carmen(data, out)
    else:
        write_bag(data, out, "ros2-sqlite3" if fmt == "ros2" else fmt)


def convert(
    log: Path,
    out: Path,
    *,
    format: str | None = None,
    in_format: str | None = None,
    options: ReadOptions | None = None,
) -> dict[str, Any]:
    """Read ``log`` and write it out as ``out``; returns what was written."""
    fmt = output_format(out, format)
    loaded = read_log(log, options=options, format=in_format)
    write_log(loaded.data, out, fmt)
    d = loaded.data
    return {
        "input": str(log),
        "input_format": loaded.format,
        "output": str(out),
        "format": fmt,
        "odometry": len(d.odometry),
        "scans": len(d.scans) if d.scans is not None else 0,
        "reference": len(d.reference) if d.reference is not None else 0,
        "cmd_vel": len(d.cmd_vel) if d.cmd_vel is not None else 0,
        "skipped": sum(loaded.skip_counts.values()),
    }
