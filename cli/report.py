"""``bayeslog report``."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from cli.common import emit_json, handle_errors


@handle_errors
def report(
    runs: Annotated[list[Path], typer.Argument(help="Run directories (e.g. runs/*); each needs RUN/evaluate/.")],
    json_out: Annotated[bool, typer.Option("--json", help="Print the rows as JSON.")] = False,
    csv_out: Annotated[Path | None, typer.Option("--csv", help="Also write the rows to this CSV file.")] = None,
) -> None:
    """One table of the runs' metrics (ATE, RPE, convergence, NEES, beam agreement)."""
    from pipeline.errors import BadInputError
    from pipeline.stages.report import collect_report, format_table

    rows, skipped = collect_report(runs)
    if skipped:
        typer.echo(f"skipped {len(skipped)} run(s) without evaluate/metrics.json: {', '.join(skipped)}", err=True)
    if not rows:
        raise BadInputError(None, None, f"none of the {len(runs)} run(s) has evaluate/metrics.json; run `bayeslog evaluate RUN` first")
    if csv_out is not None:
        import pandas as pd

        from pipeline.store import atomic_path

        with atomic_path(csv_out) as tmp:
            pd.DataFrame(rows).to_csv(tmp, index=False)
    if json_out:
        emit_json(rows)
    else:
        typer.echo(format_table(rows))
