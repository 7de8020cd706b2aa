"""Pictures: a map as a person reads it in any image viewer (walls black, free white, unknown
blue-grey; map_server's raw mode, which bayeslog keeps for graded maps, shows free space black),
likelihood and belief maps over it, and writing a figure as a PNG."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from pipeline.store import atomic_path
from pipeline.types import GridMap

if TYPE_CHECKING:
    from matplotlib.figure import Figure

#: Map shades: walls black, free white, unknown a light blue-grey (not a grey a wall could be).
WALL, FREE, UNKNOWN = (0.0, 0.0, 0.0), (1.0, 1.0, 1.0), (0.85, 0.88, 0.93)


def map_rgb(grid: GridMap, *, free_below: float = 0.25, occupied_above: float = 0.65) -> NDArray[np.float64]:
    """(H, W, 3) colours of a map, row 0 at the top (as imshow draws it): walls, free and unknown
    each their own colour, the cells in between a grey by their probability."""
    occ = np.asarray(grid.occupancy, dtype=np.float64)
    known = np.isfinite(occ)
    p = np.where(known, np.clip(occ, 0.0, 1.0), 0.0)
    grey = (1.0 - p)[..., None] * np.ones(3)
    rgb = np.where((p >= occupied_above)[..., None], WALL, grey)
    rgb = np.where((p <= free_below)[..., None], FREE, rgb)
    rgb = np.where(known[..., None], rgb, UNKNOWN)
    return np.asarray(np.flipud(rgb), dtype=np.float64)


def save_map_png(grid: GridMap, path: Path) -> None:
    """:func:`map_rgb` as an 8-bit PNG, one pixel a cell (a temporary name, then renamed)."""
    from PIL import Image

    rgb = np.round(map_rgb(grid) * 255).astype(np.uint8)
    with atomic_path(path) as tmp:
        Image.fromarray(rgb, "RGB").save(tmp, format="PNG")


def likelihood_figure(
    values: NDArray[np.floating],
    grid: GridMap,
    *,
    span: float | None = None,
    best: tuple[float, float, float] | None = None,
    truth: tuple[float, float, float] | None = None,
    title: str = "",
    units: str = "log-likelihood of the scan [nats]",
    relative: bool = True,
    cmap: str = "viridis",
    cell: float | None = None,
    best_label: str = "best cell",
) -> Any:
    """A likelihood map (per cell, NaN where none) over the map: walls, free and unknown as in
    :func:`map_rgb`, the values in a colour scale from ``span`` below the largest (the values a
    posterior can tell apart; below it the map shows through) with a colour bar in ``units``
    (``relative``: minus the best cell's, so the best is 0); the best pose (a star) and the true
    one (a circle), each with its heading, when given. Axes in the map's metres. ``cell``: the
    values' own cell size (m) on the map's origin, when coarser than the map's (a histogram's belief)."""
    from matplotlib.figure import Figure

    v = np.asarray(values, dtype=np.float64)
    finite = np.isfinite(v)
    top = float(np.max(v[finite])) if finite.any() else 0.0
    if relative:
        v = v - top  # the best cell is 0
    hi = float(np.max(v[finite])) if finite.any() else 0.0
    lo = float(np.min(v[finite])) if finite.any() else -1.0
    if span is not None:
        lo = max(lo, hi - span)
    if hi <= lo:
        lo = hi - 1.0
    # below the span the map shows through: those cells are as good as ruled out
    v = np.where(finite & (v >= lo), v, np.nan)
    x0, y0 = grid.origin[0], grid.origin[1]
    extent = (x0, x0 + grid.width * grid.resolution, y0, y0 + grid.height * grid.resolution)
    aspect = grid.height / max(grid.width, 1)
    fig = Figure(figsize=(8.0, max(3.0, min(11.0, 7.0 * aspect + 1.0))), dpi=110, layout="constrained")
    ax = fig.subplots(1, 1)
    ax.imshow(map_rgb(grid), extent=extent, interpolation="nearest", origin="upper")
    shown = np.ma.masked_invalid(np.flipud(v))
    c = cell or grid.resolution
    v_extent = (x0, x0 + v.shape[1] * c, y0, y0 + v.shape[0] * c)
    im = ax.imshow(shown, extent=v_extent, interpolation="nearest", origin="upper", cmap=cmap, vmin=lo, vmax=hi)
    ax.set_xlim(extent[0], extent[1])
    ax.set_ylim(extent[2], extent[3])
    bar = fig.colorbar(im, ax=ax, shrink=0.8)
    bar.set_label(units + (", minus the best cell's" if relative else ""))
    arrow = 0.03 * max(extent[1] - extent[0], extent[3] - extent[2])
    for pose, marker, colour, name in ((truth, "o", "#2ca02c", "true pose"), (best, "*", "#17becf", best_label)):
        if pose is None:
            continue
        x, y, th = pose
        ax.plot(x, y, marker, color=colour, ms=14, mfc="none", mew=2, label=name)
        ax.annotate("", xy=(x + arrow * np.cos(th), y + arrow * np.sin(th)), xytext=(x, y),
                    arrowprops={"arrowstyle": "->", "color": colour, "lw": 1.5})
    if truth is not None or best is not None:
        ax.legend(loc="best", fontsize="small", framealpha=0.85)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(title)
    return fig


def save_figure(fig: Figure, path: Path) -> None:
    """``fig`` as a PNG at ``path`` (a temporary name, then renamed)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    FigureCanvasAgg(fig)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png")
