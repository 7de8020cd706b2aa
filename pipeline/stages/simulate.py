"""``bayeslog simulate``: a log made on a map, written with the ingest's writers, and what
happened in it (``LOG.truth.json``: the route, a kidnapping, reverse driving, when the
distinguishing feature of a symmetric map came into view)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from pipeline.config import resolve
from pipeline.errors import BadConfigError, BadInputError
from pipeline.maps.draw import PRESETS, MapPreset, half_turn
from pipeline.maps.mapserver import load_map, save_map_server
from pipeline.motion.omni import robot_model_type
from pipeline.resources import datasets_dir
from pipeline.sensors.params import BeamParams
from pipeline.simulate import reverse_segments, simulate_scenario, spin_segments, symmetry_breaks
from pipeline.stages.convert import output_format, write_log
from pipeline.store import write_json
from pipeline.types import GridMap

#: The map the project ships (drawn by :func:`pipeline.maps.draw.office_floor`).
OFFICE_MAP = datasets_dir() / "office.yaml"


def sidecar(out: Path, what: str) -> Path:
    """``LOG.<what>`` next to the log ``out`` (``truth.json``, ``map.yaml``)."""
    return out.with_name(f"{out.name}.{what}")


def choose_map(spec: str | Path) -> tuple[GridMap, MapPreset | None]:
    """A map file if ``spec`` names one that exists, else the built-in map of that name."""
    path = Path(spec)
    if path.exists() or str(spec) not in PRESETS:
        if not path.exists() and path.suffix.lower() not in (".yaml", ".yml", ".dat"):
            raise BadInputError(
                path, None, f"no such map file, nor a built-in map (one of {', '.join(PRESETS)})"
            )
        return load_map(path), None
    preset = PRESETS[str(spec)]
    return preset.draw(), preset


def parse_point(text: str, option: str = "--waypoint") -> tuple[float, float]:
    """``X,Y`` as two floats, or a :class:`BadConfigError` naming the option."""
    try:
        x, y = (float(v) for v in text.split(","))
    except ValueError:
        raise BadConfigError(f"{option} {text}: expected X,Y in metres, e.g. 10.5,4") from None
    return x, y


def parse_segment(text: str, option: str = "--reverse-at") -> tuple[int, int]:
    """``START:STOP`` (steps) as two ints, or a :class:`BadConfigError` naming the option."""
    try:
        a, b = (int(v) for v in text.split(":"))
    except ValueError:
        raise BadConfigError(f"{option} {text}: expected START:STOP (steps), e.g. 100:125") from None
    return a, b


def simulate(
    map_path: str | Path,
    out: Path,
    *,
    format: str | None = None,
    seed: int = 0,
    steps: int = 600,
    config: Path | None = None,
    overrides: list[str] | None = None,
    waypoints: Sequence[tuple[float, float]] | None = None,
    kidnap_at: int | None = None,
    kidnap_distance: float = 10.0,
    reverse: bool = False,
    reverse_at: Sequence[tuple[int, int]] = (),
    spin: bool = False,
    spin_at: Sequence[tuple[int, int]] = (),
    sidecars: bool = True,
) -> dict[str, Any]:
    """Simulate ``steps`` steps on the map (a file, or a name in :data:`PRESETS`) and write the
    log to ``out`` and what happened to ``LOG.truth.json``; a built-in map also goes to
    ``LOG.map.yaml`` (the log carries it as well, except a CARMEN log).

    ``waypoints``: the route (default: the preset's, else spread over the free space);
    ``kidnap_at``: the step whose motion ends ``kidnap_distance`` m away; ``reverse``: back out
    for 25 steps every 150 from step 100; ``reverse_at``: explicit [start, stop) step ranges;
    ``spin``: a whole turn in place (16 steps) every 100 steps from step 50, ``spin_at``: explicit
    ranges (a log that turns in place makes alpha4, translation noise from rotation, observable).
    Scan k is taken at step k's pose (k = 0..steps). ``sidecars=False``: the log alone.
    """
    if steps < 2:
        raise BadConfigError(f"--steps {steps}: must be at least 2")
    if kidnap_at is not None and not 0 <= kidnap_at < steps:
        raise BadConfigError(f"--kidnap-at {kidnap_at}: expected a step in [0, {steps - 1}]")
    if not kidnap_distance > 0:
        raise BadConfigError(f"--kidnap-distance {kidnap_distance}: expected a number > 0 (m)")
    for option, segs in (("--reverse-at", reverse_at), ("--spin-at", spin_at)):
        for a, b in segs:
            if not 0 <= a < b <= steps:
                raise BadConfigError(f"{option} {a}:{b}: expected 0 <= START < STOP <= {steps}")
    conf = resolve(config, overrides)
    beam = BeamParams.from_section(conf["sensor"])
    m = conf["motion"]
    alpha = (m["alpha1"], m["alpha2"], m["alpha3"], m["alpha4"])
    # motion.robot_model_type = omni: a holonomic base (auto simulates a differential one)
    robot = "omni" if m["robot_model_type"] != "auto" and robot_model_type(m["robot_model_type"]) == "omni" else "differential"
    fmt = output_format(out, format)
    grid, preset = choose_map(map_path)
    if out.exists():
        raise BadInputError(out, None, "already exists; refusing to overwrite")
    route = list(waypoints) if waypoints else (preset.route if preset is not None else None)
    segments = sorted({*reverse_at, *(reverse_segments(steps) if reverse else [])})
    sim = simulate_scenario(
        grid,
        np.random.default_rng(seed),
        steps=steps,
        beam=beam,
        alpha=alpha,
        waypoints=route,
        kidnap_at=kidnap_at,
        kidnap_distance=kidnap_distance,
        reverse=segments,
        robot=robot,
        alpha5=m["alpha5"],
        spin=sorted({*spin_at, *(spin_segments(steps) if spin else [])}),
    )
    data = sim.log
    facts = dict(sim.facts)
    if "kidnap" in facts:
        facts["kidnap"]["first_scan_after"] = facts["kidnap"]["step"] + 1
    if preset is not None and preset.symmetric and data.reference is not None:
        seen = symmetry_breaks(grid, data.reference.xyt, lambda p: half_turn(grid, p))
        facts["feature"] = preset.feature
        facts["feature_in_view_at_step"] = int(np.argmax(seen)) if seen.any() else None
        facts["feature_in_view_steps"] = int(seen.sum())
    write_log(data, out, fmt)
    map_file = str(map_path)
    if preset is not None and sidecars:
        save_map_server(grid, sidecar(out, "map.yaml"))
        map_file = str(sidecar(out, "map.yaml"))
    result: dict[str, Any] = {
        "map": str(map_path),
        "map_file": map_file,
        "output": str(out),
        "format": fmt,
        "seed": seed,
        "steps": steps,
        "sensor": beam.to_dict(),
        "motion": {"alpha1": alpha[0], "alpha2": alpha[1], "alpha3": alpha[2], "alpha4": alpha[3],
                   **({"alpha5": m["alpha5"], "robot_model_type": "omni"} if robot == "omni" else {})},
        "scans": len(data.scans) if data.scans is not None else 0,
        "kidnapped_at_step": facts["kidnap"]["step"] if "kidnap" in facts else None,
        **facts,
        "truth": str(sidecar(out, "truth.json")) if sidecars else None,
    }
    if sidecars:
        write_json(sidecar(out, "truth.json"), result)
    return result
