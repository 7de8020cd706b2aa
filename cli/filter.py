"""``bayeslog filter``."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from cli.common import (
    ConfigOpt,
    SetOpt,
    config_default,
    config_option,
    emit_json,
    handle_errors,
    progress_bar,
    renamed,
    tidy,
    user_config,
)

P = "Particles"
M = "Models"


@handle_errors
def filter_run(
    run: Annotated[Path, typer.Argument(help="A run with a map (RUN/map/) and scans with odometry.")],
    method: Annotated[
        str | None, config_option("filter.method", "--method", help="mcl (Monte Carlo) or histogram (grid localization).")
    ] = None,
    resolution: Annotated[
        float | None, config_option("filter.resolution", "--resolution", help="Histogram cell size [m].", rich_help_panel="Histogram")
    ] = None,
    headings: Annotated[
        int | None, config_option("filter.headings", "--headings", help="Histogram heading bins.", rich_help_panel="Histogram")
    ] = None,
    belief_every: Annotated[
        int,
        typer.Option(
            "--belief-every",
            help="Histogram: write the (x, y) belief of every K-th scan to RUN/filter/beliefs/belief_NNNNN.npy|png.",
            rich_help_panel="Histogram",
        ),
    ] = 0,
    init: Annotated[
        str | None,
        config_option("filter.init",
            "--init",
            help="global (uniform over free space), pose (--x --y --theta), or reference (the first reference pose).",
        ),
    ] = None,
    x: Annotated[float | None, config_option("filter.x", "--x", help="Initial x [m] with --init pose.")] = None,
    y: Annotated[float | None, config_option("filter.y", "--y", help="Initial y [m].")] = None,
    theta: Annotated[float | None, config_option("filter.theta", "--theta", help="Initial heading [rad].")] = None,
    reference: Annotated[
        str | None,
        typer.Option(
            "--reference",
            help="With --init reference: 'reference' (the run's), a TUM file, or a log with corrected poses.",
        ),
    ] = None,
    min_particles: Annotated[int | None, config_option("filter.min_particles", "--min-particles", rich_help_panel=P)] = None,
    max_particles: Annotated[int | None, config_option("filter.max_particles", "--max-particles", rich_help_panel=P)] = None,
    measurement: Annotated[
        str | None,
        config_option("sensor.model",
            "--model",
            help="Sensor model (nav2's laser_model_type): likelihood_field, likelihood_field_prob (with "
            "sensor.do_beamskip) or beam (ray casting; slower).",
            rich_help_panel=M,
        ),
    ] = None,
    std_xy: Annotated[
        float | None,
        config_option("filter.std_xy",
            "--std-xy",
            help="With --init pose/reference: the start's standard deviation [m].",
            rich_help_panel=P,
        ),
    ] = None,
    std_theta: Annotated[
        float | None, config_option("filter.std_theta", "--std-theta", help="... and in heading [rad].", rich_help_panel=P)
    ] = None,
    global_init: Annotated[
        str | None,
        config_option("filter.global_init",
            "--global-init",
            help="uniform, or beam: start from the poses the beam model likes best for the first scan.",
            rich_help_panel=P,
        ),
    ] = None,
    global_particles: Annotated[
        int | None,
        config_option("filter.global_particles", "--global-particles", help="The first set of a global localization.", rich_help_panel=P),
    ] = None,
    resampler: Annotated[
        str | None,
        config_option("filter.resampler",
            "--resampler",
            help="low_variance, systematic, stratified, multinomial, residual.",
            rich_help_panel=P,
        ),
    ] = None,
    alpha: Annotated[
        str | None,
        typer.Option("--alpha", help="Odometry noise alpha1..alpha4 (nav2's convention; motion.alpha1..4, default "
                     f"{config_default(*(f'motion.alpha{i}' for i in range(1, 5)))}).", rich_help_panel=M),
    ] = None,
    sigma_hit: Annotated[
        float | None,
        config_option("sensor.field_sigma_hit", "--sigma-hit", rich_help_panel=M,
                      help="sigma_hit [m] of both sensor models, as nav2's one sigma_hit: the likelihood "
                      "field's and the beam model's (sensor.sigma_hit too)."),
    ] = None,
    max_beams: Annotated[int | None, config_option("sensor.max_beams", "--max-beams", rich_help_panel=M)] = None,
    update_min_d: Annotated[
        float | None, config_option("filter.update_min_d", "--update-min-d", help="Update after this much travel [m].", rich_help_panel=M)
    ] = None,
    update_min_a: Annotated[
        float | None, config_option("filter.update_min_a", "--update-min-a", help="... or this much turn [rad].", rich_help_panel=M)
    ] = None,
    recovery_alpha_slow: Annotated[float | None, config_option("filter.recovery_alpha_slow", "--recovery-alpha-slow", rich_help_panel=M)] = None,
    recovery_alpha_fast: Annotated[float | None, config_option("filter.recovery_alpha_fast", "--recovery-alpha-fast", rich_help_panel=M)] = None,
    seed: Annotated[int | None, config_option("filter.seed", "--seed", help="The same seed gives bit-identical outputs.")] = None,
    every: Annotated[
        int | None, config_option("filter.every", "--particles-every", help="Keep the particles of every K-th scan.")
    ] = None,
    every_old: Annotated[int | None, typer.Option("--every", hidden=True, help="Old spelling of --particles-every.")] = None,
    fail_on_divergence: Annotated[
        bool | None, config_option("filter.fail_on_divergence", "--fail-on-divergence", help="Exit 1 if the filter stops explaining the scans.")
    ] = None,
    json_out: Annotated[bool, typer.Option("--json")] = False,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="No progress bar (drawn on stderr when it is a terminal).")] = False,
    config: ConfigOpt = None,
    set_: SetOpt = None,
) -> None:
    """Monte Carlo localization over the run's scans: RUN/filter/trajectory.parquet|tum, particles.parquet.

    Options not given come from --config / --set ([filter], [motion], [sensor]; `bayeslog config`)."""
    tidy(run)
    from pipeline.config import effective
    from pipeline.stages.filter import filter_from_config
    from pipeline.stages.motion import parse_alpha
    from pipeline.stages.run import fitted_layer

    a = parse_alpha(alpha, "odometry") if alpha is not None else (None,) * 4
    every = renamed("--every", "--particles-every", every_old, every)  # --every is the review's elsewhere
    flags = {
        "filter.method": method, "filter.resolution": resolution, "filter.headings": headings, "filter.init": init,
        "filter.x": x, "filter.y": y, "filter.theta": theta, "filter.min_particles": min_particles,
        "filter.max_particles": max_particles, "filter.std_xy": std_xy, "filter.std_theta": std_theta,
        "filter.global_init": global_init, "filter.global_particles": global_particles,
        "filter.resampler": resampler, "filter.update_min_d": update_min_d, "filter.update_min_a": update_min_a,
        "filter.recovery_alpha_slow": recovery_alpha_slow, "filter.recovery_alpha_fast": recovery_alpha_fast,
        "filter.seed": seed, "filter.every": every, "filter.fail_on_divergence": fail_on_divergence,
        "sensor.model": measurement, "sensor.field_sigma_hit": sigma_hit, "sensor.sigma_hit": sigma_hit,
        "sensor.max_beams": max_beams,
        **{f"motion.alpha{i + 1}": a[i] for i in range(4)},
    }
    names = {"filter.max_particles": "--max-particles", "filter.every": "--particles-every", "sensor.model": "--model", "sensor.field_sigma_hit": "--sigma-hit",
             "sensor.sigma_hit": "--sigma-hit", **{f"motion.alpha{i}": "--alpha" for i in range(1, 5)}}
    user = user_config(config, set_, flags, names=names)
    conf = effective(fitted_layer(run, user), user)
    with progress_bar(quiet=quiet) as bar:
        task = bar.add_task(f"{conf['filter']['method']} filter: scans", total=None)
        meta = filter_from_config(run, conf, reference=reference, belief_every=belief_every,
                                  fail_on_divergence=conf["filter"]["fail_on_divergence"],
                                  progress=lambda done, total: bar.update(task, completed=done, total=total))
    from pipeline.stages.filter import filter_notes, filter_warnings

    for warning in filter_warnings(meta):
        typer.echo(f"bayeslog: warning: {warning}", err=True)
    for note in filter_notes(meta):
        typer.echo(f"bayeslog: note: {note}", err=True)
    if json_out:
        emit_json(meta)
        return
    c = meta["counts"]
    if conf["filter"]["method"] == "histogram":
        typer.echo(f"histogram filter: {c['updates']} updates -> {run / 'filter'}", err=True)
        return
    robot = meta.get("robot_model") or {}
    if robot.get("chosen") and robot.get("robot_model_type") == "omni":
        typer.echo(f"bayeslog: the odometry drives sideways for {100 * robot['lateral_share']:.0f} % of its travel: "
                   "nav2's omni motion model (motion.robot_model_type = auto)", err=True)
    typer.echo(
        f"filtered {c['scans']} scans ({c['updates']} updates, {c['resamples']} resamples, "
        f"{meta['timings']['per_update_ms']:.1f} ms an update){'; DIVERGED' if meta['diverged'] else ''} -> {run / 'filter'}",
        err=True,
    )
