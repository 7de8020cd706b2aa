"""``bayeslog report RUN...``: one table of the runs' evaluation metrics."""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from pipeline.errors import BadInputError

COLUMNS = (
    ("ate_rmse_m", ("ate", "rmse")),
    ("ate_max_m", ("ate", "max")),
    ("ate_heading_rmse_deg", ("ate", "heading_rmse_deg")),
    ("rpe_rmse_m", ("rpe", "rmse")),
    ("converged", ("convergence", "converged")),
    ("time_to_converge_s", ("convergence", "time_to_converge_s")),
    ("fraction_converged", ("convergence", "fraction_converged")),
    ("nees", ("nees",)),
    ("nees_median", ("nees_detail", "median")),
    ("beam_agreement", ("beam_agreement", "share")),
)


def metric(m: dict[str, Any], path: tuple[str, ...]) -> Any:
    v: Any = m
    for k in path:
        if not isinstance(v, dict) or v.get(k) is None:
            return None
        v = v[k]
    return v


def collect_report(runs: list[Path]) -> tuple[list[dict[str, Any]], list[str]]:
    """A row per run with RUN/evaluate/metrics.json, and the runs without one (skipped, named)."""
    rows: list[dict[str, Any]] = []
    skipped: list[str] = []
    for run in runs:
        path = run / "evaluate" / "metrics.json"
        if not path.exists():
            skipped.append(str(run))
            continue
        try:
            m = json.loads(path.read_text())
        except (json.JSONDecodeError, UnicodeDecodeError) as err:
            raise BadInputError(path, None, f"not valid JSON ({err}); rerun `bayeslog evaluate {run}`") from err
        if not isinstance(m, dict) or m.get("stage") != "evaluate":
            raise BadInputError(path, "stage", "expected the metrics of `bayeslog evaluate`")
        row: dict[str, Any] = {"run": str(run), "poses": m.get("poses"), "reference": m.get("reference") is not None}
        for name, key in COLUMNS:
            row[name] = metric(m, key)
        rows.append(row)
    return rows, skipped


def format_table(rows: list[dict[str, Any]], *, columns: Sequence[str] | None = None) -> str:
    """Fixed-width text, one line per run; '-' where a run has no such metric.

    ``columns``: the keys to show, in order (default: run, poses and the metrics); ``batch``
    adds its status and sweep columns.
    """
    names = list(columns) if columns is not None else ["run", "poses", *(n for n, _ in COLUMNS)]

    def cell(v: Any) -> str:
        if v is None:
            return "-"
        if isinstance(v, bool):
            return "yes" if v else "no"
        if isinstance(v, float):
            return f"{v:.4g}"
        return str(v)

    table = [names, *([cell(r.get(n)) for n in names] for r in rows)]
    widths = [max(len(line[i]) for line in table) for i in range(len(names))]
    return "\n".join("  ".join(c.ljust(w) if i == 0 else c.rjust(w) for i, (c, w) in enumerate(zip(line, widths, strict=True))) for line in table)
