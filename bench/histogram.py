"""Histogram localization on MIT CSAIL raw (issue 16): wall time and peak RSS of the CLI.

    mit-csail.clf (raw odometry, 1,988 scans) on the map built from csail.log's corrected poses,
    `bayeslog filter RUN --method histogram --resolution 0.2 --headings 36 --init reference
    --reference csail.log`, each run in its own process; the median wall time of --repeat runs
    and the largest peak RSS of them. --scans N: the log's first N scans only (to time older, slower
    code by extrapolation per update). Target: <= 60 s, peak RSS < 1 GB.

    python bench/histogram.py [--repeat 3] [--scans N] [--out DIR] [--init reference|global]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT.parent / "shared" / "datasets" / "mit-csail"


#: `bayeslog ARGS...` in this process, then its peak RSS (Linux: kB) into the file argv[1].
PEAK = """
import resource, runpy, sys
peak, sys.argv = sys.argv[1], ["bayeslog", *sys.argv[2:]]
try:
    runpy.run_module("cli.main", run_name="__main__")
finally:
    open(peak, "w").write(str(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss))
"""


def prepare(out: Path, scans: int | None) -> Path:
    """OUT/clf: the raw log (its first ``scans`` scans) ingested, with the map built from csail.log."""
    from pipeline.stages.ingest import ingest
    from pipeline.stages.map import load_into_run
    from pipeline.stages.scenarios import csail_map

    yaml = csail_map(DATA / "csail.log", out / "csail-map")
    log = DATA / "mit-csail.clf"
    if scans is not None:
        kept, n = [], 0
        for line in log.read_text().splitlines(keepends=True):
            n += line.startswith("FLASER")
            if n <= scans:
                kept.append(line)
        log = out / f"mit-csail-{scans}.clf"
        log.write_text("".join(kept))
    run = out / (f"clf-{scans}" if scans is not None else "clf")
    if not (run / "map" / "map.yaml").exists():
        ingest(log, run)
        load_into_run(yaml, run)
    return run


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--scans", type=int, default=None)
    ap.add_argument("--init", default="reference", choices=["reference", "global"])
    ap.add_argument("--out", type=Path, default=None)
    ap.add_argument("--prepare-only", action="store_true", help=argparse.SUPPRESS)
    a = ap.parse_args()
    out = a.out or Path(tempfile.mkdtemp(prefix="bench-histogram-"))
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    if a.prepare_only:
        print(prepare(out, a.scans))
        return
    # Prepared in a child: a child's peak RSS counts the parent's if the parent is large (Linux
    # carries the pre-exec image's high-water mark over exec), so this process stays small.
    prep = [sys.executable, __file__, "--prepare-only", "--out", str(out)]
    prep += ["--scans", str(a.scans)] if a.scans is not None else []
    run = Path(subprocess.run(prep, check=True, env=env, capture_output=True, text=True).stdout.strip())
    cmd = [sys.executable, "-c", PEAK, str(out / "peak_kb"), "filter", str(run), "--method", "histogram", "--resolution", "0.2",
           "--headings", "36", "--init", a.init, "--quiet"]
    if a.init == "reference":
        cmd += ["--reference", str(DATA / "csail.log")]
    walls, peaks = [], []
    for _ in range(a.repeat):
        t = time.perf_counter()
        subprocess.run(cmd, check=True, env=env, cwd=ROOT, stdout=subprocess.DEVNULL)
        walls.append(time.perf_counter() - t)
        peaks.append(int((out / "peak_kb").read_text()) / 1024)
    rss_mb = max(peaks)
    meta = json.loads((run / "filter" / "meta.json").read_text())
    n = meta["counts"]["updates"]
    print(f"histogram filter, MIT CSAIL raw{f' (first {a.scans} scans)' if a.scans else ''}, init {a.init}: "
          f"{meta['counts']['scans']} scans, {n} updates")
    print(f"  wall {statistics.median(walls):.1f} s (median of {a.repeat}: {', '.join(f'{w:.1f}' for w in walls)}); "
          f"stage {meta['timings']['total_s']:.2f} s, {meta['timings'].get('per_update_ms', float('nan')):.2f} ms an update "
          f"(last run); peak RSS {rss_mb:.0f} MB (the largest of {a.repeat})")
    print(f"  phases (last run): {json.dumps(meta['timings'].get('phases_s', {}))}")
    ok = statistics.median(walls) <= 60 and rss_mb < 1024
    print(f"  target <= 60 s and < 1 GB: {'met' if ok else 'NOT met'}")


if __name__ == "__main__":
    main()
