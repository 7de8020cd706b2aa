"""A log simulator: a robot driven through a map's free space, with odometry noise from the
odometry motion model and scans sampled from the beam model at the true poses.

The path visits the map: waypoints spread over the free space (farthest-point sampling), or
a route given as world points, joined by shortest paths on a coarse grid kept clear of walls,
followed by a pure-pursuit controller at a constant speed. Odometry readings are the true
motions plus noise scaled by the true motion (the odometry density's direction, so ``motion
fit`` finds the alphas again); each beam reading is drawn from the four-part mixture around
the ray-cast range.

Scenarios that make localization hard on purpose (:func:`simulate_scenario`): a given route
(on the symmetric maps of :mod:`pipeline.maps.draw`, one that reaches the distinguishing
feature late), kidnapping (the true pose jumps at one step while the odometry goes on as if
nothing happened) and reverse driving (segments where the robot backs along the way it came).
"""

from __future__ import annotations

import itertools
import math
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import ndimage

from pipeline.errors import BadConfigError
from pipeline.geometry import compose, wrap_angle
from pipeline.maps.grid import cell_centres, free_mask, world_to_cell
from pipeline.maps.raycast import RayCaster
from pipeline.motion.deadreckoning import integrate_odometry, integrate_velocity
from pipeline.motion.noise import sample_normal
from pipeline.motion.odometry import check_alpha, odometry_controls
from pipeline.motion.omni import sample_motion_model_omni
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
    # A beam with nothing within range reads the maximum, as a scanner does: the book's p_hit
    # around z* = z_max, truncated below it, would draw a wall just short of the range (7.6-8.0 m
    # of an 8 m scanner) wherever the laser sees nothing.
    out[hit & (z_exp >= z_max)] = z_max
    # short: an exponential truncated to [0, z*], by its inverse CDF
    short = comp == 1
    zs = np.maximum(z_exp[short], p.max_width)
    u = rng.uniform(size=short.sum())
    out[short] = -np.log1p(-u * (-np.expm1(-p.lambda_short * zs))) / p.lambda_short
    out[comp == 2] = z_max
    rnd = comp == 3
    out[rnd] = rng.uniform(0.0, z_max, rnd.sum())
    return out.astype(np.float32)


#: A given waypoint counts as passed when the true pose comes this close to it (m).
WAYPOINT_RADIUS = 0.15
#: Reverse driving runs at this fraction of the forward speed (backing out is slow).
REVERSE_SPEED = 0.5
#: A spin in place: one whole turn in SPIN_STEPS steps (at dt 0.2 s, about 2 rad/s).
SPIN_STEPS = 16
#: A simulated holonomic base swings its heading +-90 degrees off its way over this period (s).
OMNI_PERIOD = 20.0


def _largest_component(clear: NDArray[np.bool_]) -> NDArray[np.bool_]:
    """The largest 8-connected part of ``clear``: waypoints in another could not be reached."""
    labels, n = ndimage.label(clear, structure=np.ones((3, 3)))
    if n <= 1:
        return clear
    sizes = np.bincount(labels.ravel())[1:]
    return labels == 1 + int(np.argmax(sizes))


def _waypoint_path(
    grid: GridMap, clear: NDArray[np.bool_], rng: np.random.Generator, n_waypoints: int
) -> F64:
    """A chain of world points through free space visiting spread-out waypoints."""
    cells = np.argwhere(_largest_component(clear))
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


