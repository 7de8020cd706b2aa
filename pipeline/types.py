"""Frozen data types passed between stages; each checks its input in ``__init__``."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

F64 = NDArray[np.float64]
F32 = NDArray[np.float32]


def _as_1d(name: str, a: Any, n: int | None = None) -> F64:
    arr = np.ascontiguousarray(a, dtype=np.float64)
    if arr.ndim != 1:
        raise ValueError(f"{name} must be one-dimensional, got shape {arr.shape}")
    if n is not None and arr.shape[0] != n:
        raise ValueError(f"{name} has {arr.shape[0]} rows, expected {n}")
    return arr


@dataclass(frozen=True)
class Poses:
    """A timed pose trail (x, y, theta) in one frame, with optional velocities (v, w)."""

    t: F64
    x: F64
    y: F64
    theta: F64
    v: F64 | None = None
    w: F64 | None = None

    def __post_init__(self) -> None:
        n = np.asarray(self.t).shape[0] if np.ndim(self.t) else 0
        object.__setattr__(self, "t", _as_1d("t", self.t))
        for name in ("x", "y", "theta"):
            object.__setattr__(self, name, _as_1d(name, getattr(self, name), n))
        for name in ("v", "w"):
            if getattr(self, name) is not None:
                object.__setattr__(self, name, _as_1d(name, getattr(self, name), n))

    def __len__(self) -> int:
        return int(self.t.shape[0])

    @property
    def xyt(self) -> F64:
        """The poses as an (N, 3) array."""
        return np.stack([self.x, self.y, self.theta], axis=-1)

    @classmethod
    def empty(cls) -> Poses:
        z = np.zeros(0)
        return cls(z, z, z, z)


@dataclass(frozen=True)
class Scans:
    """Planar laser scans: ranges[M, B] float32 with one beam geometry for all M scans.

    ``odom`` is the odometry pose at each scan time (NaN where it could not be had),
    ``mount`` the laser's pose (x, y, theta) in the robot's base frame.
    """

    t: F64
    ranges: F32
    angles: F64
    range_min: float
    range_max: float
    odom: F64 = field(default_factory=lambda: np.zeros((0, 3)))
    mount: tuple[float, float, float] = (0.0, 0.0, 0.0)
    frame: str = "laser"

    def __post_init__(self) -> None:
        t = _as_1d("t", self.t)
        object.__setattr__(self, "t", t)
        ranges = np.asarray(self.ranges)
        if ranges.dtype != np.float32:
            ranges = ranges.astype(np.float32)
        if ranges.ndim != 2 or ranges.shape[0] != t.shape[0]:
            raise ValueError(f"ranges must be (M={t.shape[0]}, B), got shape {ranges.shape}")
        object.__setattr__(self, "ranges", ranges)
        angles = _as_1d("angles", self.angles, ranges.shape[1])
        object.__setattr__(self, "angles", angles)
        odom = np.asarray(self.odom, dtype=np.float64)
        if odom.shape == (0, 3) and t.shape[0] > 0:
            odom = np.full((t.shape[0], 3), np.nan)
        if odom.shape != (t.shape[0], 3):
            raise ValueError(f"odom must be (M, 3), got shape {odom.shape}")
        object.__setattr__(self, "odom", odom)
        if not (0.0 <= self.range_min < self.range_max):
            raise ValueError(f"need 0 <= range_min < range_max, got {self.range_min}, {self.range_max}")

    def __len__(self) -> int:
        return int(self.t.shape[0])

    @property
    def n_beams(self) -> int:
        return int(self.ranges.shape[1])


@dataclass(frozen=True)
class GridMap:
    """An occupancy grid: occupancy probability per cell (NaN = unknown), row 0 at the bottom."""

    occupancy: F64
    resolution: float
    origin: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        occ = np.asarray(self.occupancy, dtype=np.float64)
        if occ.ndim != 2:
            raise ValueError(f"occupancy must be 2-D, got shape {occ.shape}")
        if self.resolution <= 0:
            raise ValueError(f"resolution must be > 0, got {self.resolution}")
        object.__setattr__(self, "occupancy", occ)

    @property
    def height(self) -> int:
        return int(self.occupancy.shape[0])

    @property
    def width(self) -> int:
        return int(self.occupancy.shape[1])


@dataclass(frozen=True)
class Twists:
    """Timed velocity commands (v forward, w turn rate)."""

    t: F64
    v: F64
    w: F64

    def __post_init__(self) -> None:
        t = _as_1d("t", self.t)
        object.__setattr__(self, "t", t)
        object.__setattr__(self, "v", _as_1d("v", self.v, t.shape[0]))
        object.__setattr__(self, "w", _as_1d("w", self.w, t.shape[0]))

    def __len__(self) -> int:
        return int(self.t.shape[0])


@dataclass(frozen=True)
class LogData:
    """Everything a log holds that the pipeline uses, in SI units, in one frame convention."""

    odometry: Poses
    scans: Scans | None
    reference: Poses | None = None
    cmd_vel: Twists | None = None
    map: GridMap | None = None
    time_base: str = "epoch"  # or "log_start"
    #: somebody else's estimate recorded in the log (e.g. nav2's /amcl_pose), kept to be scored
    estimate: Poses | None = None
