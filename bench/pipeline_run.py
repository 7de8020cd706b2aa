"""Where `bayeslog run` spends its time: stage by stage, phase by phase, beside the kernel limits.

Each log goes through `run_pipeline` (what `bayeslog run LOG -o RUN` does) ``--rounds`` times, every
stage forced, in this one process; the seconds are medians over the rounds (the first round also
compiles the numba kernels: its total is printed apart). The phases are every stage's
``timings.phases_s`` (RUN/<stage>/meta.json). For a phase bound by one kernel (``timings.work``:
pipeline/timing.py) the line says how many of its operations it did and at what rate, beside that
kernel's limit measured in the same process on the same map:

    gather  numpy fancy-index gather of float32 from an array the size of the run's likelihood field
            (the map padded as LikelihoodField pads it), random cells, per element
    rng     numpy Generator standard_normal draws per second (the motion kernels draw their normals
            in numba, by a ziggurat of their own)
    ray     the project's RayCaster.cast_scan on the run's map at the log's range limit, particle-style
            rays (1,000 poses near a free cell x 100 beams), as bench/sensors.py measures it

Logs: ``demo`` (the log `bayeslog demo` simulates, with its settings: pipeline.stages.demo) and the
shared logs bench/localization.py knows (its specs: log, map, config), e.g. turtlebot4-mac, aces,
mit-csail-tracking, wean-hall-1. The review stage is on (it is a stage of the run).

    python bench/pipeline_run.py [--logs demo,turtlebot4-mac] [--rounds 3] [--data DIR] [--out DIR]
                             [--demo-steps 300]
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

# Not named bench/pipeline.py: this folder is first on every bench script's path, and a
# pipeline.py in it would stand in for the package.
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from localization import DATA, specs  # the shared logs, as that bench runs them

DEFAULT_LOGS = "demo,turtlebot4-mac"


# --- kernel limits ----------------------------------------------------------------------------------


def best_rate(fn: Any, n: int, repeat: int = 5) -> float:
    """Operations per second of ``fn`` (doing ``n``), the best of ``repeat`` after one warm-up call:
    a limit is what the machine can do, not what it did under the other helper's load."""
    fn()
    best = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return n / best


def kernel_limits(run: Path) -> dict[str, float]:
    """The three kernels' rates (per second) on the run's map."""
    from pipeline.maps.grid import cell_centres, free_mask
    from pipeline.maps.raycast import RayCaster
    from pipeline.sensors.likelihood_field import LikelihoodField
    from pipeline.sensors.params import FieldParams
    from pipeline.stages.map import run_map
    from pipeline.store import read_meta

    grid = run_map(run)
    laser = read_meta(run, "ingest").get("laser") or {}
    range_max = float(laser.get("range_max") or 10.0)
    rng = np.random.default_rng(0)
    lf = LikelihoodField.build(grid, FieldParams(), z_max=range_max)
    field = rng.random(lf.log_p.shape, dtype=np.float32).reshape(-1)
    n_gather = 4_000_000
    idx = rng.integers(0, field.shape[0], n_gather)
    out = np.empty(n_gather, dtype=np.float32)
    gather = best_rate(lambda: np.take(field, idx, out=out), n_gather)
    gen = np.random.default_rng(1)
    draws = np.empty(4_000_000)
    normal = best_rate(lambda: gen.standard_normal(out=draws), draws.shape[0])
    rc = RayCaster.build(grid)
    free = np.argwhere(free_mask(grid))
    c = free[rng.integers(len(free))]
    centre = cell_centres(grid, c[0], c[1])
    poses = np.column_stack([centre[0] + rng.normal(0, 0.3, 1000), centre[1] + rng.normal(0, 0.3, 1000),
                             rng.uniform(-np.pi, np.pi, 1000)])
    beams = np.linspace(-np.pi, np.pi, 100, endpoint=False)
    ray = best_rate(lambda: rc.cast_scan(poses, beams, max_range=range_max), poses.shape[0] * beams.shape[0])
    return {"gather": gather, "rng": normal, "ray": ray, "field_cells": float(field.shape[0]),
            "range_max": range_max}


# --- runs -------------------------------------------------------------------------------------------


def log_specs(names: list[str], data: Path, out: Path, demo_steps: int) -> tuple[list[dict[str, Any]], dict[str, str]]:
    """What to run per name: log, map, --set items (the demo simulated here; the others as
    bench/localization.py prepares them)."""
    from pipeline.stages.demo import SETTINGS, TRUTH
    from pipeline.stages.simulate import OFFICE_MAP, simulate

    out_specs: list[dict[str, Any]] = []
    if "demo" in names:
        log = out / "demo" / "office.mcap"
        if not log.exists():
            log.parent.mkdir(parents=True, exist_ok=True)
            simulate(OFFICE_MAP, log, seed=0, steps=demo_steps, overrides=TRUTH, sidecars=False)
        out_specs.append({"name": "demo", "log": str(log), "map": str(OFFICE_MAP), "sets": list(SETTINGS)})
    shared = [n for n in names if n != "demo"]
    got, failed = specs(shared, data, out) if shared else ([], {})
    for s in got:
        out_specs.append({"name": s["name"], "log": s["log"], "map": s["map"], "sets": s["sets"]})
    order = {n: i for i, n in enumerate(names)}
    return sorted(out_specs, key=lambda s: order[s["name"]]), failed