def route_path(
    grid: GridMap, clear: NDArray[np.bool_], waypoints: ArrayLike, *, clearance: float
) -> tuple[F64, list[int]]:
    """A chain of world points through the given waypoints (K, 2) in order, joined by shortest
    paths over the ``clear`` cells of ``grid``; and the index in the chain of each waypoint (the
    chain passes exactly through them)."""
    wp = np.asarray(waypoints, dtype=np.float64).reshape(-1, 2)
    if wp.shape[0] < 2 or not np.isfinite(wp).all():
        raise BadConfigError(f"waypoints: expected at least 2 finite (x, y) points, got {wp.shape[0]}")
    rows, cols = world_to_cell(grid, wp)
    for i, (r, c) in enumerate(zip(rows, cols, strict=True)):
        inside = 0 <= r < grid.height and 0 <= c < grid.width
        if not inside or not clear[r, c]:
            raise BadConfigError(
                f"waypoint {i} ({wp[i, 0]:g}, {wp[i, 1]:g}): not in free space "
                f"at least {clearance:g} m from a wall (or outside the map)"
            )
    route: list[tuple[int, int]] = [(int(rows[0]), int(cols[0]))]
    stops = [0]
    for i in range(1, wp.shape[0]):
        a, b = (int(rows[i - 1]), int(cols[i - 1])), (int(rows[i]), int(cols[i]))
        seg = _bfs(clear, a, b)
        if seg[-1] != b:
            raise BadConfigError(
                f"waypoint {i} ({wp[i, 0]:g}, {wp[i, 1]:g}): cannot be reached from waypoint {i - 1} "
                f"keeping {clearance:g} m from the walls"
            )
        route.extend(seg[1:])
        stops.append(len(route) - 1)
    r = np.asarray(route)
    path = cell_centres(grid, r[:, 0], r[:, 1])
    path[stops] = wp  # through the points themselves, not their cells' centres
    return path, stops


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


def _nearest(path: F64, xy: F64, around: int, window: int = 25) -> int:
    """The index of the path point nearest ``xy`` within ``window`` of index ``around``."""
    lo, hi = max(0, around - window), min(path.shape[0], around + window + 1)
    return lo + int(np.argmin(np.hypot(*(path[lo:hi] - xy).T)))


def _landing(path: F64, xy: F64, target: int, distance: float) -> tuple[F64, int] | None:
    """A pose on the path ``distance`` from ``xy`` (the first such point after ``target``, else
    the first anywhere), heading along the path; and the index of the path point after it."""
    d = np.hypot(*(path - xy).T)
    order = list(range(target, path.shape[0] - 1)) + list(range(0, min(target, path.shape[0] - 1)))
    for i in order:
        if (d[i] - distance) * (d[i + 1] - distance) > 0 or d[i] == d[i + 1]:
            continue
        a, b = path[i], path[i + 1]
        # |a + f (b - a) - xy| = distance, 0 <= f <= 1: the root on the segment
        e, ab = a - xy, b - a
        qa, qb, qc = ab @ ab, 2 * (e @ ab), e @ e - distance**2
        disc = math.sqrt(max(qb * qb - 4 * qa * qc, 0.0))
        roots = [f for f in ((-qb - disc) / (2 * qa), (-qb + disc) / (2 * qa)) if -1e-9 <= f <= 1 + 1e-9]
        if not roots:
            continue
        p = a + min(max(roots[0], 0.0), 1.0) * ab
        return np.array([p[0], p[1], math.atan2(ab[1], ab[0])]), i + 1
    return None


@dataclass
class _Drive:
    truth: F64  # (steps + 1, 3) true poses
    moved: F64  # (steps + 1, 3) the pose each step's control reached (= truth but at a kidnap)
    v: F64
    w: F64
    waypoint_steps: list[int] = field(default_factory=list)
    kidnap: dict[str, Any] | None = None


