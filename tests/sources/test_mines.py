"""The Mines rover log: encoder odometry by hand, and a corridor from dead reckoning."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from pipeline.errors import BadInputError
from pipeline.geometry import compose
from pipeline.motion.encoders import differential_drive
from pipeline.sources.base import ReadOptions
from pipeline.sources.registry import guess_format
from pipeline.stages.ingest import read_log
from tests.conftest import dataset

K = 0.077 * 2 * math.pi / 2000  # metres a wheel travels per count


def test_differential_drive_by_hand() -> None:
    # Straight: both wheels one turn of a 0.1 m wheel: 2 pi 0.1 m ahead.
    p = differential_drive([0, 2 * np.pi], [0, 2 * np.pi], wheel_radius=0.1, wheel_separation=0.5)
    np.testing.assert_allclose(p[-1], [2 * np.pi * 0.1, 0, 0], atol=1e-12)
    # Spin in place: wheels opposite, turn = (dr - dl) / separation.
    p = differential_drive([0, -1.0], [0, 1.0], wheel_radius=0.1, wheel_separation=0.5)
    np.testing.assert_allclose(p[-1], [0, 0, 0.4], atol=1e-12)
    # A quarter circle of radius 1 (centre line): wheels at radius 0.75 and 1.25.
    left, right = 0.75 * np.pi / 2 / 0.1, 1.25 * np.pi / 2 / 0.1
    p = differential_drive([0, left], [0, right], wheel_radius=0.1, wheel_separation=0.5)
    np.testing.assert_allclose(p[-1], [1, 1, np.pi / 2], atol=1e-12)


def test_first_records_by_hand() -> None:
    loaded = read_log(dataset("mines-rover/exp1.dat"), format="mines")
    s = loaded.data.scans
    assert s is not None and s.ranges.shape == (756, 682)
    assert s.t[0] == pytest.approx(212.387282)
    # Records 1-8: the encoders read 29221 / 25178 throughout: no motion.
    np.testing.assert_array_equal(s.odom[:8], 0.0)
    # Record 9: both wheels +1 count: straight ahead by K.
    np.testing.assert_allclose(s.odom[8], [K, 0, 0], atol=1e-12)
    # Record 10: left +8, right +7: travel 7.5 K, turn -K / 0.33 on an arc.
    dth = -K / 0.33
    ds = 7.5 * K
    x = K + ds * math.cos(dth / 2) * math.sin(dth / 2) / (dth / 2)
    y = ds * math.sin(dth / 2) * math.sin(dth / 2) / (dth / 2)
    np.testing.assert_allclose(s.odom[9], [x, y, dth], atol=1e-12)
    # 0 mm is no return: +inf, counted.
    assert loaded.stats["scans"]["inf_ranges"] == int(np.isinf(s.ranges).sum()) > 0
    assert s.range_max == 4.0 and s.mount == (0.145, 0.0, 0.0)
    np.testing.assert_allclose(s.angles[[0, -1]], np.radians([-120, 120]))


def _endpoints(ticks_per_rev: float, n: int = 100) -> tuple[np.ndarray, np.ndarray]:
    s = read_log(
        dataset("mines-rover/exp1.dat"),
        format="mines",
        options=ReadOptions(ticks_per_revolution=ticks_per_rev),
    ).data.scans
    assert s is not None
    pts = []
    for i in range(n):
        lp = compose(s.odom[i], np.asarray(s.mount))
        r = s.ranges[i].astype(float)
        ok = np.isfinite(r) & (r < s.range_max) & (r >= s.range_min)
        a = lp[2] + s.angles[ok]
        pts.append(np.column_stack([lp[0] + r[ok] * np.cos(a), lp[1] + r[ok] * np.sin(a)]))
    return np.vstack(pts), s.odom[:n, :2]


def _cells_for_80_percent(p: np.ndarray, res: float = 0.05) -> int:
    ix = np.floor((p - p.min(axis=0)) / res).astype(np.int64)
    _, counts = np.unique(ix[:, 0] * 1_000_000 + ix[:, 1], return_counts=True)
    c = np.cumsum(np.sort(counts)[::-1]) / counts.sum()
    return int(np.searchsorted(c, 0.8))


def test_dead_reckoned_scans_draw_a_corridor() -> None:
    p, path = _endpoints(2000)
    # Walls line up: 80 % of 100 scans' endpoints fall in few 5 cm cells (measured 810),
    # half as many as when the travel is off by a factor of 2 (measured 1,610).
    sharp, blurred = _cells_for_80_percent(p), _cells_for_80_percent(_endpoints(4000)[0])
    assert sharp < 1000 and sharp < 0.6 * blurred
    # A corridor: along the path's main direction, a free band where the robot drives and
    # walls on both sides of it.
    c = path.mean(axis=0)
    d = np.linalg.svd(path - c)[2][0]
    along, lateral = (p - c) @ d, (p - c) @ np.array([-d[1], d[0]])
    near = lateral[np.abs(along) < 2.0]
    assert np.abs(near).min() > 0.15 and (np.abs(near) < 0.2).mean() == 0.0
    assert (near > 0).mean() > 0.25 and (near < 0).mean() > 0.25
    assert np.ptp(path @ d) > 4.0  # over 4 m of corridor


def test_guess_and_bad_records(tmp_path: Path) -> None:
    assert guess_format(dataset("mines-rover/exp1.dat")) == "mines"
    rec = dataset("mines-rover/exp1.dat").read_text().splitlines()[0]
    bad = tmp_path / "bad.dat"
    bad.write_text(rec + "\n" + " ".join(rec.split()[:100]) + "\n")
    with pytest.raises(BadInputError, match="line 2: expected at least 706 fields"):
        read_log(bad, format="mines")
