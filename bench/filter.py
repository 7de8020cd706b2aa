"""MCL throughput: one update at 10,000 particles x 180 beams, and a whole real log.

    one update      motion (odometry model) + likelihood field + resampling, 10,000 particles x
                    180 beams on the Wean Hall map (800 x 800 cells of 10 cm); medians of --repeat;
                    a naive numpy MCL (one array operation per line of the book's tables) beside it
    whole log       wean-hall/robotdata1.log (713 scans, 135 s) at 10,000 particles and all 180 beams,
                    as a multiple of real time
Targets: <= 4 ms an update on 2 cores; >= 30x real time on the whole log.

    python bench/filter.py [--repeat 7]
"""

from __future__ import annotations

import argparse
import math
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from pipeline.filters.mcl import Mcl, MclConfig
from pipeline.filters.resampling import low_variance_resample
from pipeline.maps.mapserver import load_cmu_map
from pipeline.motion.odometry import sample_motion_model_odometry
from pipeline.sources.base import ReadOptions
from pipeline.stages.ingest import read_log

DATA = Path(__file__).resolve().parents[2] / "shared" / "datasets" / "wean-hall"


def naive_update(mcl: Mcl, u: np.ndarray, ranges: np.ndarray, rng: np.random.Generator) -> None:
    """Table 8.2 with numpy: sample motion, weigh by the field, resample."""
    x = sample_motion_model_odometry(mcl.particles, u, mcl.cfg.alpha, rng)
    lf = mcl.likelihood_field
    g = lf.grid
    lp = x.copy()
    mx, my, mth = mcl.mount
    lp[:, 0] += np.cos(x[:, 2]) * mx - np.sin(x[:, 2]) * my
    lp[:, 1] += np.sin(x[:, 2]) * mx + np.cos(x[:, 2]) * my
    ok = np.isfinite(ranges) & (ranges < lf.z_max)
    th = lp[:, 2:3] + (mcl.angles[ok] + mth)[None, :]
    ex = lp[:, 0:1] + ranges[ok] * np.cos(th)
    ey = lp[:, 1:2] + ranges[ok] * np.sin(th)
    c = np.clip((ex - g.origin[0]) / g.resolution + lf.pad, 0, lf.log_p.shape[1] - 1).astype(np.int64)
    r = np.clip((ey - g.origin[1]) / g.resolution + lf.pad, 0, lf.log_p.shape[0] - 1).astype(np.int64)
    ll = lf.log_p[r, c].sum(axis=1)
    w = np.exp(ll - ll.max())
    mcl.particles = x[low_variance_resample(w, x.shape[0], rng)]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeat", type=int, default=7)
    ap.add_argument("--particles", type=int, default=10_000)
    args = ap.parse_args()
    n = args.particles
    grid = load_cmu_map(DATA / "wean.dat")
    loaded = read_log(DATA / "robotdata1.log", options=ReadOptions())
    s = loaded.data.scans
    assert s is not None
    cfg = MclConfig(
        min_particles=n,
        max_particles=n,
        global_particles=n,
        max_beams=180,
        resample_ess=1.0,
        update_min_d=0.0,
        update_min_a=0.0,
        sigma_hit=0.1,
        alpha=(0.05, 0.05, 0.05, 0.05),
    )
    rng = np.random.default_rng(0)
    mcl = Mcl.build(
        grid, cfg, angles=s.angles, range_max=s.range_max, range_min=s.range_min, mount=s.mount, rng=rng
    )
    mcl.init_global()
    mcl.step(s.odom[0], s.ranges[0])
    times = []
    for k in range(1, args.repeat + 1):
        mcl.last_odom = s.odom[k] - np.array([0.1, 0.0, 0.0])  # force a motion of 10 cm
        t0 = time.perf_counter()
        mcl.step(s.odom[k], s.ranges[k])
        times.append(time.perf_counter() - t0)
    ours = statistics.median(times)
    naive = []
    ranges = s.ranges[1].astype(np.float64)
    for _ in range(max(3, args.repeat // 2)):
        t0 = time.perf_counter()
        naive_update(mcl, np.array([0.0, 0.1, 0.0]), ranges, rng)
        naive.append(time.perf_counter() - t0)
    naive_t = statistics.median(naive)
    print(
        f"one MCL update, {n} particles x 180 beams: {ours * 1e3:.2f} ms (target <= 4); naive numpy {naive_t * 1e3:.1f} ms, x{naive_t / ours:.1f}"
    )

    # The whole log: every scan at n particles, all beams, nav2's update thresholds.
    with tempfile.TemporaryDirectory() as d:
        from pipeline.stages.filter import run_filter
        from pipeline.stages.ingest import ingest
        from pipeline.stages.map import load_into_run

        run = Path(d) / "run"
        ingest(DATA / "robotdata1.log", run)
        load_into_run(DATA / "wean.dat", run)
        whole = MclConfig(
            min_particles=n,
            max_particles=n,
            global_particles=n,
            max_beams=180,
            sigma_hit=0.1,
            alpha=(0.05, 0.05, 0.05, 0.05),
        )
        t0 = time.perf_counter()
        meta = run_filter(run, cfg=whole, init="global", every=1000)
        wall = time.perf_counter() - t0
    duration = float(s.t[-1] - s.t[0])
    print(
        f"whole robotdata1.log ({len(s)} scans, {duration:.0f} s of data, {meta['counts']['updates']} updates) at {n} particles: "
        f"{wall:.2f} s, {duration / wall:.0f}x real time (target >= 30)"
    )
    _ = math


if __name__ == "__main__":
    main()