def _run_drive(
    path: F64,
    start: F64,
    *,
    steps: int,
    dt: float,
    speed: float,
    lookahead: float,
    stops: Sequence[int] = (),
    backwards: NDArray[np.bool_] | None = None,
    spinning: NDArray[np.int8] | None = None,
    kidnap_at: int | None = None,
    kidnap_distance: float = 10.0,
) -> _Drive:
    """Pure pursuit along ``path`` at constant speed. ``stops``: path indices the robot must
    pass within :data:`WAYPOINT_RADIUS` of, in order; ``backwards[k]``: step k backs along the
    way it came; ``spinning[k]``: step k turns in place (+1 left, -1 right), a whole turn in
    :data:`SPIN_STEPS` steps;
    ``kidnap_at``: at that step the robot is carried ``kidnap_distance`` away (to a point on its
    path) after its ordinary motion."""
    truth = np.empty((steps + 1, 3))
    truth[0] = start
    moved = truth.copy()
    v = np.full(steps, speed)
    w = np.zeros(steps)
    target = 0
    pending = list(stops)
    passed: list[int] = []
    reversing = False
    kidnap: dict[str, Any] | None = None
    # On a given route (tight places: closets, doors) turn almost on the spot; on the
    # farthest-point tour keep half the speed in turns.
    slowest = 0.1 if stops else 0.5
    for k in range(steps):
        x = truth[k]
        while pending and math.hypot(*(path[pending[0]] - x[:2])) < WAYPOINT_RADIUS:
            pending.pop(0)
            passed.append(k)
        if spinning is not None and spinning[k]:
            v[k], w[k] = 0.0, float(spinning[k]) * 2 * math.pi / (SPIN_STEPS * dt)
            moved[k + 1] = integrate_velocity(x, [0.0], [w[k]], [dt])[1]
            truth[k + 1] = moved[k + 1]
            continue
        back = bool(backwards[k]) if backwards is not None else False
        if back != reversing:  # re-anchor the target where the robot is
            target = _nearest(path, x[:2], target)
            reversing = back
        held = False
        if reversing:
            while target > 0 and math.hypot(*(path[target] - x[:2])) < lookahead:
                target -= 1
        else:
            # Advance the target point along the path to the lookahead distance (not past the
            # next waypoint still to pass).
            limit = pending[0] if pending else path.shape[0] - 1
            while target < limit and math.hypot(*(path[target] - x[:2])) < lookahead:
                target += 1
            held = bool(pending) and target == pending[0]
            if not pending and target >= path.shape[0] - 1 and math.hypot(*(path[-1] - x[:2])) < lookahead:
                path = path[::-1].copy()  # turn back along the route
                target = 0
        dx, dy = path[target] - x[:2]
        dist = math.hypot(dx, dy)
        s = speed * (REVERSE_SPEED if reversing else 1.0)
        heading = x[2] + (math.pi if reversing else 0.0)
        alpha = wrap_angle(math.atan2(dy, dx) - heading)
        # Towards a waypoint to pass, steer on the arc through it (pure pursuit at its distance).
        reach = max(min(lookahead, dist), 0.25) if held else lookahead
        if reversing and target == 0 and dist < lookahead:
            v[k], w[k] = 0.0, 0.0  # backed to the start of the way: wait
        else:
            w[k] = float(np.clip(2.0 * s * math.sin(alpha) / max(reach, 1e-6), -1.5, 1.5))
            v[k] = s * max(slowest, math.cos(alpha))  # slow down in sharp turns, but keep moving
            if reversing:
                v[k] = -v[k]
        moved[k + 1] = integrate_velocity(x, [v[k]], [w[k]], [dt])[1]
        truth[k + 1] = moved[k + 1]
        if kidnap_at is not None and k == kidnap_at:
            land = _landing(path, moved[k + 1, :2], target, kidnap_distance)
            if land is None:
                raise BadConfigError(
                    f"kidnap at step {k}: no free pose on the robot's route {kidnap_distance:g} m "
                    f"from where it is ({moved[k + 1, 0]:.2f}, {moved[k + 1, 1]:.2f})"
                )
            truth[k + 1], target = land
            while pending and pending[0] < target:  # waypoints the robot was carried past
                pending.pop(0)
                passed.append(-1)
            kidnap = {
                "step": k,
                "from": [float(a) for a in moved[k + 1]],
                "to": [float(a) for a in truth[k + 1]],
                "distance": float(math.hypot(*(truth[k + 1, :2] - moved[k + 1, :2]))),
            }
    return _Drive(truth, moved, v, w, passed, kidnap)


def spin_segments(steps: int, *, first: int = 50, every: int = 100, length: int = SPIN_STEPS) -> list[tuple[int, int]]:
    """Step ranges [start, stop) of turning in place: ``length`` steps (one whole turn)
    every ``every`` steps from step ``first`` (what ``bayeslog simulate --spin`` drives)."""
    return [(a, min(a + length, steps)) for a in range(first, steps, every)]


def reverse_segments(
    steps: int, *, first: int = 100, every: int = 150, length: int = 25
) -> list[tuple[int, int]]:
    """Step ranges [start, stop) of reverse driving: ``length`` steps (5 s at dt 0.2) every
    ``every`` steps from step ``first`` (what ``bayeslog simulate --reverse`` drives)."""
    return [(a, min(a + length, steps)) for a in range(first, steps, every)]


