"""The ``bayeslog`` command: one thin typer app, one module per command group."""

from __future__ import annotations

import typer

from cli.batch import batch
from cli.calibrate import calibrate
from cli.datasets import app as datasets_app
from cli.demo import demo
from cli.evaluate import evaluate
from cli.filter import filter_run
from cli.likelihood import likelihood
from cli.logs import convert, info, ingest
from cli.maps import app as map_app
from cli.motion import app as motion_app
from cli.report import report
from cli.review import review
from cli.run import config, run
from cli.sensor import app as sensor_app
from cli.simulate import simulate

app = typer.Typer(
    name="bayeslog",
    help="Offline probabilistic robotics on recorded robot logs (ROS 1/2 bags, MCAP, CARMEN, CMU).",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    add_completion=False,
)
app.command("info")(info)
app.command("ingest")(ingest)
app.command("convert")(convert)
app.command("demo")(demo)
app.command("simulate")(simulate)
app.command("likelihood")(likelihood)
app.command("filter")(filter_run)
app.command("evaluate")(evaluate)
app.command("review")(review)
app.command("report")(report)
app.command("run")(run)
app.command("batch")(batch)
app.command("config")(config)
app.command("calibrate")(calibrate)
app.add_typer(motion_app, name="motion")
app.add_typer(map_app, name="map")
app.add_typer(sensor_app, name="sensor")
app.add_typer(datasets_app, name="datasets")


@app.callback()
def _root(
    version: bool = typer.Option(False, "--version", help="Print the version and exit.", is_eager=True),
) -> None:
    if version:
        from pipeline import __version__

        typer.echo(__version__)
        raise typer.Exit()


def main() -> None:
    app()


if __name__ == "__main__":
    main()
