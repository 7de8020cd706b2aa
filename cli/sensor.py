"""``bayeslog sensor fit``."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from cli.common import ConfigOpt, SetOpt, config_option, emit_json, handle_errors, tidy, user_config

app = typer.Typer(
    help="Sensor models: learn their parameters from scans at known poses.", no_args_is_help=True
)


@app.command("fit")
@handle_errors
def fit(
    run: Annotated[Path, typer.Argument(help="A run with scans, a map (RUN/map/) and poses.")],
    poses: Annotated[
        str, typer.Option("--poses", help="'reference' (the run's reference poses) or a TUM file.")
    ] = "reference",
    max_beams: Annotated[int | None, config_option("sensor.max_beams", "--max-beams", help="Beams used per scan (spread evenly).")] = None,
    json_out: Annotated[bool, typer.Option("--json", help="Print the fitted parameters as JSON.")] = False,
    config: ConfigOpt = None,
    set_: SetOpt = None,
) -> None:
    """EM for z_hit, z_short, z_max, z_rand, sigma_hit, lambda_short (table 6.2); ML for the
    likelihood field; writes RUN/sensor/params.toml and a nav2_amcl YAML block."""
    tidy(run)
    from pipeline.config import effective
    from pipeline.stages.sensor import fit_sensor

    conf = effective(user_config(config, set_, {"sensor.max_beams": max_beams}))
    result = fit_sensor(run, poses=poses, max_beams=conf["sensor"]["max_beams"], config=conf)
    for warning in result["warnings"]:
        typer.echo(f"bayeslog: warning: {warning}", err=True)
    if json_out:
        emit_json(result)
        return
    s = result["sensor"]
    typer.echo("beam model: " + ", ".join(f"{k} {v:.4g}" for k, v in s.items()))
    ll = result["log_likelihood"]
    typer.echo(
        f"log-likelihood of {result['readings']} readings: {ll['before']:.6g} before, {ll['after']:.6g} after ({result['iterations']} EM iterations)"
    )
    f = result["likelihood_field"]
    typer.echo(
        f"likelihood field: z_hit {f['z_hit']:.4g}, z_rand {f['z_rand']:.4g}, sigma_hit {f['sigma_hit']:.4g}"
    )
    typer.echo(f"wrote {run / 'sensor'}/params.toml and nav2_amcl.yaml", err=True)
