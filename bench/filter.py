"""MCL throughput: one update at 10,000 particles x 180 beams, and a whole real log.

    one update      motion (odometry model) + likelihood field + resampling, 10,000 particles x
                    180 beams on the Wean Hall map (800 x 800 cells of 10 cm); medians of --repeat;
                    a naive numpy MCL (one array operation per line of the book's tables) beside it
    whole log       wean-hall/robotdata1.log (713 scans, 135 s) at 10,000 particles and all 180 beams,
                    as a multiple of real time
    field kernel    LikelihoodField.log_likelihood at 10,000 poses x 180 beams (spread over the map after a
                    global start's first updates, and a tracked cluster) beside a one-pass numba kernel of
                    the same sums (the kernel before 0484c47), which must give the same floats
    where it goes   with --phases: one update from a global start, the median milliseconds of each of the
                    engine's methods over --repeat updates (each method timed around its calls; nested
                    calls count in both)
    baseline        the same update (from a global start, and tracking from a pose) with this checkout's
                    code and with the code at --against (default e287ed4, where issue 11 was measured),
                    each in its own process, alternating, medians over the rounds
Targets: <= 4 ms an update on 2 cores; >= 30x real time on the whole log; issue 11: an update no
slower than the code at e287ed4 measured beside it.

    python bench/filter.py [--repeat 7] [--against COMMIT] [--rounds 3] [--phases]
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
from numba import njit, prange

from pipeline.filters.mcl import Mcl, MclConfig
from pipeline.filters.resampling import low_variance_resample
from pipeline.maps.mapserver import load_cmu_map
from pipeline.motion.odometry import sample_motion_model_odometry
from pipeline.sensors.params import FieldParams
from pipeline.sources.base import ReadOptions
from pipeline.stages.ingest import read_log

DATA = Path(__file__).resolve().parents[2] / "shared" / "datasets" / "wean-hall"
ROOT = Path(__file__).resolve().parents[1]

#: One update's median [ms] at N particles x 180 beams on Wean Hall, with the ``pipeline`` package of
#: the tree ROOT_DIR (argv[1]); only the engine API both trees share.
TIMER = """
import json, statistics, sys, time
sys.path.insert(0, sys.argv[1])
import numpy as np
from pipeline.filters.mcl import Mcl, MclConfig
from pipeline.maps.mapserver import load_cmu_map
from pipeline.sources.base import ReadOptions
from pipeline.stages.ingest import read_log
data, n, repeat = sys.argv[2], int(sys.argv[3]), int(sys.argv[4])
grid = load_cmu_map(__import__("pathlib").Path(data) / "wean.dat")
s = read_log(__import__("pathlib").Path(data) / "robotdata1.log", options=ReadOptions()).data.scans
import dataclasses
if "field" in {f.name for f in dataclasses.fields(MclConfig)}:  # the field's mixture one key since 2026-12-21
    from pipeline.sensors.params import FieldParams
    sensor = {"field": FieldParams(sigma_hit=0.1)}
else:
    sensor = {"sigma_hit": 0.1}
cfg = MclConfig(min_particles=n, max_particles=n, global_particles=n, max_beams=180, resample_ess=1.0,
                update_min_d=0.0, update_min_a=0.0, alpha=(0.05, 0.05, 0.05, 0.05), **sensor)
out = {}
for start in ("global", "pose"):
    mcl = Mcl.build(grid, cfg, angles=s.angles, range_max=s.range_max, range_min=s.range_min, mount=s.mount,
                    rng=np.random.default_rng(0))
    if start == "global":
        mcl.init_global()
    else:
        mcl.init_pose(np.array([38.0, 42.0, 1.57]))
    mcl.step(s.odom[0], s.ranges[0])
    times = []
    for k in range(1, repeat + 1):
        mcl.last_odom = s.odom[k] - np.array([0.1, 0.0, 0.0])
        t0 = time.perf_counter()
        mcl.step(s.odom[k], s.ranges[k])
        times.append(time.perf_counter() - t0)
    out[start] = 1e3 * statistics.median(times)
