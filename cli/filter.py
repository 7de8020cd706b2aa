"""``bayeslog filter``."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from cli.common import emit_json, handle_errors

P = "Particles"
M = "Models"


@handle_errors
def filter_run(
    run: Annotated[Path, typer.Argument(help="A run with a map (RUN/map/) and scans with odometry.")],
    method: Annotated[
        str, typer.Option("--method", help="mcl (Monte Carlo) or histogram (grid localization).")
    ] = "mcl",
    resolution: Annotated[
        float, typer.Option("--resolution", help="Histogram cell size [m].", rich_help_panel="Histogram")
    ] = 0.2,
    headings: Annotated[
        int, typer.Option("--headings", help="Histogram heading bins.", rich_help_panel="Histogram")
    ] = 36,
    belief_every: Annotated[
        int,
        typer.Option(
            "--belief-every",
            help="Histogram: write the (x, y) belief of every K-th scan to RUN/likelihood/belief_NNNNN.npy|png.",
            rich_help_panel="Histogram",
        ),
    ] = 0,
    init: Annotated[
        str,
        typer.Option(
            "--init",
            help="global (uniform over free space), pose (--x --y --theta), or reference (the first reference pose).",
        ),
    ] = "global",
    x: Annotated[float | None, typer.Option("--x", help="Initial x [m] with --init pose.")] = None,
    y: Annotated[float | None, typer.Option("--y", help="Initial y [m].")] = None,
    theta: Annotated[float | None, typer.Option("--theta", help="Initial heading [rad].")] = None,
    reference: Annotated[
        str | None,
        typer.Option(
            "--reference",
            help="With --init reference: 'reference' (the run's), a TUM file, or a log with corrected poses.",
        ),
    ] = None,
    min_particles: Annotated[int, typer.Option("--min-particles", rich_help_panel=P)] = 500,
    max_particles: Annotated[int, typer.Option("--max-particles", rich_help_panel=P)] = 5000,
    measurement: Annotated[
        str,
        typer.Option(
            "--model",
            help="Sensor model: field (likelihood field) or beam (ray casting; slower).",
            rich_help_panel=M,
        ),
    ] = "field",
    std_xy: Annotated[
        float,
        typer.Option(
            "--std-xy",
            help="With --init pose/reference: the start's standard deviation [m].",
            rich_help_panel=P,
        ),
    ] = 0.25,
    std_theta: Annotated[
        float, typer.Option("--std-theta", help="... and in heading [rad].", rich_help_panel=P)
    ] = 0.26,
    global_init: Annotated[
        str,
        typer.Option(
            "--global-init",
            help="uniform, or beam: start from the poses the beam model likes best for the first scan.",
            rich_help_panel=P,
        ),
    ] = "uniform",
    global_particles: Annotated[
        int,
        typer.Option("--global-particles", help="The first set of a global localization.", rich_help_panel=P),
    ] = 50_000,
    resampler: Annotated[
        str,
        typer.Option(
            "--resampler",
            help="low_variance, systematic, stratified, multinomial, residual.",
            rich_help_panel=P,
        ),
    ] = "low_variance",
    alpha: Annotated[
        str,
        typer.Option("--alpha", help="Odometry noise alpha1..alpha4 (nav2's convention).", rich_help_panel=M),
    ] = "0.2,0.2,0.2,0.2",
    sigma_hit: Annotated[
        float, typer.Option("--sigma-hit", help="Likelihood field sigma [m].", rich_help_panel=M)
    ] = 0.2,
    max_beams: Annotated[int, typer.Option("--max-beams", rich_help_panel=M)] = 60,
    update_min_d: Annotated[
        float, typer.Option("--update-min-d", help="Update after this much travel [m].", rich_help_panel=M)
    ] = 0.25,
    update_min_a: Annotated[
        float, typer.Option("--update-min-a", help="... or this much turn [rad].", rich_help_panel=M)
    ] = 0.2,
    recovery_alpha_slow: Annotated[float, typer.Option("--recovery-alpha-slow", rich_help_panel=M)] = 0.0,
    recovery_alpha_fast: Annotated[float, typer.Option("--recovery-alpha-fast", rich_help_panel=M)] = 0.0,
    seed: Annotated[int, typer.Option("--seed", help="The same seed gives bit-identical outputs.")] = 0,
    every: Annotated[int, typer.Option("--every", help="Keep the particles of every K-th scan.")] = 10,
    fail_on_divergence: Annotated[
        bool, typer.Option("--fail-on-divergence", help="Exit 1 if the filter stops explaining the scans.")
    ] = False,
    json_out: Annotated[bool, typer.Option("--json")] = False,
) -> None:
    """Monte Carlo localization over the run's scans: RUN/filter/trajectory.parquet|tum, particles.parquet."""
    from pipeline.errors import BadConfigError
    from pipeline.filters.mcl import MclConfig
    from pipeline.stages.filter import run_filter
    from pipeline.stages.motion import parse_alpha

    if method not in ("mcl", "histogram"):
        raise BadConfigError(f"--method {method}: expected mcl or histogram")
    a = parse_alpha(alpha, "odometry")
    cfg = MclConfig(
        min_particles=min_particles,
        max_particles=max_particles,
        global_particles=global_particles,
        global_init=global_init,
        measurement=measurement,
        init_std=(std_xy, std_xy, std_theta),
        alpha=(a[0], a[1], a[2], a[3]),
        sigma_hit=sigma_hit,
        max_beams=max_beams,
        resampler=resampler,
        update_min_d=update_min_d,
        update_min_a=update_min_a,
        recovery_alpha_slow=recovery_alpha_slow,
        recovery_alpha_fast=recovery_alpha_fast,
    )
    pose = (x, y, theta) if x is not None and y is not None and theta is not None else None
    if method == "histogram":
        from pipeline.stages.filter import run_histogram

        a4 = parse_alpha(alpha, "odometry")
        meta = run_histogram(
            run,
            resolution=resolution,
            headings=headings,
            alpha=(a4[0], a4[1], a4[2], a4[3]),
            sigma_hit=sigma_hit,
            max_beams=max_beams,
            init=init,
            pose=pose,
            reference=reference,
            belief_every=belief_every,
            update_min_d=update_min_d,
            update_min_a=update_min_a,
        )
        if json_out:
            emit_json(meta)
        else:
            typer.echo(f"histogram filter: {meta['counts']['updates']} updates -> {run / 'filter'}", err=True)
        return
    meta = run_filter(
        run,
        cfg=cfg,
        seed=seed,
        init=init,
        pose=pose,
        reference=reference,
        every=every,
        fail_on_divergence=fail_on_divergence,
    )
    if json_out:
        emit_json(meta)
        return
    c = meta["counts"]
    typer.echo(
        f"filtered {c['scans']} scans ({c['updates']} updates, {c['resamples']} resamples, "
        f"{meta['timings']['per_update_ms']:.1f} ms an update){'; DIVERGED' if meta['diverged'] else ''} -> {run / 'filter'}",
        err=True,
    )
