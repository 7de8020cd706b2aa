"""MCL accuracy on simulated logs of the project's office map, over many seeds.

    tracking   from the reference pose: translation and heading RMSE per seed
    global     uniform start: the first scan from which the error stays under 0.3 m and 10 deg
Targets: tracking RMSE <= 0.05 m and <= 1 deg; global localization converged within 30 scans and
staying converged in >= 19 of 20 seeds.

    python bench/accuracy.py [--seeds 20]
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq

from pipeline.filters.mcl import MclConfig
from pipeline.geometry import interpolate_poses, wrap_angle
from pipeline.maps.mapserver import load_map
from pipeline.sensors.params import FieldParams
from pipeline.simulate import simulate_log
from pipeline.stages.convert import write_log
from pipeline.stages.filter import run_filter
from pipeline.stages.ingest import ingest
from pipeline.stages.simulate import OFFICE_MAP
from pipeline.store import load_ingest

ALPHA = (0.1, 0.05, 0.05, 0.01)
TRACKING = MclConfig(
    max_particles=3000, alpha=ALPHA, update_min_d=0.05, update_min_a=0.05, field=FieldParams(sigma_hit=0.1), max_beams=120
)
GLOBAL = MclConfig(
    max_particles=5000,
    global_particles=300_000,
    alpha=ALPHA,
    field=FieldParams(sigma_hit=0.1),
    max_beams=120,
    update_min_d=0.1,
    update_min_a=0.1,
)


def errors(run: Path) -> tuple[np.ndarray, np.ndarray]:
    ref = load_ingest(run).reference
    assert ref is not None
    t = pq.read_table(run / "filter" / "trajectory.parquet")
    tt = t.column("t").to_numpy()
    r, _ = interpolate_poses(ref.t, ref.xyt, tt)
    e = np.hypot(t.column("x").to_numpy() - r[:, 0], t.column("y").to_numpy() - r[:, 1])
    h = np.degrees(np.abs(wrap_angle(t.column("theta").to_numpy() - r[:, 2])))
    return e, h


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=int, default=20)
    args = ap.parse_args()
    grid = load_map(OFFICE_MAP)
    rmse, hrmse, converged = [], [], 0
    for seed in range(args.seeds):
        with tempfile.TemporaryDirectory() as d:
            tmp = Path(d)
            log = simulate_log(
                grid, np.random.default_rng(100 + seed), steps=300, alpha=(0.05, 0.01, 0.02, 0.002)
            )
            write_log(log, tmp / "s.mcap", "mcap")
            ingest(tmp / "s.mcap", tmp / "run")
            run_filter(tmp / "run", cfg=TRACKING, init="reference", seed=seed)
            e, h = errors(tmp / "run")
            rmse.append(float(np.sqrt(np.mean(e**2))))
            hrmse.append(float(np.sqrt(np.mean(h**2))))
            run_filter(tmp / "run", cfg=GLOBAL, init="global", seed=seed)
            e, h = errors(tmp / "run")
            ok = (e < 0.3) & (h < 10)
            first = int(np.argmax(ok)) if ok.any() else None
            if first is not None and first <= 30 and ok[first:].all():
                converged += 1
    print(
        f"tracking, {args.seeds} seeds: translation RMSE median {np.median(rmse):.3f} m, max {max(rmse):.3f} (target <= 0.05)"
    )
    print(
        f"tracking, {args.seeds} seeds: heading RMSE median {np.median(hrmse):.2f} deg, max {max(hrmse):.2f} (target <= 1)"
    )
    print(
        f"global localization: converged within 30 scans and stayed in {converged} of {args.seeds} seeds (target >= 19 of 20)"
    )


if __name__ == "__main__":
    main()