print(json.dumps(out))
"""


def baseline(commit: str, n: int, repeat: int, rounds: int) -> tuple[dict[str, float], dict[str, float]]:
    """Median update times [ms] (global start, tracking) of this checkout and of ``commit``, each
    timed in a fresh process (its numba kernels compiled there), alternating over ``rounds``."""
    with tempfile.TemporaryDirectory() as d:
        old = Path(d) / "old"
        old.mkdir()
        tar = subprocess.run(["git", "-C", str(ROOT), "archive", commit, "pipeline"], check=True, capture_output=True)
        subprocess.run(["tar", "-x", "-C", str(old)], input=tar.stdout, check=True)
        got: dict[str, list[dict[str, float]]] = {"ours": [], "old": []}
        for _ in range(rounds):
            for who, root in (("ours", ROOT), ("old", old)):
                r = subprocess.run([sys.executable, "-c", TIMER, str(root), str(DATA), str(n), str(repeat)],
                                   check=True, capture_output=True, text=True)
                got[who].append(json.loads(r.stdout.strip().splitlines()[-1]))
    med = {w: {k: statistics.median(x[k] for x in v) for k in ("global", "pose")} for w, v in got.items()}
    return med["ours"], med["old"]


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


@njit(parallel=True, fastmath=True)
def one_pass_field(log_p, poses, r, a, mx, my, mth, ox, oy, oyaw, inv_res, out):
    """The reference: each pose's beams looked up and summed in one loop."""
    h, w = log_p.shape
    co, so = math.cos(-oyaw), math.sin(-oyaw)
    n = r.shape[0]
    ex, ey = np.empty(n), np.empty(n)
    for k in range(n):
        ex[k] = (r[k] * math.cos(a[k] + mth) + mx) * inv_res
        ey[k] = (r[k] * math.sin(a[k] + mth) + my) * inv_res
    for i in prange(poses.shape[0]):
        dx, dy = poses[i, 0] - ox, poses[i, 1] - oy
        gx0, gy0 = (co * dx - so * dy) * inv_res, (so * dx + co * dy) * inv_res
        c, s = math.cos(poses[i, 2] - oyaw), math.sin(poses[i, 2] - oyaw)
        total = 0.0
        for k in range(n):
            ix = min(max(int(gx0 + c * ex[k] - s * ey[k]), 0), w - 1)
            iy = min(max(int(gy0 + s * ex[k] + c * ey[k]), 0), h - 1)
            total += log_p[iy, ix]
        out[i] = total


def field_kernel_ratio(mcl: Mcl, ranges: np.ndarray, repeat: int) -> tuple[float, float]:
    """Median ms of the field's log-likelihood of ``mcl``'s particles, and of the one-pass reference."""
    lf = mcl.likelihood_field
    z = np.asarray(ranges, dtype=np.float64)
    args = lf._kernel_args(mcl.particles, z, mcl.angles, mount=mcl.mount, range_min=mcl.range_min)
    ref = np.empty(mcl.particles.shape[0])
    one_pass_field(lf.log_p, *args, ref)
    ours = lf.log_likelihood(mcl.particles, z, mcl.angles, mount=mcl.mount, range_min=mcl.range_min)
    assert np.array_equal(ours, ref), "the field's kernel and the one-pass reference differ"
    t_ours, t_ref = [], []
    for _ in range(max(repeat, 20)):
        t0 = time.perf_counter()
        lf.log_likelihood(mcl.particles, z, mcl.angles, mount=mcl.mount, range_min=mcl.range_min)
        t_ours.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        one_pass_field(lf.log_p, *args, ref)
        t_ref.append(time.perf_counter() - t0)
    return 1e3 * statistics.median(t_ours), 1e3 * statistics.median(t_ref)


