"""``bayeslog demo``: the pipeline on a log the project simulates itself."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from cli.common import handle_errors


@handle_errors
def demo(
    out: Annotated[Path, typer.Option("-o", "--out", help="Folder for the demo's log and run.")] = Path(
        "runs/demo"
    ),
    seed: Annotated[int, typer.Option("--seed", help="Seed of the simulated log.")] = 0,
    steps: Annotated[int, typer.Option("--steps", help="Steps of 0.2 s to simulate.")] = 300,
) -> None:
    """Simulate a log on the project's office map, write it as MCAP, then run the stages that
    exist so far: info, ingest, motion sample and fit, sensor fit, likelihood maps, map build."""
    import shutil

    from cli.logs import info, ingest
    from pipeline.stages.likelihood import likelihood_maps
    from pipeline.stages.motion import fit_motion, fit_result, motion_pairs_from_run, sample_motion, write_fit
    from pipeline.stages.sensor import fit_sensor
    from pipeline.stages.simulate import OFFICE_MAP, simulate

    out.mkdir(parents=True, exist_ok=True)
    log = out / "office.mcap"
    if log.exists():
        log.unlink()
    simulated = [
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
    simulate(OFFICE_MAP, log, seed=seed, steps=steps, overrides=simulated)
    typer.echo(f"simulated {log} on {OFFICE_MAP.name} with {' '.join(simulated)}", err=True)
    info(log)
    run = out / "run"
    shutil.rmtree(run, ignore_errors=True)
    ingest(log, out=run)
    meta = sample_motion(run, particles=1000, every=50, seed=seed)
    last = meta["spread"][-1]
    typer.echo(
        f"motion sample: {meta['counts']['controls']} controls, 1000 particles; after the last step "
        f"std x {last['std_x']:.3f} m, y {last['std_y']:.3f} m, theta {last['std_theta'] * 57.29578:.1f} deg"
    )
    u, truth = motion_pairs_from_run(run, "reference")
    result = fit_result(fit_motion(u, truth), {"run": str(run), "reference": "reference"})
    write_fit(run, result)
    alphas = ", ".join(f"{result[f'alpha{i}']:.4g}" for i in range(1, 5))
    typer.echo(f"motion fit against the simulated truth: alpha1..4 = {alphas} ({result['noise']})")
    sensor = fit_sensor(run)
    typer.echo("sensor fit: " + ", ".join(f"{k} {v:.3g}" for k, v in sensor["sensor"].items()))
    lik = likelihood_maps(run, scans=[0, steps // 2], max_beams=60)
    for s in lik["scans"]:
        typer.echo(
            f"likelihood of scan {s['scan']}: maximum {s.get('error_m', float('nan')):.2f} m from the true pose"
        )
    typer.echo(
        f"run directory: {run}  (pictures: {run / 'likelihood'}/*.png; later stages: filter, evaluate, review)"
    )
