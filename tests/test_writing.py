"""What every writer goes through: atomic_path (the old file or the whole new one) and TOML out."""

from __future__ import annotations

import math
import tomllib
from pathlib import Path

import numpy as np
import pytest

from pipeline.config import toml_text, toml_value
from pipeline.store import atomic_path, write_text


def test_a_failed_write_leaves_the_old_file_and_no_temporary(tmp_path: Path) -> None:
    path = tmp_path / "a.toml"
    write_text(path, "old\n")
    with pytest.raises(RuntimeError), atomic_path(path) as tmp:
        assert tmp.parent == path.parent and tmp.suffix == ".toml" and tmp.name.startswith(".")
        tmp.write_text("half")
        raise RuntimeError("disk full")
    assert path.read_text() == "old\n" and sorted(p.name for p in tmp_path.iterdir()) == ["a.toml"]
    with atomic_path(path) as tmp:
        tmp.write_text("new\n")
        assert path.read_text() == "old\n"  # not before the block ends
    assert path.read_text() == "new\n" and sorted(p.name for p in tmp_path.iterdir()) == ["a.toml"]


def test_toml_text_reads_back_with_numpy_scalars_and_odd_values() -> None:
    doc = {"motion": {"alpha1": np.float64(0.05), "n": np.int64(3), "noise": 'say "hi" \\ there', "on": True,
                      "x": math.nan, "ll": -math.inf, "fitted": {"readings": np.int32(7)}}}
    back = tomllib.loads(toml_text(doc, ["a comment", ""]))
    m = back["motion"]
    assert m["alpha1"] == 0.05 and m["n"] == 3 and m["noise"] == 'say "hi" \\ there' and m["on"] is True
    assert math.isnan(m["x"]) and m["ll"] == -math.inf and m["fitted"] == {"readings": 7}
    assert toml_text({"s": {"k": 1}}, ["a comment", ""]).startswith("# a comment\n#\n[s]\n")
    assert [toml_value(v) for v in (True, 0.2, "beam", math.nan, 5)] == ["true", "0.2", '"beam"', "nan", "5"]


def test_a_broken_json_file_of_the_run_is_one_clear_error(tmp_path: Path) -> None:
    from pipeline.errors import BadInputError
    from pipeline.store import read_json, read_meta

    (tmp_path / "filter").mkdir()
    meta = tmp_path / "filter" / "meta.json"
    meta.write_text('{"stage": "filter",\n "x": }\n')
    with pytest.raises(BadInputError, match=r"meta.json: line 2: not valid JSON"):
        read_meta(tmp_path, "filter")
    meta.write_bytes(b'{"stage": "\xff"}')
    with pytest.raises(BadInputError, match=r"meta.json: byte 11: not UTF-8"):
        read_meta(tmp_path, "filter")
    meta.write_text("[1, 2]")
    with pytest.raises(BadInputError, match="expected a JSON object, found list"):
        read_json(meta)
    with pytest.raises(BadInputError, match="no evaluate output here; run `bayeslog evaluate` first"):
        read_meta(tmp_path, "evaluate")


def test_a_run_that_is_a_file_is_one_line_with_exit_2_and_the_file_is_untouched(tmp_path: Path) -> None:
    from typer.testing import CliRunner

    from cli.main import app
    from tests.conftest import dataset

    f = tmp_path / "F"
    f.write_text("x\n")
    log = str(dataset("wean-hall/robotdata1.log"))
    for out, words in ((f, f"{f}: is a file; expected a run directory"),
                       (f / "run", f"{f / 'run'}: a parent of the run directory is a file")):
        r = CliRunner().invoke(app, ["ingest", log, "-o", str(out), "-q"])
        assert r.exit_code == 2 and words in r.stderr, r.stderr
        assert len(r.stderr.strip().splitlines()) == 1
    assert f.read_text() == "x\n" and sorted(p.name for p in tmp_path.iterdir()) == ["F"]


def test_a_run_in_a_folder_we_may_not_write_is_one_line_with_exit_2(tmp_path: Path) -> None:
    import os
    import shutil
    import subprocess
    import sys

    from tests.conftest import dataset

    setpriv = shutil.which("setpriv")
    if setpriv is None or os.geteuid() != 0:  # as another user the folder's mode alone says no
        pytest.skip("needs root and setpriv to drop the override of file permissions")
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    r = subprocess.run(
        [setpriv, "--bounding-set=-dac_override,-dac_read_search,-fowner", "--inh-caps=-all",
         sys.executable, "-m", "cli.main", "ingest", str(dataset("wean-hall/robotdata1.log")), "-o", str(ro / "run")],
        capture_output=True, text=True, cwd=Path(__file__).resolve().parents[1], timeout=120,
    )
    assert r.returncode == 2, r.stderr
    assert r.stderr.strip() == f"bayeslog: error: {ro / 'run'}: permission denied: cannot write the run here"
    assert list(ro.iterdir()) == []


def test_every_stage_command_removes_the_temporaries_of_dead_processes_and_says_so(tmp_path: Path) -> None:
    import os
    import socket
    import subprocess

    from typer.testing import CliRunner

    from cli.main import app
    from tests.conftest import dataset

    done = subprocess.Popen(["true"])
    done.wait()  # its pid is a dead process's
    host = socket.gethostname()
    run = tmp_path / "run"
    run.mkdir()
    dead = run / f".filter.tmp-{host}-{done.pid}-k2x8"
    live = run / f".review.tmp-{host}-{os.getpid()}-q7zz"
    for d in (dead, live):
        d.mkdir()
        (d / "part.parquet").write_bytes(b"half")
    r = CliRunner().invoke(app, ["map", "load", str(dataset("wean-hall/wean.dat")), str(run)])
    assert r.exit_code == 0, r.output
    assert f"removed 1 temporary folder that dead processes left in {run}: {dead.name}" in r.stderr
    assert not dead.exists() and live.exists()  # a live process's is its own business


