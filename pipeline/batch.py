"""Many runs at once: logs x a parameter sweep, on a local process pool or a Dask cluster.

Each task is one :func:`pipeline.stages.run.run_pipeline` into its own run directory,
``RUNS/<log>[/<sweep point>]``. Nothing else is shared between tasks, so a task that fails,
or a worker that dies, costs only that task, and its rerun resumes (stages already written
are up to date and skipped). A pipeline error (a bad log, a diverged filter with
``filter.fail_on_divergence``) is a *result*: the task is reported as failed, never
retried. Any other exception is retried ``retries`` times; on Dask, a task whose worker
died is rescheduled by Dask itself (up to ``distributed.scheduler.allowed-failures``).
"""

from __future__ import annotations

import hashlib
import itertools
import os
import re
import time
from collections import Counter, deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pipeline.config import Config, check_value, read_value, split_assignment
from pipeline.errors import BadConfigError, BadInputError, BayeslogError
from pipeline.store import atomic_path

OK, FAILED = "ok", "failed"

#: Config keys that name files: made absolute before tasks leave this process, because a
#: Dask worker's working directory is not ours.
_PATH_KEYS = (("map", "file"), ("evaluate", "reference"), ("map", "build_poses"))
_NOT_PATHS = {("map", "build_poses"): ("reference", "odometry")}

_UNSAFE = re.compile(r"[^A-Za-z0-9._+-]")
_MAX_NAME = 120

Row = dict[str, Any]
Progress = Callable[[Row], None]


@dataclass(frozen=True)
class Task:
    """One run of the batch."""

    log: Path  # absolute
    run: Path  # absolute: RUNS/name
    name: str  # the run directory relative to RUNS, e.g. "office/filter.max_particles-1000"
    overrides: dict[str, Any]  # the sweep point: {"section.key": checked value}


def sweep_grid(sweeps: Sequence[str]) -> list[dict[str, Any]]:
    """The sweep points of ``section.key=v1,v2,...`` items: their cartesian product.

    Points come in a stable order (the items as given, the last varying fastest); each is
    ``{"section.key": checked value}``. No items: one empty point. An unknown key, a bad
    value, a key swept twice or a value given twice is a BadConfigError naming it.
    """
    axes: list[tuple[str, list[Any]]] = []
    for item in sweeps:
        section, key, rhs = split_assignment(item, "--sweep", "section.key=value1,value2,...")
        if not rhs:
            raise BadConfigError(f"--sweep {item}: expected section.key=value1,value2,...")
        dotted = f"{section}.{key}"
        if any(d == dotted for d, _ in axes):
            raise BadConfigError(f"--sweep {dotted}: swept twice; give all its values in one --sweep")
        values: list[Any] = []
        for text in rhs.split(","):
            if not text.strip():
                raise BadConfigError(f"--sweep {item}: an empty value")
            value = check_value(section, key, read_value(text.strip()), "--sweep ")
            if value in values:
                raise BadConfigError(f"--sweep {item}: {_text(value)} given twice")
            values.append(value)
        axes.append((dotted, values))
    return [dict(zip([d for d, _ in axes], combo, strict=True)) for combo in itertools.product(*(v for _, v in axes))]