def one_round(spec: dict[str, Any], run: Path) -> dict[str, Any]:
    """One forced `bayeslog run`: the seconds of each stage as run saw them, and each stage's timings."""
    from pipeline.config import user_layers
    from pipeline.stages.run import RAN, run_pipeline

    user = user_layers(None, spec["sets"])
    t0 = time.perf_counter()
    summary = run_pipeline(Path(spec["log"]), run, user=user, map_path=Path(spec["map"]) if spec["map"] else None,
                           force=True)
    wall = time.perf_counter() - t0
    stages = {}
    for st in summary["stages"]:
        if st["status"] != RAN:
            continue
        meta = json.loads((run / st["stage"] / "meta.json").read_text())
        stages[st["stage"]] = {"seconds": st["seconds"], "timings": meta.get("timings") or {}}
    return {"wall": wall, "stages": stages}


def med(values: list[float]) -> float:
    return float(statistics.median(values)) if values else float("nan")


def si(x: float) -> str:
    """3 significant figures with a k / M / G suffix."""
    for div, unit in ((1e9, "G"), (1e6, "M"), (1e3, "k")):
        if abs(x) >= div:
            return f"{x / div:.3g}{unit}"
    return f"{x:.3g}"


NAMES = {"gather": "gathers", "rng": "normal draws", "ray": "rays"}


def report(name: str, rounds: list[dict[str, Any]], limits: dict[str, float]) -> list[str]:
    """The table of one log: a line per stage, then a line per phase."""
    lines = [f"## {name}: median of {len(rounds)} rounds; `bayeslog run` {med([r['wall'] for r in rounds]):.2f} s "
             f"(first round {rounds[0]['wall']:.2f} s: it also compiles the numba kernels)",
             f"limits on this map ({si(limits['field_cells'])} cells in the field, range_max {limits['range_max']:g} m): "
             f"gather {si(limits['gather'])}/s, normal draws {si(limits['rng'])}/s, rays {si(limits['ray'])}/s",
             "",
             f"{'stage / phase':28s} {'seconds':>9s} {'share':>6s}  work",
             "-" * 100]
    total = med([sum(s["seconds"] for s in r["stages"].values()) for r in rounds])
    for stage in rounds[0]["stages"]:
        per = [r["stages"][stage] for r in rounds if stage in r["stages"]]
        sec = med([p["seconds"] for p in per])
        meta_total = med([p["timings"].get("total_s", np.nan) for p in per])
        lines.append(f"{stage:28s} {sec:9.3f} {sec / total:6.1%}  (its meta.json: total_s {meta_total:.3f})")
        phases: list[str] = []
        for p in per:
            phases += [k for k in p["timings"].get("phases_s", {}) if k not in phases]
        for ph in phases:
            t = med([p["timings"]["phases_s"].get(ph, 0.0) for p in per])
            work = per[0]["timings"].get("work", {}).get(ph)
            text = ""
            if work and t > 0:
                n = med([p["timings"].get("work", {}).get(ph, {}).get("n", 0) for p in per])
                rate, limit = n / t, limits[work["kernel"]]
                text = (f"{si(n)} {NAMES[work['kernel']]} in {t:.3f} s = {si(rate)}/s, limit {si(limit)}/s, "
                        f"ratio {rate / limit:.3f}")
            lines.append(f"  {ph:26s} {t:9.3f} {t / total:6.1%}  {text}")
        covered = med([sum(p["timings"].get("phases_s", {}).values()) for p in per])
        rest = max(0.0, sec - covered)
        lines.append(f"  {'(no phase)':26s} {rest:9.3f} {rest / total:6.1%}  run's input hashes and meta.json, untimed steps")
    lines.append(f"{'all stages':28s} {total:9.3f}")
    return lines


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--logs", default=DEFAULT_LOGS, help=f"comma-separated: demo and bench/localization.py's names "
                    f"(default {DEFAULT_LOGS})")
    ap.add_argument("--rounds", type=int, default=3, help="runs per log; seconds are their medians")
    ap.add_argument("--data", type=Path, default=DATA, help="the shared datasets (default ../shared/datasets)")
    ap.add_argument("--out", type=Path, default=None, help="where the runs go (default a temporary folder)")
    ap.add_argument("--demo-steps", type=int, default=300, help="the demo log's length (its default: 300)")
    args = ap.parse_args()
    names = [n.strip() for n in args.logs.split(",") if n.strip()]
    with tempfile.TemporaryDirectory(prefix="bench-pipeline-") as tmp:
        out = args.out or Path(tmp)
        todo, failed = log_specs(names, args.data, out, args.demo_steps)
        for n, why in failed.items():
            print(f"{n}: not run ({why})")
        for spec in todo:
            rounds = []
            try:
                for k in range(args.rounds):
                    rounds.append(one_round(spec, out / "runs" / spec["name"]))
                    print(f"{spec['name']}: round {k + 1} {rounds[-1]['wall']:.1f} s", file=sys.stderr)
            except Exception as err:  # a row saying so, not a crash
                print(f"{spec['name']}: failed: {type(err).__name__}: {err}")
                continue
            limits = kernel_limits(out / "runs" / spec["name"])
            print("\n".join(report(spec["name"], rounds, limits)))
            print()


if __name__ == "__main__":
    main()
