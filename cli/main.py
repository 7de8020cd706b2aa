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
    # help texts hold units and section names in brackets ("[m]", "[filter]"): not rich markup
    rich_markup_mode="markdown",
    context_settings={"help_option_names": ["-h", "--help"]},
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


def _print_version(value: bool) -> None:
    """--version: handled while the options are parsed, so that it needs no command."""
    if value:
        from pipeline import __version__

        typer.echo(__version__)
        raise typer.Exit()


@app.callback()
def _root(
    version: bool = typer.Option(False, "--version", help="Print the version and exit.", is_eager=True,
                                 callback=_print_version),
) -> None:
    """Offline probabilistic robotics on recorded robot logs (ROS 1/2 bags, MCAP, CARMEN, CMU)."""


def main(argv: list[str] | None = None) -> int:
    """The ``bayeslog`` command: a usage error is one line on stderr and exit 2 (typer draws a
    box of five); a reader that closes the pipe early (``| head -1``) ends the command quietly
    with exit 0 for what it took."""
    import os
    import sys

    from typer._click.exceptions import NoArgsIsHelpError, UsageError

    try:
        code = app(args=argv, prog_name="bayeslog", standalone_mode=False)
        sys.stdout.flush()  # here, not at exit, where a closed pipe is a traceback and exit 120
    except NoArgsIsHelpError as err:  # `bayeslog` alone, or a group alone: its help
        sys.stderr.write(err.ctx.get_help() + "\n" if err.ctx is not None else str(err) + "\n")
        code = 2
    except UsageError as err:
        where = err.ctx.command_path if err.ctx is not None else "bayeslog"
        sys.stderr.write(f"bayeslog: error: {err.format_message()} (try '{where} -h')\n")
        code = 2
    except typer.Abort:
        sys.stderr.write("bayeslog: error: aborted\n")
        code = 1
    except BrokenPipeError:
        # the reader is gone: what was written stands; flushing again would raise once more
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        code = 0
    except SystemExit:
        from typer._click.utils import PacifyFlushWrapper

        # typer meets a closed pipe (EPIPE) with exit 1 behind a stdout that swallows the rest
        if not isinstance(sys.stdout, PacifyFlushWrapper):
            raise
        code = 0
    code = code if isinstance(code, int) else 0
    sys.exit(code)


if __name__ == "__main__":
    main()
