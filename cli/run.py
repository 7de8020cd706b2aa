"""``bayeslog run`` (every stage, skipping what is up to date) and ``bayeslog config``."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Annotated, Any

import typer

from cli.common import ConfigOpt, SetOpt, emit_json, handle_errors, progress_bar, user_config

RUN_ARG = Annotated[Path, typer.Option("-o", "--out", help="The run directory (RUN/ingest, RUN/map, ... RUN/review.rrd).")]


def format_summary(summary: dict[str, Any]) -> str:
    """The end-of-run text: a line per stage, the key metrics, where the recording is."""
    lines = [f"run {summary['run']} ({summary['seconds']:.1f} s)"]
    for st in summary["stages"]:
        extra = f"{st['seconds']:.1f} s" if st["status"] == "ran" else ""
        why = f"  ({st['why']})" if st["why"] and st["status"] != "up to date" else ""
        lines.append(f"  {st['stage']:<9} {st['status']:<10} {extra:>8}{why}")
    m = summary["metrics"]

    def f(v: Any, unit: str = "", fmt: str = ".3f") -> str:
        if v is None:
            return "-"
        if isinstance(v, bool):
            return "yes" if v else "no"
        return f"{v:{fmt}}{unit}"

    lines.append(
        f"  ATE RMSE {f(m['ate_rmse_m'], ' m')}, max {f(m['ate_max_m'], ' m')}, heading RMSE "
        f"{f(m['ate_heading_rmse_deg'], ' deg', '.2f')}, RPE RMSE {f(m['rpe_rmse_m'], ' m')}; converged "
        f"{f(m['converged'])} (after {f(m['time_to_converge_s'], ' s', '.1f')}); beam agreement {f(m['beam_agreement'])}"
    )
    if summary["diverged"]:
        lines.append("  the filter LOST TRACK (see the warnings, RUN/filter/meta.json: lost_at_scans)")
    if summary["review"]:
        lines.append(f"  review: rerun {summary['review']}")
    return "\n".join(lines)


@contextmanager
def stage_progress(*, quiet: bool) -> Iterator[Callable[[Any], None]]:
    """One progress display across the stages (stderr, a terminal only): the bar says which
    stage runs and why; a line stays for each stage done."""
    from pipeline.stages.run import RAN, RUNNING, STAGES, StageReport

    with progress_bar(quiet=quiet) as bar:
        live = not bar.disable
        task = bar.add_task("run", total=len(STAGES))
        done = 0

        def show(rep: StageReport) -> None:
            nonlocal done
            if rep.status == RUNNING:
                bar.update(task, description=f"{rep.name}: running ({rep.why})")
                return
            done += 1
            bar.update(task, completed=done)
            if live:
                took = f" {rep.seconds:.1f} s" if rep.status == RAN else ""
                bar.console.print(f"{rep.name}: {rep.status}{took}")
            for note in rep.info.get("notes", []) if not quiet else []:
                if live:
                    bar.console.print(f"note: {rep.name}: {note}", markup=False, highlight=False)
                else:
                    typer.echo(f"note: {rep.name}: {note}", err=True)

        yield show


@handle_errors
def run(
    log: Annotated[Path, typer.Argument(help="A ROS 1 .bag, ROS 2 bag directory, .mcap, CARMEN or CMU log.")],
    out: RUN_ARG,
    config: ConfigOpt = None,
    set_: SetOpt = None,
    map_path: Annotated[
        Path | None,
        typer.Option("--map", help="A map to localize in (map_server YAML, CMU .dat); same as --set map.file=..."),
    ] = None,
    force: Annotated[bool, typer.Option("--force", help="Rerun every stage, even those up to date.")] = False,
    json_out: Annotated[bool, typer.Option("--json", help="Print the summary as JSON on stdout.")] = False,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="No progress and no summary.")] = False,
) -> None:
    """Ingest, map, motion, sensor fit (if asked), filter, evaluate and review a log in one go.

    A stage is skipped when its outputs are newer than its inputs and it was run with the
    same config and code version (recorded in its meta.json); --force reruns them all.
    Exit 1 when the filter diverged and filter.fail_on_divergence is set (after writing all).
    """
    from pipeline.stages.run import run_pipeline

    user = user_config(config, set_)
    with stage_progress(quiet=quiet) as show:
        summary = run_pipeline(log, out, user=user, map_path=map_path, force=force, progress=show)
    for warning in summary["warnings"]:
        typer.echo(f"bayeslog: warning: {warning}", err=True)
    for note in summary.get("notes", []) if not quiet else []:
        typer.echo(f"bayeslog: note: {note}", err=True)
    if json_out:
        emit_json(summary)
    elif not quiet:
        typer.echo(format_summary(summary))


@handle_errors
def config(
    config: ConfigOpt = None,
    set_: SetOpt = None,
) -> None:
    """Print every config key with its default and a comment; with --config/--set, the
    effective values instead (checked: an unknown key or a value out of range is an error)."""
    from pipeline.config import describe, effective

    values = None if config is None and not set_ else effective(user_config(config, set_))
    if values is not None:
        from pipeline.stages.filter import mcl_config

        mcl_config(values)  # the keys that must agree (weights summing to 1, min <= max particles), as run checks them
    typer.echo(describe(values), nl=False)
