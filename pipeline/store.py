"""The run directory: every artifact read and written here, each write atomic.

A stage writes its whole folder under a temporary name and renames it into place, so a
failed stage leaves the last good folder, or none, never a half-written one.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import json
import math
import os
import re
import shutil
import socket
import tempfile
import threading
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from pipeline.errors import BadInputError
from pipeline.types import LogData, Poses, Scans, Twists

INGEST = "ingest"


class StaleStageError(BadInputError):
    """A stage folder of the run was made from another upstream folder than the run holds now
    (a run that failed half way, a stage rerun by hand): what reads it would mix two logs."""


#: The command that makes each stage folder again, for the messages that ask for it.
MAKES = {"ingest": "ingest LOG -o RUN", "map": "map load MAP RUN (or map build RUN)", "motion": "motion sample RUN",
         "motion_fit": "motion fit RUN", "sensor": "sensor fit RUN", "calibrate": "calibrate RUN", "filter": "filter RUN",
         "likelihood": "likelihood RUN"}


def stage_id(run: Path, stage: str) -> str | None:
    """The identity ``stage_dir`` gave ``run/stage`` when it was written (None: absent, or written
    by a bayeslog before identities)."""
    path = run / stage / "meta.json"
    if not path.is_file():
        return None
    ident = read_json(path).get("id")
    return ident if isinstance(ident, str) else None


def made_from(run: Path, reads: Sequence[str]) -> dict[str, str]:
    """The identities of the stage folders a stage is about to read (those present), after
    checking that each was made from what its own upstream folders hold now: a StaleStageError
    names the first that was not (its upstream replaced since, or gone)."""
    checked: set[str] = set()
    out: dict[str, str] = {}
    for stage in reads:
        ident = stage_id(run, stage)
        if ident is None:
            continue
        _check_fresh(run, stage, checked)
        out[stage] = ident
    return out


def _check_fresh(run: Path, stage: str, checked: set[str]) -> None:
    if stage in checked:
        return
    checked.add(stage)
    sources = read_json(run / stage / "meta.json").get("made_from")
    if not isinstance(sources, dict):
        return  # written before identities: nothing to compare
    for upstream, was in sources.items():
        now = stage_id(run, upstream)
        if now != was:
            if now is None:
                what = f"made from {run / upstream}, which is gone or was written by an older bayeslog"
            else:
                held = ""
                if upstream == "ingest":
                    held = f" (ingested from {Path(str(read_json(run / 'ingest' / 'meta.json').get('source'))).name})"
                what = f"made from another {upstream} than {run / upstream} holds now{held}"
            raise StaleStageError(
                run / stage, None,
                f"{what}; make it again (`bayeslog {MAKES.get(stage, stage + ' RUN')}`) or run the whole log again "
                "(`bayeslog run LOG -o RUN`)")
        _check_fresh(run, upstream, checked)


def folders_in_run(run: Path, paths: Sequence[Path | str]) -> list[str]:
    """The run's stage folders that ``paths`` lie in (``RUN/filter/trajectory.tum`` -> filter)."""
    home = run.resolve()
    out: list[str] = []
    for p in paths:
        where = Path(p).resolve()
        if where.is_relative_to(home) and len(parts := where.relative_to(home).parts) > 1 and parts[0] not in out:
            out.append(parts[0])
    return out


def refresh_made_from(run: Path, stage: str) -> None:
    """Record that ``run/stage`` holds what its upstream folders hold now (``run`` found its inputs'
    content unchanged although an upstream folder was written again)."""
    path = run / stage / "meta.json"
    if not path.is_file():
        return
    meta = read_json(path)
    sources = meta.get("made_from")
    if not isinstance(sources, dict):
        return
    now = {u: stage_id(run, u) for u in sources}
    if now != sources and all(v is not None for v in now.values()):
        meta["made_from"] = now
        write_json(path, meta)


