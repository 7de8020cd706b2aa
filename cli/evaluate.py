"""``bayeslog evaluate``."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import typer

from cli.common import emit_json, handle_errors

R = "Reference"
T = "Thresholds"


def _table(m: dict[str, Any]) -> str:
    rows = [f"{'metric':<28}{'value':>12}"]
    for key, label in (("ate", "ATE"), ("rpe", "RPE")):
        part = m.get(key)
        if not part or "rmse" not in part:
            continue
        unit = "m"
        for s in ("rmse", "mean", "median", "max"):
            rows.append(f"{label + ' ' + s + ' [' + unit + ']':<28}{part[s]:>12.4f}")
        rows.append(f"{label + ' heading rmse [deg]':<28}{part['heading_rmse_deg']:>12.3f}")
    c = m.get("convergence")
    if c:
        ttc = c["time_to_converge_s"]
        rows.append(f"{'time to converge [s]':<28}{(f'{ttc:.2f}' if ttc is not None else 'never'):>12}")
        rows.append(f"{'fraction converged':<28}{c['fraction_converged']:>12.3f}")
    if m.get("nees") is not None:
        rows.append(f"{'NEES (3 if consistent)':<28}{m['nees']:>12.3f}")
        d = m["nees_detail"]
        rows.append(f"{'NEES median':<28}{d['median']:>12.3f}")
        if d["singular_covariances"]:
            rows.append(f"{'singular covariances':<28}{d['singular_covariances']:>12d}")
    b = m.get("beam_agreement")
    if b:
        rows.append(f"{'beam agreement':<28}{b['share']:>12.3f}")
    return "\n".join(rows)


@handle_errors
def evaluate(
    run: Annotated[Path, typer.Argument(help="A run with a filtered trajectory (RUN/filter/).")],
    reference: Annotated[
        Path | None,
        typer.Option("--reference", "-r", help="A TUM file of reference poses (default: the run's reference).", rich_help_panel=R),
    ] = None,
    align: Annotated[
        bool, typer.Option("--align", help="SE(2)-align the estimate to the reference before the ATE.", rich_help_panel=R)
    ] = False,
    max_diff: Annotated[
        float, typer.Option("--max-diff", help="Largest time difference when matching poses [s].", rich_help_panel=R)
    ] = 0.01,
    delta: Annotated[float, typer.Option("--delta", help="RPE pair spacing.", rich_help_panel=R)] = 1.0,
    delta_unit: Annotated[
        str, typer.Option("--delta-unit", help="RPE spacing in m (path length) or frames.", rich_help_panel=R)
    ] = "m",
    converged_within: Annotated[
        float, typer.Option("--converged-within", help="Converged: position error at most this [m].", rich_help_panel=T)
    ] = 0.3,
    converged_heading: Annotated[
        float, typer.Option("--converged-heading", help="Converged: heading error at most this [deg].", rich_help_panel=T)
    ] = 10.0,
    beam_within: Annotated[
        float, typer.Option("--beam-within", help="Beam agreement: endpoint within this of an occupied cell [m].", rich_help_panel=T)
    ] = 0.1,
    json_out: Annotated[bool, typer.Option("--json", help="Print the metrics as JSON.")] = False,
) -> None:
    """Score the filter's trajectory: ATE, RPE, convergence, NEES, beam agreement -> RUN/evaluate/."""
    from pipeline.stages.evaluate import evaluate_run

    m = evaluate_run(
        run, reference=reference, align=align, max_diff=max_diff, delta=delta, delta_unit=delta_unit,
        converged_within=converged_within, converged_heading_deg=converged_heading, beam_within=beam_within,
    )
    if json_out:
        emit_json(m)
        return
    typer.echo(_table(m))
    typer.echo(f"-> {run / 'evaluate'}", err=True)
