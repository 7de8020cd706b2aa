"""`bayeslog calibrate` against what it should find (issue 12, item 1), no reference poses used.

    sim          office-map logs simulated with known noise (alphas 0.05, 0.01, 0.02, 0.005; the
                 default beam mixture with sigma_hit 0.05), turning in place every 100 steps
                 (`simulate --spin`: else alpha4 is hardly observable; --no-spin), one per seed: the calibrated alphas and
                 sensor models against the simulator's, and against `motion fit` at the true poses
                 (both directions: the book's, noise sized by the true motion, and the sampler's)
    turtlebot4   the ROS 2 bag on its map: beam agreement of `filter --config RUN/calibrate/params.toml`
                 beside the defaults' in the same run, over filter seeds (target: >= 0.806, the
                 hand-tuned manifest config's)
    mit-csail    mit-csail.clf (raw odometry) on the map built from csail.log, started from csail.log's
                 first pose: the calibrated alphas against `motion fit` at csail.log's corrected poses
                 (target: within 30 %)

    python bench/calibrate.py [--cases sim,turtlebot4,mit-csail] [--seeds 3] [--steps 800]
                              [--rounds 8] [--data DIR] [--out DIR]

Prints a line per case and a Markdown table; rounds and seconds are the calibration's own.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

DATA = Path(__file__).resolve().parents[2] / "shared" / "datasets"
TRUE_ALPHA = (0.05, 0.01, 0.02, 0.005)
TRUE_SIGMA = 0.05
PER_SCAN = ["filter.update_min_d=0", "filter.update_min_a=0"]
#: MIT CSAIL is calibrated with an update every CSAIL_STEP m of odometry (no turn threshold), and
#: `motion fit` pairs csail.log's poses at least that far apart: both alphas per CSAIL_STEP.
CSAIL_STEP = 0.5
TRUE_Z = {"z_hit": 0.85, "z_short": 0.05, "z_max": 0.05, "z_rand": 0.05}


def calibrate_run(run: Path, sets: list[str], rounds: int) -> dict[str, Any]:
    from pipeline.config import effective, parse_set
    from pipeline.stages.calibrate import calibrate

    return calibrate(run, effective(parse_set(sets)), rounds=rounds)


def motion_fits(run: Path, reference: str, *, min_step: float = 0.0) -> dict[str, list[float]]:
    """`motion fit` at the reference (both directions); ``min_step`` > 0: the pairs merged until
    each spans at least that much odometry translation (the calibration's update spacing)."""
    from pipeline.geometry import compose
    from pipeline.motion.fit import fit_odometry_alphas, motions_to_controls
    from pipeline.motion.odometry import apply_odometry_controls
    from pipeline.stages.motion import motion_pairs_from_run

    u, t = motion_pairs_from_run(run, reference)
    if min_step > 0:
        merged_u, merged_t = [], []
        odo, ref, moved = np.zeros(3), np.zeros(3), 0.0
        for uk, tk in zip(u, t, strict=True):
            odo, ref = apply_odometry_controls(odo, uk), compose(ref, tk)
            moved += abs(uk[1])
            if moved >= min_step:
                merged_u.append(motions_to_controls(odo)[0])
                merged_t.append(ref)
                odo, ref, moved = np.zeros(3), np.zeros(3), 0.0
        u, t = np.asarray(merged_u), np.asarray(merged_t)
    return {
        "book": list(fit_odometry_alphas(u, t).alpha),
        "sampler": list(fit_odometry_alphas(u, t, reading_scaled=True).alpha),
    }


def fmt(a: list[float]) -> str:
    return ", ".join(f"{x:.3g}" for x in a)


def ratios(a: list[float], b: list[float] | tuple[float, ...]) -> str:
    return ", ".join(f"{x / y:.2f}" for x, y in zip(a, b, strict=True))


def case_sim(out: Path, seeds: int, steps: int, rounds: int, spin: bool = True) -> list[dict[str, Any]]:
    from pipeline.config import parse_set
    from pipeline.stages.ingest import ingest
    from pipeline.stages.map import load_into_run
    from pipeline.stages.simulate import OFFICE_MAP, simulate

    rows = []
    noise = [f"motion.alpha{i + 1}={a}" for i, a in enumerate(TRUE_ALPHA)] + [f"sensor.sigma_hit={TRUE_SIGMA}"]
    parse_set(noise)
    for seed in range(1, seeds + 1):
        work = out / f"sim-{seed}"
        log = work / "sim.mcap"
        work.mkdir(parents=True, exist_ok=True)
        if not log.exists():
            simulate(OFFICE_MAP, log, seed=seed, steps=steps, overrides=noise, spin=spin, sidecars=False)
        run = work / "run"
        ingest(log, run)
        load_into_run(OFFICE_MAP, run)
        # an update at every scan: the alphas per step, as the simulator's noise
        meta = calibrate_run(run, PER_SCAN, rounds)
        res = meta["result"]
        alpha = [res["motion"][f"alpha{i}"] for i in range(1, 5)]
        at_truth = motion_fits(run, "reference")
        s = res["sensor"]
        row = {
            "case": f"sim seed {seed}",
            "alpha": alpha,
            "vs_truth": ratios(alpha, TRUE_ALPHA),
            "fit_at_truth_book": at_truth["book"],
            "fit_at_truth_sampler": at_truth["sampler"],
            "vs_fit_at_truth": ratios(alpha, at_truth["sampler"]),
            "z_error": max(abs(s[k] - v) for k, v in TRUE_Z.items()),
            "sigma_ratio": s["sigma_hit"] / TRUE_SIGMA,
            "field_sigma_ratio": s["field_sigma_hit"] / TRUE_SIGMA,
            "rounds": len(meta["rounds"]),
            "converged": meta["converged"],
            "seconds": meta["timings"]["total_s"],
        }
        print(
            f"  sim seed {seed}: alphas {fmt(alpha)} (/ truth: {row['vs_truth']}; / sampler fit at truth "
            f"{fmt(at_truth['sampler'])}: {row['vs_fit_at_truth']}; book fit at truth {fmt(at_truth['book'])}); "
            f"z weights off by <= {row['z_error']:.3f}, sigma_hit x{row['sigma_ratio']:.3f}, field x"
            f"{row['field_sigma_ratio']:.3f}; {row['rounds']} rounds, "
            f"{'converged' if row['converged'] else 'NOT converged'}, {row['seconds']:.0f} s",
            flush=True,
        )
        rows.append(row)
    return rows


def filter_agreement(run: Path, config: Path | None, seed: int) -> float:
    from pipeline.config import effective, load_partial, parse_set
    from pipeline.stages.evaluate import evaluate_run
    from pipeline.stages.filter import filter_from_config

    layers = [load_partial(config)] if config else []
    conf = effective(*layers, parse_set([f"filter.seed={seed}"]))
    filter_from_config(run, conf)
    evaluate_run(run)
    m = json.loads((run / "evaluate" / "metrics.json").read_text())
    return float(m["beam_agreement"]["share"])


def case_turtlebot(data: Path, out: Path, seeds: int, rounds: int) -> list[dict[str, Any]]:
    from pipeline.stages.ingest import ingest
    from pipeline.stages.map import load_into_run

    run = out / "turtlebot4"
    ingest(data / "turtlebot4-mac" / "bags" / "macfirst_floor_take_2", run)
    load_into_run(data / "turtlebot4-mac" / "maps" / "mac_1st_floor_final.yaml", run)
    meta = calibrate_run(run, [], rounds)
    params = run / "calibrate" / "params.toml"
    calibrated = [filter_agreement(run, params, s) for s in range(seeds)]
    default = [filter_agreement(run, None, s) for s in range(seeds)]
    res = meta["result"]
    alpha = [res["motion"][f"alpha{i}"] for i in range(1, 5)]
    row = {
        "case": "turtlebot4", "alpha": alpha, "agreement_calibrated": float(np.median(calibrated)),
        "agreement_default": float(np.median(default)), "rounds": len(meta["rounds"]),
        "converged": meta["converged"], "seconds": meta["timings"]["total_s"],
        "sensor": res["sensor"],
    }
    print(
        f"  turtlebot4: alphas {fmt(alpha)}; field sigma_hit {res['sensor']['field_sigma_hit']:.3g}; beam agreement "
        f"calibrated {row['agreement_calibrated']:.3f} (seeds {', '.join(f'{a:.3f}' for a in calibrated)}), defaults "
        f"{row['agreement_default']:.3f}; {row['rounds']} rounds, {'converged' if row['converged'] else 'NOT converged'}, "
        f"{row['seconds']:.0f} s",
        flush=True,
    )
    return [row]


def case_csail(data: Path, out: Path, rounds: int) -> list[dict[str, Any]]:
    from bench.localization import csail_reference, tracking_start
    from pipeline.stages.ingest import ingest
    from pipeline.stages.map import load_into_run

    yaml, tum = csail_reference(data, out)
    clf = data / "mit-csail" / "mit-csail.clf"
    x, y, th = tracking_start(clf, tum, out)
    run = out / "mit-csail"
    ingest(clf, run)
    load_into_run(yaml, run)
    spacing = [f"filter.update_min_d={CSAIL_STEP}", "filter.update_min_a=10"]
    meta = calibrate_run(run, ["filter.init=pose", f"filter.x={x}", f"filter.y={y}", f"filter.theta={th}", *spacing],
                         rounds)
    res = meta["result"]
    alpha = [res["motion"][f"alpha{i}"] for i in range(1, 5)]
    # motion fit at csail.log's corrected poses (at its own poses), pairs at least CSAIL_STEP of odometry apart
    fits = motion_fits(run, str(tum), min_step=CSAIL_STEP)
    row = {
        "case": "mit-csail", "alpha": alpha, "motion_fit_book": fits["book"], "motion_fit_sampler": fits["sampler"],
        "vs_motion_fit": ratios(alpha, fits["book"]), "vs_motion_fit_sampler": ratios(alpha, fits["sampler"]),
        "rounds": len(meta["rounds"]), "converged": meta["converged"], "seconds": meta["timings"]["total_s"],
    }
    print(
        f"  mit-csail: alphas {fmt(alpha)}; motion fit at csail.log {fmt(fits['book'])} (ratio {row['vs_motion_fit']}), "
        f"sampler's direction {fmt(fits['sampler'])} (ratio {row['vs_motion_fit_sampler']}); {row['rounds']} rounds, "
        f"{'converged' if row['converged'] else 'NOT converged'}, {row['seconds']:.0f} s",
        flush=True,
    )
    return [row]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--cases", default="sim,turtlebot4,mit-csail")
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--steps", type=int, default=800)
    ap.add_argument("--rounds", type=int, default=8)
    ap.add_argument("--data", type=Path, default=DATA)
    ap.add_argument("--out", type=Path, default=None)
    ap.add_argument("--no-spin", action="store_true",
                    help="simulated logs without turns in place (alpha4 is then hardly observable)")
    a = ap.parse_args()
    out = a.out or Path(tempfile.mkdtemp(prefix="bench-calibrate-"))
    out.mkdir(parents=True, exist_ok=True)
    cases = a.cases.split(",")
    print(f"bench/calibrate.py: {', '.join(cases)}; work in {out}", flush=True)
    t0 = time.perf_counter()
    rows: list[dict[str, Any]] = []
    if "sim" in cases:
        rows += case_sim(out, a.seeds, a.steps, a.rounds, spin=not a.no_spin)
    if "turtlebot4" in cases:
        rows += case_turtlebot(a.data, out, a.seeds, a.rounds)
    if "mit-csail" in cases:
        rows += case_csail(a.data, out, a.rounds)
    (out / "calibrate.json").write_text(json.dumps(rows, indent=2, default=float))
    sims = [r for r in rows if r["case"].startswith("sim")]
    if sims:
        worst = max(abs(r["alpha"][i] / TRUE_ALPHA[i] - 1) for r in sims for i in range(4))
        print(f"- sim: alphas within 25 % of the truth: {'met' if worst <= 0.25 else 'NOT met'} (worst {worst:.0%}); "
              f"z weights within 0.03: {'met' if max(r['z_error'] for r in sims) <= 0.03 else 'NOT met'}; sigma_hit "
              f"within 15 %: {'met' if max(abs(r['sigma_ratio'] - 1) for r in sims) <= 0.15 else 'NOT met'}")
    for r in rows:
        if r["case"] == "turtlebot4":
            print(f"- TurtleBot4 calibrated beam agreement >= 0.806: {'met' if r['agreement_calibrated'] >= 0.806 else 'NOT met'} "
                  f"({r['agreement_calibrated']:.3f})")
        if r["case"] == "mit-csail":
            worst = max(abs(x / y - 1) for x, y in zip(r["alpha"], r["motion_fit_book"], strict=True))
            print(f"- MIT CSAIL alphas within 30 % of motion fit's: {'met' if worst <= 0.3 else 'NOT met'} (worst {worst:.0%})")
    print(f"({time.perf_counter() - t0:.0f} s in all)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