def _stamp_identity(folder: Path, sources: dict[str, str]) -> None:
    path = folder / "meta.json"
    meta = read_json(path) if path.exists() else {}
    meta["id"] = _content_id(folder, sources)
    meta["made_from"] = dict(sources)
    write_json(path, meta)


def _content_id(folder: Path, sources: dict[str, str]) -> str:
    """A folder's identity from what it holds (every file but meta.json, whose timings differ from
    run to run) and what it was made from: the same stage made again from the same inputs, or in
    another run directory, has the same id, and what was made from it stays fresh."""
    held = sha256_of(folder, leave_out=("meta.json",))
    return hashlib.sha256(f"{held} {sorted(sources.items())}".encode()).hexdigest()[:32]


@contextlib.contextmanager
def stage_dir(run: Path, name: str, *, sources: dict[str, str] | None = None) -> Iterator[Path]:
    """A fresh temporary folder that becomes ``run/name`` only if the block succeeds (each
    folder of a run has one command that writes it, and that command writes all of it).
    Its meta.json gets an ``id`` (from what it holds and was made from) and ``made_from``:
    ``sources``, the identities of the folders it was made from (:func:`made_from`, taken before
    the stage read them), so that what reads this folder later can tell when those were replaced.
    A run that is a file, or a folder this process may not write, is a BadInputError naming it."""
    if run.exists() and not run.is_dir():
        raise BadInputError(run, None, "is a file; expected a run directory (a folder, or a name for a new one)")
    try:
        run.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".{name}.tmp-{_owner()}-", dir=run))
    except PermissionError as err:
        raise BadInputError(Path(err.filename or run), None, "permission denied: cannot write the run here") from None
    except NotADirectoryError as err:
        raise BadInputError(Path(err.filename or run), None, "a parent of the run directory is a file") from None
    os.chmod(tmp, 0o777 & ~_umask())
    try:
        yield tmp
        _stamp_identity(tmp, sources or {})
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    final = run / name
    old = None
    if final.exists():
        old = Path(tempfile.mkdtemp(prefix=f".{name}.old-{_owner()}-", dir=run))
        os.replace(final, old / name)
    os.replace(tmp, final)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)


def _owner() -> str:
    # Who made a temporary folder: a process killed mid-stage leaves one, and only a process
    # on the same host can tell that its maker is gone.
    return f"{socket.gethostname()}-{os.getpid()}"


def remove_stale_temporaries(run: Path) -> list[Path]:
    """Remove the temporary folders of stages whose process died on this host (a killed
    worker, a power cut); returns what was removed. Folders of live processes are kept."""
    removed: list[Path] = []
    if not run.is_dir():
        return removed
    host = socket.gethostname()
    for p in run.iterdir():
        # stage_dir's names: .<stage>.tmp-<host>-<pid>-<random> (or .old-); mkdtemp's random has no '-'
        m = _TEMPORARY.fullmatch(p.name)
        if m is None or not p.is_dir() or m["host"] != host or _alive(int(m["pid"])):
            continue
        shutil.rmtree(p, ignore_errors=True)
        removed.append(p)
    return removed


_TEMPORARY = re.compile(r"\.[^.]+\.(?:tmp|old)-(?P<host>.+)-(?P<pid>\d+)-[^-]+")


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


#: The file that says a process works in a run directory (JSON: host, pid, since, command).
LOCK_NAME = ".bayeslog.lock"
_held: dict[Path, int] = {}  # runs this process holds, and how many blocks hold each


@contextlib.contextmanager
def run_lock(run: Path, *, command: str = "") -> Iterator[str | None]:
    """Hold ``run`` for this process while the block runs: a second process that asks for it is
    refused (BadInputError naming the holder's host, pid, start and command), so two commands
    never write one run. Re-entrant within a process. A lock left by a dead process on this host
    is broken: the block gets a note saying so (else None). A folder this process may not create
    or write is not locked: the stage's own write gives the clear error."""
    key = run.resolve()
    if key in _held:
        _held[key] += 1
        try:
            yield None
        finally:
            _held[key] -= 1
        return
    created = not run.exists()
    lock = run / LOCK_NAME
    try:
        run.mkdir(parents=True, exist_ok=True)
        note = _take_lock(lock, command)
    except (PermissionError, NotADirectoryError, FileExistsError):
        yield None  # not a folder we can write: nothing can be written to it either
        return
    _held[key] = 1
    try:
        yield note
    finally:
        del _held[key]
        lock.unlink(missing_ok=True)
        if created:
            with contextlib.suppress(OSError):  # not empty: the command wrote into it
                run.rmdir()


