"""``bayeslog simulate``: a log made on a map, written with the ingest's writers."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from pipeline.config import resolve
from pipeline.errors import BadConfigError
from pipeline.maps.mapserver import load_map
from pipeline.resources import datasets_dir
from pipeline.sensors.params import BeamParams
from pipeline.simulate import simulate_log
from pipeline.stages.convert import output_format, write_log

#: The map the project ships (drawn by :func:`pipeline.maps.draw.office_floor`).
OFFICE_MAP = datasets_dir() / "office.yaml"


def simulate(
    map_path: Path,
    out: Path,
    *,
    format: str | None = None,
    seed: int = 0,
    steps: int = 600,
    config: Path | None = None,
    overrides: list[str] | None = None,
) -> dict[str, Any]:
    """Simulate ``steps`` steps on the map and write the log to ``out``."""
    if steps < 2:
        raise BadConfigError(f"--steps {steps}: must be at least 2")
    conf = resolve(config, overrides)
    beam = BeamParams.from_section(conf["sensor"])
    m = conf["motion"]
    alpha = (m["alpha1"], m["alpha2"], m["alpha3"], m["alpha4"])
    fmt = output_format(out, format)
    grid = load_map(map_path)
    data = simulate_log(grid, np.random.default_rng(seed), steps=steps, beam=beam, alpha=alpha)
    write_log(data, out, fmt)
    return {
        "map": str(map_path),
        "output": str(out),
        "format": fmt,
        "seed": seed,
        "steps": steps,
        "sensor": beam.to_dict(),
        "motion": {"alpha1": alpha[0], "alpha2": alpha[1], "alpha3": alpha[2], "alpha4": alpha[3]},
        "scans": len(data.scans) if data.scans is not None else 0,
    }