def update_phases(mcl: Mcl, s: Any, repeat: int) -> dict[str, float]:
    """Median ms a global-start update spends in each of the engine's methods (timed around each
    call of ``mcl``'s class, restored after)."""
    names = ["_move", "_measurement", "_resample", "estimate", "_weigh_others", "_endpoint_cells", "_lost",
             "_refit", "_refit_noise", "_record", "_mixture_proposal"]
    spent: dict[str, float] = {}
    saved = {n: getattr(Mcl, n) for n in names}

    def timed(name: str, f: Any) -> Any:
        def g(*a: Any, **k: Any) -> Any:
            t0 = time.perf_counter()
            try:
                return f(*a, **k)
            finally:
                spent[name] = spent.get(name, 0.0) + time.perf_counter() - t0
        return g

    rows: list[dict[str, float]] = []
    try:
        for n in names:
            setattr(Mcl, n, timed(n, saved[n]))
        for k in range(1, repeat + 1):
            mcl.last_odom = s.odom[k] - np.array([0.1, 0.0, 0.0])
            spent.clear()
            t0 = time.perf_counter()
            mcl.step(s.odom[k], s.ranges[k])
            rows.append({**spent, "the whole update": time.perf_counter() - t0})
    finally:
        for n in names:
            setattr(Mcl, n, saved[n])
    keys = {k for r in rows for k in r}
    return {k: 1e3 * statistics.median(r.get(k, 0.0) for r in rows) for k in keys}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeat", type=int, default=7)
    ap.add_argument("--particles", type=int, default=10_000)
    ap.add_argument("--against", default="e287ed4", help="the commit whose update time is measured beside ours")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--phases", action="store_true", help="print where a global-start update's time goes")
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
        field=FieldParams(sigma_hit=0.1),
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
    spread = field_kernel_ratio(mcl, s.ranges[args.repeat + 1], args.repeat)
    tracked = Mcl.build(grid, cfg, angles=s.angles, range_max=s.range_max, range_min=s.range_min, mount=s.mount,
                        rng=np.random.default_rng(1))
    tracked.init_pose(np.array([38.0, 42.0, 1.57]))
    cluster = field_kernel_ratio(tracked, s.ranges[0], args.repeat)
    for what, (ours_k, ref_k) in (("spread over the map", spread), ("a tracked cluster", cluster)):
        print(f"field kernel, {n} poses x 180 beams, {what}: {ours_k:.2f} ms; a one-pass kernel of the same "
              f"sums {ref_k:.2f} ms, x{ref_k / ours_k:.2f}")
    if args.phases:
        phases = update_phases(mcl, s, max(args.repeat, 15))
        print("one update from a global start, median ms by method (nested calls count in both):")
        for name, ms in sorted(phases.items(), key=lambda kv: -kv[1]):
            if ms >= 0.005:
                print(f"    {name:20s} {ms:7.2f}")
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
            field=FieldParams(sigma_hit=0.1),
            alpha=(0.05, 0.05, 0.05, 0.05),
        )
        # and without the mixture proposal (filter.proposal_ess = 0), alternating, medians
        walls: dict[float, list[float]] = {whole.proposal_ess: [], 0.0: []}
        metas: dict[float, dict] = {}
        for _ in range(args.rounds):
            for share in walls:
                t0 = time.perf_counter()
                metas[share] = run_filter(run, cfg=replace(whole, proposal_ess=share), init="global", every=1000)
                walls[share].append(time.perf_counter() - t0)
        wall, plain = (statistics.median(walls[k]) for k in walls)
        meta = metas[whole.proposal_ess]
    duration = float(s.t[-1] - s.t[0])
    print(
        f"whole robotdata1.log ({len(s)} scans, {duration:.0f} s of data, {meta['counts']['updates']} updates) at {n} particles: "
        f"{wall:.2f} s, {duration / wall:.0f}x real time (target >= 30); without the mixture proposal "
        f"({meta['counts']['proposal_updates']} updates drew from it) {plain:.2f} s, x{plain / wall:.2f}; of the "
        f"last run, the pass from the end (filter.reverse_pass) {meta['timings']['phases_s'].get('reverse', 0.0):.2f} s"
    )
    ours_b, old_b = baseline(args.against, n, args.repeat, args.rounds)
    for k, what in (("global", "from a global start"), ("pose", "tracking")):
        print(f"one update {what}, {n} particles x 180 beams: {ours_b[k]:.2f} ms; the code at {args.against} "
              f"{old_b[k]:.2f} ms beside it, x{old_b[k] / ours_b[k]:.2f} (target >= 1)")
    _ = math


if __name__ == "__main__":
    main()