def _take_lock(lock: Path, command: str) -> str | None:
    import datetime

    me = {"host": socket.gethostname(), "pid": os.getpid(),
          "since": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"), "command": command}
    note = None
    for _ in range(2):
        try:
            fd = os.open(lock, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o666)
        except FileExistsError:
            holder = _lock_holder(lock)
            # a dead process's, or this pid's from before (not in _held: a reused pid)
            stale = holder is not None and holder.get("host") == me["host"] and (
                holder["pid"] == me["pid"] or not _alive(holder["pid"]))
            if holder is None or not stale:
                raise BadInputError(lock.parent, None, _in_use(lock, holder)) from None
            lock.unlink(missing_ok=True)
            note = (f"{lock.parent}: broke the lock of bayeslog process {holder['pid']} "
                    f"({holder.get('command') or 'a command'}, since {holder.get('since')}), which is no longer running")
            continue
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(json.dumps(me) + "\n")
        return note
    raise BadInputError(lock.parent, None, f"could not take {lock} (another process took it meanwhile)")


def _lock_holder(lock: Path) -> dict[str, Any] | None:
    try:
        holder = json.loads(lock.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return holder if isinstance(holder, dict) and isinstance(holder.get("pid"), int) else None


def _in_use(lock: Path, holder: dict[str, Any] | None) -> str:
    if holder is None:
        return f"in use: {lock} exists but does not say who holds it; remove it if no bayeslog command works here"
    return (f"in use by bayeslog process {holder['pid']} on {holder.get('host')} ({holder.get('command') or 'a command'}, "
            f"since {holder.get('since')}); wait for it to end, or remove {lock} if that process is gone")


@contextlib.contextmanager
def atomic_path(path: Path) -> Iterator[Path]:
    """A temporary name beside ``path`` to write the file to (hidden, this process's, ``path``'s
    suffix kept for writers that read the format from it): renamed to ``path`` when the block
    ends, removed when it raises. A reader sees the old file or the whole new one, never part."""
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}-{threading.get_ident()}{path.suffix}")
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def write_text(path: Path, text: str, *, encoding: str = "utf-8") -> None:
    """``text`` at ``path``, atomically (:func:`atomic_path`)."""
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding=encoding)


def json_text(obj: Any, *, indent: int | None = 2) -> str:
    """``obj`` as strict JSON (RFC 8259): NaN and infinities, which JSON cannot spell, are null
    (a value not defined, or not finite), numpy scalars and arrays plain numbers and lists."""
    return json.dumps(finite_or_null(obj), indent=indent, sort_keys=False, default=_json_default, allow_nan=False)


def finite_or_null(o: Any) -> Any:
    """``o`` with every NaN or infinite float (numpy's too, in dicts, lists, tuples and arrays) as
    None: what strict JSON spells null."""
    if isinstance(o, float | np.floating):
        return float(o) if math.isfinite(o) else None
    if isinstance(o, dict):
        return {k: finite_or_null(v) for k, v in o.items()}
    if isinstance(o, list | tuple):
        return [finite_or_null(v) for v in o]
    if isinstance(o, np.ndarray):
        return finite_or_null(o.tolist())
    return o


def write_json(path: Path, obj: Any) -> None:
    """``obj`` as strict JSON at ``path`` (:func:`json_text`), atomically."""
    write_text(path, json_text(obj) + "\n")


