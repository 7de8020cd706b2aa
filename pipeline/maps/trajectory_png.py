"""Trajectories over the map and the error over time (matplotlib): RUN/evaluate/trajectories.png.

The figure is built apart from the file (:func:`trajectory_figure`, arrays in, a Figure out), so
that tests can read what it shows: axes, labels, legend entries.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from pipeline.maps.picture import map_rgb
from pipeline.types import GridMap

if TYPE_CHECKING:
    from matplotlib.figure import Figure

ESTIMATE = "#d62728"
REFERENCE = "#1f77b4"


def trajectory_figure(
    *,
    est: NDArray[np.float64],
    ref: NDArray[np.float64] | None,
    error: NDArray[np.float64] | None,
    t: NDArray[np.float64],
    grid: GridMap | None,
    converged_at: float | None = None,
    title: str = "",
) -> Figure:
    """Top: the map (metre axes) with the reference (wide, blue, under) and the estimate
    (thin, red, over it), each with its start (circle) and end (square); bottom, when there is
    a reference: the translation error against time, the convergence time marked."""
    from matplotlib.figure import Figure

    has_panel = error is not None and bool(np.isfinite(error).any())
    fig = Figure(figsize=(8.0, 9.0 if has_panel else 7.0), dpi=110, layout="constrained")
    if has_panel:
        top, bottom = fig.subplots(2, 1, height_ratios=[3, 1])
    else:
        top, bottom = fig.subplots(1, 1), None
    if grid is not None:
        x0, y0 = grid.origin[0], grid.origin[1]
        extent = (x0, x0 + grid.width * grid.resolution, y0, y0 + grid.height * grid.resolution)
        top.imshow(map_rgb(grid), extent=extent, interpolation="nearest", origin="upper")
    for xy, colour, width, name, z in (
        (ref, REFERENCE, 3.0, "reference", 2),
        (est, ESTIMATE, 1.2, "estimate", 3),
    ):
        if xy is None:
            continue
        p = xy[:, :2]
        top.plot(p[:, 0], p[:, 1], color=colour, lw=width, label=name, zorder=z, alpha=0.9 if z == 3 else 0.6)
        ok = np.flatnonzero(np.isfinite(p).all(axis=1))
        if ok.size:
            top.plot(*p[ok[0]], "o", color=colour, ms=8, mfc="none", mew=2, zorder=z + 2, label=f"{name} start")
            top.plot(*p[ok[-1]], "s", color=colour, ms=8, mfc="none", mew=2, zorder=z + 2, label=f"{name} end")
    top.set_aspect("equal")
    top.set_xlabel("x [m]")
    top.set_ylabel("y [m]")
    top.grid(True, lw=0.3, alpha=0.5)
    top.legend(loc="best", fontsize="small", framealpha=0.85)
    top.set_title(title or "trajectories over the map")
    if bottom is not None and error is not None:
        ok = np.isfinite(error)
        tt = t - t[0]
        bottom.plot(tt[ok], error[ok], color=ESTIMATE, lw=1.0, label="translation error")
        if converged_at is not None:
            bottom.axvline(converged_at, color="k", ls="--", lw=1.0, label=f"converged at {converged_at:.1f} s")
        bottom.set_xlabel("time since the first pose [s]")
        bottom.set_ylabel("error [m]")
        bottom.set_ylim(bottom=0)
        bottom.grid(True, lw=0.3, alpha=0.5)
        bottom.legend(loc="upper right", fontsize="small")
    return fig


def metrics_rows(metrics: dict[str, Any]) -> list[tuple[str, str]]:
    """RUN/evaluate/metrics.json as (what, value with its unit) rows, the report's table."""

    def f(v: Any, fmt: str, unit: str = "") -> str:
        return "-" if v is None else f"{v:{fmt}}{unit}"

    ate, rpe = metrics.get("ate") or {}, metrics.get("rpe") or {}
    conv, nees = metrics.get("convergence") or {}, metrics.get("nees_detail") or {}
    beam = metrics.get("beam_agreement") or {}
    rows = [("poses (matched to the reference)", f"{metrics.get('poses', '-')} ({metrics.get('matched', '-')})")]
    if ate:
        rows += [
            ("ATE RMSE / median / max", f"{ate['rmse']:.3f} / {ate['median']:.3f} / {ate['max']:.3f} m"),
            ("heading RMSE / max", f"{ate['heading_rmse_deg']:.2f} / {ate['heading_max_deg']:.2f} deg"),
        ]
    if rpe.get("pairs"):
        rows.append((f"RPE RMSE (per {rpe['delta']:g} {rpe['unit']}, {rpe['pairs']} pairs)", f"{rpe['rmse']:.3f} m"))
    if conv:
        rows += [
            (f"converged (within {conv['within_m']:g} m, {conv['within_heading_deg']:g} deg)",
             "yes, after " + f(conv.get("time_to_converge_s"), ".1f", " s") if conv.get("converged") else "no"),
            ("share of the time within bounds", f(conv.get("fraction_converged"), ".1%")),
        ]
    if nees:
        rows.append(("NEES mean / median (3 is consistent)",
                     f"{f(metrics.get('nees'), '.2f')} / {f(nees.get('median'), '.2f')}"
                     + (f"; {nees['singular_covariances']} singular left out" if nees.get("singular_covariances") else "")))
    if beam:
        rows.append((f"beam agreement (endpoints within {beam.get('within_m', 0.1):g} m of a wall)",
                     f(beam.get("share"), ".3f")))
    return rows


def report_figure(metrics: dict[str, Any], *, title: str = "") -> Figure:
    """RUN/evaluate/report.png: the metrics as a table, one row a figure with its unit."""
    from matplotlib.figure import Figure

    rows = metrics_rows(metrics)
    fig = Figure(figsize=(8.0, 0.45 * len(rows) + 1.2), dpi=110, layout="constrained")
    ax = fig.subplots(1, 1)
    ax.axis("off")
    table = ax.table(cellText=[list(r) for r in rows], colLabels=["metric", "value"], loc="center",
                     cellLoc="left", colLoc="left", colWidths=[0.62, 0.38])
    table.auto_set_font_size(False)
    table.set_fontsize(10)
    table.scale(1.0, 1.4)
    ax.set_title(title or "evaluation")
    return fig
