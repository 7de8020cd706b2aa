"""Writing a review against filtering the same log: wean-hall/robotdata1.log filtered with
10,000 particles (global localization, the README's Wean Hall settings), reviewed with 2,000
particles shown per kept step, with and without the scan likelihood layer (review.likelihood).
Target (issue 13): the review with the layer takes at most half the filter's time; the layer is
on by default only while it does.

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
        filter_s: list[float] = []
        review_s: dict[bool, list[float]] = {True: [], False: []}
        size: dict[bool, int] = {}
        steps = 0
        for _ in range(args.repeat):
            r = runner.invoke(app, ["filter", str(run), *FILTER])
            assert r.exit_code == 0, r.output
            filter_s.append(json.loads((run / "filter" / "meta.json").read_text())["timings"]["total_s"])
            for layer in (False, True):
                t0 = time.perf_counter()
                info = write_review(run, run / "review.rrd", max_particles=2000, likelihood=layer)
                review_s[layer].append(time.perf_counter() - t0)
                size[layer] = info["bytes"]
                steps = info["counts"].get("likelihood_steps", steps)
    f = statistics.median(filter_s)
    off, on = statistics.median(review_s[False]), statistics.median(review_s[True])
    print(f"filter   robotdata1.log, 10,000 particles: median {f:.2f} s of {args.repeat} {_runs(filter_s)}")
    print(f"review   without the likelihood layer: median {off:.2f} s {_runs(review_s[False])}, {size[False] / 1e6:.1f} MB")
    print(f"review   with it ({steps} kept steps):   median {on:.2f} s {_runs(review_s[True])}, {size[True] / 1e6:.1f} MB")
    print(f"ratio    review / filter = {off / f:.2f} without, {on / f:.2f} with (target <= 0.5 with)")


def _runs(values: list[float]) -> str:
    return "(" + ", ".join(f"{v:.2f}" for v in values) + ")"


if __name__ == "__main__":
    main()