def run_relative(path: Path | str, run: Path) -> str:
    """``path`` as a run's records name it: relative to the run directory when it lies in the
    folder that holds the run (``filter/trajectory.parquet``, ``../log.mcap`` for a log beside
    it), else absolute (a dataset that stays where it is). The same run made in another folder,
    or copied there with its log, records the same text."""
    where, home = Path(path).resolve(), run.resolve()
    if where.is_relative_to(home.parent):
        return Path(os.path.relpath(where, home)).as_posix()
    return where.as_posix()


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _json_default(o: Any) -> Any:
    if isinstance(o, np.integer):
        return int(o)
    if isinstance(o, np.floating):
        return float(o)
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    if dataclasses.is_dataclass(o) and not isinstance(o, type):
        return dataclasses.asdict(o)
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def sha256_of(path: Path, *, leave_out: Sequence[str] = ()) -> str:
    """Digest of a file, or of a directory's files (names and contents, sorted; those named in
    ``leave_out``, relative to it, left out)."""
    h = hashlib.sha256()
    files = sorted(p for p in path.rglob("*") if p.is_file()) if path.is_dir() else [path]
    files = [f for f in files if not path.is_dir() or f.relative_to(path).as_posix() not in leave_out]
    for f in files:
        if path.is_dir():
            h.update(f.relative_to(path).as_posix().encode() + b"\0")
        with open(f, "rb") as fh:
            while chunk := fh.read(1 << 22):
                h.update(chunk)
    return h.hexdigest()


def _write_table(table: pa.Table, path: Path) -> None:
    # Dictionary encoding never pays on measured floats, and it is most of the write time.
    pq.write_table(table, path, compression="snappy", use_dictionary=False, write_statistics=["t"])


_ARROW_TYPES = {
    np.dtype(np.float64): pa.float64(),
    np.dtype(np.float32): pa.float32(),
    np.dtype(np.int32): pa.int32(),
    np.dtype(np.int64): pa.int64(),
}


def _arrow(a: np.ndarray) -> pa.Array:
    """A numpy array as an Arrow array without a copy (and without pyarrow importing pandas)."""
    a = np.ascontiguousarray(a)
    if a.dtype == np.bool_:  # Arrow packs booleans in bits
        bits = np.packbits(a, bitorder="little")
        return pa.Array.from_buffers(pa.bool_(), a.shape[0], [None, pa.py_buffer(bits)])
    return pa.Array.from_buffers(_ARROW_TYPES[a.dtype], a.shape[0], [None, pa.py_buffer(a)])


def _table(cols: dict[str, Any]) -> pa.Table:
    arrays = [c if isinstance(c, pa.Array) else _arrow(np.asarray(c)) for c in cols.values()]
    return pa.Table.from_arrays(arrays, names=list(cols))


def poses_table(p: Poses) -> pa.Table:
    cols: dict[str, Any] = {"t": p.t, "x": p.x, "y": p.y, "theta": p.theta}
    if p.v is not None and p.w is not None:
        cols["v"], cols["w"] = p.v, p.w
    return _table(cols)


def _scan_columns(t: np.ndarray, ranges: np.ndarray, odom: np.ndarray, ref: np.ndarray | None) -> pa.Table:
    m, b = ranges.shape
    offsets = _arrow(np.arange(0, (m + 1) * b, b, dtype=np.int32 if m * b < 2**31 else np.int64))
    values = _arrow(ranges.reshape(-1))
    list_type = pa.ListArray if offsets.type == pa.int32() else pa.LargeListArray
    cols: dict[str, Any] = {
        "t": t,
        "ranges": list_type.from_arrays(offsets, values),
        "odom_x": odom[:, 0],
        "odom_y": odom[:, 1],
        "odom_theta": odom[:, 2],
    }
    if ref is not None:
        cols["ref_x"], cols["ref_y"], cols["ref_theta"] = ref[:, 0], ref[:, 1], ref[:, 2]
    return _table(cols)


