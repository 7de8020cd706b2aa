"""MCL throughput: one update at 10,000 particles x 180 beams, and a whole real log.

    one update      motion (odometry model) + likelihood field + resampling, 10,000 particles x
                    180 beams on the Wean Hall map (800 x 800 cells of 10 cm); medians of --repeat;
                    a naive numpy MCL (one array operation per line of the book's tables) beside it
    whole log       wean-hall/robotdata1.log (713 scans, 135 s) at 10,000 particles and all 180 beams,
                    as a multiple of real time
    baseline        the same update (from a global start, and tracking from a pose) with this checkout's
                    code and with the code at --against (default e287ed4, where issue 11 was measured),
                    each in its own process, alternating, medians over the rounds
Targets: <= 4 ms an update on 2 cores; >= 30x real time on the whole log; issue 11: an update no
slower than the code at e287ed4 measured beside it.

    python bench/filter.py [--repeat 7] [--against COMMIT] [--rounds 3]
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

import numpy as np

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


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeat", type=int, default=7)
    ap.add_argument("--particles", type=int, default=10_000)
    ap.add_argument("--against", default="e287ed4", help="the commit whose update time is measured beside ours")
    ap.add_argument("--rounds", type=int, default=3)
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
