"""``bayeslog review``."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Annotated

import typer

from cli.common import (
    ConfigOpt,
    SetOpt,
    config_option,
    emit_json,
    handle_errors,
    rerun_viewer,
    tidy,
    user_config,
)

T = "Thinning"


@handle_errors
def review(
    run: Annotated[Path, typer.Argument(help="A run directory; whatever it holds goes into the recording.")],
    output: Annotated[
        Path | None, typer.Option("--output", "-o", help="The .rrd to write (default RUN/review.rrd).")
    ] = None,
    every: Annotated[int | None, config_option("review.every", "--every", help="Keep every K-th scan.", rich_help_panel=T)] = None,
    max_particles: Annotated[
        int | None, config_option("review.max_particles", "--max-particles", help="Particles shown per kept step (0: none).", rich_help_panel=T)
    ] = None,
    seed: Annotated[int | None, config_option("review.seed", "--seed", help="Seed of the particle thinning.", rich_help_panel=T)] = None,
    likelihood: Annotated[
        bool | None,
        config_option("review.likelihood", "--likelihood/--no-likelihood",
                     help="The scan's coarse likelihood map at each kept step (review.likelihood)."),
    ] = None,
    open_viewer: Annotated[
        bool, typer.Option("--open", help="Spawn the rerun viewer on the file when one is installed.")
    ] = False,
    json_out: Annotated[bool, typer.Option("--json", help="Print what went into the recording as JSON.")] = False,
    config: ConfigOpt = None,
    set_: SetOpt = None,
) -> None:
    """Write a rerun .rrd of the run: map, likelihood layers, scans, particles, poses, trajectories, series."""
    tidy(run)
    from pipeline.config import effective
    from pipeline.stages.review import review_options, write_review

    flags = {"review.every": every, "review.max_particles": max_particles, "review.seed": seed,
             "review.likelihood": likelihood}
    # asked for by name: written whatever review.enabled says (that key is the run's)
    conf = effective(user_config(config, set_, flags), {"review": {"enabled": True}})
    info = write_review(run, output, **(review_options(conf) or {}))
    if json_out:
        emit_json(info)
    else:
        c = info["counts"]
        typer.echo(
            f"wrote {info['output']}: {info['bytes'] / 1e6:.1f} MB, {c.get('steps', 0)} steps, "
            f"{c.get('particles_shown', 0)} particles shown",
            err=True,
        )
    if open_viewer:
        import subprocess

        viewer = rerun_viewer()
        if viewer is None:
            typer.echo(f"no rerun viewer beside {sys.executable} nor on PATH; open the file with `rerun FILE` "
                       "where one is installed (pip install rerun-sdk)", err=True)
        else:
            subprocess.Popen([str(viewer), info["output"]], start_new_session=True)