@dataclass(frozen=True)
class Simulation:
    """A simulated log and what happened in it, as JSON-ready facts: ``waypoint_steps`` (the
    step at which each given waypoint was passed; -1: carried past it, absent: not reached),
    ``kidnap`` (``step``: the motion from scan ``step`` to ``step + 1`` ends with the jump;
    ``from``, ``to``: poses; ``distance``), ``reverse_segments`` ([start, stop) steps)."""

    log: LogData
    facts: dict[str, Any]


def simulate_scenario(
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
    waypoints: ArrayLike | None = None,
    kidnap_at: int | None = None,
    kidnap_distance: float = 10.0,
    reverse: Sequence[tuple[int, int]] = (),
    robot: str = "differential",
    alpha5: float = 0.02,
    spin: Sequence[tuple[int, int]] = (),
) -> Simulation:
    """A simulated log on ``grid``: odometry, a scan at every step, the truth as reference.

    ``waypoints`` (K, 2): world points the robot drives through in order (each passed within
    :data:`WAYPOINT_RADIUS`), then back and forth along the same way; None: 8 waypoints spread
    over the free space by farthest-point sampling from a random start. ``kidnap_at``: at that
    step (0 <= k < steps) the true pose jumps ``kidnap_distance`` m to a free pose on the
    robot's route (heading along it) while the odometry integrates the step's ordinary motion.
    ``reverse``: step ranges [start, stop) in which the robot backs along the way it came at
    :data:`REVERSE_SPEED` times ``speed`` (v < 0), facing the way it drove. ``spin``: step ranges
    in which the robot turns in place, left and right by turns (a segment of :data:`SPIN_STEPS`
    steps is one whole turn). ``robot="omni"``:
    a holonomic base on the same route, its heading swinging up to 90 degrees off the way it
    drives (a period of :data:`OMNI_PERIOD` s), its odometry noisy by nav2's omni model
    (alpha1..alpha4 and ``alpha5``). The same ``rng`` state gives the same log.
    """
    beam = beam or BeamParams()
    a = check_alpha(alpha, 4)
    if robot not in ("differential", "omni"):
        raise BadConfigError(f"robot {robot!r}: expected differential or omni")
    if kidnap_at is not None and not 0 <= kidnap_at < steps:
        raise BadConfigError(f"kidnap step {kidnap_at}: expected a step in [0, {steps - 1}]")
    if not (np.isfinite(kidnap_distance) and kidnap_distance > 0):
        raise BadConfigError(f"kidnap distance {kidnap_distance}: expected a number > 0")
    backwards = np.zeros(steps, dtype=bool)
    for seg in reverse:
        lo, hi = int(seg[0]), int(seg[1])
        if not 0 <= lo < hi <= steps:
            raise BadConfigError(f"reverse segment {lo}:{hi}: expected 0 <= start < stop <= {steps}")
        backwards[lo:hi] = True
    spinning = np.zeros(steps, dtype=np.int8)
    for i, seg in enumerate(spin):
        lo, hi = int(seg[0]), int(seg[1])
        if not 0 <= lo < hi <= steps:
            raise BadConfigError(f"spin segment {lo}:{hi}: expected 0 <= start < stop <= {steps}")
        spinning[lo:hi] = 1 if i % 2 == 0 else -1
    free = free_mask(grid)
    dist = ndimage.distance_transform_edt(free) * grid.resolution
    # Plan on a coarse grid (cells of about 0.2 m) where the robot keeps its clearance.
    k = max(1, round(0.2 / grid.resolution))
    coarse_clear = (dist >= clearance)[::k, ::k]
    coarse = GridMap(np.where(coarse_clear, 0.0, 1.0), grid.resolution * k, grid.origin)
    stops: list[int] = []
    if waypoints is None:
        path = _waypoint_path(coarse, coarse_clear, rng, n_waypoints=8)
    else:
        path, stops = route_path(coarse, coarse_clear, waypoints, clearance=clearance)
        stops = stops[1:]  # the first is where the robot starts
    heading = math.atan2(*(path[min(5, len(path) - 1)] - path[0])[::-1])
    run = _run_drive(
        path,
        np.array([path[0, 0], path[0, 1], heading]),
        steps=steps,
        dt=dt,
        speed=speed,
        lookahead=0.6,
        stops=stops,
        backwards=backwards if backwards.any() else None,
        spinning=spinning if spinning.any() else None,
        kidnap_at=kidnap_at,
        kidnap_distance=kidnap_distance,
    )
    truth, v, w = run.truth, run.v, run.w
    moved = run.moved
    t = np.asarray(t0 + dt * np.arange(steps + 1), dtype=np.float64)
    if robot == "omni":  # the same route, the heading swung off it
        swing = 0.5 * np.pi * np.sin(2 * np.pi * dt * np.arange(steps + 1) / OMNI_PERIOD)
        truth, moved = truth.copy(), moved.copy()
        for p in (truth, moved):
            p[:, 2] = wrap_angle(p[:, 2] + swing)
        w = np.diff(np.unwrap(truth[:, 2])) / dt
    # Odometry: the true controls (the motion each step drove, not a kidnapper's jump) plus
    # noise scaled by the true motion; in reverse a rotation near pi is noise-wise one near 0.
    true_u = odometry_controls(truth[:-1], moved[1:])
    if robot == "omni":
        noisy_motion = sample_motion_model_omni(np.zeros_like(true_u), true_u, [*a, alpha5], rng)
        noisy = odometry_controls(np.zeros_like(true_u), noisy_motion)
    else:
        r1, tr, r2 = true_u[:, 0], true_u[:, 1], true_u[:, 2]
        n1, n2 = (np.minimum(np.abs(r), np.pi - np.abs(r)) for r in (r1, r2))
        noisy = true_u + np.column_stack(
            [
                sample_normal(a[0] * n1**2 + a[1] * tr**2, rng),
                sample_normal(a[2] * tr**2 + a[3] * (n1**2 + n2**2), rng),
                sample_normal(a[0] * n2**2 + a[1] * tr**2, rng),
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
    log = LogData(
        Poses(t, odom[:, 0], odom[:, 1], odom[:, 2], ov, ow),
        scans,
        Poses(t, truth[:, 0], truth[:, 1], truth[:, 2]),
        cmd,
        grid,
        time_base="epoch",
    )
    facts: dict[str, Any] = {"steps": steps, "dt": dt, "t0": t0, "speed": speed, "max_range": max_range}
    if waypoints is not None:
        facts["waypoints"] = np.asarray(waypoints, dtype=np.float64).reshape(-1, 2).tolist()
        facts["waypoint_steps"] = [0, *run.waypoint_steps]
    if run.kidnap is not None:
        facts["kidnap"] = run.kidnap
    if robot == "omni":
        facts["robot"] = "omni"
    if spinning.any():
        facts["spin_segments"] = [[int(lo), int(hi)] for lo, hi in spin]
    if backwards.any():
        facts["reverse_segments"] = [[int(lo), int(hi)] for lo, hi in reverse]
    return Simulation(log, facts)


def simulate_log(grid: GridMap, rng: np.random.Generator, **options: Any) -> LogData:
    """A simulated log on ``grid`` (:func:`simulate_scenario`'s log; the same keyword options)."""
    return simulate_scenario(grid, rng, **options).log


def symmetry_breaks(
    grid: GridMap,
    poses: ArrayLike,
    symmetry: Callable[[F64], F64],
    *,
    n_beams: int = 360,
    fov: float = 2 * math.pi * 359 / 360,
    max_range: float = 8.0,
    mount: tuple[float, float, float] = (0.1, 0.0, 0.0),
    tolerance: float = 0.1,
    min_beams: int = 3,
) -> NDArray[np.bool_]:
    """Per pose: whether the expected scan there and the one at ``symmetry(pose)`` differ (at
    least ``min_beams`` beams by more than ``tolerance`` m), i.e. whether the distinguishing
    feature of a symmetric map (or the place its twin would see it) is in view."""
    p = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
    angles = np.linspace(-fov / 2, fov / 2, n_beams)
    caster = RayCaster.build(grid)
    a = caster.cast_scan(p, angles, max_range=max_range, mount=mount)
    b = caster.cast_scan(symmetry(p), angles, max_range=max_range, mount=mount)
    return np.asarray((np.abs(a - b) > tolerance).sum(axis=1) >= min_beams)


def laser_poses(poses: F64, mount: tuple[float, float, float]) -> F64:
    return compose(poses, np.asarray(mount))
