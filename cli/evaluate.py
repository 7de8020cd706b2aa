"""``bayeslog evaluate``."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import typer

from cli.common import ConfigOpt, SetOpt, config_option, emit_json, fail, handle_errors, tidy, user_config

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
        bool | None, config_option("evaluate.align", "--align", help="SE(2)-align the estimate to the reference before the ATE.", rich_help_panel=R)
    ] = None,
    max_diff: Annotated[
        float | None, config_option("evaluate.max_diff", "--max-diff", help="Largest time difference when matching poses [s].", rich_help_panel=R)
    ] = None,
    delta: Annotated[float | None, config_option("evaluate.delta", "--delta", help="RPE pair spacing.", rich_help_panel=R)] = None,
    delta_unit: Annotated[
        str | None, config_option("evaluate.delta_unit", "--delta-unit", help="RPE spacing in m (path length) or frames.", rich_help_panel=R)
    ] = None,
    converged_within: Annotated[
        float | None, config_option("evaluate.converged_within", "--converged-within", help="Converged: position error at most this [m].", rich_help_panel=T)
    ] = None,
    converged_heading: Annotated[
        float | None, config_option("evaluate.converged_heading", "--converged-heading", help="Converged: heading error at most this [deg].", rich_help_panel=T)
    ] = None,
    beam_within: Annotated[
        float | None, config_option("evaluate.beam_within", "--beam-within", help="Beam agreement: endpoint within this of an occupied cell [m].", rich_help_panel=T)
    ] = None,
    estimate: Annotated[
        Path | None,
        typer.Option("--estimate", help="Score this TUM file (another tool's estimate) instead of the filter's "
                     "trajectory -> RUN/evaluate-STEM/.", rich_help_panel=R),
    ] = None,
    estimate_topic: Annotated[
        str | None,
        typer.Option("--estimate-topic", help="Score the estimate `ingest --estimate-topic` kept from this topic "
                     "(RUN/ingest/estimate.parquet) -> RUN/evaluate-TOPIC/.", rich_help_panel=R),
    ] = None,
    json_out: Annotated[bool, typer.Option("--json", help="Print the metrics as JSON.")] = False,
    config: ConfigOpt = None,
    set_: SetOpt = None,
) -> None:
    """Score the filter's trajectory (or --estimate): ATE, RPE, convergence, NEES, beam agreement -> RUN/evaluate/."""
    tidy(run)
    from pipeline.config import effective
    from pipeline.stages.evaluate import evaluate_folder, evaluate_options, evaluate_run, recorded_estimate

    if estimate is not None and estimate_topic is not None:
        raise fail("give --estimate or --estimate-topic, not both")
    name = None
    if estimate_topic is not None:
        estimate, name = recorded_estimate(run, estimate_topic)

    flags = {"evaluate.reference": None if reference is None else str(reference), "evaluate.align": align,
             "evaluate.max_diff": max_diff, "evaluate.delta": delta, "evaluate.delta_unit": delta_unit,
             "evaluate.converged_within": converged_within, "evaluate.converged_heading": converged_heading,
             "evaluate.beam_within": beam_within}
    m = evaluate_run(run, **evaluate_options(effective(user_config(config, set_, flags))), estimate=estimate, name=name)
    if json_out:
        emit_json(m)
        return
    typer.echo(_table(m))
    typer.echo(f"-> {run / evaluate_folder(estimate, name)}", err=True)
