"""Write the hard simulated logs of issue 11 into a folder, for given seeds: the symmetric
corridor and twin rooms (the one feature reached late), the office with a kidnapping at
mid-log, the office with reverse driving, the office with 0.2 m range noise and z_rand 0.2,
a log on the MIT CSAIL map built from csail.log and one on Wean Hall's map (wean.dat). Each log
has its LOG.truth.json (what happened, at which steps); logs already there are kept.

    python bench/scenarios.py [-o hard-logs] [--seeds 0,1,2] [--steps 600] [--csail PATH] [--wean PATH]
"""

from __future__ import annotations

import argparse
from pathlib import Path

from pipeline.stages.scenarios import write_hard_logs

CSAIL = Path(__file__).resolve().parents[2] / "shared" / "datasets" / "mit-csail" / "csail.log"
WEAN = Path(__file__).resolve().parents[2] / "shared" / "datasets" / "wean-hall" / "wean.dat"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("-o", "--out", type=Path, default=Path("hard-logs"))
    ap.add_argument("--seeds", default="0", help="comma-separated seeds")
    ap.add_argument("--steps", type=int, default=600)
    ap.add_argument("--csail", type=Path, default=CSAIL, help="csail.log (left out if missing)")
    ap.add_argument("--wean", type=Path, default=WEAN, help="wean.dat (left out if missing)")
    args = ap.parse_args()
    seeds = [int(s) for s in args.seeds.split(",")]
    csail = args.csail if args.csail.exists() else None
    if csail is None:
        print(f"({args.csail} not found: no CSAIL log)")
    wean = args.wean if args.wean.exists() else None
    if wean is None:
        print(f"({args.wean} not found: no Wean Hall log)")
    for r in write_hard_logs(args.out, seeds, steps=args.steps, csail_log=csail, wean_map=wean):
        print(f"{r['file']}  map {r['map']}  {r['steps']} steps  {r['hard']}")


if __name__ == "__main__":
    main()
