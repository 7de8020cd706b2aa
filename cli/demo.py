"""``bayeslog demo``: the pipeline on a log the project simulates itself."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from cli.common import handle_errors


@handle_errors
def demo(
    out: Annotated[Path, typer.Option("-o", "--out", help="Folder for the demo's log and run.")] = Path(
        "runs/demo"
    ),
    seed: Annotated[int, typer.Option("--seed", help="Seed of the simulated log.")] = 0,
) -> None:
    """Simulate a small log (a robot looping in a room), write it as MCAP, then run the stages
    that exist so far on it: info, ingest, motion sample, motion fit."""
    import shutil

    import numpy as np

    from cli.logs import info, ingest
    from pipeline.sources.synthetic import box_room_log
    from pipeline.stages.convert import write_log

    out.mkdir(parents=True, exist_ok=True)
    log = out / "box_room.mcap"
    if log.exists():
        log.unlink()
    write_log(box_room_log(np.random.default_rng(seed)), log, "mcap")
    typer.echo(f"simulated {log}", err=True)
    info(log)
    run = out / "run"
    shutil.rmtree(run, ignore_errors=True)
    ingest(log, out=run)
    from pipeline.stages.motion import fit_motion, fit_result, motion_pairs_from_run, sample_motion, write_fit

    meta = sample_motion(run, particles=1000, every=50, seed=seed)
    last = meta["spread"][-1]
    typer.echo(
        f"motion sample: {meta['counts']['controls']} controls, 1000 particles; after the last step "
        f"std x {last['std_x']:.3f} m, y {last['std_y']:.3f} m, theta {last['std_theta'] * 57.29578:.1f} deg"
    )
    u, truth = motion_pairs_from_run(run, "reference")
    result = fit_result(fit_motion(u, truth), {"run": str(run), "reference": "reference"})
    write_fit(run, result)
    alphas = ", ".join(f"{result[f'alpha{i}']:.4g}" for i in range(1, 5))
    typer.echo(f"motion fit against the simulated truth: alpha1..4 = {alphas} ({result['noise']})")
    typer.echo(f"run directory: {run}  (later stages: map, sensor, filter, evaluate, review)")
