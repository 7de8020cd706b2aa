"""Maps the project draws itself, with no download: a small office floor for the demo, the
tests and the benchmarks; and deliberately symmetric maps (a corridor of identical rooms, two
identical rooms) on which global localization stays ambiguous until the robot reaches the one
feature that tells the places apart. :data:`PRESETS` names them for ``bayeslog simulate``."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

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


# --- Deliberately symmetric maps: test data for global localization (issue 11) -------------
#
# Each is drawn as one half (or one period) and completed by a half turn about the map's centre,
# so that the grid is exactly symmetric cell for cell; then ONE distinguishing feature is added.
# The half turn is a rigid motion: a robot at pose p and one at ``half_turn(grid, p)`` see the
# same scan (a mirror image would not, its scans run the other way round).


def half_turn(grid: GridMap, poses: np.ndarray) -> np.ndarray:
    """Poses (..., 3) turned by pi about the centre of ``grid`` (the symmetric maps' symmetry)."""
    p = np.asarray(poses, dtype=np.float64)
    cx = grid.origin[0] + 0.5 * grid.width * grid.resolution
    cy = grid.origin[1] + 0.5 * grid.height * grid.resolution
    out = np.empty_like(p)
    out[..., 0] = 2.0 * cx - p[..., 0]
    out[..., 1] = 2.0 * cy - p[..., 1]
    out[..., 2] = np.mod(p[..., 2] + 2.0 * np.pi, 2.0 * np.pi) - np.pi  # theta + pi, in [-pi, pi)
    return out


class _Canvas:
    """An occupancy array drawn in metres (row 0 at the bottom), boxes rounded to cells."""

    def __init__(self, width: float, height: float, resolution: float, wall: float) -> None:
        self.res = resolution
        self.wall = wall
        self.occ = np.zeros((round(height / resolution), round(width / resolution)))
        t = max(1, round(wall / resolution))
        self.occ[:t, :] = self.occ[-t:, :] = self.occ[:, :t] = self.occ[:, -t:] = 1.0

    def box(self, x0: float, y0: float, x1: float, y1: float, value: float = 1.0) -> None:
        r0, r1 = round(y0 / self.res), round(y1 / self.res)
        c0, c1 = round(x0 / self.res), round(x1 / self.res)
        self.occ[max(r0, 0) : max(r1, r0 + 1), max(c0, 0) : max(c1, c0 + 1)] = value

    def half_turn_symmetric(self) -> None:
        self.occ = np.maximum(self.occ, self.occ[::-1, ::-1])

    def grid(self) -> GridMap:
        return GridMap(self.occ.copy(), self.res, (0.0, 0.0, 0.0))


def symmetric_corridor(
    *,
    rooms: int = 10,
    spacing: float = 3.0,
    corridor: float = 2.0,
    depth: float = 3.0,
    door: float = 0.9,
    resolution: float = 0.05,
    wall: float = 0.1,
    feature: bool = True,
) -> GridMap:
    """A long corridor (``rooms * spacing`` m, 30 m by default, and ``corridor`` m wide) with
    ``rooms`` identical empty rooms on each side, every door centred in its room, ``spacing``
    apart. Translations by ``spacing`` (away from the ends) and the half turn about the centre
    map it onto itself. The one distinguishing feature (``feature=True``): a 0.6 m square pillar
    in the last room on the north side (the east end), seen only through that room's door, from
    within about 1.5 m of it (:func:`corridor_feature_box`).

    Deterministic; lengths in metres; occupancy 1 in walls, 0 elsewhere (all known).
    """
    length = rooms * spacing
    c = _Canvas(length, 2 * depth + corridor, resolution, wall)
    y_s = depth  # the inner face of the corridor's south wall
    # The south corridor wall with a door per room, then the walls between the south rooms;
    # the half turn draws the north side.
    for k in range(rooms):
        x0, x1 = k * spacing, (k + 1) * spacing
        mid = 0.5 * (x0 + x1)
        c.box(x0, y_s - wall, mid - 0.5 * door, y_s)
        c.box(mid + 0.5 * door, y_s - wall, x1, y_s)
        if k > 0:
            c.box(x0 - 0.5 * wall, 0.0, x0 + 0.5 * wall, y_s)
    c.half_turn_symmetric()
    if feature:
        c.box(*corridor_feature_box(rooms=rooms, spacing=spacing, corridor=corridor, depth=depth))
    return c.grid()


def corridor_feature_box(
    *, rooms: int = 10, spacing: float = 3.0, corridor: float = 2.0, depth: float = 3.0
) -> tuple[float, float, float, float]:
    """The pillar of :func:`symmetric_corridor`: (x0, y0, x1, y1), in the last north room."""
    mid = (rooms - 0.5) * spacing
    y = depth + corridor + 0.5 * depth + 0.2
    return (mid - 0.3, y - 0.3, mid + 0.3, y + 0.3)


def twin_rooms(*, resolution: float = 0.05, wall: float = 0.1, feature: bool = True) -> GridMap:
    """Two identical 7 x 7 m rooms joined by a short corridor (2 m long, 1.2 m wide) through
    doors in the middle of their facing walls; the east room is the west room turned by a half
    turn about the map's centre, furniture and all (a table, a cupboard, an L-shaped desk, a
    pillar, and a closet in a corner, open on one side). The one distinguishing feature
    (``feature=True``): a 0.5 m box in the far corner of the east room's closet (the south-east
    corner of the map), seen only from inside the closet or from the low strip of the east
    room near its opening (y below about 1.3 m). 16 x 7 m.

    Deterministic; lengths in metres; occupancy 1 in walls, 0 elsewhere (all known).
    """
    c = _Canvas(16.0, 7.0, resolution, wall)
    # The west room's east wall with the door (y 2.9..4.1), and the corridor's walls.
    c.box(7.0 - wall, 0.0, 7.0, 2.9)
    c.box(7.0 - wall, 4.1, 7.0, 7.0)
    c.box(7.0, 2.9 - wall, 8.0, 2.9)
    c.box(7.0, 4.1, 8.0, 4.1 + wall)
    c.box(7.0, 0.0, 8.0, 2.9 - wall)  # solid on either side of the corridor: no closed-off free space
    c.box(7.0, 4.1 + wall, 8.0, 7.0)
    # Furniture of the west room.
    c.box(2.5, 1.5, 3.7, 2.3)  # a table
    c.box(4.8, 0.1, 6.2, 0.6)  # a cupboard against the south wall
    c.box(4.5, 5.2, 6.9, 5.6)  # an L-shaped desk against the east wall
    c.box(6.5, 4.4, 6.9, 5.6)
    c.box(1.0, 3.8, 1.3, 4.1)  # a pillar
    # A closet in the north-west corner (x 0..2, y 5.4..7), open to the east above y 5.9.
    c.box(0.0, 5.4, 2.0, 5.5)
    c.box(2.0 - wall, 5.4, 2.0, 5.9)
    c.half_turn_symmetric()
    if feature:
        c.box(*TWIN_ROOMS_FEATURE_BOX)
    return c.grid()


#: The box of :func:`twin_rooms`: (x0, y0, x1, y1), in the east room's closet.
TWIN_ROOMS_FEATURE_BOX = (15.3, 0.95, 15.8, 1.45)


@dataclass(frozen=True)
class MapPreset:
    """A built-in map for ``bayeslog simulate NAME``: how to draw it, the route the robot drives
    on it (None: waypoints spread over the free space), whether :func:`half_turn` maps it onto
    itself but for one feature, and where that feature is."""

    name: str
    draw: Callable[..., GridMap]
    route: tuple[tuple[float, float], ...] | None
    symmetric: bool
    feature: str
    hard: str


PRESETS: dict[str, MapPreset] = {
    "office": MapPreset(
        "office",
        office_floor,
        None,
        False,
        "",
        "16 x 12 m office floor, every room furnished differently (datasets/office.yaml)",
    ),
    # From the middle of the repeated part (its half-turn twin is at x 19.5 facing west) east
    # along the corridor to its end: the pillar comes into view through the last north door
    # at about step 214 (x 27 m), the end wall at x 22; then back west.
    "corridor": MapPreset(
        "corridor",
        symmetric_corridor,
        ((10.5, 4.0), (28.0, 4.0)),
        True,
        "a 0.6 m pillar in the last north room (x 28.2-28.8, y 6.4-7.0), seen through its door",
        "30 x 2 m corridor, 20 identical rooms; position ambiguous by 3 m steps and a half turn",
    ),
    # Across the west room (clear of its closet), through the corridor, round the east room,
    # then down to the strip by the east closet (the box comes into view at about step 205) and
    # into the closet; then back.
    "twin-rooms": MapPreset(
        "twin-rooms",
        twin_rooms,
        ((2.0, 2.8), (5.5, 3.5), (10.0, 3.5), (11.0, 5.0), (13.0, 3.2), (11.0, 1.0), (14.6, 0.6)),
        True,
        "a 0.5 m box in the east room's closet (x 15.3-15.8, y 0.95-1.45)",
        "two identical furnished rooms, one the other turned by a half turn",
    ),
}