def _text(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    return repr(v) if isinstance(v, float) else str(v)


def _digest(text: str) -> str:
    return hashlib.sha1(text.encode()).hexdigest()[:8]


def _safe(name: str) -> str:
    """``name`` as one portable path component: no separators, no hidden names, not too long."""
    out = _UNSAFE.sub("_", name)
    if out.startswith("."):
        out = "_" + out[1:]
    if len(out) > _MAX_NAME:
        out = out[: _MAX_NAME - 9] + "-" + _digest(name)
    return out or "_"


def _log_names(logs: Sequence[Path]) -> list[str]:
    """A distinct folder name per (absolute, distinct) log: its stem; where stems clash, its
    name with the suffix (``a_bag``, ``a_mcap``), then as many parent folders as it takes
    (``robot1_log_bag``), and last a digest of the path. The same logs give the same names."""

    def candidate(p: Path, level: int) -> str:
        if level == 0:
            return _safe(p.stem or p.name)
        full = f"{p.stem}_{p.suffix[1:]}" if p.suffix else p.name
        parents = p.parent.parts[1:]  # not the root
        if level - 1 <= len(parents):
            return _safe("_".join([*parents[len(parents) - (level - 1):], full]))
        return _safe("_".join([*parents, full]) + "-" + _digest(str(p)))

    levels = [0] * len(logs)
    while True:
        names = [candidate(p, lv) for p, lv in zip(logs, levels, strict=True)]
        counts = Counter(names)
        clashing = [i for i, n in enumerate(names) if counts[n] > 1]
        if not clashing:
            return names
        for i in clashing:
            # the last level (with the digest) is distinct for distinct paths
            levels[i] = min(levels[i] + 1, len(logs[i].parent.parts) + 1)


def _point_names(grid: Sequence[dict[str, Any]]) -> list[str]:
    """A folder name per sweep point, ``filter.max_particles-1000+motion.alpha1-0.1``: Make can
    name it as a target (no ``=``, ``,``, ``:`` or spaces)."""
    names = [_safe("+".join(f"{k}-{_text(v)}" for k, v in point.items())) for point in grid]
    counts = Counter(names)
    # distinct values may look alike once made safe (a/b, a_b): tell them apart
    return [n if counts[n] == 1 else _safe(f"{n}-{_digest(repr(sorted(p.items())))}") for n, p in zip(names, grid, strict=True)]


def _absolute(path: Path) -> Path:
    return Path(os.path.abspath(path))


def _absolute_values(dotted: dict[str, Any]) -> dict[str, Any]:
    out = dict(dotted)
    for section, key in _PATH_KEYS:
        v = out.get(f"{section}.{key}")
        if isinstance(v, str) and v and v not in _NOT_PATHS.get((section, key), ()):
            out[f"{section}.{key}"] = str(_absolute(Path(v)))
    return out


def _absolute_config(conf: Config) -> Config:
    flat = _absolute_values({f"{s}.{k}": v for s, keys in conf.items() for k, v in keys.items()})
    out: Config = {}
    for dotted, v in flat.items():
        s, k = dotted.split(".", 1)
        out.setdefault(s, {})[k] = v
    return out


def plan(logs: Sequence[Path], runs_dir: Path, sweeps: Sequence[str]) -> list[Task]:
    """One task per log and sweep point (log-major), each with its own run directory.

    ``RUNS/<log>`` without sweeps, else ``RUNS/<log>/<point>`` (see :func:`_log_names`,
    :func:`_point_names`). A missing log, or one given twice, is a BadInputError.
    """
    grid = sweep_grid(sweeps)
    paths = [_absolute(p) for p in logs]
    seen: dict[Path, Path] = {}
    for given, p in zip(logs, paths, strict=True):
        if not p.exists():
            raise BadInputError(given, None, "no such log")
        if p in seen:
            raise BadInputError(given, None, f"given twice (also as {seen[p]})")
        seen[p] = given
    runs = _absolute(runs_dir)
    points = _point_names(grid) if sweeps else [""]
    tasks = []
    for log, log_name in zip(paths, _log_names(paths), strict=True):
        for point, point_name in zip(grid, points, strict=True):
            name = f"{log_name}/{point_name}" if point_name else log_name
            tasks.append(Task(log, runs / name, name, _absolute_values(point)))
    return tasks


def _task_config(base: Config, overrides: dict[str, Any]) -> Config:
    """The base (--config, --set) with the sweep point over it: a swept key wins."""
    user: Config = {s: dict(keys) for s, keys in base.items()}
    for dotted, value in overrides.items():
        section, key = dotted.split(".", 1)
        user.setdefault(section, {})[key] = value
    return user


def _row(task: Task) -> Row:
    return {"name": task.name, "log": str(task.log), **task.overrides, "status": OK, "error": "",
            "seconds": None, "host": "", "pid": None, "ran": ""}


def run_task(task: Task, base: Config, map_path: Path | None, force: bool) -> Row:
    """Run one task where it is called (a pool or Dask worker) and return its row.

    A pipeline error makes a ``failed`` row with its message: retrying cannot mend a bad
    log. Anything else propagates, for the caller's retry.
    """
    import socket

    from pipeline.stages.run import run_pipeline

    row = _row(task)
    row.update(host=socket.gethostname(), pid=os.getpid())
    t0 = time.perf_counter()
    try:
        summary = run_pipeline(task.log, task.run, user=_task_config(base, task.overrides), map_path=map_path, force=force)
    except BayeslogError as err:
        row.update(status=FAILED, error=str(err))
    else:
        row["ran"] = " ".join(summary["ran"])
    row["seconds"] = round(time.perf_counter() - t0, 3)
    return row


def _crashed(task: Task, err: BaseException, attempts: int) -> Row:
    row = _row(task)
    if type(err).__name__ == "KilledWorker":
        # Dask gave up: the task was running on each of allowed-failures workers that died
        row.update(status=FAILED, error="its worker died on every try (distributed.scheduler.allowed-failures)")
        return row
    first = (str(err).splitlines() or [""])[0]
    what = f"{type(err).__name__}: {first}" if first else type(err).__name__
    row.update(status=FAILED, error=f"{what} (after {attempts} attempt{'s' if attempts != 1 else ''})")
    return row


def run_batch(
    tasks: Sequence[Task],
    *,
    base: Config | None = None,
    map_path: Path | None = None,
    force: bool = False,
    scheduler: str | None = None,
    workers: int = 2,
    retries: int = 2,
    connect_timeout: float | None = None,
    progress: Progress | None = None,
) -> list[Row]:
    """Run every task; the rows in the tasks' order, one per task, ``ok`` or ``failed``.

    With ``scheduler`` (``tcp://HOST:PORT``), on that Dask cluster: the workers must see the
    logs and RUNS at the same paths (a shared filesystem) and have bayeslog installed.
    Without, on ``workers`` local processes. ``progress`` is called with each row as it
    comes. An unreachable scheduler (after ``connect_timeout`` seconds; None: Dask's
    ``distributed.comm.timeouts.connect``) is a BadConfigError naming it.
    """
    if workers < 1:
        raise BadConfigError(f"--workers {workers}: expected at least 1")
    if retries < 0:
        raise BadConfigError(f"--retries {retries}: expected 0 or more")
    args = (_absolute_config(base or {}), _absolute(map_path) if map_path is not None else None, force)
    if not tasks:
        return []
    if scheduler:
        return _run_dask(tasks, args, scheduler=scheduler, retries=retries, timeout=connect_timeout, progress=progress)
    return _run_local(tasks, args, workers=workers, retries=retries, progress=progress)


def share_cores(workers: int) -> None:
    """In one of ``workers`` processes on this machine: numba's parallel kernels use this process's
    share of the cores. Each would otherwise start a thread per core, and with more threads than
    cores every parallel region may wait for a descheduled thread."""
    import numba

    most = int(numba.config.NUMBA_NUM_THREADS)  # type: ignore[attr-defined]  # the pool's size, fixed at import
    numba.set_num_threads(max(1, min(most, (os.cpu_count() or 1) // max(1, workers))))


def _run_local(tasks: Sequence[Task], args: tuple[Any, ...], *, workers: int, retries: int,
               progress: Progress | None) -> list[Row]:
    import multiprocessing
    from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
    from concurrent.futures.process import BrokenProcessPool

    # spawn: a fork of a process with numba's and pyarrow's threads can deadlock
    ctx = multiprocessing.get_context("spawn")
    rows: list[Row | None] = [None] * len(tasks)
    attempts = [0] * len(tasks)
    todo = deque(range(len(tasks)))

    def settle(i: int, fut: Future[Row]) -> None:
        err = fut.exception()
        if err is not None and attempts[i] <= retries:
            todo.append(i)
            return
        row = fut.result() if err is None else _crashed(tasks[i], err, attempts[i])
        rows[i] = row
        if progress:
            progress(row)

    pool = ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=share_cores, initargs=(workers,))
    running: dict[Future[Row], int] = {}
    try:
        while todo or running:
            # No more in flight than workers: each submitted task has a process of its own,
            # so when a process dies and breaks the pool, every task in flight had started
            # (and is charged an attempt) and none merely queued is.
            while todo and len(running) < workers:
                i = todo.popleft()
                attempts[i] += 1
                running[pool.submit(run_task, tasks[i], *args)] = i
            done, _ = wait(running, return_when=FIRST_COMPLETED)
            broken = any(isinstance(f.exception(), BrokenProcessPool) for f in done)
            if broken:  # the rest fail with it too; settle them all, then a fresh pool
                done, _ = wait(running)
            for fut in done:
                settle(running.pop(fut), fut)
            if broken:
                pool.shutdown(wait=False, cancel_futures=True)
                pool = ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=share_cores,
                                           initargs=(workers,))
    finally:
        pool.shutdown(wait=False, cancel_futures=True)
    return [r for r in rows if r is not None]


def _run_dask(tasks: Sequence[Task], args: tuple[Any, ...], *, scheduler: str, retries: int, timeout: float | None,
              progress: Progress | None) -> list[Row]:
    import uuid

    from distributed import Client, as_completed

    try:
        extra = {} if timeout is None else {"timeout": timeout}
        client = Client(scheduler, set_as_default=False, **extra)
    except (OSError, ValueError) as err:
        first = (str(err).splitlines() or [""])[0]
        raise BadConfigError(f"--scheduler {scheduler}: cannot reach the Dask scheduler ({first})") from err
    rows: list[Row | None] = [None] * len(tasks)
    batch = uuid.uuid4().hex[:8]
    with client:
        futures = {
            # a key of its own per task and batch: two batches of the same runs are two jobs
            client.submit(run_task, task, *args, key=f"bayeslog-run-{batch}-{i}", retries=retries, pure=False): i
            for i, task in enumerate(tasks)
        }
        try:
            for fut in as_completed(futures, loop=client.loop):  # not the default client: we set none
                i = futures[fut]
                row = fut.result() if fut.status == "finished" else _crashed(tasks[i], _dask_error(fut), retries + 1)
                rows[i] = row
                if progress:
                    progress(row)
        finally:
            client.cancel([f for f in futures if not f.done()])
    return [r for r in rows if r is not None]


def _dask_error(fut: Any) -> BaseException:
    """What a Dask future that did not finish failed with."""
    from concurrent.futures import CancelledError

    try:
        err = fut.exception()
    except CancelledError as cancelled:  # a cancelled future (e.g. the scheduler lost it) raises
        return cancelled
    return err if isinstance(err, BaseException) else RuntimeError(f"task {fut.key} ended as {fut.status}")


def write_csv(path: Path, rows: Sequence[Row]) -> None:
    """The rows as CSV at ``path``, written under a temporary name and renamed."""
    import pandas as pd

    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path) as tmp:
        pd.DataFrame(list(rows)).to_csv(tmp, index=False)

