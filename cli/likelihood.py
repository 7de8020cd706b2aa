"""``bayeslog likelihood``."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from cli.common import ConfigOpt, SetOpt, config_option, emit_json, handle_errors, tidy, user_config


@handle_errors
def likelihood(
    run: Annotated[Path, typer.Argument(help="A run with a map and scans.")],
    scan: Annotated[
        list[int] | None, typer.Option("--scan", help="Scan index (repeatable); default the first.")
    ] = None,
    model: Annotated[
        str | None,
        config_option("sensor.model",
            "--model",
            help="likelihood_field or beam (ray casting; slower). Default: beam when its range table "
            "fits in memory (it ranks the true pose far better on large maps), else the field; sensor.model if set.",
        ),
    ] = None,
    headings: Annotated[
        int, typer.Option("--headings", help="Headings tried per cell; the best is kept.")
    ] = 72,
    max_beams: Annotated[int | None, config_option("sensor.max_beams", "--max-beams", help="Beams used per scan.")] = None,
    json_out: Annotated[bool, typer.Option("--json")] = False,
    config: ConfigOpt = None,
    set_: SetOpt = None,
) -> None:
    """Write the map's likelihood field and, per scan, log P(z | x, y, theta*, m) over the free cells."""
    tidy(run)
    from pipeline.config import effective
    from pipeline.stages.likelihood import fitted_sensor, likelihood_maps

    user = user_config(config, set_, {"sensor.model": model, "sensor.max_beams": max_beams})
    # the user's own keys over what `sensor fit` found (RUN/sensor/params.toml), over the defaults
    se = effective({"sensor": fitted_sensor(run)}, user)["sensor"]
    chosen = ("beam" if se["model"] == "beam" else "field") if "model" in user.get("sensor", {}) else "auto"
    meta = likelihood_maps(run, scans=scan, model=chosen, headings=headings, max_beams=se["max_beams"], sensor=se)
    if chosen == "auto":
        typer.echo(f"bayeslog: note: likelihood with {meta['model_why']}", err=True)
    if json_out:
        emit_json(meta)
        return
    for s in meta["scans"]:
        x, y, th = s["best_pose"]
        extra = f"; {s['error_m']:.2f} m from the reference" if "error_m" in s else ""
        typer.echo(f"scan {s['scan']}: most likely at ({x:.2f}, {y:.2f}, {th * 57.29578:.0f} deg){extra}")
    typer.echo(f"wrote {run / 'likelihood'}/", err=True)
