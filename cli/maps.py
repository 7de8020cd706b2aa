"""``bayeslog map load`` and ``bayeslog map build``."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from cli.common import ConfigOpt, SetOpt, config_option, emit_json, handle_errors, tidy, user_config

app = typer.Typer(
    help="The run's occupancy grid map: load one, or build one from known poses.", no_args_is_help=True
)


@app.command("load")
@handle_errors
def load(
    map_path: Annotated[
        Path, typer.Argument(help="A map_server .yaml (trinary, scale or raw) or a CMU .dat map.")
    ],
    run: Annotated[Path, typer.Argument(help="The run directory; the map goes to RUN/map/.")],
    json_out: Annotated[
        bool, typer.Option("--json", help="Print the map's size and cell counts as JSON.")
    ] = False,
) -> None:
    """Put a map into RUN/map/ (map_server format, probabilities kept)."""
    tidy(run)
    from pipeline.stages.map import load_into_run

    meta = load_into_run(map_path, run)
    if json_out:
        emit_json(meta)
        return
    c = meta["counts"]
    typer.echo(
        f"map {map_path}: {c['width']} x {c['height']} cells of {c['resolution']} m; "
        f"{c['occupied']} occupied, {c['free']} free, {c['unknown']} unknown -> {run / 'map'}",
        err=True,
    )
    for warning in meta["warnings"]:
        typer.echo(f"bayeslog: warning: {warning}", err=True)


@app.command("build")
@handle_errors
def build(
    run: Annotated[Path, typer.Argument(help="A run with scans and poses.")],
    poses: Annotated[
        str | None, config_option("map.build_poses", "--poses", help="reference (the run's), odometry, or a TUM file.")
    ] = None,
    resolution: Annotated[float | None, config_option("map.resolution", "--resolution", help="Cell size [m].")] = None,
    clear_range: Annotated[
        float | None,
        typer.Option("--clear-range", help="How far beams without a return clear free space [m] (default 5)."),
    ] = None,
    json_out: Annotated[
        bool, typer.Option("--json", help="Print the map's size, counts and endpoint agreement.")
    ] = False,
    config: ConfigOpt = None,
    set_: SetOpt = None,
) -> None:
    """Occupancy grid mapping with known poses (log-odds, inverse sensor model) into RUN/map/."""
    tidy(run)
    from pipeline.config import effective
    from pipeline.stages.map import build_into_run

    mp = effective(user_config(config, set_, {"map.build_poses": poses, "map.resolution": resolution},
                                 names={"map.build_poses": "--poses"}))["map"]
    poses = mp["build_poses"]
    meta = build_into_run(
        run, poses=poses, resolution=mp["resolution"], clear_range=clear_range, hit_band=mp["hit_band"],
        restore_below=mp["restore_below"],
    )
    for warning in meta["warnings"]:
        typer.echo(f"bayeslog: warning: {warning}", err=True)
    if json_out:
        emit_json(meta)
        return
    c = meta["counts"]
    typer.echo(
        f"built {c['width']} x {c['height']} cells of {c['resolution']} m from {meta['scans_used']} scans at {poses} poses "
        f"(hit band {meta['hit_band']:.3g} m; walls of {meta['scans_restored']} poorly explained scans restored); "
        f"{meta['endpoint_agreement']:.1%} of endpoints within "
        f"{meta['endpoint_agreement_within_m'] * 100:g} cm of an occupied cell -> {run / 'map'}",
        err=True,
    )
