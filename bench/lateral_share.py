"""How sideways each shared log's odometry drives: what `motion.robot_model_type = auto` reads.

    python bench/lateral_share.py [--data DIR]

Prints, per log, the share of the odometry's travel driven 30 degrees or more off the step's
mean heading (`pipeline.motion.omni.lateral_share` over steps of at least 5 cm) and the model
`auto` takes (omni above `LATERAL_SHARE_OMNI`), and the same for a simulated holonomic base and
a simulated differential one beside them.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

DATA = Path(__file__).resolve().parents[2] / "shared" / "datasets"
LOGS = [
    "mit-csail/mit-csail.clf", "mit-csail/csail.log", "wean-hall/robotdata1.log", "wean-hall/robotdata3.log",
    "intel/intel.gfs.log", "turtlebot4-mac/bags/macfirst_floor_take_2", "mines-rover/exp1.dat",
    "radish-corrected/aces-corrected.log.gz", "radish-corrected/csail-corrected.log.gz",
    "radish-corrected/freiburg-079-corrected.log.gz", "radish-corrected/intel-corrected.log.gz",
]


def main() -> int:
    from pipeline.maps.mapserver import load_map
    from pipeline.motion.omni import LATERAL_SHARE_OMNI, lateral_share, odometry_steps
    from pipeline.simulate import simulate_scenario
    from pipeline.sources.base import ReadOptions
    from pipeline.stages.ingest import read_log
    from pipeline.stages.simulate import OFFICE_MAP

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data", type=Path, default=DATA)
    a = ap.parse_args()

    def line(name: str, odom: np.ndarray) -> None:
        steps = odometry_steps(odom)
        share = lateral_share(steps)
        print(f"{name:<50} {share:6.3f}  {len(steps):6d} steps  -> {'omni' if share > LATERAL_SHARE_OMNI else 'differential'}")

    for rel in LOGS:
        path = a.data / rel
        if not path.exists():
            print(f"{rel:<50} missing")
            continue
        data = read_log(path, options=ReadOptions()).data
        if data.scans is not None:
            line(rel, data.scans.odom)
    grid = load_map(OFFICE_MAP)
    for robot in ("differential", "omni"):
        for seed in (1, 2):
            sim = simulate_scenario(grid, np.random.default_rng(seed), steps=300, robot=robot)
            line(f"simulated {robot} (office, seed {seed})", sim.log.scans.odom)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
