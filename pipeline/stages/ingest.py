"""``bayeslog ingest``: a log in, the run's ingest tables and meta.json out."""

from __future__ import annotations

import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from pipeline import __version__
from pipeline.errors import BadInputError
from pipeline.sources.base import ReadOptions, ReadReport
from pipeline.sources.builder import LogBuilder, ScanSink, ScanSummary
from pipeline.sources.registry import BAG_FORMATS, guess_format, open_reader
from pipeline.store import (
    ScanTableWriter,
    made_from,
    run_relative,
    sha256_of,
    stage_dir,
    write_ingest,
    write_json,
)
from pipeline.timing import PhaseTimer
from pipeline.types import LogData


@dataclass
class LoadedLog:
    """A log read into memory, with everything meta.json says about how.

    When the scans were streamed to a sink, ``data.scans`` is None and ``scans`` still
    describes them.
    """

    data: LogData
    scans: ScanSummary | None
    format: str
    report: ReadReport
    stats: dict[str, Any]
    skipped: list[dict[str, str]]
    skip_counts: dict[str, int]
    seconds: float

    @property
    def summary_only(self) -> bool:
        """The scans went to a sink: their ranges are not in ``data``."""
        return self.scans is not None and self.data.scans is None


def read_log(
    path: Path,
    *,
    options: ReadOptions | None = None,
    format: str | None = None,
    progress: Callable[[int], None] | None = None,
    scan_sink: ScanSink | None = None,
) -> LoadedLog:
    """Read any supported log into memory, streaming record by record.

    ``scan_sink`` receives the scans table while the log is read (see ``LogBuilder.attach_sink``).
    """
    options = options or ReadOptions()
    fmt = format or guess_format(path)
    if options.estimate_topic and fmt not in BAG_FORMATS:
        raise BadInputError(path, f"--estimate-topic {options.estimate_topic}",
                            f"a {fmt} log has no topics; an estimate topic is read from ROS bags and MCAP files")
    reader = open_reader(path, fmt)
    builder = LogBuilder(
        path, skip_bad=options.skip_bad, reorder_tolerance=options.reorder_tolerance, progress=progress
    )
    if scan_sink is not None:
        builder.attach_sink(scan_sink)
    t0 = time.perf_counter()
    try:
        report = reader.read(builder, options)
        data, stats = builder.finish(time_base=report.time_base)
    except BaseException:
        if scan_sink is not None:
            scan_sink.abort()
        raise
    if builder.n_scans == 0 and builder.n_odometry == 0 and data.reference is None:
        raise BadInputError(path, None, "the log holds no scans, odometry or poses: nothing to ingest")
    return LoadedLog(
        data,
        builder.summary,
        fmt,
        report,
        stats,
        builder.skipped,
        builder.skip_counts,
        time.perf_counter() - t0,
    )


def ingest(
    log: Path,
    run: Path,
    *,
    options: ReadOptions | None = None,
    format: str | None = None,
    progress: Callable[[int], None] | None = None,
    check: Callable[[dict[str, Any]], object] | None = None,
) -> dict[str, Any]:
    """Read ``log`` and write ``run/ingest/`` (and ``run/map/`` when the log has a map).
    ``check``: called with the new meta before anything of the run is replaced; what it raises
    leaves the run as it was (``run`` checks there what its later stages will need of the log)."""
    options = options or ReadOptions()
    timer = PhaseTimer()
    with stage_dir(run, "ingest") as folder:
        with ThreadPoolExecutor(max_workers=1) as pool:
            # hashlib releases the GIL: the digest costs no wall time beside the read.
            digest = pool.submit(sha256_of, log) if log.exists() else None
            sink = ScanTableWriter(folder / "scans.parquet")
            # read: the records read and decoded, the scans streamed to scans.parquet as they come
            with timer.phase("read"):
                loaded = read_log(log, options=options, format=format, progress=progress, scan_sink=sink)
            if loaded.summary_only and not loaded.stats.get("streamed"):
                # A late record changed a scan already written: read again, all in memory.
                with timer.phase("read_again"):
                    loaded = read_log(log, options=options, format=format, progress=progress)
            with timer.phase("digest_wait"):  # what the SHA-256 took beyond the read
                sha = digest.result() if digest is not None else None
        with timer.phase("write"):
            meta = _meta(log, run, loaded, options, sha)
            meta["scans_streamed"] = bool(loaded.stats.get("streamed"))
            meta["files"] = write_ingest(folder, loaded.data, scans_written=meta["scans_streamed"])
        meta["timings"] = timer.timings(read_s=loaded.seconds, write_s=timer.phases["write"])
        write_json(folder / "meta.json", meta)
        if check is not None:
            check(meta)
    data = loaded.data
    if data.map is not None:
        from pipeline.stages.map import write_run_map

        write_run_map(
            run,
            data.map,
            {"source": run_relative(log, run), "from": loaded.report.topics.get("map"), "how": "from the log"},
            sources=made_from(run, ["ingest"]),
        )
    return meta


