"""Maps the project draws itself: a small office floor for the demo, the tests and the
benchmarks, with no download."""

from __future__ import annotations

import numpy as np

from pipeline.types import GridMap


def office_floor(
    *, width: float = 16.0, height: float = 12.0, resolution: float = 0.05, wall: float = 0.1
) -> GridMap:
    """An office floor: outer walls, a corridor, rooms with doors, pillars and a table.

    Deterministic; lengths in metres. Occupancy is 1 in walls, 0 elsewhere (all known).
    """
    w, h = round(width / resolution), round(height / resolution)
    occ = np.zeros((h, w))
    t = max(1, round(wall / resolution))

    def box(x0: float, y0: float, x1: float, y1: float) -> None:
        r0, r1 = round(y0 / resolution), round(y1 / resolution)
        c0, c1 = round(x0 / resolution), round(x1 / resolution)
        occ[max(r0, 0) : max(r1, r0 + 1), max(c0, 0) : max(c1, c0 + 1)] = 1.0

    def hwall(x0: float, x1: float, y: float) -> None:
        box(x0, y, x1, y + wall)

    def vwall(x: float, y0: float, y1: float) -> None:
        box(x, y0, x + wall, y1)

    occ[:t, :] = occ[-t:, :] = occ[:, :t] = occ[:, -t:] = 1.0
    # A corridor along the middle, rooms above and below it.
    yc0, yc1 = 0.42 * height, 0.58 * height
    for y in (yc0, yc1):
        x = 0.0
        for k, door in enumerate(np.linspace(0.12, 0.88, 4) * width):
            hwall(x, door - 0.45, y)
            x = door + 0.45
            if k == 3:
                hwall(x, width, y)
    for frac in (0.25, 0.5, 0.75):
        vwall(frac * width, 0.0, yc0)
        vwall(frac * width + 0.9 if frac == 0.5 else frac * width, yc1, height)
    # Furniture, different in every room so that no two places look alike: pillars in the
    # corridor, tables, cupboards, an L-shaped desk, a round-ish column.
    for x in (0.3, 0.62):
        box(x * width, 0.49 * height, x * width + 0.3, 0.49 * height + 0.3)
    box(0.06 * width, 0.1 * height, 0.06 * width + 1.2, 0.1 * height + 0.6)
    box(0.8 * width, 0.75 * height, 0.8 * width + 0.4, 0.75 * height + 1.5)
    box(0.33 * width, 0.08 * height, 0.33 * width + 0.5, 0.08 * height + 0.5)
    box(0.33 * width, 0.22 * height, 0.33 * width + 1.6, 0.22 * height + 0.25)
    box(0.56 * width, 0.3 * height, 0.56 * width + 0.25, 0.3 * height + 1.2)
    box(0.6 * width, 0.05 * height, 0.6 * width + 1.4, 0.05 * height + 0.2)
    box(0.85 * width, 0.15 * height, 0.85 * width + 0.8, 0.15 * height + 0.8)
    box(0.1 * width, 0.7 * height, 0.1 * width + 0.3, 0.7 * height + 2.0)
    box(0.1 * width, 0.7 * height, 0.1 * width + 1.5, 0.7 * height + 0.3)
    box(0.4 * width, 0.85 * height, 0.4 * width + 0.6, 0.85 * height + 0.6)
    box(0.6 * width, 0.68 * height, 0.6 * width + 1.0, 0.68 * height + 0.4)
    box(0.92 * width, 0.45 * height, 0.92 * width + 0.6, 0.45 * height + 0.2)
    return GridMap(occ, resolution, (0.0, 0.0, 0.0))


def random_building(size: int, resolution: float, rng: np.random.Generator, *, rooms: int = 40) -> GridMap:
    """A large random floor plan (size x size cells): walls of random rooms with gaps."""
    occ = np.zeros((size, size))
    occ[:3, :] = occ[-3:, :] = occ[:, :3] = occ[:, -3:] = 1.0
    for _ in range(rooms):
        x0, y0 = rng.integers(0, size - 40, 2)
        wd, ht = rng.integers(40, size // 4, 2)
        x1, y1 = min(size - 1, x0 + wd), min(size - 1, y0 + ht)
        for side in range(4):
            seg = [(y0, y0 + 2, x0, x1), (y1 - 2, y1, x0, x1), (y0, y1, x0, x0 + 2), (y0, y1, x1 - 2, x1)][
                side
            ]
            occ[seg[0] : seg[1], seg[2] : seg[3]] = 1.0
            # a door in each wall
            if side < 2:
                d = rng.integers(x0, max(x0 + 1, x1 - 20))
                occ[seg[0] : seg[1], d : d + 18] = 0.0
            else:
                d = rng.integers(y0, max(y0 + 1, y1 - 20))
                occ[d : d + 18, seg[2] : seg[3]] = 0.0
    for _ in range(size // 10):
        x, y = rng.integers(5, size - 10, 2)
        occ[y : y + 6, x : x + 6] = 1.0
    return GridMap(occ, resolution, (0.0, 0.0, 0.0))
