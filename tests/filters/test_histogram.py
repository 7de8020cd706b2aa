"""The histogram filter's fast path (float32 belief, updates inside the belief's bounding box,
numba kernels) against the plain full-grid float64 implementation it replaced, on a tiny map."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from scipy import ndimage

from pipeline.filters.histogram import HistogramFilter
from pipeline.geometry import compose
from pipeline.maps.raycast import cast_exact
from pipeline.motion.odometry import odometry_controls
from pipeline.sensors.beam import select_beams
from pipeline.sensors.likelihood_field import LikelihoodField
from pipeline.sensors.params import FieldParams
from pipeline.types import GridMap
from tests.conftest import simulated_run

ALPHA = (0.1, 0.05, 0.05, 0.02)
MOUNT = (0.1, 0.0, 0.0)
Z_MAX = 4.0


def tiny_map() -> GridMap:
    """3 x 4 m at 5 cm: walls round the edge, a pillar and a wall stub, a strip of unknown."""
    occ = np.zeros((60, 80))
    occ[:2, :] = occ[-2:, :] = occ[:, :2] = occ[:, -2:] = 1.0
    occ[20:28, 30:38] = 1.0
    occ[40:58, 55:57] = 1.0
    occ[2:6, 60:78] = np.nan
    return GridMap(occ, 0.05, (-1.0, 0.5, 0.0))


class Reference:
    """The filter as it was: the whole grid, float64 log belief; per heading scipy's shift, a
    fractional roll over headings, Gaussian blurs, the free mask; and the scan's log-likelihood
    at each free cell and heading in plain numpy (endpoint -> field cell -> log p)."""

    def __init__(self, hf: HistogramFilter) -> None:
        self.hf = hf
        self.log_bel = np.where(hf.free[:, :, None], 0.0, -np.inf) * np.ones(hf.headings)
        self.log_bel -= _logsum(self.log_bel)

    def init_pose(self, pose: np.ndarray, std: tuple[float, float, float]) -> None:
        hf = self.hf
        rc, xy = hf.cell_poses()
        dth = (hf.heading_of() - pose[2] + np.pi) % (2 * np.pi) - np.pi
        d2 = ((xy[:, 0] - pose[0]) / std[0]) ** 2 + ((xy[:, 1] - pose[1]) / std[1]) ** 2
        lb = np.full(self.log_bel.shape, -np.inf)
        lb[rc[:, 0], rc[:, 1], :] = -0.5 * d2[:, None] - 0.5 * (dth[None, :] / std[2]) ** 2
        self.log_bel = lb - _logsum(lb)

    def predict(self, u: np.ndarray) -> None:
        hf = self.hf
        rot1, trans, rot2 = (float(v) for v in u)
        a1, a2, a3, a4 = hf.alpha
        sd_rot = math.sqrt(a1 * (rot1**2 + rot2**2) + 2 * a2 * trans**2)
        sd_trans = math.sqrt(a3 * trans**2 + a4 * (rot1**2 + rot2**2))
        bel = np.exp(self.log_bel - np.max(self.log_bel))
        out = np.empty_like(bel)
        for k, th in enumerate(hf.heading_of()):
            d = (trans * math.sin(th + rot1) / hf.resolution, trans * math.cos(th + rot1) / hf.resolution)
            out[:, :, k] = ndimage.shift(bel[:, :, k], d, order=1, mode="constant", cval=0.0)
        step = 2 * np.pi / hf.headings
        turn = (rot1 + rot2) / step
        lo = math.floor(turn)
        out = (1 - (turn - lo)) * np.roll(out, lo, axis=2) + (turn - lo) * np.roll(out, lo + 1, axis=2)
        sig_xy = max(sd_trans / hf.resolution, 1e-3)
        out = ndimage.gaussian_filter(out, (sig_xy, sig_xy, 0), mode="constant")
        out = ndimage.gaussian_filter1d(out, max(sd_rot / step, 1e-3), axis=2, mode="wrap")
        out[~hf.free] = 0.0
        with np.errstate(divide="ignore"):
            self.log_bel = np.log(out / out.sum())

    def correct(self, ranges: np.ndarray) -> float:
        hf, f = self.hf, self.hf.field
        rc, xy = hf.cell_poses()
        th = hf.heading_of()
        beams = select_beams(hf.angles.shape[0], hf.max_beams)
        z, a = ranges[beams], hf.angles[beams]
        use = np.isfinite(z) & (z >= hf.range_min) & (z < f.z_max)
        z, a = z[use], a[use]
        # every free cell x heading, its sensor pose, every beam's endpoint, the field cell under it
        x = np.repeat(xy[:, 0], th.size)
        y = np.repeat(xy[:, 1], th.size)
        t = np.tile(th, xy.shape[0])
        mx, my, mth = hf.mount
        sx, sy, st = x + mx * np.cos(t) - my * np.sin(t), y + mx * np.sin(t) + my * np.cos(t), t + mth
        ex = sx[:, None] + z[None, :] * np.cos(st[:, None] + a[None, :])
        ey = sy[:, None] + z[None, :] * np.sin(st[:, None] + a[None, :])
        res, (h, w) = hf.grid.resolution, f.log_p.shape
        ox, oy = hf.grid.origin[0] - f.pad * res, hf.grid.origin[1] - f.pad * res
        col = np.clip(np.floor((ex - ox) / res).astype(int), 0, w - 1)
        row = np.clip(np.floor((ey - oy) / res).astype(int), 0, h - 1)
        ll = f.log_p[row, col].astype(np.float64).sum(axis=1).reshape(xy.shape[0], th.size)
        lb = self.log_bel.copy()
        lb[rc[:, 0], rc[:, 1], :] += ll
        total = _logsum(lb)
        self.log_bel = lb - total
        return total


def _logsum(a: np.ndarray) -> float:
    m = float(np.max(a))
    return m + math.log(float(np.sum(np.exp(a - m))))


def _path() -> list[np.ndarray]:
    """Poses through the free space: straight runs, turns, a turn on the spot and one long
    jump (4.5 cells), so that the belief leaves the box it started in."""
    moves = [(0.15, 0.0), (0.15, 0.2), (0.2, -0.3), (0.0, 1.1), (0.45, 0.0), (0.1, 0.4), (0.15, -0.6)]
    p = [np.array([-0.1, 1.3, 0.3])]
    for d, turn in moves:
        p.append(compose(p[-1], np.array([d, 0.0, turn])))
    return p


@pytest.mark.parametrize("start", ["pose", "global"])
def test_the_fast_path_equals_the_full_grid_float64_filter(start: str) -> None:
    grid = tiny_map()
    angles = np.linspace(-math.pi, math.pi, 36, endpoint=False)
    field = LikelihoodField.build(grid, FieldParams(sigma_hit=0.1), z_max=Z_MAX)
    hf = HistogramFilter.build(grid, field, resolution=0.1, headings=12, alpha=ALPHA, angles=angles,
                               mount=MOUNT, max_beams=24, range_min=0.05)
    ref = Reference(hf)
    path = _path()
    if start == "pose":
        std = (0.15, 0.15, 0.3)
        hf.init_pose(path[0], std)
        ref.init_pose(path[0], std)
    np.testing.assert_allclose(hf.bel, np.exp(ref.log_bel), rtol=0, atol=1e-7)
    biggest = 0.0
    for i, pose in enumerate(path):
        sensor = compose(pose, np.array(MOUNT))
        ranges = cast_exact(grid, np.full(36, sensor[0]), np.full(36, sensor[1]), sensor[2] + angles, max_range=Z_MAX)
        ranges[::7] = np.inf  # no return
        if i:
            u = odometry_controls(path[i - 1], pose)
            hf.predict(u)
            ref.predict(u)
            np.testing.assert_allclose(hf.bel, np.exp(ref.log_bel), rtol=0, atol=2e-6, err_msg=f"predict {i}")
        ll, ll_ref = hf.correct(ranges), ref.correct(ranges)
        p_ref = np.exp(ref.log_bel)
        # float32 belief: ~1e-7 of the largest probability; states under 1e-30 of the best dropped
        np.testing.assert_allclose(hf.bel, p_ref, rtol=0, atol=2e-6, err_msg=f"correct {i}")
        assert ll == pytest.approx(ll_ref, abs=1e-4), i
        mode, mean = hf.estimate()
        r, c, k = np.unravel_index(int(np.argmax(p_ref)), p_ref.shape)
        assert mode == pytest.approx([*hf._centres(np.array([r]), np.array([c]))[0], hf.heading_of()[k]]), i
        ys, xs = np.indices(p_ref.shape[:2])
        pr = p_ref.sum(axis=2)
        ref_mean = hf.grid.origin[0] + ((pr * xs).sum() + 0.5) * hf.resolution, hf.grid.origin[1] + ((pr * ys).sum() + 0.5) * hf.resolution
        assert mean[:2] == pytest.approx(ref_mean, abs=1e-5), i
        cov = hf.covariance(mean)
        assert np.all(np.isfinite(cov)) and cov[0, 0] >= 0, i
        biggest = max(biggest, float(p_ref.max()))
    # not a trivial agreement: the scans concentrated the belief (a uniform one has 1 / states)
    assert biggest > 0.05, biggest
    # and the estimate tracked the pose
    assert math.hypot(mean[0] - path[-1][0], mean[1] - path[-1][1]) < 0.2, (mean, path[-1])


def test_a_belief_outside_its_box_stays_zero_and_the_box_holds_all_of_it() -> None:
    grid = tiny_map()
    angles = np.linspace(-math.pi, math.pi, 36, endpoint=False)
    hf = HistogramFilter.build(grid, LikelihoodField.build(grid, FieldParams(), z_max=Z_MAX), resolution=0.1,
                               headings=12, alpha=ALPHA, angles=angles, mount=MOUNT)
    hf.init_pose(np.array([0.0, 1.5, 0.0]), (0.1, 0.1, 0.3))
    r0, r1, c0, c1 = hf.box()
    assert (r1 - r0) * (c1 - c0) < hf.free.size / 2  # a pose start is a small box
    for _ in range(4):
        hf.predict(np.array([0.0, 0.4, 0.0]))
    r0, r1, c0, c1 = hf.box()
    inside = np.zeros(hf.free.shape, dtype=bool)
    inside[r0:r1, c0:c1] = True
    assert hf.bel[~inside].max() == 0.0 and hf.bel[inside].sum() == pytest.approx(1.0, abs=1e-5)
    assert hf.bel[r0].any() and hf.bel[r1 - 1].any() and hf.bel[:, c0].any() and hf.bel[:, c1 - 1].any()


def test_run_histogram_reports_progress_per_scan_and_writes_the_beliefs(tmp_path: Path) -> None:
    from pipeline.stages.filter import run_histogram

    run = simulated_run(tmp_path, seed=4, steps=25)
    calls: list[tuple[int, int]] = []
    meta = run_histogram(run, init="reference", belief_every=10, update_min_d=0.05,
                         progress=lambda done, total: calls.append((done, total)))
    n = meta["counts"]["scans"]
    assert calls == [(i, n) for i in range(1, n + 1)] and n == 26
    assert sorted(p.name for p in (run / "filter" / "beliefs").iterdir()) == [
        f"belief_{i:05d}.{e}" for i in (0, 10, 20) for e in ("npy", "png")]
    t = meta["timings"]
    assert t["total_s"] >= t["filter_s"] > 0 and set(t["phases_s"]) == {"predict", "correct", "estimate"}


def test_run_filter_reports_progress_per_scan(tmp_path: Path) -> None:
    """The particle filter reports its scans as the histogram filter does: `bayeslog filter`'s bar."""
    from pipeline.filters.mcl import MclConfig
    from pipeline.stages.filter import run_filter

    run = simulated_run(tmp_path, seed=4, steps=25)
    calls: list[tuple[int, int]] = []
    meta = run_filter(run, cfg=MclConfig(max_particles=300, min_particles=100), init="reference",
                      progress=lambda done, total: calls.append((done, total)))
    n = meta["counts"]["scans"]
    assert calls == [(i, n) for i in range(1, n + 1)] and n == 26