class ScanTableWriter:
    """Writes scans.parquet row group by row group on a thread of its own.

    Parquet encoding releases the GIL, so the table is written while the log is still
    being read. Nothing is visible under ``path`` until ``close`` succeeds.
    """

    def __init__(self, path: Path) -> None:
        from concurrent.futures import ThreadPoolExecutor

        self.path = path
        self._tmp = path.with_name(path.name + ".part")
        self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="scans-writer")
        self._writer: pq.ParquetWriter | None = None
        self._pending: list[Any] = []

    def _write(self, table: pa.Table) -> None:
        if self._writer is None:
            self._writer = pq.ParquetWriter(
                self._tmp, table.schema, compression="snappy", use_dictionary=False, write_statistics=["t"]
            )
        self._writer.write_table(table)

    def write(self, t: np.ndarray, ranges: np.ndarray, odom: np.ndarray, ref: np.ndarray | None) -> None:
        table = _scan_columns(np.ascontiguousarray(t), ranges, odom, ref)
        self._pending.append(self._pool.submit(self._write, table))

    def close(self) -> None:
        try:
            for f in self._pending:
                f.result()
            if self._writer is not None:
                self._writer.close()
            os.replace(self._tmp, self.path)
        except BaseException:
            self.abort()
            raise
        finally:
            self._pool.shutdown(wait=True)

    def abort(self) -> None:
        for f in self._pending:
            f.cancel()
        self._pool.shutdown(wait=True)
        if self._writer is not None:
            with contextlib.suppress(Exception):
                self._writer.close()
        self._tmp.unlink(missing_ok=True)


def scans_table(s: Scans, reference: Poses | None = None) -> pa.Table:
    """The scans.parquet table: ranges as list<float32>, odometry (and reference) at each scan."""
    ref = None
    if reference is not None and len(reference) > 0:
        from pipeline.geometry import poses_at_rows

        ref = poses_at_rows(reference.t, reference.xyt, s.t)[0]
    return _scan_columns(s.t, s.ranges, s.odom, ref)


def write_ingest(folder: Path, data: LogData, *, scans_written: bool = False) -> dict[str, str]:
    """The ingest tables into ``folder``; returns the names written.

    ``scans_written``: a :class:`ScanTableWriter` already wrote scans.parquet there.
    """
    written = {}
    _write_table(poses_table(data.odometry), folder / "odometry.parquet")
    written["odometry"] = "odometry.parquet"
    if scans_written:
        written["scans"] = "scans.parquet"
    elif data.scans is not None:
        _write_table(scans_table(data.scans, data.reference), folder / "scans.parquet")
        written["scans"] = "scans.parquet"
    if data.reference is not None:
        _write_table(poses_table(data.reference), folder / "reference.parquet")
        written["reference"] = "reference.parquet"
        write_tum(folder / "reference.tum", data.reference)  # for evo, as it is
        written["reference_tum"] = "reference.tum"
    if data.estimate is not None:
        _write_table(poses_table(data.estimate), folder / "estimate.parquet")
        write_tum(folder / "estimate.tum", data.estimate)
        written["estimate"] = "estimate.parquet"
        written["estimate_tum"] = "estimate.tum"
    if data.cmd_vel is not None:
        c = data.cmd_vel
        _write_table(_table({"t": c.t, "v": c.v, "w": c.w}), folder / "cmd_vel.parquet")
        written["cmd_vel"] = "cmd_vel.parquet"
    return written


def read_json(path: Path, *, missing: str | None = None) -> dict[str, Any]:
    """A JSON object file of the run: a BadInputError naming the file and the line for one
    that is not valid JSON, and ``missing`` (or "no such file") for one that is not there."""
    try:
        obj = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise BadInputError(path, None, missing or "no such file") from None
    except UnicodeDecodeError as err:
        raise BadInputError(path, f"byte {err.start}", "not UTF-8 text; expected JSON") from None
    except json.JSONDecodeError as err:
        raise BadInputError(path, f"line {err.lineno}", f"not valid JSON: {err.msg}") from err
    if not isinstance(obj, dict):
        raise BadInputError(path, None, f"expected a JSON object, found {type(obj).__name__}")
    return obj


