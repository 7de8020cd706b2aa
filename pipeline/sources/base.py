"""What every log reader offers: a cheap summary (``info``) and a streaming read."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Protocol

from pipeline.sources.builder import LogBuilder


@dataclass(frozen=True, kw_only=True)
class ReadOptions:
    """Choices a user can make about how a log is read; ``None`` means guess."""

    scan_topic: str | None = None
    odom_topic: str | None = None
    reference_topic: str | None = None
    estimate_topic: str | None = None  # another localizer's poses, kept as RUN/ingest/estimate.parquet
    cmd_vel_topic: str | None = None
    base_frame: str | None = None
    odom_frame: str | None = None
    max_range: float | None = None
    skip_bad: bool = False
    reference_from_laser: bool = False
    reorder_tolerance: float = 1.0
    wheel_radius: float | None = None
    wheel_separation: float | None = None
    ticks_per_revolution: float | None = None
    left_joint: str | None = None
    right_joint: str | None = None


@dataclass
class StreamInfo:
    """One topic (bag) or message kind (text log)."""

    name: str
    type: str
    count: int
    role: str | None = None
    why: str = ""


@dataclass
class LogInfo:
    """A log's summary: what ``bayeslog info`` prints."""

    path: str
    format: str
    start: float | None
    end: float | None
    time_base: str
    streams: list[StreamInfo] = field(default_factory=list)
    roles: dict[str, str] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)
    #: The frames the streams name (odom, base, laser), where the log has frames.
    frames: dict[str, str] = field(default_factory=dict)
    #: The laser's pose on the base (x [m], y [m], yaw [rad]) from the log's transforms.
    laser_mount: tuple[float, float, float] | None = None

    @property
    def duration(self) -> float | None:
        if self.start is None or self.end is None:
            return None
        return self.end - self.start

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["duration"] = self.duration
        return d


@dataclass
class ReadReport:
    """What a reader tells the ingest stage besides the data: for meta.json."""

    format: str
    topics: dict[str, str] = field(default_factory=dict)
    frames: dict[str, str] = field(default_factory=dict)
    time_base: str = "epoch"
    notes: list[str] = field(default_factory=list)
    #: What the user should look at: the log may not say what the reader took it to say.
    warnings: list[str] = field(default_factory=list)
    extra: dict[str, Any] = field(default_factory=dict)
    #: How the log's stamps were checked and, if its clock was degenerate, what replaced it.
    stamps: dict[str, Any] | None = None
    #: The reference poses are the scans' own (the same log lines): pair them by scan.
    reference_per_scan: bool = False


class LogReader(Protocol):
    """A format's reader. Construction does not read the log."""

    path: Path
    format: str

    def info(self, options: ReadOptions) -> LogInfo:
        """Summarise the log and say which streams would be used and why."""
        ...

    def read(self, builder: LogBuilder, options: ReadOptions) -> ReadReport:
        """Stream the log's records into ``builder``."""
        ...
