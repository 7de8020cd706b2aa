"""``bayeslog simulate``."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from cli.common import emit_json, handle_errors


@handle_errors
def simulate(
    map_path: Annotated[
        Path, typer.Argument(help="A map (.yaml or .dat); datasets/office.yaml is the project's own.")
    ],
    out: Annotated[
        Path, typer.Option("-o", "--out", help="The log to write: .bag, .mcap, .clf or a directory (ROS 2).")
    ],
    format: Annotated[
        str | None,
        typer.Option("--format", help="ros1, ros2, ros2-mcap, mcap, carmen (default: from the suffix)."),
    ] = None,
    seed: Annotated[
        int, typer.Option("--seed", help="Seed of the path, the odometry noise and the readings.")
    ] = 0,
    steps: Annotated[int, typer.Option("--steps", help="Steps of 0.2 s (one scan each).")] = 600,
    config: Annotated[
        Path | None,
        typer.Option("--config", help="A TOML file: [sensor] z_hit.. lambda_short, [motion] alpha1..alpha4."),
    ] = None,
    set_: Annotated[
        list[str] | None, typer.Option("--set", help="Override a key, e.g. sensor.z_hit=0.7 (repeatable).")
    ] = None,
    json_out: Annotated[bool, typer.Option("--json", help="Print what was simulated as JSON.")] = False,
) -> None:
    """Drive a robot through the map's free space; write odometry, scans and the ground truth."""
    from pipeline.stages.simulate import simulate as run

    result = run(map_path, out, format=format, seed=seed, steps=steps, config=config, overrides=set_ or [])
    if json_out:
        emit_json(result)
    else:
        typer.echo(f"simulated {result['scans']} scans on {map_path} -> {out} ({result['format']})", err=True)
