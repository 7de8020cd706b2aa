"""Writing a review against filtering the same log: wean-hall/robotdata1.log filtered with
10,000 particles (global localization, the README's Wean Hall settings), reviewed with 2,000
particles shown per kept step. Target: the review takes less time than the filter.

    python bench/review.py [--repeat 3]

Both figures are in-process (no interpreter start-up); the filter's is its meta.json total."""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import time
from pathlib import Path

from typer.testing import CliRunner

from cli.main import app
from pipeline.stages.review import write_review

DATA = Path(__file__).resolve().parents[2] / "shared" / "datasets" / "wean-hall"
FILTER = [
    "--init", "global", "--global-init", "beam", "--global-particles", "300000",
    "--max-particles", "10000", "--min-particles", "10000", "--sigma-hit", "0.1", "--max-beams", "180",
    "--alpha", "0.1,0.05,0.05,0.01", "--update-min-d", "0.05", "--update-min-a", "0.05", "--seed", "1",
]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    runner = CliRunner()
    with tempfile.TemporaryDirectory() as tmp:
        run = Path(tmp) / "run"
        assert runner.invoke(app, ["ingest", str(DATA / "robotdata1.log"), "-o", str(run), "-q"]).exit_code == 0
        assert runner.invoke(app, ["map", "load", str(DATA / "wean.dat"), str(run)]).exit_code == 0
        filter_s, review_s, size = [], [], 0
        for _ in range(args.repeat):
            r = runner.invoke(app, ["filter", str(run), *FILTER])
            assert r.exit_code == 0, r.output
            filter_s.append(json.loads((run / "filter" / "meta.json").read_text())["timings"]["total_s"])
            t0 = time.perf_counter()
            info = write_review(run, run / "review.rrd", max_particles=2000)
            review_s.append(time.perf_counter() - t0)
            size = info["bytes"]
    f, rv = statistics.median(filter_s), statistics.median(review_s)
    print(f"filter   robotdata1.log, 10,000 particles: median {f:.2f} s of {args.repeat}")
    print(f"review   2,000 particles shown a kept step: median {rv:.2f} s, {size / 1e6:.1f} MB")
    print(f"ratio    review / filter = {rv / f:.2f} (target < 1)")


if __name__ == "__main__":
    main()
