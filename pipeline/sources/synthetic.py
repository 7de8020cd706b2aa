"""A small log the project writes itself: a robot driving loops in a rectangular room.

Ranges are exact ray/wall intersections plus Gaussian noise; odometry is the true motion
corrupted by the odometry noise model's kind of error; the true poses are the reference.
Used by the tests (known poses, known ranges); the demo simulates on the office map instead.
"""

from __future__ import annotations

import numpy as np

from pipeline.geometry import compose, relative, wrap_angle
from pipeline.types import LogData, Poses, Scans, Twists


def box_ranges(poses: np.ndarray, angles: np.ndarray, width: float, height: float) -> np.ndarray:
    """Exact range from each pose along each beam to the walls of [0, width] x [0, height]."""
    x, y, th = poses[:, 0:1], poses[:, 1:2], poses[:, 2:3]
    a = th + angles[None, :]
    c, s = np.cos(a), np.sin(a)
    with np.errstate(divide="ignore", invalid="ignore"):
        tx = np.where(c > 0, (width - x) / c, np.where(c < 0, -x / c, np.inf))
        ty = np.where(s > 0, (height - y) / s, np.where(s < 0, -y / s, np.inf))
    return np.minimum(tx, ty)


def box_room_log(
    rng: np.random.Generator,
    *,
    n_scans: int = 200,
    n_beams: int = 181,
    width: float = 8.0,
    height: float = 6.0,
    scan_rate: float = 5.0,
    odom_rate: float = 20.0,
    range_max: float = 7.5,
    range_noise: float = 0.01,
    t0: float = 1_700_000_000.0,
) -> LogData:
    """Loops around the room's centre; odometry at ``odom_rate``, scans at ``scan_rate``."""
    duration = n_scans / scan_rate
    n_odom = int(duration * odom_rate) + 1
    t = t0 + np.arange(n_odom) / odom_rate
    phase = 2 * np.pi * (t - t0) / 40.0  # one loop in 40 s
    cx, cy, rx, ry = width / 2, height / 2, width / 4, height / 4
    x, y = cx + rx * np.cos(phase), cy + ry * np.sin(phase)
    dx, dy = -rx * np.sin(phase), ry * np.cos(phase)
    th = np.arctan2(dy, dx)
    truth = np.stack([x, y, th], axis=-1)
    # Odometry: integrate the true relative motions with a small multiplicative error each.
    steps = relative(truth[:-1], truth[1:])
    steps *= 1.0 + rng.normal(0.0, [0.02, 0.02, 0.03], size=steps.shape)
    odom = np.empty_like(truth)
    odom[0] = (0.0, 0.0, 0.0)
    for i, d in enumerate(steps):
        odom[i + 1] = compose(odom[i], d)
    dt = 1.0 / odom_rate
    v = np.r_[np.hypot(steps[:, 0], steps[:, 1]) / dt, 0.0]
    w = np.r_[wrap_angle(steps[:, 2]) / dt, 0.0]
    # Scans at every (odom_rate / scan_rate)-th odometry instant, from a laser 0.1 m ahead.
    k = round(odom_rate / scan_rate)
    idx = np.arange(0, n_odom, k)[:n_scans]
    mount = (0.1, 0.0, 0.0)
    angles = np.linspace(-np.pi / 2, np.pi / 2, n_beams)
    laser = compose(truth[idx], np.asarray(mount))
    ranges = box_ranges(laser, angles, width, height) + rng.normal(
        0.0, range_noise, size=(idx.shape[0], n_beams)
    )
    ranges = np.where(ranges > range_max, range_max, ranges).astype(np.float32)
    scans = Scans(t[idx], ranges.astype(np.float32), angles, 0.05, range_max, odom=odom[idx], mount=mount)
    cmd = Twists(t[::4], v[::4], w[::4])
    return LogData(
        Poses(t, odom[:, 0], odom[:, 1], odom[:, 2], v, w),
        scans,
        Poses(t, x, y, th),
        cmd,
        None,
        time_base="epoch",
    )
