"""A log simulator: a robot driven through a map's free space, with odometry noise from the
odometry motion model and scans sampled from the beam model at the true poses.

The path visits the map: waypoints spread over the free space (farthest-point sampling),
joined by shortest paths on a coarse grid kept clear of walls, followed by a pure-pursuit
controller at a constant speed. Odometry readings are the true motions plus noise scaled by
the true motion (the odometry density's direction, so ``motion fit`` finds the alphas again);
each beam reading is drawn from the four-part mixture around the ray-cast range.
"""

from __future__ import annotations

import itertools
import math
from collections import deque

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage

from pipeline.geometry import compose, wrap_angle
from pipeline.maps.grid import cell_centres, free_mask
from pipeline.maps.raycast import RayCaster
from pipeline.motion.deadreckoning import integrate_odometry, integrate_velocity
from pipeline.motion.noise import sample_normal
from pipeline.motion.odometry import check_alpha, odometry_controls
from pipeline.sensors.params import BeamParams
from pipeline.types import GridMap, LogData, Poses, Scans, Twists

F64 = NDArray[np.float64]


def sample_beam_readings(
    z_exp: F64, z_max: float, p: BeamParams, rng: np.random.Generator
) -> NDArray[np.float32]:
    """One reading per expected range, drawn from the beam model's mixture."""
    z_exp = np.clip(np.asarray(z_exp, dtype=np.float64), 0.0, z_max)
    shape = z_exp.shape
    comp = rng.choice(4, size=shape, p=[p.z_hit, p.z_short, p.z_max, p.z_rand])
    out = np.empty(shape)
    # hit: a normal around z*, truncated to [0, z_max] (redraw the few outside)
    hit = comp == 0
    z = z_exp[hit] + p.sigma_hit * rng.standard_normal(hit.sum())
    bad = (z < 0) | (z > z_max)
    while bad.any():
        z[bad] = z_exp[hit][bad] + p.sigma_hit * rng.standard_normal(bad.sum())
        bad = (z < 0) | (z > z_max)
    out[hit] = z
    # short: an exponential truncated to [0, z*], by its inverse CDF
    short = comp == 1
    zs = np.maximum(z_exp[short], p.max_width)
    u = rng.uniform(size=short.sum())
    out[short] = -np.log1p(-u * (-np.expm1(-p.lambda_short * zs))) / p.lambda_short
    out[comp == 2] = z_max
    rnd = comp == 3
    out[rnd] = rng.uniform(0.0, z_max, rnd.sum())
    return out.astype(np.float32)


def _waypoint_path(
    grid: GridMap, clear: NDArray[np.bool_], rng: np.random.Generator, n_waypoints: int
) -> F64:
    """A chain of world points through free space visiting spread-out waypoints."""
    cells = np.argwhere(clear)
    if cells.shape[0] < 2:
        raise ValueError("the map has no free space wide enough for the robot")
    # Farthest-point sampling of waypoints over the clear cells.
    picks = [cells[rng.integers(cells.shape[0])]]
    d = np.full(cells.shape[0], np.inf)
    for _ in range(n_waypoints - 1):
        d = np.minimum(d, np.hypot(*(cells - picks[-1]).T))
        picks.append(cells[int(np.argmax(d))])
    route: list[tuple[int, int]] = [tuple(picks[0])]
    for a, b in itertools.pairwise(picks):
        seg = _bfs(clear, tuple(a), tuple(b))
        route.extend(seg[1:])
    r = np.asarray(route)
    return cell_centres(grid, r[:, 0], r[:, 1])