def _meta(log: Path, run: Path, loaded: LoadedLog, options: ReadOptions, sha: str | None) -> dict[str, Any]:
    data = loaded.data
    meta: dict[str, Any] = {
        "stage": "ingest",
        "version": __version__,
        "source": run_relative(log, run),
        "sha256": sha,
        "format": loaded.format,
        "time_base": data.time_base,
        "time_unit": "s",
        "topics": loaded.report.topics,
        "frames": loaded.report.frames,
        "counts": {k: v for k, v in loaded.stats.items() if k != "streamed"},
        "skipped": {
            "total": sum(loaded.skip_counts.values()),
            "by_kind": loaded.skip_counts,
            "items": loaded.skipped,
        },
        "notes": list(loaded.report.notes),
        "warnings": list(loaded.report.warnings),
        "reference_per_scan": loaded.report.reference_per_scan and data.reference is not None,
        "options": {k: v for k, v in asdict(options).items() if v is not None},
        "reader": loaded.report.extra,
    }
    if loaded.report.stamps is not None:
        meta["stamps"] = loaded.report.stamps
    if loaded.scans is None:
        why = "no laser scans found"
        if not loaded.report.topics.get("scans"):
            why += " (no sensor_msgs/LaserScan topic or laser lines)"
        meta["laser"] = None
        meta["notes"].append(why)
        return meta
    s = loaded.scans
    meta["laser"] = {
        "frame": s.frame,
        "mount": list(s.mount),
        "n_beams": int(s.angles.shape[0]),
        "angle_min": float(s.angles[0]),
        "angle_max": float(s.angles[-1]),
        "angle_increment": float(s.angles[1] - s.angles[0]) if s.angles.shape[0] > 1 else 0.0,
        "angles": s.angles.tolist(),
        "range_min": s.range_min,
        "range_max": s.range_max,
    }
    if len(data.odometry) == 0:
        meta["notes"].append(
            "the log has no odometry: scans carry no odometry pose, and stages that need "
            "odometry will refuse this run"
        )
    return meta


def _opt(v: Any) -> Any:
    """The config's way of saying 'guess' ('' or 0) as the readers' None."""
    return None if v in ("", 0, 0.0) else v


def ingest_options(conf: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """``ingest``'s keywords from the ``[ingest]`` section: the reader's options and the format
    (None: guessed from the log)."""
    fmt = conf["ingest"]["format"]
    return {"options": read_options(conf["ingest"]), "format": None if fmt == "auto" else fmt}


def read_options(ingest: dict[str, Any]) -> ReadOptions:
    """The reader's options from an ``[ingest]`` config section."""
    return ReadOptions(
        scan_topic=_opt(ingest["scan_topic"]),
        odom_topic=_opt(ingest["odom_topic"]),
        reference_topic=_opt(ingest["reference_topic"]),
        estimate_topic=_opt(ingest["estimate_topic"]),
        cmd_vel_topic=_opt(ingest["cmd_vel_topic"]),
        base_frame=_opt(ingest["base_frame"]),
        max_range=_opt(ingest["laser_max_range"]),
        skip_bad=ingest["skip_bad"],
        reference_from_laser=ingest["reference_from_laser"],
        wheel_radius=_opt(ingest["wheel_radius"]),
        wheel_separation=_opt(ingest["wheel_separation"]),
        ticks_per_revolution=_opt(ingest["ticks_per_revolution"]),
    )
