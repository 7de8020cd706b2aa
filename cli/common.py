"""What every command shares: error-to-exit-code mapping, progress on stderr, JSON output."""

from __future__ import annotations

import contextlib
import functools
import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from contextvars import ContextVar
from pathlib import Path
from typing import Annotated, Any, ParamSpec, TypeVar

import typer

P = ParamSpec("P")
R = TypeVar("R")
T = TypeVar("T")

#: The run locks the running command holds (handle_errors lets them go when it ends).
_LOCKS: ContextVar[contextlib.ExitStack | None] = ContextVar("bayeslog_run_locks", default=None)


def rerun_viewer() -> Path | None:
    """The rerun viewer of bayeslog's own environment (``rerun`` beside this Python: the venv
    bayeslog runs in has it, whether or not that is on PATH), else the one on PATH."""
    import shutil

    here = Path(sys.executable).parent / "rerun"
    if here.is_file():  # short when it is below the current directory (.venv/bin/rerun)
        return here.relative_to(Path.cwd()) if here.is_relative_to(Path.cwd()) else here
    found = shutil.which("rerun")
    return Path(found) if found else None


def fail(message: str, code: int = 2) -> typer.Exit:
    """Print one line on stderr and return the Exit to raise."""
    typer.echo(f"bayeslog: error: {message}", err=True)
    return typer.Exit(code)


def config_default(*dotted: str) -> str:
    """The config's defaults of the keys ``dotted`` as help shows them (comma-separated)."""
    from pipeline.config import SECTIONS

    def shown(d: Any) -> str:
        if isinstance(d, bool):
            return "true" if d else "false"
        if d == "" or (isinstance(d, float) and d != d):
            return "none"
        return f"{d:g}" if isinstance(d, float) else str(d)

    return ",".join(shown(SECTIONS[s][k].default) for s, k in (name.split(".", 1) for name in dotted))


def config_option(dotted: str, *decls: str, help: str = "", **kw: Any) -> Any:
    """A typer option that sets config key ``dotted``: its help says the key and its default
    (the option's own default is None: not given, the config decides)."""
    note = f"({dotted}, default {config_default(dotted)})"
    return typer.Option(*decls, help=f"{help} {note}" if help else note, **kw)


def renamed(old: str, new: str, given: T | None, value: T | None) -> T | None:
    """The value of an option given by its old spelling ``old`` (said on stderr, once), unless
    ``new`` is given too: each flag name means one thing across the commands."""
    if given is None:
        return value
    typer.echo(f"bayeslog: warning: {old} is now {new} here; {old} goes in the next release", err=True)
    return value if value is not None else given


def handle_errors(fn: Callable[P, R]) -> Callable[P, R]:
    """Turn the pipeline's own errors into one line on stderr and their exit code."""
    from pipeline.errors import BayeslogError

    @functools.wraps(fn)
    def wrapper(*args: P.args, **kwargs: P.kwargs) -> R:
        stack = contextlib.ExitStack()
        token = _LOCKS.set(stack)
        try:
            with stack:  # the runs this command held (tidy) are let go as it ends
                return fn(*args, **kwargs)
        except BayeslogError as err:
            raise fail(str(err), err.exit_code) from None
        except KeyboardInterrupt:
            raise fail("interrupted", 130) from None
        finally:
            _LOCKS.reset(token)

    return wrapper


def emit_json(obj: Any) -> None:
    from pipeline.store import json_text

    sys.stdout.write(json_text(obj) + "\n")


def progress_bar(*, quiet: bool) -> Any:
    """A rich Progress on stderr: drawn when stderr is a terminal, silent otherwise or with --quiet."""
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    console = Console(stderr=True)
    return Progress(
        TextColumn("{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        console=console,
        disable=quiet or not console.is_terminal,
        transient=True,
    )


@contextmanager
def progress(description: str, total: int | None, *, quiet: bool) -> Iterator[Callable[[int], None]]:
    """A progress bar on stderr when it is a terminal; silent otherwise or with --quiet."""
    with progress_bar(quiet=quiet) as bar:
        task = bar.add_task(description, total=total)
        yield lambda n: bar.update(task, completed=n)


ConfigOpt = Annotated[
    Path | None,
    typer.Option(
        "--config",
        help="A TOML file with a section per stage (ingest, map, motion, sensor, filter, evaluate, review); `bayeslog config` prints the defaults.",
        rich_help_panel="Configuration",
    ),
]
SetOpt = Annotated[
    list[str] | None,
    typer.Option(
        "--set",
        help="section.key=value over the config file (repeatable), e.g. --set filter.max_particles=2000.",
        rich_help_panel="Configuration",
    ),
]


def user_config(
    config: Path | None,
    set_: list[str] | None,
    flags: dict[str, Any] | None = None,
    *,
    names: dict[str, str] | None = None,
) -> Any:
    """The user's partial config: the file, then ``--set``, then the command's own flags
    (``{"section.key": value}``; None means the flag was not given). ``names``: the option
    that sets a key where it is not ``--key-with-dashes``, for the error message."""
    from pipeline.config import SECTIONS, check_value, user_layers
    from pipeline.errors import BadConfigError

    out = user_layers(config, set_ or [])
    for dotted, value in (flags or {}).items():
        if value is None:
            continue
        section, key = dotted.split(".", 1)
        try:
            out.setdefault(section, {})[key] = check_value(section, key, value)
        except BadConfigError:
            option = (names or {}).get(dotted, "--" + key.replace("_", "-"))
            raise BadConfigError(
                f"{option} {value}: expected {SECTIONS[section][key].allowed()} ({dotted})"
            ) from None
    return out


def tidy(run: Path | None) -> None:
    """Hold ``run`` for the running command (another process's command there is an exit 2 naming
    it), then remove the temporary folders that stages of dead processes left in it (a killed
    command, a power cut), and say so on stderr; those of live processes are kept."""
    from pipeline.store import remove_stale_temporaries, run_lock

    if run is None:
        return
    stack = _LOCKS.get()
    if stack is not None:
        broke = stack.enter_context(run_lock(run, command=" ".join(sys.argv[1:])[:200]))
        if broke:
            typer.echo(f"bayeslog: note: {broke}", err=True)
    removed = remove_stale_temporaries(run)
    if removed:
        typer.echo(f"bayeslog: note: removed {len(removed)} temporary folder{'s' if len(removed) > 1 else ''} "
                   f"that dead processes left in {run}: {', '.join(p.name for p in removed)}", err=True)
