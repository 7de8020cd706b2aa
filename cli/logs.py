"""Commands on logs: ``info``, ``ingest``, ``convert``."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from cli.common import (
    ConfigOpt,
    SetOpt,
    config_option,
    emit_json,
    handle_errors,
    progress,
    renamed,
    tidy,
    user_config,
)

if TYPE_CHECKING:
    from pipeline.sources.base import ReadOptions

LOG_ARG = Annotated[
    Path, typer.Argument(help="A ROS 1 .bag, ROS 2 bag directory, .db3, .mcap, CARMEN or CMU log.")
]
FORMAT_OPT = Annotated[
    str | None,
    config_option(
        "ingest.format", "--format",
        help="Input format (ros1, ros2, mcap, carmen, cmu, mines); guessed from suffix and first bytes.",
        rich_help_panel="Input",
    ),
]
TOPICS = "Streams"


def _read_options(**flags: object) -> ReadOptions:
    """The reader's options from ``flags`` (``[ingest]`` keys; None: not given) over the config's
    defaults, through ``read_options`` as ``ingest`` builds them (it adds --config and --set)."""
    from pipeline.config import effective
    from pipeline.stages.ingest import read_options

    given = {f"ingest.{k}": v for k, v in flags.items()}
    return read_options(effective(user_config(None, None, given))["ingest"])


ScanTopic = Annotated[
    str | None,
    config_option("ingest.scan_topic", "--scan-topic", help="LaserScan topic (or CARMEN laser message, e.g. FLASER).",
                  rich_help_panel=TOPICS),
]
OdomTopic = Annotated[
    str | None, config_option("ingest.odom_topic", "--odom-topic", help="Odometry topic.", rich_help_panel=TOPICS)
]
RefTopic = Annotated[
    str | None,
    config_option("ingest.reference_topic", "--reference-topic", help="Ground-truth poses (Odometry, PoseStamped).", rich_help_panel=TOPICS
    ),
]
EstTopic = Annotated[
    str | None,
    config_option("ingest.estimate_topic", "--estimate-topic", help="Another localizer's poses to keep for `evaluate --estimate-topic` "
                 "(e.g. /amcl_pose) -> RUN/ingest/estimate.parquet.", rich_help_panel=TOPICS),
]
CmdTopic = Annotated[
    str | None,
    config_option("ingest.cmd_vel_topic", "--cmd-vel-topic", help="Velocity commands (Twist, TwistStamped).", rich_help_panel=TOPICS),
]
BaseFrame = Annotated[
    str | None,
    config_option("ingest.base_frame", "--base-frame", help="Robot base frame (none: the odometry's child frame).", rich_help_panel=TOPICS
    ),
]
MaxRange = Annotated[
    float | None,
    config_option("ingest.laser_max_range", "--max-range", help="Override the laser's maximum range [m] (0: the log's).", rich_help_panel="Input"),
]
SkipBad = Annotated[
    bool,
    config_option("ingest.skip_bad", "--skip-bad",
        help="Skip bad records (listed in meta.json) instead of stopping.",
        rich_help_panel="Input",
    ),
]
WheelRadius = Annotated[
    float | None,
    config_option("ingest.wheel_radius", "--wheel-radius", help="Encoder odometry: wheel radius [m].", rich_help_panel="Wheel encoders"
    ),
]
WheelSeparation = Annotated[
    float | None,
    config_option("ingest.wheel_separation", "--wheel-separation",
        help="Encoder odometry: distance between the wheels [m].",
        rich_help_panel="Wheel encoders",
    ),
]
LeftJoint = Annotated[
    str | None,
    typer.Option(
        "--left-joint",
        help="JointState name of the left wheel (default: the one whose name holds 'left').",
        rich_help_panel="Wheel encoders",
    ),
]
RightJoint = Annotated[
    str | None,
    typer.Option(
        "--right-joint", help="JointState name of the right wheel.", rich_help_panel="Wheel encoders"
    ),
]
TicksPerRev = Annotated[
    float | None,
    config_option("ingest.ticks_per_revolution", "--ticks-per-rev",
        help="Encoder odometry: counts per wheel revolution.",
        rich_help_panel="Wheel encoders",
    ),
]
RefFromLaser = Annotated[
    bool,
    config_option("ingest.reference_from_laser", "--reference-from-laser",
        help="CARMEN: the laser lines' robot poses are corrected poses; use them as reference. "
        "Of a FLASER/RLASER line (n r1..rn x y theta odom_x odom_y odom_theta ts) that is the second "
        "triple, odom_x odom_y odom_theta, not the laser's pose x y theta; of a ROBOTLASER line, "
        "its robot pose.",
        rich_help_panel="Input",
    ),
]


def _human_time(t: float | None, base: str) -> str:
    if t is None:
        return "-"
    if base == "epoch":
        import datetime as dt

        return dt.datetime.fromtimestamp(t, tz=dt.UTC).strftime("%Y-%m-%d %H:%M:%S.%f")[:-3] + " UTC"
    return f"{t:.3f} s (log time)"


@handle_errors
def info(
    log: LOG_ARG,
    json_out: Annotated[bool, typer.Option("--json", help="Print the summary as JSON on stdout.")] = False,
    format: FORMAT_OPT = None,
    scan_topic: ScanTopic = None,
    odom_topic: OdomTopic = None,
    reference_topic: RefTopic = None,
    cmd_vel_topic: CmdTopic = None,
) -> None:
    """Summarise a log: format, duration, every stream, and which would be used and why."""
    from pipeline.sources.registry import guess_format, open_reader

    opts = _read_options(scan_topic=scan_topic, odom_topic=odom_topic, reference_topic=reference_topic,
                         cmd_vel_topic=cmd_vel_topic)
    fmt = format or guess_format(log)
    summary = open_reader(log, fmt).info(opts)
    if json_out:
        emit_json(summary.to_dict())
        return
    d = summary.duration
    lines = [
        f"path:      {summary.path}",
        f"format:    {summary.format}",
        f"duration:  {d:.3f} s" if d is not None else "duration:  -",
        f"start:     {_human_time(summary.start, summary.time_base)}",
        f"end:       {_human_time(summary.end, summary.time_base)}",
        "streams:",
    ]
    width = max([len(s.name) for s in summary.streams] + [5])
    twidth = max([len(s.type) for s in summary.streams] + [5])
    for s in summary.streams:
        role = f"-> {s.role}: {s.why}" if s.role else f"({s.why})" if s.why else ""
        lines.append(f"  {s.name:<{width}}  {s.type:<{twidth}}  {s.count:>8}  {role}")
    for role in ("scans", "odometry", "reference", "cmd_vel", "map"):
        lines.append(f"{role + ':':<10} {summary.roles.get(role, 'none')}")
    f = summary.frames
    if f:
        odom = f"{f['odom']} -> {f['base']} (odometry)" if "odom" in f and "base" in f else f.get("base", "-")
        lines.append(f"frames:    {odom}; laser {f.get('laser', '-')}")
    if summary.laser_mount is not None:
        x, y, yaw = summary.laser_mount
        lines.append(f"laser:     mounted at x {x:.3f} m, y {y:.3f} m, yaw {math.degrees(yaw):.1f} deg on "
                     f"{f.get('base', 'the base')} (from the log's TF)")
    for note in summary.notes:
        lines.append(f"note:      {note}")
    typer.echo("\n".join(lines))


@handle_errors
def ingest(
    log: LOG_ARG,
    out: Annotated[Path, typer.Option("-o", "--out", help="The run directory to write (RUN/ingest/...).")],
    format: FORMAT_OPT = None,
    scan_topic: ScanTopic = None,
    odom_topic: OdomTopic = None,
    reference_topic: RefTopic = None,
    estimate_topic: EstTopic = None,
    cmd_vel_topic: CmdTopic = None,
    base_frame: BaseFrame = None,
    max_range: MaxRange = None,
    skip_bad: SkipBad = False,
    reference_from_laser: RefFromLaser = False,
    wheel_radius: WheelRadius = None,
    wheel_separation: WheelSeparation = None,
    ticks_per_rev: TicksPerRev = None,
    left_joint: LeftJoint = None,
    right_joint: RightJoint = None,
    json_out: Annotated[
        bool, typer.Option("--json", help="Print meta.json's counts as JSON on stdout.")
    ] = False,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="No progress, no summary.")] = False,
    config: ConfigOpt = None,
    set_: SetOpt = None,
) -> None:
    """Read a log into RUN/ingest/: odometry, scans, reference poses, meta.json (and RUN/map/).

    Options not given come from --config / --set ([ingest]; `bayeslog config`)."""
    tidy(out)
    from pipeline.config import effective
    from pipeline.stages.ingest import ingest as run_ingest
    from pipeline.stages.ingest import read_options

    flags = {
        "ingest.format": format, "ingest.scan_topic": scan_topic, "ingest.odom_topic": odom_topic,
        "ingest.reference_topic": reference_topic, "ingest.cmd_vel_topic": cmd_vel_topic,
        "ingest.estimate_topic": estimate_topic, "ingest.base_frame": base_frame, "ingest.laser_max_range": max_range, "ingest.skip_bad": skip_bad or None,
        "ingest.reference_from_laser": reference_from_laser or None, "ingest.wheel_radius": wheel_radius,
        "ingest.wheel_separation": wheel_separation, "ingest.ticks_per_revolution": ticks_per_rev,
    }
    section = effective(user_config(config, set_, flags, names={"ingest.ticks_per_revolution": "--ticks-per-rev"}))["ingest"]
    opts = dataclasses.replace(read_options(section), left_joint=left_joint, right_joint=right_joint)
    format = None if section["format"] == "auto" else section["format"]
    with progress(f"ingest {log.name}", None, quiet=quiet) as tick:
        meta = run_ingest(log, out, options=opts, format=format, progress=tick)
    counts = meta["counts"]
    if json_out:
        emit_json({k: meta[k] for k in ("source", "format", "topics", "counts", "skipped", "notes", "warnings",
                                        "files")})
        return
    if quiet:
        return
    scans = counts.get("scans", {})
    msg = (
        f"ingested {meta['format']} log {log}: {counts['odometry']['count']} odometry, "
        f"{scans.get('count', 0)} scans of {scans.get('beams', 0)} beams"
    )
    if "reference" in counts:
        msg += f", {counts['reference']['count']} reference poses"
    typer.echo(msg + f" -> {out / 'ingest'}", err=True)
    if meta["skipped"]["total"]:
        typer.echo(
            f"skipped {meta['skipped']['total']} items: {meta['skipped']['by_kind']} (see meta.json)",
            err=True,
        )
    for note in meta["notes"]:
        typer.echo(f"note: {note}", err=True)
    for warning in meta["warnings"]:
        typer.echo(f"bayeslog: warning: {warning}", err=True)


@handle_errors
def convert(
    log: LOG_ARG,
    out: Annotated[
        Path,
        typer.Option(
            "-o", "--out", help="Output: FILE.bag, FILE.mcap, FILE.clf, or a directory name (ROS 2 bag)."
        ),
    ],
    to: Annotated[
        str | None,
        typer.Option(
            "--out-format",
            help="Output format: ros1, ros2 (=ros2-sqlite3), ros2-mcap, mcap, carmen.",
            rich_help_panel="Output",
        ),
    ] = None,
    to_old: Annotated[str | None, typer.Option("--format", hidden=True, help="Old spelling of --out-format.")] = None,
    in_format: Annotated[
        str | None,
        typer.Option("--in-format", help="Input format, if the guess is wrong.", rich_help_panel="Input"),
    ] = None,
    scan_topic: ScanTopic = None,
    odom_topic: OdomTopic = None,
    reference_topic: RefTopic = None,
    skip_bad: SkipBad = False,
    json_out: Annotated[bool, typer.Option("--json", help="Print what was written as JSON.")] = False,
) -> None:
    """Write a log's odometry, scans, reference, cmd_vel and map in another format."""
    from pipeline.stages.convert import convert as run_convert

    to = renamed("--format", "--out-format", to_old, to)  # --format is the input's elsewhere
    opts = _read_options(scan_topic=scan_topic, odom_topic=odom_topic, reference_topic=reference_topic,
                         skip_bad=skip_bad or None)
    result = run_convert(log, out, format=to, in_format=in_format, options=opts)
    if json_out:
        emit_json(result)
    else:
        typer.echo(
            f"wrote {result['format']} {out}: {result['odometry']} odometry, {result['scans']} scans",
            err=True,
        )
