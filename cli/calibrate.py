"""``bayeslog calibrate``."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import typer

from cli.common import ConfigOpt, SetOpt, emit_json, handle_errors, progress, user_config


@handle_errors
def calibrate(
    run: Annotated[Path, typer.Argument(help="A run with scans and odometry (RUN/ingest) and a map (RUN/map).")],
    rounds: Annotated[int, typer.Option("--rounds", min=1, max=50, help="Most rounds of localize / fit.")] = 5,
    lag: Annotated[int, typer.Option("--lag", min=1, max=200, help="The smoother's lag, in scans.")] = 10,
    json_out: Annotated[bool, typer.Option("--json", help="Print RUN/calibrate/meta.json's content.")] = False,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="No progress bar.")] = False,
    config: ConfigOpt = None,
    set_: SetOpt = None,
) -> None:
    """Fit the odometry alphas and both sensor models with no reference poses: rounds of
    localizing (every scan an update, a fixed-lag smoother over the particles), the sensor
    models at the confident smoothed poses, the alphas by EM over the smoothed particle pairs.
    Writes RUN/calibrate/params.toml (give it to --config) and nav2_amcl.yaml."""
    from pipeline.config import effective
    from pipeline.stages.calibrate import calibrate as run_calibrate

    conf = effective(user_config(config, set_, {}))
    with progress("calibrate: rounds", rounds, quiet=quiet) as bar:

        def report(r: int, n: int, e: dict[str, Any]) -> None:
            bar(r)
            if not json_out:
                a = ", ".join(f"{x:.4g}" for x in e["alpha"])
                b = e["beam"]
                typer.echo(
                    f"round {r}: alpha {a}; beam z_hit {b['z_hit']:.3f} z_short {b['z_short']:.3f} z_max "
                    f"{b['z_max']:.3f} z_rand {b['z_rand']:.3f} sigma_hit {b['sigma_hit']:.4g}; field sigma_hit "
                    f"{e['field']['sigma_hit']:.4g}; log-likelihood {e['log_likelihood']:.6g}; beam agreement "
                    f"{e['beam_agreement']:.3f}; {e['confident_scans']}/{e['scans']} scans confident; "
                    f"{e['seconds']:.1f} s"
                )

        meta = run_calibrate(run, conf, rounds=rounds, lag=lag, progress=report)
    if json_out:
        emit_json(meta)
        return
    state = "converged" if meta["converged"] else f"NOT converged in {len(meta['rounds'])} rounds (raise --rounds)"
    typer.echo(f"{state}; {meta['timings']['total_s']:.1f} s")
    typer.echo(f"wrote {run / 'calibrate'}/params.toml and nav2_amcl.yaml", err=True)
