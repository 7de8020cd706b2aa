"""``bayeslog simulate``."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from cli.common import emit_json, handle_errors, renamed

S = "Scenario"
C = "Configuration"


@handle_errors
def simulate(
    map_path: Annotated[
        str,
        typer.Argument(
            metavar="MAP",
            help="A map (.yaml or .dat), or a built-in one: office (datasets/office.yaml), corridor "
            "(30 m of identical rooms, one pillar), twin-rooms (two identical rooms, one box).",
        ),
    ],
    out: Annotated[
        Path, typer.Option("-o", "--out", help="The log to write: .bag, .mcap, .clf or a directory (ROS 2).")
    ],
    out_format: Annotated[
        str | None,
        typer.Option("--out-format", help="ros1, ros2, ros2-mcap, mcap, carmen (default: from the suffix)."),
    ] = None,
    format_old: Annotated[str | None, typer.Option("--format", hidden=True, help="Old spelling of --out-format.")] = None,
    seed: Annotated[
        int, typer.Option("--seed", help="Seed of the path, the odometry noise and the readings.")
    ] = 0,
    steps: Annotated[int, typer.Option("--steps", help="Steps of 0.2 s (one scan each).")] = 600,
    waypoint: Annotated[
        list[str] | None,
        typer.Option(
            "--waypoint",
            metavar="X,Y",
            help="A point (metres) the robot drives through, in the order given (repeatable); "
            "default: the built-in map's route, else points spread over the free space.",
            rich_help_panel=S,
        ),
    ] = None,
    kidnap_at: Annotated[
        int | None,
        typer.Option(
            "--kidnap-at",
            metavar="STEP",
            help="Carry the robot away at this step: the truth jumps, the odometry does not.",
            rich_help_panel=S,
        ),
    ] = None,
    kidnap_distance: Annotated[
        float,
        typer.Option(
            "--kidnap-distance", help="How far, in metres (to a free pose on the route).", rich_help_panel=S
        ),
    ] = 10.0,
    reverse: Annotated[
        bool,
        typer.Option(
            "--reverse",
            help="Back out (v < 0, at half speed) for 25 steps every 150 steps from step 100.",
            rich_help_panel=S,
        ),
    ] = False,
    reverse_at: Annotated[
        list[str] | None,
        typer.Option(
            "--reverse-at",
            metavar="START:STOP",
            help="Back out in these steps (repeatable).",
            rich_help_panel=S,
        ),
    ] = None,
    spin: Annotated[
        bool,
        typer.Option(
            "--spin",
            help="Turn in place (a whole turn, 16 steps) every 100 steps from step 50, left and right by turns: "
            "what makes alpha4 (translation noise from rotation) observable to a calibration.",
            rich_help_panel=S,
        ),
    ] = False,
    spin_at: Annotated[
        list[str] | None,
        typer.Option("--spin-at", metavar="START:STOP", help="Turn in place in these steps (repeatable).",
                     rich_help_panel=S),
    ] = None,
    config: Annotated[
        Path | None,
        typer.Option(
            "--config",
            help="A TOML file: sensor.z_hit .. lambda_short, motion.alpha1 .. alpha4.",
            rich_help_panel=C,
        ),
    ] = None,
    set_: Annotated[
        list[str] | None,
        typer.Option(
            "--set",
            help="Override a key, e.g. sensor.z_hit=0.7 or sensor.sigma_hit=0.2 (repeatable).",
            rich_help_panel=C,
        ),
    ] = None,
    json_out: Annotated[bool, typer.Option("--json", help="Print what was simulated as JSON.")] = False,
) -> None:
    """Drive a robot through the map's free space; write odometry, scans and the ground truth,
    and what happened (route, kidnapping, reverse driving, when a symmetric map's feature came
    into view) to LOG.truth.json; a built-in map also to LOG.map.yaml."""
    from pipeline.stages.simulate import parse_point, parse_segment
    from pipeline.stages.simulate import simulate as run

    result = run(
        map_path,
        out,
        format=renamed("--format", "--out-format", format_old, out_format),  # --format is the input's elsewhere
        seed=seed,
        steps=steps,
        config=config,
        overrides=set_ or [],
        waypoints=[parse_point(p) for p in waypoint or []] or None,
        kidnap_at=kidnap_at,
        kidnap_distance=kidnap_distance,
        reverse=reverse,
        reverse_at=[parse_segment(s) for s in reverse_at or []],
        spin=spin,
        spin_at=[parse_segment(s, "--spin-at") for s in spin_at or []],
    )
    if json_out:
        emit_json(result)
        return
    notes = []
    if result.get("kidnap"):
        k = result["kidnap"]
        notes.append(f"kidnapped at step {k['step']} by {k['distance']:.1f} m")
    if result.get("reverse_segments"):
        notes.append(f"reverse in {len(result['reverse_segments'])} segments")
    if result.get("spin_segments"):
        notes.append(f"{len(result['spin_segments'])} turns in place")
    if result.get("feature_in_view_at_step") is not None:
        notes.append(f"feature in view from step {result['feature_in_view_at_step']}")
    extra = f"; {', '.join(notes)}" if notes else ""
    typer.echo(
        f"simulated {result['scans']} scans on {map_path} -> {out} ({result['format']}){extra}; "
        f"truth: {result['truth']}",
        err=True,
    )
