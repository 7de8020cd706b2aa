"""A run never mixes two logs: `run` checks what its stages need of a log before it replaces
anything, and every stage command refuses a folder made from another upstream folder than the
run holds now (issue 15, item 1)."""

from __future__ import annotations

import hashlib
from pathlib import Path

import pytest
from typer.testing import CliRunner

from cli.main import app
from pipeline.errors import BadInputError
from pipeline.stages.simulate import OFFICE_MAP, simulate
from pipeline.store import StaleStageError, made_from, refresh_made_from, stage_dir, stage_id, write_json

runner = CliRunner()
QUICK = ["--set", "filter.global_init=beam", "--set", "filter.global_particles=20000", "--set", "filter.max_particles=1000",
         "--set", "review.every=10", "--set", "review.max_particles=50"]
# a raw CARMEN log: odometry and scans, no map, no reference poses
RAW = ("ODOM 0 0 0 0 0 0 1.0 h 1.0\nODOM 0.1 0 0 0 0 0 1.1 h 1.1\n"
       "FLASER 3 1.0 1.0 1.0 0 0 0 0 0 0 1.2 h 1.2\nODOM 0.2 0 0 0 0 0 1.3 h 1.3\n"
       "FLASER 3 1.0 1.0 1.0 0.2 0 0 0.2 0 0 1.4 h 1.4\n")


def _digest(run: Path) -> dict[str, str]:
    return {p.relative_to(run).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(run.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def made(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """A simulated log run into RUN with the office map, and a raw log with no map or poses."""
    home = tmp_path_factory.mktemp("stale")
    log = home / "sim.mcap"
    simulate(OFFICE_MAP, log, format="mcap", seed=5, steps=60)
    r = runner.invoke(app, ["run", str(log), "-o", str(home / "run"), "--map", str(OFFICE_MAP), "-q", *QUICK])
    assert r.exit_code == 0, r.output
    (home / "raw.clf").write_text(RAW)
    return home, log


def test_a_run_that_cannot_go_through_replaces_nothing(made: tuple[Path, Path], tmp_path: Path) -> None:
    import shutil

    home, _ = made
    run = tmp_path / "run"
    shutil.copytree(home / "run", run)
    before = _digest(run)
    # the case: a log with no map and no poses, and no --map (before: ingest/ held it after the exit 2)
    r = runner.invoke(app, ["run", str(home / "raw.clf"), "-o", str(run)])
    assert r.exit_code == 2 and "no map: the log has none and no reference poses" in r.stderr
    # a start at reference poses the log does not have
    r = runner.invoke(app, ["run", str(home / "raw.clf"), "-o", str(run), "--map", str(OFFICE_MAP),
                            "--set", "filter.init=reference"])
    assert r.exit_code == 2 and "filter.init = reference, but the log has no reference poses" in r.stderr
    # a log with odometry and no scans
    (tmp_path / "odo.clf").write_text("".join(f"ODOM {0.1 * k} 0 0 0 0 0 {1 + 0.1 * k} h 0\n" for k in range(5)))
    r = runner.invoke(app, ["run", str(tmp_path / "odo.clf"), "-o", str(run), "--map", str(OFFICE_MAP)])
    assert r.exit_code == 2 and "the log has no scans: nothing to localize" in r.stderr
    assert _digest(run) == before


def test_every_command_refuses_a_folder_made_from_another_log(made: tuple[Path, Path], tmp_path: Path) -> None:
    import shutil

    home, log = made
    run = tmp_path / "run"
    shutil.copytree(home / "run", run)
    assert runner.invoke(app, ["ingest", str(home / "raw.clf"), "-o", str(run)]).exit_code == 0
    stale = "made from another ingest than"
    for command, folder in ((["evaluate", str(run)], "filter"), (["review", str(run)], "motion"),
                            (["sensor", "fit", str(run), "--poses", str(run / "filter" / "trajectory.tum")], "filter")):
        r = runner.invoke(app, command)
        assert r.exit_code == 2, (command, r.output)
        assert f"{run / folder}: {stale} {run / 'ingest'} holds now (ingested from raw.clf)" in r.stderr, r.stderr
        assert len(r.stderr.strip().splitlines()) == 1
    # the map was loaded from a file: it belongs to no log, and the filter may use it
    r = runner.invoke(app, ["filter", str(run), "--max-particles", "500", "--min-particles", "200"])
    assert r.exit_code == 0, r.output
    # `run` with the first log makes the run whole again: every command goes through
    r = runner.invoke(app, ["run", str(log), "-o", str(run), "--map", str(OFFICE_MAP), "-q", *QUICK])
    assert r.exit_code == 0, r.output
    assert runner.invoke(app, ["evaluate", str(run)]).exit_code == 0


def test_a_map_built_from_the_old_log_s_poses_is_stale_for_the_filter(made: tuple[Path, Path], tmp_path: Path) -> None:
    home, log = made
    run = tmp_path / "run"
    assert runner.invoke(app, ["ingest", str(log), "-o", str(run)]).exit_code == 0
    assert runner.invoke(app, ["map", "build", str(run), "--resolution", "0.1"]).exit_code == 0
    assert runner.invoke(app, ["ingest", str(home / "raw.clf"), "-o", str(run)]).exit_code == 0
    r = runner.invoke(app, ["filter", str(run)])
    assert r.exit_code == 2 and f"{run / 'map'}: made from another ingest" in r.stderr and "map build RUN" in r.stderr
    assert not (run / "filter").exists()


def _stage(run: Path, name: str, sources: dict[str, str], data: str = "") -> str:
    with stage_dir(run, name, sources=sources) as folder:
        write_json(folder / "meta.json", {"stage": name, "timings": {"total_s": len(data) * 0.1 + 1}})
        (folder / "data.txt").write_text(data)
    ident = stage_id(run, name)
    assert ident is not None
    return ident


def test_identities_by_hand(tmp_path: Path) -> None:
    run = tmp_path / "run"
    a = _stage(run, "ingest", {}, "log one")
    b = _stage(run, "map", made_from(run, ["ingest"]))
    c = _stage(run, "filter", made_from(run, ["ingest", "map", "sensor"]))  # no sensor/: not recorded
    assert made_from(run, ["filter"]) == {"filter": c}
    # the same content written again (its meta.json's timings aside): the same identity, nothing stale
    assert _stage(run, "ingest", {}, "log one") == a and made_from(run, ["filter"]) == {"filter": c}
    assert _stage(tmp_path / "elsewhere", "ingest", {}, "log one") == a  # in another run directory too
    a2 = _stage(run, "ingest", {}, "log two")  # other content: another identity
    assert a2 != a
    with pytest.raises(StaleStageError, match="run/filter: made from another ingest"):
        made_from(run, ["filter"])
    with pytest.raises(StaleStageError, match="run/map: made from another ingest"):
        made_from(run, ["map"])
    # `run` found the inputs' content unchanged: what was made from the old identity is made from the new
    refresh_made_from(run, "map")
    refresh_made_from(run, "filter")
    assert made_from(run, ["filter"]) == {"filter": c} and stage_id(run, "map") == b
    # an upstream folder removed: what was made from it is stale too
    import shutil

    shutil.rmtree(run / "map")
    with pytest.raises(BadInputError, match=r"made from .*run/map, which is gone"):
        made_from(run, ["filter"])