def read_meta(run: Path, stage: str = INGEST) -> dict[str, Any]:
    """RUN/<stage>/meta.json (:func:`read_json`)."""
    return read_json(run / stage / "meta.json", missing=f"no {stage} output here; run `bayeslog {stage}` first")


def _read(path: Path) -> pa.Table:
    try:
        return pq.read_table(path)
    except FileNotFoundError:
        raise BadInputError(path, None, "missing; run `bayeslog ingest` first") from None
    except pa.ArrowException as err:
        raise BadInputError(path, None, f"not a readable Parquet table: {err}") from err


def _poses(t: pa.Table) -> Poses:
    cols = {n: t.column(n).to_numpy() for n in t.column_names}
    return Poses(cols["t"], cols["x"], cols["y"], cols["theta"], cols.get("v"), cols.get("w"))


def load_ingest(run: Path) -> LogData:
    """The ingest tables of a run, back as a :class:`LogData`."""
    meta = read_meta(run)
    folder = run / INGEST
    odometry = _poses(_read(folder / "odometry.parquet"))
    scans = None
    if (folder / "scans.parquet").exists():
        t = _read(folder / "scans.parquet")
        lasr = meta["laser"]
        flat = t.column("ranges").combine_chunks()
        values = flat.flatten().to_numpy(zero_copy_only=False)
        ranges = (
            values.reshape(t.num_rows, -1) if t.num_rows else np.zeros((0, len(lasr["angles"])), np.float32)
        )
        odom = np.stack([t.column(c).to_numpy() for c in ("odom_x", "odom_y", "odom_theta")], axis=-1)
        scans = Scans(
            t.column("t").to_numpy(),
            ranges,
            np.asarray(lasr["angles"]),
            lasr["range_min"],
            lasr["range_max"],
            odom=odom,
            mount=tuple(lasr["mount"]),
            frame=lasr.get("frame", "laser"),
        )
    reference = (
        _poses(_read(folder / "reference.parquet")) if (folder / "reference.parquet").exists() else None
    )
    cmd_vel = None
    if (folder / "cmd_vel.parquet").exists():
        c = _read(folder / "cmd_vel.parquet")
        cmd_vel = Twists(*(c.column(n).to_numpy() for n in ("t", "v", "w")))
    estimate = _poses(_read(folder / "estimate.parquet")) if (folder / "estimate.parquet").exists() else None
    return LogData(odometry, scans, reference, cmd_vel, None, time_base=meta.get("time_base", "epoch"),
                   estimate=estimate)


def _read_columns(path: Path, columns: list[str] | None = None) -> pa.Table:
    try:
        return pq.read_table(path, columns=columns)
    except FileNotFoundError:
        raise BadInputError(path, None, "missing; run `bayeslog ingest` first") from None
    except (pa.ArrowException, KeyError) as err:
        raise BadInputError(path, None, f"not a readable scans table: {err}") from err


