"""``bayeslog demo``: the whole pipeline on a log the project simulates on its own map."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from pipeline.config import parse_set
from pipeline.stages.run import Progress, run_pipeline
from pipeline.stages.simulate import OFFICE_MAP, simulate
from pipeline.store import sha256_of

# What the simulated robot really has: the fits should find these again.
TRUTH = [
    "sensor.z_hit=0.75",
    "sensor.z_short=0.1",
    "sensor.z_max=0.05",
    "sensor.z_rand=0.1",
    "sensor.sigma_hit=0.05",
    "motion.alpha1=0.05",
    "motion.alpha2=0.01",
    "motion.alpha3=0.02",
    "motion.alpha4=0.002",
]

# How the demo runs the pipeline: fit both models to the simulator's reference poses, then
# localize globally (the beam model proposes the first particles), with the fits' values.
SETTINGS = [
    "sensor.fit=true",
    "motion.fit=true",
    "sensor.max_beams=120",
    "filter.global_init=beam",
    "filter.global_particles=100000",
    "filter.update_min_d=0.1",
    "filter.update_min_a=0.1",
    "review.every=2",
]


def run_demo(
    out: Path, *, seed: int = 0, steps: int = 300, progress: Progress | None = None, force: bool = False
) -> dict[str, Any]:
    """Simulate ``out/office.mcap`` (kept when a new simulation gives the same bytes, so a
    second demo skips every stage) and run the pipeline into ``out/run``."""
    out.mkdir(parents=True, exist_ok=True)
    log = out / "office.mcap"
    fresh = out / ".office.new.mcap"
    fresh.unlink(missing_ok=True)
    simulate(OFFICE_MAP, fresh, seed=seed, steps=steps, overrides=TRUTH, sidecars=False)
    if log.exists() and sha256_of(log) == sha256_of(fresh):
        fresh.unlink()
    else:
        os.replace(fresh, log)
    summary = run_pipeline(log, out / "run", user=parse_set(SETTINGS), map_path=OFFICE_MAP, force=force,
                           progress=progress)
    summary["truth"] = {s.split("=")[0]: float(s.split("=")[1]) for s in TRUTH}
    summary["settings"] = SETTINGS
    return summary
