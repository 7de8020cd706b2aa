"""``bayeslog batch LOG... -o RUNS``: many runs and sweeps, locally or on a Dask cluster."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

from cli.common import ConfigOpt, SetOpt, emit_json, handle_errors, progress, user_config

if TYPE_CHECKING:
    from pipeline.batch import Task


def batch_rows(runs: Path, tasks: list[Task], rows: list[dict[str, Any]]) -> tuple[list[dict[str, Any]], list[str]]:
    """The batch rows with each ok run's metrics (as ``report`` reads them), and the ok runs
    whose metrics are not visible here (the workers wrote them somewhere else)."""
    from pipeline.batch import OK
    from pipeline.stages.report import collect_report

    shown = [runs / t.name for t in tasks]
    # a failed run may hold an older run's metrics (the last good artifact): not its own
    metrics, missing = collect_report([p for p, r in zip(shown, rows, strict=True) if r["status"] == OK])
    by_run = {m["run"]: m for m in metrics}
    out = []
    for path, row in zip(shown, rows, strict=True):
        merged: dict[str, Any] = {"run": str(path), **row}
        merged.update({k: v for k, v in by_run.get(str(path), {}).items() if k != "run"})
        merged["worker"] = f"{row['host']}:{row['pid']}" if row.get("host") else None
        del merged["name"]
        out.append(merged)
    return out, missing


@handle_errors
def batch(
    logs: Annotated[list[Path], typer.Argument(help="Logs (ROS 1/2 bags, MCAP, CARMEN, CMU): a run per log and sweep point.")],
    out: Annotated[Path, typer.Option("-o", "--out", help="RUNS: a run directory per log (RUNS/<log>), per sweep point inside it (RUNS/<log>/<point>), and RUNS/batch.csv.")],
    config: ConfigOpt = None,
    set_: SetOpt = None,
    map_path: Annotated[
        Path | None, typer.Option("--map", help="A map to localize in for every log (map_server YAML, CMU .dat).")
    ] = None,
    sweep: Annotated[
        list[str] | None,
        typer.Option("--sweep", help="section.key=v1,v2,... (repeatable): a run per combination, over --config/--set.",
                     rich_help_panel="Configuration"),
    ] = None,
    scheduler: Annotated[
        str | None,
        typer.Option("--scheduler", help="A Dask scheduler (tcp://HOST:8786) to run on; its workers need bayeslog and "
                     "the logs and RUNS at the same paths (a shared filesystem). Without: local processes. "
                     "Waits distributed.comm.timeouts.connect (Dask's config, 30 s) for it."),
    ] = None,
    workers: Annotated[int, typer.Option("--workers", min=1, help="Local processes (without --scheduler).")] = 2,
    retries: Annotated[
        int, typer.Option("--retries", min=0, help="Reruns of a task that crashed (not of a pipeline error, e.g. a bad log).")
    ] = 2,
    force: Annotated[bool, typer.Option("--force", help="Rerun every stage of every run, even those up to date.")] = False,
    json_out: Annotated[bool, typer.Option("--json", help="Print the rows as JSON instead of the table.")] = False,
    csv_out: Annotated[Path | None, typer.Option("--csv", help="Also write the rows to this CSV file.")] = None,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="No progress and no table.")] = False,
) -> None:
    """Run every log under every sweep point, each run in its own directory, and print one
    table of them (as `bayeslog report`, with status and sweep columns).

    Runs already up to date are skipped stage by stage, so a rerun resumes an interrupted
    batch. Exit 1 when any run failed (after the table; RUNS/batch.csv has the errors).
    On a cluster, start workers with `dask worker tcp://HOST:8786 --nworkers N --nthreads 1`.
    """
    from pipeline.batch import FAILED, plan, run_batch, write_csv
    from pipeline.stages.report import COLUMNS, format_table

    user = user_config(config, set_)
    tasks = plan(logs, out, sweep or [])
    with progress("batch", len(tasks), quiet=quiet) as advance:
        done = 0

        def one_done(_row: dict[str, Any]) -> None:
            nonlocal done
            done += 1
            advance(done)

        rows = run_batch(tasks, base=user, map_path=map_path, force=force, scheduler=scheduler, workers=workers,
                         retries=retries, progress=one_done)
    table, missing = batch_rows(out, tasks, rows)
    write_csv(out / "batch.csv", table)
    if csv_out is not None:
        write_csv(csv_out, table)
    if json_out:
        emit_json(table)
    elif not quiet:
        sweep_keys = list(tasks[0].overrides) if tasks else []
        typer.echo(format_table(table, columns=["run", "status", *sweep_keys, "poses", *(n for n, _ in COLUMNS),
                                                "seconds", "worker"]))
    if missing:
        typer.echo(f"bayeslog: warning: {len(missing)} run(s) finished but their metrics are not here "
                   f"(e.g. {missing[0]}): RUNS must be on a filesystem the workers share", err=True)
    failed = [r for r in table if r["status"] == FAILED]
    for r in failed:
        typer.echo(f"bayeslog: failed: {r['run']}: {r['error']}", err=True)
    if failed:
        raise typer.Exit(1)