def load_scan_poses(run: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """(t, odometry pose at each scan (M, 3), reference pose at each scan or None): the
    scans table without its ranges."""
    path = run / INGEST / "scans.parquet"
    schema = pq.read_schema(path) if path.exists() else None
    if schema is None:
        raise BadInputError(path, None, "missing: the run has no scans (ingest a log with laser scans)")
    names = ["t", "odom_x", "odom_y", "odom_theta"]
    has_ref = "ref_x" in schema.names
    t = _read_columns(path, [*names, *(["ref_x", "ref_y", "ref_theta"] if has_ref else [])])
    col = lambda n: t.column(n).to_numpy()  # noqa: E731
    odom = np.column_stack([col("odom_x"), col("odom_y"), col("odom_theta")])
    ref = np.column_stack([col("ref_x"), col("ref_y"), col("ref_theta")]) if has_ref else None
    return col("t"), odom, ref


def load_reference(run: Path) -> Poses:
    """The run's reference poses (RUN/ingest/reference.parquet)."""
    return _poses(_read(run / INGEST / "reference.parquet"))


def load_odometry(run: Path) -> Poses:
    """The run's odometry table."""
    return _poses(_read(run / INGEST / "odometry.parquet"))


def load_cmd_vel(run: Path) -> Twists | None:
    path = run / INGEST / "cmd_vel.parquet"
    if not path.exists():
        return None
    c = _read(path)
    return Twists(*(c.column(n).to_numpy() for n in ("t", "v", "w")))


def write_table(path: Path, cols: dict[str, Any]) -> None:
    """A Parquet table of numpy columns (written to a temporary name, then renamed)."""
    with atomic_path(path) as tmp:
        _write_table(_table(cols), tmp)


def read_text_file(path: Path, expected: str, *, missing: str = "no such file or directory") -> str:
    """A UTF-8 text file's text, or a BadInputError: ``missing``, unreadable, or not text
    (naming the line of the first byte that is not UTF-8, and what was ``expected``)."""
    try:
        data = path.read_bytes()
    except FileNotFoundError as err:
        raise BadInputError(path, None, missing) from err
    except OSError as err:
        raise BadInputError(path, None, f"cannot read: {err.strerror}") from err
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as err:
        line = data.count(b"\n", 0, err.start) + 1
        raise BadInputError(path, f"line {line}", f"not UTF-8 text at byte {err.start}; expected {expected}") from err


def read_number_rows(path: Path, columns: int, layout: str) -> np.ndarray:
    """A text file of ``columns`` numbers a line ('#' comments, blank lines skipped)."""
    rows = []
    lines = read_text_file(path, f"{columns} numbers a line '{layout}'").split("\n")  # as editors count lines
    for i, line in enumerate(lines, start=1):
        s = line.strip()
        if not s or s.startswith("#"):
            continue
        parts = s.replace(",", " ").split()
        if len(parts) != columns:
            raise BadInputError(path, f"line {i}", f"expected {columns} numbers '{layout}', got {len(parts)}")
        try:
            rows.append([float(v) for v in parts])
        except ValueError as err:
            raise BadInputError(path, f"line {i}", f"expected numbers: {err}") from None
    return np.asarray(rows, dtype=np.float64).reshape(-1, columns)


def read_tum(path: Path) -> Poses:
    """A TUM trajectory (t x y z qx qy qz qw per line, '#' comments) as planar poses."""
    from pipeline.geometry import yaw_from_quaternion

    a = read_number_rows(path, 8, "t x y z qx qy qz qw")
    if a.shape[0] == 0:
        raise BadInputError(path, None, "no poses in the TUM file")
    if not np.isfinite(a[:, 0]).all():
        i = int(np.argmax(~np.isfinite(a[:, 0])))
        raise BadInputError(path, f"pose {i + 1}", f"timestamp {a[i, 0]} is not a finite number")
    if (np.diff(a[:, 0]) <= 0).any():
        i = int(np.argmax(np.diff(a[:, 0]) <= 0))
        raise BadInputError(path, f"pose {i + 2}", "timestamps must increase")
    return Poses(a[:, 0], a[:, 1], a[:, 2], yaw_from_quaternion(a[:, 4], a[:, 5], a[:, 6], a[:, 7]))


def write_tum(path: Path, poses: Poses) -> None:
    """Poses as a TUM trajectory file (z = 0, rotation about z), readable by evo."""
    from pipeline.geometry import quaternion_from_yaw

    qx, qy, qz, qw = quaternion_from_yaw(poses.theta)
    body = "".join(
        f"{t:.9f} {x:.9g} {y:.9g} 0 {a:.9g} {b:.9g} {c:.9g} {d:.9g}\n"
        for t, x, y, a, b, c, d in zip(poses.t, poses.x, poses.y, qx, qy, qz, qw, strict=True)
    )
    write_text(path, "# timestamp tx ty tz qx qy qz qw\n" + body)