def _bfs(clear: NDArray[np.bool_], start: tuple[int, int], goal: tuple[int, int]) -> list[tuple[int, int]]:
    h, w = clear.shape
    prev = -np.ones((h, w), dtype=np.int64)
    prev[start] = start[0] * w + start[1]
    q = deque([start])
    while q:
        r, c = q.popleft()
        if (r, c) == goal:
            break
        for dr, dc in ((1, 0), (-1, 0), (0, 1), (0, -1), (1, 1), (1, -1), (-1, 1), (-1, -1)):
            rr, cc = r + dr, c + dc
            if 0 <= rr < h and 0 <= cc < w and clear[rr, cc] and prev[rr, cc] < 0:
                prev[rr, cc] = r * w + c
                q.append((rr, cc))
    if prev[goal] < 0:
        return [start]  # unreachable: stay
    path = [goal]
    while path[-1] != start:
        k = prev[path[-1]]
        path.append((int(k // w), int(k % w)))
    return path[::-1]


def drive(
    path: F64, start: F64, *, steps: int, dt: float, speed: float, lookahead: float
) -> tuple[F64, F64, F64]:
    """Pure pursuit along ``path``: (true poses (steps+1, 3), v, w) at constant speed."""
    poses = np.empty((steps + 1, 3))
    poses[0] = start
    v = np.full(steps, speed)
    w = np.zeros(steps)
    target = 0
    for k in range(steps):
        x = poses[k]
        # Advance the target point along the path to the lookahead distance.
        while target < path.shape[0] - 1 and math.hypot(*(path[target] - x[:2])) < lookahead:
            target += 1
        if target >= path.shape[0] - 1 and math.hypot(*(path[-1] - x[:2])) < lookahead:
            path = path[::-1].copy()  # turn back along the route
            target = 0
        dx, dy = path[target] - x[:2]
        alpha = wrap_angle(math.atan2(dy, dx) - x[2])
        w[k] = float(np.clip(2.0 * speed * math.sin(alpha) / max(lookahead, 1e-6), -1.5, 1.5))
        v[k] = speed * max(0.5, math.cos(alpha))  # slow down in sharp turns, but keep moving
        poses[k + 1] = integrate_velocity(x, [v[k]], [w[k]], [dt])[1]
    return poses, v, w


def simulate_log(
    grid: GridMap,
    rng: np.random.Generator,
    *,
    steps: int = 600,
    dt: float = 0.2,
    speed: float = 0.4,
    beam: BeamParams | None = None,
    alpha: tuple[float, float, float, float] = (0.05, 0.01, 0.02, 0.01),
    n_beams: int = 360,
    fov: float = 2 * math.pi * 359 / 360,
    max_range: float = 8.0,
    mount: tuple[float, float, float] = (0.1, 0.0, 0.0),
    clearance: float = 0.35,
    t0: float = 1_700_000_000.0,
) -> LogData:
    """A simulated log on ``grid``: odometry, scans at every step, and the truth as reference."""
    beam = beam or BeamParams()
    a = check_alpha(alpha, 4)
    free = free_mask(grid)
    dist = ndimage.distance_transform_edt(free) * grid.resolution
    # Plan on a coarse grid (cells of about 0.2 m) where the robot keeps its clearance.
    k = max(1, round(0.2 / grid.resolution))
    coarse_clear = (dist >= clearance)[::k, ::k]
    coarse = GridMap(np.where(coarse_clear, 0.0, 1.0), grid.resolution * k, grid.origin)
    path = _waypoint_path(coarse, coarse_clear, rng, n_waypoints=8)
    heading = math.atan2(*(path[min(5, len(path) - 1)] - path[0])[::-1])
    truth, v, w = drive(
        path, np.array([path[0, 0], path[0, 1], heading]), steps=steps, dt=dt, speed=speed, lookahead=0.6
    )
    t = np.asarray(t0 + dt * np.arange(steps + 1), dtype=np.float64)
    # Odometry: true controls plus noise scaled by the true motion.
    true_u = odometry_controls(truth[:-1], truth[1:])
    r1, tr, r2 = true_u[:, 0], true_u[:, 1], true_u[:, 2]
    noisy = true_u + np.column_stack(
        [
            sample_normal(a[0] * r1**2 + a[1] * tr**2, rng),
            sample_normal(a[2] * tr**2 + a[3] * (r1**2 + r2**2), rng),
            sample_normal(a[0] * r2**2 + a[1] * tr**2, rng),
        ]
    )
    odom = integrate_odometry(np.zeros(3), noisy)
    angles = np.linspace(-fov / 2, fov / 2, n_beams)  # default: a 360-degree scanner, 1 degree apart
    caster = RayCaster.build(grid)
    z_exp = caster.cast_scan(truth, angles, max_range=max_range, mount=mount)
    ranges = sample_beam_readings(z_exp, max_range, beam, rng)
    scans = Scans(t, ranges, angles, 0.0, max_range, odom=odom, mount=mount)
    cmd = Twists(t[:-1], v, w)
    ov = np.r_[v, v[-1]]
    ow = np.r_[w, w[-1]]
    return LogData(
        Poses(t, odom[:, 0], odom[:, 1], odom[:, 2], ov, ow),
        scans,
        Poses(t, truth[:, 0], truth[:, 1], truth[:, 2]),
        cmd,
        grid,
        time_base="epoch",
    )


def laser_poses(poses: F64, mount: tuple[float, float, float]) -> F64:
    return compose(poses, np.asarray(mount))
