"""``bayeslog motion sample`` and ``bayeslog motion fit``."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from cli.common import (
    ConfigOpt,
    SetOpt,
    config_option,
    emit_json,
    fail,
    handle_errors,
    renamed,
    tidy,
    user_config,
)

app = typer.Typer(
    help="Motion models: sample clouds from a run's controls; fit the odometry noise.", no_args_is_help=True
)

ALPHA_HELP = (
    "Noise parameters, comma-separated: alpha1..alpha4 for the odometry model, the book's and "
    "nav2_amcl's convention (variances alpha1 rot^2 + alpha2 trans^2, alpha3 trans^2 + alpha4 rot^2: "
    "paste them into nav2_amcl's alpha1..alpha4, ROS 1 amcl's odom_alpha1..4, and back); alpha1..alpha6 for the velocity model. "
    "Default: nav2's 0.2,0.2,0.2,0.2 / 0.1,0.01,0.01,0.1,0.01,0.01."
)


@app.command("sample")
@handle_errors
def sample(
    run: Annotated[Path, typer.Argument(help="The run directory (after `bayeslog ingest`).")],
    model: Annotated[
        str | None, config_option("motion.model", "--motion-model", help="odometry or velocity.", rich_help_panel="Model")
    ] = None,
    model_old: Annotated[str | None, typer.Option("--model", hidden=True, help="Old spelling of --motion-model.")] = None,
    noise: Annotated[
        str | None, config_option("motion.noise", "--noise", help="normal or triangular.", rich_help_panel="Model")
    ] = None,
    alpha: Annotated[str | None, typer.Option("--alpha", help=ALPHA_HELP, rich_help_panel="Model")] = None,
    particles: Annotated[int | None, config_option("motion.sample_particles", "--particles", "-n", help="Samples propagated.")] = None,
    every: Annotated[
        int | None, config_option("motion.sample_every", "--sample-every", help="Keep every K-th step in samples.parquet.")
    ] = None,
    every_old: Annotated[int | None, typer.Option("--every", hidden=True, help="Old spelling of --sample-every.")] = None,
    seed: Annotated[int | None, config_option("motion.seed", "--seed", help="Seed: the same seed gives the same samples.")] = None,
    velocity_source: Annotated[
        str,
        typer.Option(
            "--velocity-source",
            help="Velocity controls from: auto (cmd_vel if the log has it, else the Odometry twists, else poses), cmd_vel, twist, poses (arcs through the odometry poses).",
            rich_help_panel="Model",
        ),
    ] = "auto",
    backwards: Annotated[
        bool,
        typer.Option(
            "--backwards",
            help="Odometry model: reverse driving gets forward-sized rotation noise (nav2's corrected model).",
            rich_help_panel="Model",
        ),
    ] = False,
    json_out: Annotated[bool, typer.Option("--json", help="Print the spread per kept step as JSON.")] = False,
    quiet: Annotated[bool, typer.Option("--quiet", "-q")] = False,
    config: ConfigOpt = None,
    set_: SetOpt = None,
) -> None:
    """Propagate N samples from the first pose through the controls between scans; print the spread."""
    tidy(run)
    from pipeline.config import effective
    from pipeline.stages.motion import parse_alpha, sample_motion

    # --model is the sensor model's and --every the particles' or the review's elsewhere
    model = renamed("--model", "--motion-model", model_old, model)
    every = renamed("--every", "--sample-every", every_old, every)
    flags: dict[str, object] = {"motion.model": model, "motion.noise": noise, "motion.sample_particles": particles,
                                "motion.sample_every": every, "motion.seed": seed}
    names = {"motion.sample_particles": "--particles", "motion.model": "--motion-model", "motion.seed": "--seed"}
    mo = effective(user_config(config, set_, flags, names=names))["motion"]
    # [motion] holds the odometry model's alpha1..alpha4; the velocity model's six come from --alpha
    if mo["model"] == "odometry" and alpha is None:
        alphas: tuple[float, ...] | None = tuple(mo[f"alpha{i}"] for i in range(1, 5))
    else:
        alphas = parse_alpha(alpha, mo["model"])
    meta = sample_motion(
        run,
        model=mo["model"],
        noise=mo["noise"],
        alpha=alphas,
        particles=mo["sample_particles"],
        every=mo["sample_every"],
        seed=mo["seed"],
        velocity_source=velocity_source,
        backwards=backwards,
        robot_model=mo["robot_model_type"],
        alpha5=mo["alpha5"],
    )
    if json_out:
        emit_json({"config": meta["config"], "spread": meta["spread"]})
        return
    if quiet:
        return
    typer.echo(f"{'step':>6} {'t':>16} {'std_x [m]':>10} {'std_y [m]':>10} {'std_theta [deg]':>16}")
    for s in meta["spread"]:
        typer.echo(
            f"{s['step']:>6} {s['t']:>16.3f} {s['std_x']:>10.4f} {s['std_y']:>10.4f} {s['std_theta'] * 57.29577951308232:>16.3f}"
        )
    typer.echo(
        f"wrote {run / 'motion'}/{{controls,samples}}.parquet ({meta['counts']['controls']} controls)",
        err=True,
    )


@app.command("fit")
@handle_errors
def fit(
    run: Annotated[
        Path | None, typer.Argument(help="A run directory; or give --odometry and --reference files.")
    ] = None,
    reference: Annotated[
        str | None,
        typer.Option(
            "--reference",
            "-r",
            help="With RUN: a TUM file, or 'reference' for the run's own reference poses. Without: a motions file (dx dy dtheta a line).",
        ),
    ] = None,
    odometry: Annotated[
        Path | None,
        typer.Option(
            "--odometry", help="A motions file of odometry readings, line by line beside --reference."
        ),
    ] = None,
    noise: Annotated[
        str | None,
        typer.Option("--noise", help="Fit one law (normal, triangular); default: both, best reported first."),
    ] = None,
    out: Annotated[
        Path | None, typer.Option("-o", "--out", help="Write the [motion] config section to this TOML file.")
    ] = None,
    json_out: Annotated[bool, typer.Option("--json", help="Print the result as JSON.")] = False,
    backwards: Annotated[
        bool,
        typer.Option("--backwards/--book", help="nav2's differential model, reverse driving folded (the "
                     "filter's default, motion.backwards), or the book's table 5.5."),
    ] = True,
    robot_model_type: Annotated[
        str,
        typer.Option("--robot-model-type", help="differential (alpha1..4), omni (nav2's omni model: alpha1..5) "
                     "or auto: omni when the odometry drives sideways (30 degrees or more off its heading) for over 20 % of its travel."),
    ] = "auto",
) -> None:
    """Fit alpha1..alpha4 of the odometry model (alpha1..alpha5 of the omni model) by maximum
    likelihood of the reference motions.

    The fit assumes odometry = true motion + noise whose variance is scaled by the true
    motion (the density's direction, table 5.5), not by the reading (the sampler's).
    """
    tidy(run)
    from pipeline.motion.fit import motions_to_controls
    from pipeline.motion.omni import robot_model_for
    from pipeline.stages.motion import (
        fit_motion,
        fit_result,
        motion_pairs_from_run,
        motion_toml,
        read_motions,
        robot_model_of_run,
        write_fit,
    )

    if reference is None:
        raise fail(
            "motion fit needs --reference (a TUM file or 'reference' with RUN; a motions file with --odometry)"
        )
    if run is not None and odometry is not None:
        raise fail("give either RUN or --odometry, not both")
    if run is None and odometry is None:
        raise fail("give RUN (with --reference TUM|reference) or --odometry A.dat --reference B.dat")
    sources: dict[str, str] = {}
    if odometry is not None:
        odo, ref = read_motions(odometry), read_motions(Path(reference))
        if odo.shape != ref.shape:
            raise fail(
                f"{odometry} has {odo.shape[0]} motions but {reference} has {ref.shape[0]}: they pair line by line"
            )
        u, truth, source = motions_to_controls(odo), ref, {"odometry": str(odometry), "reference": reference}
    else:
        assert run is not None
        from pipeline.store import folders_in_run, made_from

        sources = made_from(run, ["ingest", *folders_in_run(run, [] if reference == "reference" else [reference])])
        u, truth = motion_pairs_from_run(run, reference)
        source = {"run": ".", "reference": reference}
    # a run: from its odometry trail; motion files: from their motions
    robot = (robot_model_of_run(run, robot_model_type) if run is not None else robot_model_for(robot_model_type, u))[0]
    result = fit_result(fit_motion(u, truth, noise=noise, backwards=backwards, robot_model=robot), source,
                        backwards=backwards)
    if run is not None:
        write_fit(run, result, sources=sources)
    if out is not None:
        from pipeline.store import write_text

        write_text(out, motion_toml(result))
    if json_out:
        emit_json(result)
        return
    typer.echo(f"noise law: {result['noise']}   motions: {result['n_motions']}   "
               f"robot_model_type: {result['robot_model_type']}")
    for i in range(1, 6):
        if f"alpha{i}" in result:
            typer.echo(f"alpha{i} = {result[f'alpha{i}']:.6g}")
    for law, ll in result["log_likelihood"].items():
        extra = (
            f"  ({result['unexplained_pairs'][law]} motions outside the law's support)"
            if result["unexplained_pairs"][law]
            else ""
        )
        typer.echo(f"log-likelihood ({law}): {ll:.6g}{extra}")
