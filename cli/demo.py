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
    """Simulate a small log (a robot looping in a room), write it as MCAP, then info + ingest it."""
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
    typer.echo(f"run directory: {run}  (later stages: map, motion, filter, review)")
