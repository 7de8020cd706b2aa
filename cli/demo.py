"""``bayeslog demo``: the whole pipeline on a log the project simulates itself."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from cli.common import emit_json, handle_errors, rerun_viewer


@handle_errors
def demo(
    out: Annotated[Path, typer.Option("-o", "--out", help="Folder for the demo's log and run.")] = Path(
        "runs/demo"
    ),
    seed: Annotated[int, typer.Option("--seed", help="Seed of the simulated log.")] = 0,
    steps: Annotated[int, typer.Option("--steps", help="Steps of 0.2 s to simulate.")] = 300,
    force: Annotated[bool, typer.Option("--force", help="Rerun every stage.")] = False,
    json_out: Annotated[bool, typer.Option("--json", help="Print the summary as JSON on stdout.")] = False,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="No progress.")] = False,
) -> None:
    """Simulate a log on the project's office map (no download), run every stage on it
    (ingest, map, motion sample and fit, sensor fit, global localization, evaluate, review),
    and print the metrics and how to open the recording. A second demo skips every stage."""
    from cli.run import format_summary, stage_progress
    from pipeline.stages.demo import SETTINGS, TRUTH, run_demo

    with stage_progress(quiet=quiet) as show:
        summary = run_demo(out, seed=seed, steps=steps, progress=show, force=force)
    if json_out:
        emit_json(summary)
        return
    run = Path(summary["run"])
    typer.echo(f"simulated {summary['log']} on the office map with {' '.join(TRUTH)}")
    typer.echo(f"pipeline settings: {' '.join(SETTINGS)}")
    typer.echo(format_summary(summary))
    for st in summary["stages"]:
        if st["stage"] == "motion" and "fit" in st:
            typer.echo("  motion fit: " + ", ".join(f"{k} {v:.3g}" for k, v in st["fit"].items()))
        if st["stage"] == "sensor" and "sensor" in st:
            typer.echo("  sensor fit: " + ", ".join(f"{k} {v:.3g}" for k, v in st["sensor"].items()))
    typer.echo(
        f"open the recording: {rerun_viewer() or 'rerun'} "
        f"{summary['review']}   (or `bayeslog review {run} --open`)\n"
        f"metrics: {run / 'evaluate' / 'metrics.json'}; picture: {run / 'evaluate' / 'trajectories.png'}"
    )