def _strict(text: str) -> object:
    import json

    def refuse(name: str) -> None:
        raise ValueError(f"not JSON: {name}")

    return json.loads(text, parse_constant=refuse)  # what JSON.parse and jq accept


def test_json_is_strict_nan_and_infinities_null(tmp_path: Path) -> None:
    from pipeline.store import json_text, read_json, write_json

    obj = {"a": math.nan, "b": [1.0, -math.inf, np.float32("nan")], "c": np.array([np.inf, 2.5]),
           "d": (np.float64(3.0), np.int64(4)), "e": {"f": None, "g": "NaN"}}
    want = {"a": None, "b": [1.0, None, None], "c": [None, 2.5], "d": [3.0, 4], "e": {"f": None, "g": "NaN"}}
    assert _strict(json_text(obj)) == want
    write_json(tmp_path / "m.json", obj)
    assert _strict((tmp_path / "m.json").read_text()) == want == read_json(tmp_path / "m.json")


def test_paths_are_named_relative_to_the_run_when_they_lie_beside_it(tmp_path: Path) -> None:
    from pipeline.store import run_relative

    run = tmp_path / "a" / "run"
    assert run_relative(run / "filter" / "trajectory.parquet", run) == "filter/trajectory.parquet"
    assert run_relative(tmp_path / "a" / "log.mcap", run) == "../log.mcap"
    assert run_relative(run, run) == "."
    far = Path("/usr/share/some.yaml")
    assert run_relative(far, run) == "/usr/share/some.yaml"  # a file that stays where it is


@pytest.mark.slow
def test_two_demos_in_different_folders_record_the_same_paths(tmp_path: Path) -> None:
    from typer.testing import CliRunner

    from cli.main import app

    texts = []
    for out in (tmp_path / "one", tmp_path / "x" / "y" / "two"):
        r = CliRunner().invoke(app, ["demo", "-o", str(out), "--quiet"])
        assert r.exit_code == 0, r.output
        meta = (out / "run" / "ingest" / "meta.json").read_text()
        metrics = (out / "run" / "evaluate" / "metrics.json").read_text()
        for text in (meta, metrics, (out / "run" / "filter" / "meta.json").read_text()):
            _strict(text)
            assert str(tmp_path) not in text
        texts.append((_strict(meta)["source"], _strict(metrics)["estimate"], _strict(metrics)["reference"]))  # type: ignore[index]
    assert texts[0] == texts[1] == ("../office.mcap", "filter/trajectory.parquet", "ingest reference")


def _lock_of(run: Path, pid: int) -> Path:
    import json
    import socket

    from pipeline.store import LOCK_NAME

    run.mkdir(parents=True, exist_ok=True)
    lock = run / LOCK_NAME
    lock.write_text(json.dumps({"host": socket.gethostname(), "pid": pid, "since": "2026-12-21T10:00:00+00:00",
                                "command": "run some.mcap"}))
    return lock


def test_a_run_held_by_a_live_process_is_refused_by_every_command_naming_it(tmp_path: Path) -> None:
    import subprocess

    from typer.testing import CliRunner

    from cli.main import app
    from pipeline.errors import BadInputError
    from pipeline.stages.run import run_pipeline
    from tests.conftest import dataset

    holder = subprocess.Popen(["sleep", "60"])
    try:
        run = tmp_path / "run"
        lock = _lock_of(run, holder.pid)
        want = f"in use by bayeslog process {holder.pid}"
        r = CliRunner().invoke(app, ["map", "load", str(dataset("wean-hall/wean.dat")), str(run)])
        assert r.exit_code == 2 and want in r.stderr and "(run some.mcap, since 2026-12-21T10:00:00+00:00)" in r.stderr
        assert len(r.stderr.strip().splitlines()) == 1 and not (run / "map").exists()
        with pytest.raises(BadInputError, match=want):
            run_pipeline(dataset("wean-hall/wean.dat"), run)
        assert lock.exists()  # the holder's, left alone
    finally:
        holder.kill()
        holder.wait()


def test_a_dead_process_s_lock_is_broken_and_said_and_ours_let_go(tmp_path: Path) -> None:
    import subprocess

    from typer.testing import CliRunner

    from cli.main import app
    from pipeline.errors import BadInputError
    from pipeline.store import LOCK_NAME, run_lock
    from tests.conftest import dataset

    done = subprocess.Popen(["true"])
    done.wait()
    run = tmp_path / "run"
    _lock_of(run, done.pid)
    r = CliRunner().invoke(app, ["map", "load", str(dataset("wean-hall/wean.dat")), str(run)])
    assert r.exit_code == 0, r.output
    assert f"broke the lock of bayeslog process {done.pid} (run some.mcap" in r.stderr
    assert not (run / LOCK_NAME).exists() and (run / "map" / "map.yaml").exists()  # let go at the end
    # held: re-entrant in this process, and a lock file that does not say who holds it is refused
    with run_lock(run) as note, run_lock(run):
        assert note is None and (run / LOCK_NAME).exists()
    assert not (run / LOCK_NAME).exists()
    (run / LOCK_NAME).write_text("garbage")
    with pytest.raises(BadInputError, match="does not say who holds it; remove it"), run_lock(run):
        pass
    # a run folder made only to hold the lock goes again when the command fails
    r = CliRunner().invoke(app, ["filter", str(tmp_path / "new")])
    assert r.exit_code == 2 and not (tmp_path / "new").exists()
