"""Trajectories over the map and the error over time, as one PNG (Pillow, no plotting library)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from pipeline.types import GridMap

ESTIMATE = (220, 40, 40)
REFERENCE = (30, 120, 230)
PANEL_HEIGHT = 160


def _polyline(xy: NDArray[np.float64]) -> list[list[tuple[float, float]]]:
    """Runs of finite points (a NaN breaks the line)."""
    runs: list[list[tuple[float, float]]] = [[]]
    for x, y in xy:
        if np.isfinite(x) and np.isfinite(y):
            runs[-1].append((float(x), float(y)))
        elif runs[-1]:
            runs.append([])
    return [r for r in runs if len(r) >= 2]


def save_trajectory_png(
    path: Path,
    *,
    est: NDArray[np.float64],
    ref: NDArray[np.float64] | None,
    error: NDArray[np.float64] | None,
    t: NDArray[np.float64],
    grid: GridMap | None,
    max_side: int = 1200,
) -> None:
    """Top: the map (grey) with the reference (blue) and the estimate (red) in metres;
    bottom: the translation error against time when there is a reference."""
    from PIL import Image, ImageDraw

    pts = [est[:, :2]] + ([ref[:, :2]] if ref is not None else [])
    allp = np.concatenate(pts)
    allp = allp[np.isfinite(allp).all(axis=1)]
    if grid is not None:
        x0, y0 = grid.origin[0], grid.origin[1]
        x1, y1 = x0 + grid.width * grid.resolution, y0 + grid.height * grid.resolution
    else:
        x0, y0 = allp.min(axis=0) - 1.0
        x1, y1 = allp.max(axis=0) + 1.0
    scale = max_side / max(x1 - x0, y1 - y0, 1e-6)
    w, h = max(1, int((x1 - x0) * scale)), max(1, int((y1 - y0) * scale))
    has_panel = error is not None and np.isfinite(error).any()
    img = Image.new("RGB", (w, h + (PANEL_HEIGHT if has_panel else 0)), (255, 255, 255))
    if grid is not None:
        occ = grid.occupancy
        g = np.where(np.isfinite(occ), 255 - 255 * np.clip(occ, 0, 1), 200).astype(np.uint8)
        img.paste(Image.fromarray(np.flipud(g)).convert("RGB").resize((w, h), Image.Resampling.NEAREST), (0, 0))
    draw = ImageDraw.Draw(img)

    def to_px(xy: list[tuple[float, float]]) -> list[tuple[float, float]]:
        return [((x - x0) * scale, h - (y - y0) * scale) for x, y in xy]

    if ref is not None:
        for run in _polyline(ref[:, :2]):
            draw.line(to_px(run), fill=REFERENCE, width=2)
    for run in _polyline(est[:, :2]):
        draw.line(to_px(run), fill=ESTIMATE, width=2)
    if has_panel and error is not None:
        ok = np.isfinite(error)
        tt, ee = t[ok] - t[0], error[ok]
        top, span_t, span_e = h + 10, max(float(tt.max()), 1e-9), max(float(ee.max()), 1e-9)
        draw.rectangle([0, h, w - 1, h + PANEL_HEIGHT - 1], outline=(0, 0, 0))
        line = [(5 + (w - 10) * a / span_t, top + (PANEL_HEIGHT - 20) * (1 - b / span_e)) for a, b in zip(tt, ee, strict=True)]
        if len(line) >= 2:
            draw.line(line, fill=ESTIMATE, width=1)
        draw.text((8, h + 4), f"translation error, max {span_e:.3f} m over {span_t:.1f} s", fill=(0, 0, 0))
    tmp = path.with_name(path.name + ".tmp.png")
    img.save(tmp)
    os.replace(tmp, path)
