"""``bayeslog calibrate``."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import typer

from cli.common import ConfigOpt, SetOpt, config_default, emit_json, handle_errors, progress, user_config


def round_line(e: dict[str, Any]) -> str:
    """One round of RUN/calibrate/meta.json as a line."""
    a = ", ".join(f"{x:.4g}" for x in e["alpha"])
    b = e["beam"]
    return (
        f"round {e['round']}: alpha {a}; beam z_hit {b['z_hit']:.3f} z_short {b['z_short']:.3f} z_max "
        f"{b['z_max']:.3f} z_rand {b['z_rand']:.3f} sigma_hit {b['sigma_hit']:.4g}; field sigma_hit "
        f"{e['field']['sigma_hit']:.4g}; log-likelihood {e['log_likelihood']:.6g}; beam agreement "
        f"{e['beam_agreement']:.3f}; {e['confident_scans']}/{e['scans']} updates confident; {e['seconds']:.1f} s"
        + (f"; EM limit {', '.join(f'{x:.4g}' for x in e['limit'])}" if e.get("limit") else "")
    )


@handle_errors
def calibrate(
    source: Annotated[Path, typer.Argument(help="A log (then -o RUN, and --map unless the log has one), or a run "
                                                "directory with scans, odometry and a map.")],
    out: Annotated[Path | None, typer.Option("-o", "--out", help="The run directory, for a log.")] = None,
    map_path: Annotated[Path | None, typer.Option("--map", help="A map to localize in (map_server YAML, CMU .dat).")] = None,
    rounds: Annotated[int | None, typer.Option("--rounds", min=1, max=50, help="Most rounds of localize / fit "
                                                                                f"(calibrate.rounds, default {config_default('calibrate.rounds')}).")] = None,
    lag: Annotated[int | None, typer.Option("--lag", min=1, max=200, help="The smoother's lag in scans "
                                                                           f"(calibrate.lag, default {config_default('calibrate.lag')}).")] = None,
    json_out: Annotated[bool, typer.Option("--json", help="Print RUN/calibrate/meta.json's content.")] = False,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="No progress bar.")] = False,
    config: ConfigOpt = None,
    set_: SetOpt = None,
) -> None:
    """Fit the odometry alphas and both sensor models with no reference poses: rounds of
    localizing (every scan an update, a fixed-lag smoother over the particles), the sensor
    models at the confident smoothed poses, the alphas by EM over the smoothed particle pairs,
    until they stop moving. Writes RUN/calibrate/params.toml (give it to --config) and
    nav2_amcl.yaml."""
    import json

    from pipeline.config import effective
    from pipeline.errors import BadConfigError
    from pipeline.stages.calibrate import calibrate as run_calibrate

    user = user_config(config, set_, {"calibrate.rounds": rounds, "calibrate.lag": lag})
    conf = effective(user)
    ca = conf["calibrate"]
    printed = False
    if (source / "ingest" / "meta.json").is_file() and out is None:
        run = source
        if map_path is not None:
            raise BadConfigError(f"--map {map_path}: {run} is a run; load a map into it with bayeslog map load")
        with progress("calibrate: rounds", ca["rounds"], quiet=quiet) as bar:

            def report(r: int, n: int, e: dict[str, Any]) -> None:
                bar(r)
                if not json_out:
                    typer.echo(round_line(e))

            meta = run_calibrate(run, conf, rounds=ca["rounds"], lag=ca["lag"], progress=report)
        printed = True
    else:
        from cli.run import stage_progress
        from pipeline.stages.run import run_pipeline

        if out is None:
            raise BadConfigError(f"{source} is a log: give the run directory with -o RUN")
        run = out
        with stage_progress(quiet=quiet) as show:
            summary = run_pipeline(source, run, user={**user, "calibrate": {**user.get("calibrate", {}), "enabled": True}},
                                   map_path=map_path, progress=show, until="calibrate")
        for warning in summary["warnings"]:
            typer.echo(f"bayeslog: warning: {warning}", err=True)
        meta = json.loads((run / "calibrate" / "meta.json").read_text())
    for warning in meta.get("warnings", []):
        typer.echo(f"bayeslog: warning: {warning}", err=True)
    if json_out:
        emit_json(meta)
        return
    if not printed:
        for e in meta["rounds"]:
            typer.echo(round_line(e))
    n = len(meta["rounds"])
    state = "converged" if meta["converged"] else "NOT converged (raise --rounds)"
    typer.echo(f"{state} after {n} rounds; {meta['timings']['total_s']:.1f} s")
    typer.echo(f"wrote {run / 'calibrate'}/params.toml and nav2_amcl.yaml", err=True)
