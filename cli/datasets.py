"""``bayeslog datasets list|fetch|path``: the public logs of the manifest, in a local cache."""

from __future__ import annotations

import shlex
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

from cli.common import emit_json, handle_errors, progress

if TYPE_CHECKING:
    from pipeline.datasets import Dataset

app = typer.Typer(
    help="Public robot logs of the dataset manifest: list them, fetch and verify them into a cache, print their paths.",
    no_args_is_help=True,
)

DIR_HELP = "The dataset cache (default: $BAYESLOG_DATA, else ~/.cache/bayeslog/datasets)."
DirOption = Annotated[Path | None, typer.Option("--dir", help=DIR_HELP, metavar="DIR", show_default=False)]


@app.command("list")
@handle_errors
def list_datasets(
    *,
    dir_: DirOption = None,
    json_out: Annotated[bool, typer.Option("--json", help="Print the datasets as JSON.")] = False,
    names: Annotated[
        bool, typer.Option("--names", help="Only the names of the datasets `bayeslog run` can take (they have a config).")
    ] = False,
) -> None:
    """Every dataset of the manifest: format, size, whether it is in the cache, map, reference."""
    from pipeline.datasets import is_fetched, load_manifest, local_path, map_path

    datasets = load_manifest()
    if names:
        for d in datasets:
            if d.config or d.map or d.ingest:
                typer.echo(d.name)
        return
    if json_out:
        emit_json([_row(d, is_fetched(d, dir_), local_path(d, dir_), map_path(d, dir_)) for d in datasets])
        return
    header = ["name", "format", "size", "fetched", "map", "reference"]
    rows = [
        [
            d.name,
            d.format,
            _megabytes(d.size),
            "yes" if is_fetched(d, dir_) else "no",
            d.map or "-",
            d.reference or "-",
        ]
        for d in datasets
    ]
    widths = [max(len(r[i]) for r in [header, *rows]) for i in range(len(header))]
    for r in [header, *rows]:
        cells = [c.rjust(w) if i == 2 else c.ljust(w) for i, (c, w) in enumerate(zip(r, widths, strict=True))]
        typer.echo("  ".join(cells).rstrip())


@app.command("fetch")
@handle_errors
def fetch(
    names: Annotated[
        list[str] | None,
        typer.Argument(
            help="Dataset names (see `bayeslog datasets list`).", metavar="NAME", show_default=False
        ),
    ] = None,
    *,
    all_: Annotated[bool, typer.Option("--all", help="Fetch every dataset of the manifest.")] = False,
    dir_: DirOption = None,
    mirror: Annotated[
        str | None,
        typer.Option(
            "--mirror",
            metavar="URL",
            help="Download each file from MIRROR/<its manifest path> instead of its own URL: an http(s):// or file:// base URL, or a folder laid out like ../shared/datasets (default: $BAYESLOG_DATASETS_MIRROR).",
            show_default=False,
        ),
    ] = None,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="No progress bar.")] = False,
) -> None:
    """Download and verify datasets into the cache (a wrong sha256 is refused); print each log's path."""
    from pipeline.datasets import fetch as fetch_dataset
    from pipeline.datasets import find, load_manifest
    from pipeline.errors import BadConfigError

    if all_ and names:
        raise BadConfigError("give dataset names or --all, not both")
    if not all_ and not names:
        raise BadConfigError("give one or more dataset names, or --all (see `bayeslog datasets list`)")
    # Every name is checked before the first download, so a typo costs no time.
    datasets = load_manifest() if all_ else [find(n) for n in dict.fromkeys(names or [])]
    for d in datasets:
        with progress(d.name, d.size, quiet=quiet) as update:
            path = fetch_dataset(d, dir_, mirror=mirror, progress=update)
        typer.echo(str(path))


@app.command("config")
@handle_errors
def config(
    name: Annotated[str, typer.Argument(help="A dataset name (see `bayeslog datasets list`).")],
    *,
    dir_: DirOption = None,
    out: Annotated[Path | None, typer.Option("-o", "--out", help="Write the TOML here (atomically) instead of stdout.")] = None,
) -> None:
    """The config that suits a dataset, for `bayeslog run --config` (its map as map.file)."""

    from pipeline.config import toml_text
    from pipeline.datasets import find, run_config

    d = find(name)
    conf = run_config(d, dir_)
    text = toml_text(conf, [f"bayeslog run config for dataset {d.name} (datasets/manifest.toml)"])
    if out is None:
        typer.echo(text, nl=False)
        return
    from pipeline.store import write_text

    out.parent.mkdir(parents=True, exist_ok=True)
    write_text(out, text)


@app.command("path")
@handle_errors
def path(
    name: Annotated[str, typer.Argument(help="A dataset name (see `bayeslog datasets list`).")],
    *,
    dir_: DirOption = None,
    map_: Annotated[bool, typer.Option("--map", help="Print the path of the dataset's map instead.")] = False,
) -> None:
    """Print where a fetched dataset's log (or map) is; exit 2 if it is not fetched."""
    from pipeline.datasets import cache_dir, find, is_fetched, local_path, map_path
    from pipeline.errors import BadInputError

    d = find(name)
    target = map_path(d, dir_) if map_ else local_path(d, dir_)
    if target is None:
        raise BadInputError(None, None, f"dataset {name!r} has no map")
    if not is_fetched(d, dir_):
        command = f"bayeslog datasets fetch {shlex.quote(name)}"
        if dir_ is not None:
            command += f" --dir {shlex.quote(str(dir_))}"
        raise BadInputError(
            None, None, f"dataset {name!r} is not fetched into {cache_dir(dir_)}; run `{command}`"
        )
    typer.echo(str(target))


def _row(d: Dataset, fetched: bool, log: Path, map_file: Path | None) -> dict[str, Any]:
    return {
        "name": d.name,
        "format": d.format,
        "size": d.size,
        "fetched": fetched,
        "path": str(log),
        "map": d.map,
        "map_path": None if map_file is None else str(map_file),
        "reference": d.reference,
        "ingest": list(d.ingest),
        "origin": d.origin,
        "notes": d.notes,
        "files": [{"path": f.path, "size": f.size, "sha256": f.sha256, "url": f.url} for f in d.files],
    }


def _megabytes(n: int) -> str:
    return f"{n / 1e6:.1f} MB"
