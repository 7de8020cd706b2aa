"""CARMEN lines that are not read, and lines read twice, are counted and said (issue 15, item 7)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from cli.main import app
from pipeline.sources.base import ReadOptions
from pipeline.sources.carmen import laser_layout
from pipeline.stages.ingest import LoadedLog, read_log
from tests.conftest import dataset

MIT = "mit-csail/mit-csail.clf"  # 1,988 FLASER lines, raw odometry, a good clock
MIT_SCANS = 1988


def _lines(rel: str) -> list[str]:
    return dataset(rel).read_text().splitlines()


def _flaser_index(lines: list[str], k: int) -> int:
    """The index of the k-th FLASER line (from 0)."""
    return [i for i, line in enumerate(lines) if line.startswith("FLASER ")][k]


def _save(tmp_path: Path, lines: list[str], name: str = "log.clf") -> Path:
    p = tmp_path / name
    p.write_text("\n".join(lines) + "\n")
    return p


@pytest.fixture(scope="module")
def mit() -> LoadedLog:
    return read_log(dataset(MIT))


@pytest.mark.parametrize("kind", ["SYNC", "PARAM", "NEFF", "SONAR"])
def test_a_real_scan_renamed_to_a_kind_not_read_is_one_scan_fewer_counted_and_warned(
    kind: str, tmp_path: Path, mit: LoadedLog
) -> None:
    lines = _lines(MIT)
    i = _flaser_index(lines, 99)
    lines[i] = kind + lines[i].removeprefix("FLASER")
    loaded = read_log(_save(tmp_path, lines))
    assert mit.data.scans is not None and len(mit.data.scans) == MIT_SCANS
    s = loaded.data.scans
    assert s is not None and len(s) == MIT_SCANS - 1
    assert np.array_equal(s.t, np.delete(mit.data.scans.t, 99))
    extra = loaded.report.extra
    assert extra["not_used"] == {kind: 1} and extra["lines"] == {"FLASER": MIT_SCANS - 1, kind: 1}
    assert extra["laser_like"] == {kind: {"count": 1, "layout": "FLASER", "lines": [i + 1]}}
    assert f"1 {kind} line (line {i + 1}) is laid out as a FLASER line: its scan is not read" in (
        loaded.report.warnings[-1]
    )
    assert extra["dialect"] == "carmen" and loaded.data.reference is None
    # the first range of the line is not taken for a parameter named '361'
    assert "361" not in extra["params"]


def test_a_scan_renamed_rlaser_is_counted_as_another_laser(tmp_path: Path) -> None:
    lines = _lines(MIT)
    i = _flaser_index(lines, 99)
    lines[i] = "RLASER" + lines[i].removeprefix("FLASER")
    loaded = read_log(_save(tmp_path, lines))
    assert loaded.data.scans is not None and len(loaded.data.scans) == MIT_SCANS - 1
    assert loaded.report.extra["not_used"] == {"RLASER": 1} and loaded.report.warnings == []
    assert "1 line not used: RLASER 1 (another laser; the scans are FLASER)" in loaded.report.notes


def test_a_log_with_flaser_and_rlaser_reads_one_and_counts_the_other(tmp_path: Path) -> None:
    lines = _lines(MIT)
    both: list[str] = []
    for line in lines:
        both.append(line)
        if line.startswith("FLASER ") and len(both) % 10 == 0:
            both.append("RLASER" + line.removeprefix("FLASER"))
    n_rear = sum(line.startswith("RLASER") for line in both)
    p = _save(tmp_path, both)
    front = read_log(p)
    assert front.data.scans is not None and len(front.data.scans) == MIT_SCANS
    assert front.report.extra["scan_choice"] == "the front laser (preferred over RLASER)"
    assert front.report.extra["not_used"] == {"RLASER": n_rear} and n_rear > 100
    rear = read_log(p, options=ReadOptions(scan_topic="RLASER"))
    assert rear.data.scans is not None and len(rear.data.scans) == n_rear
    assert rear.report.extra["not_used"] == {"FLASER": MIT_SCANS}
    assert rear.data.scans.mount == (0.0, 0.0, pytest.approx(np.pi))


def test_the_projects_own_robotlaser1_log_with_a_line_renamed_sync(tmp_path: Path) -> None:
    from pipeline.maps.mapserver import load_map
    from pipeline.simulate import simulate_log
    from pipeline.sources.carmen import write_carmen
    from pipeline.stages.simulate import OFFICE_MAP

    d = simulate_log(load_map(OFFICE_MAP), np.random.default_rng(3), steps=20)
    write_carmen(d, tmp_path / "sim.clf")
    lines = (tmp_path / "sim.clf").read_text().splitlines()
    i = [j for j, line in enumerate(lines) if line.startswith("ROBOTLASER1 ")][5]
    lines[i] = "SYNC" + lines[i].removeprefix("ROBOTLASER1")
    loaded = read_log(_save(tmp_path, lines, "renamed.clf"))
    assert loaded.data.scans is not None and d.scans is not None
    assert len(loaded.data.scans) == len(d.scans) - 1
    assert loaded.report.extra["laser_like"]["SYNC"]["layout"] == "ROBOTLASER1"


@pytest.mark.parametrize(
    "line",
    [
        "SYNC",
        "NEFF 15",
        "PARAM robot_frontlaser_offset 0.25 host 1.0",
        "PARAM robot_allow_rear_motion on 1134863807.658747 b21 1134863807.658743",
        "SONAR 16 0.1 0.2 0.3 0.4 0.5 0.6 0.7 0.8 0.9 1 h 2",  # too few values for 16 ranges
        "SYNC 0 0 0 0 0 0 0 10.0 h 10.0",  # no range
    ],
)
def test_lines_that_are_no_laser_line_are_not_taken_for_one(line: str) -> None:
    assert laser_layout(line) is None


def test_one_neff_line_in_a_raw_log_keeps_it_raw_and_is_warned_of(tmp_path: Path) -> None:
    lines = _lines(MIT)
    i = _flaser_index(lines, 10)
    lines.insert(i + 1, "NEFF 35.5")  # a NEFF line that is not a renamed scan
    loaded = read_log(_save(tmp_path, lines))
    rep = loaded.report
    assert rep.extra["dialect"] == "carmen" and loaded.data.reference is None
    assert loaded.data.scans is not None and len(loaded.data.scans) == MIT_SCANS
    assert rep.extra["not_used"] == {"NEFF": 1} and rep.extra["laser_like"] == {}
    assert rep.warnings == [
        "1 NEFF line beside 1988 FLASER lines: GMapping output has one per scan (it is recognized from "
        "50% of the scans' count), so this is read as a raw log (laser poses are odometry, not "
        "reference) and the NEFF line is not read"
    ]
    assert not any("GMapping output" in n for n in rep.notes)


def test_gmapping_output_still_reads_as_gmapping(tmp_path: Path) -> None:
    """intel.gfs.log: 910 NEFF lines for 910 scans; with every other NEFF line gone, still GMapping."""
    whole = read_log(dataset("intel/intel.gfs.log"))
    assert whole.report.extra["dialect"] == "gmapping" and whole.report.warnings == []
    assert whole.data.reference is not None and len(whole.data.reference) == 910
    # its 32 repeated ODOM lines are GMapping's unused echo: no duplicates to drop
    assert whole.skip_counts == {}
    assert "14541 lines not used: ODOM 14541 (GMapping's echo of its laser poses)" in whole.report.notes
    lines = _lines("intel/intel.gfs.log")
    neff = [i for i, line in enumerate(lines) if line.startswith("NEFF")]
    half = read_log(_save(tmp_path, [x for i, x in enumerate(lines) if i not in set(neff[1::2])], "half.gfs.log"))
    assert half.report.extra["lines"]["NEFF"] == 455 and half.report.extra["dialect"] == "gmapping"
    few = read_log(_save(tmp_path, [x for i, x in enumerate(lines) if i not in set(neff[1:])], "few.gfs.log"))
    assert few.report.extra["dialect"] == "carmen" and few.data.reference is None
    assert few.report.warnings[0].startswith("1 NEFF line beside 910 FLASER lines")


def test_the_share_of_neff_lines_decides_on_the_whole_file(tmp_path: Path) -> None:
    def log(n_neff: int) -> Path:
        body = [f"FLASER 2 1 2 {j} 0 0 {j} 0 0 {10 + j}.0 h 0" for j in range(4)] + ["NEFF 3"] * n_neff
        return _save(tmp_path, body, f"n{n_neff}.log")

    assert read_log(log(2)).report.extra["dialect"] == "gmapping"
    raw = read_log(log(1))
    assert raw.report.extra["dialect"] == "carmen" and raw.data.reference is None
    assert raw.report.warnings[0].startswith("1 NEFF line beside 4 FLASER lines")


def test_three_exact_duplicate_lines_are_dropped_and_counted(tmp_path: Path, mit: LoadedLog) -> None:
    lines = _lines(MIT)
    at = [_flaser_index(lines, k) for k in (100, 110, 120)]
    for i in reversed(at):
        lines.insert(i + 1, lines[i])
    loaded = read_log(_save(tmp_path, lines))
    s, s0 = loaded.data.scans, mit.data.scans
    assert s is not None and s0 is not None and len(s) == MIT_SCANS
    assert np.array_equal(s.t, s0.t) and np.array_equal(s.ranges, s0.ranges)
    assert len(loaded.data.odometry) == MIT_SCANS
    assert loaded.skip_counts == {"duplicate FLASER line": 3}
    first = at[0] + 1
    assert loaded.skipped[0] == {
        "where": f"line {first + 1}",
        "kind": "duplicate FLASER line",
        "reason": f"the same FLASER record as line {first}",
    }
    flaser = loaded.report.stamps["streams"]["FLASER"] if loaded.report.stamps else {}
    assert flaser["duplicates"] == 3 and flaser["repeats"] == 0
    assert "duplicates and repeated stamps: FLASER: 3 exact duplicate lines dropped (the same record twice)" in (
        loaded.report.notes
    )


def test_a_line_copied_six_times_does_not_make_a_good_clock_degenerate(tmp_path: Path, mit: LoadedLog) -> None:
    """Before: six equal stamps in a row made the clock 'degenerate' and every stamp was replaced."""
    lines = _lines(MIT)
    i = _flaser_index(lines, 50)
    lines[i:i] = [lines[i]] * 5
    loaded = read_log(_save(tmp_path, lines))
    assert loaded.report.stamps is not None and loaded.report.stamps["clock"] == "ok"
    assert loaded.data.scans is not None and mit.data.scans is not None
    assert np.array_equal(loaded.data.scans.t, mit.data.scans.t)
    assert loaded.skip_counts == {"duplicate FLASER line": 5}


def test_repeated_stamps_with_other_content_are_kept_and_counted(tmp_path: Path) -> None:
    lines = _lines(MIT)
    i = _flaser_index(lines, 100)
    a, b = lines[i].split(), lines[i + 1].split()
    assert b[0] == "FLASER"
    b[-3], b[-1] = a[-3], a[-1]  # the next scan gets this one's stamps
    lines[i + 1] = " ".join(b)
    loaded = read_log(_save(tmp_path, lines))
    assert loaded.data.scans is not None and len(loaded.data.scans) == MIT_SCANS
    assert loaded.skip_counts == {}
    assert loaded.report.stamps is not None
    flaser = loaded.report.stamps["streams"]["FLASER"]
    assert flaser["repeats"] == 1 and flaser["duplicates"] == 0
    assert (
        "duplicates and repeated stamps: FLASER: 1 stamp equal to the one before with other content (kept)"
        in loaded.report.notes
    )


def test_exact_duplicate_odom_lines_of_a_raw_log_are_dropped(tmp_path: Path) -> None:
    body = [
        "ODOM 0 0 0 0 0 0 10.0 h 10.0",
        "ODOM 0.1 0 0 0 0 0 10.1 h 10.1",
        "ODOM 0.1 0 0 0 0 0 10.1 h 10.1",
        "ODOM 0.2 0 0 0 0 0 10.1 h 10.1",  # same stamp, other pose: kept
        "ODOM 0.3 0 0 0 0 0 10.3 h 10.3",
    ]
    loaded = read_log(_save(tmp_path, body))
    assert loaded.data.odometry.x.tolist() == [0.0, 0.1, 0.2, 0.3]
    assert loaded.skip_counts == {"duplicate ODOM line": 1}


def test_ingest_says_on_stderr_and_in_meta_json_what_it_did_not_read(tmp_path: Path) -> None:
    lines = _lines(MIT)
    i = _flaser_index(lines, 99)
    lines[i] = "SYNC" + lines[i].removeprefix("FLASER")
    j = _flaser_index(lines, 200)
    lines.insert(j + 1, lines[j])
    p = _save(tmp_path, lines)
    r = CliRunner().invoke(app, ["ingest", str(p), "-o", str(tmp_path / "run")])
    assert r.exit_code == 0, r.output
    assert f"{MIT_SCANS - 1} scans of 361 beams" in r.stderr
    assert "skipped 1 items: {'duplicate FLASER line': 1}" in r.stderr
    assert "note: 1 line of kinds we do not read: SYNC 1\n" in r.stderr
    assert "note: duplicates and repeated stamps: FLASER: 1 exact duplicate line dropped" in r.stderr
    assert f"bayeslog: warning: 1 SYNC line (line {i + 1}) is laid out as a FLASER line" in r.stderr
    meta = json.loads((tmp_path / "run" / "ingest" / "meta.json").read_text())
    assert meta["counts"]["scans"]["count"] == MIT_SCANS - 1
    assert meta["reader"]["not_used"] == {"SYNC": 1} and meta["skipped"]["by_kind"] == {"duplicate FLASER line": 1}
    assert meta["warnings"] == [w.removeprefix("bayeslog: warning: ") for w in r.stderr.splitlines()
                                if w.startswith("bayeslog: warning: ")]
    assert meta["stamps"]["streams"]["FLASER"]["duplicates"] == 1


def test_reference_from_laser_takes_the_second_triple_as_its_help_says(tmp_path: Path) -> None:
    # laser pose (first triple) 0.25 m ahead of the robot pose (second triple)
    p = _save(tmp_path, [f"FLASER 2 1 2 {j + 0.25} 1 0 {j} 1 0 {10 + j}.0 h 0" for j in range(3)])
    ref = read_log(p, options=ReadOptions(reference_from_laser=True)).data.reference
    assert ref is not None and ref.x.tolist() == [0.0, 1.0, 2.0]
    r = CliRunner().invoke(app, ["ingest", "--help"])
    text = " ".join(r.output.replace("│", " ").split())
    assert "that is the second triple, odom_x odom_y odom_theta, not the laser's pose x y theta" in text, text
    readme = " ".join((Path(__file__).resolve().parents[2] / "README.md").read_text().split())
    assert "`--reference-from-laser` takes the robot pose of each laser line" in readme


def test_identical_lines_under_a_clock_that_repeats_anyway_are_kept(tmp_path: Path) -> None:
    """%g stamps: a robot standing still writes equal lines that are readings, not copies."""
    still = "FLASER 2 1 2 0 0 0 0 0 0 1.13486e+09 h 1.13486e+09"
    moving = [f"FLASER 2 1 2 {j} 0 0 {j} 0 0 1.13486e+09 h 1.13486e+09" for j in range(1, 5)]
    loaded = read_log(_save(tmp_path, [still] * 6 + moving))
    assert loaded.data.scans is not None and len(loaded.data.scans) == 10
    assert loaded.skip_counts == {}
    st = loaded.report.stamps
    assert st is not None and st["clock"] == "degenerate"
    assert st["streams"]["FLASER"]["identical_kept"] == 5 and st["streams"]["FLASER"]["duplicates"] == 0
    assert any("FLASER: 5 lines equal to an earlier one kept" in n for n in loaded.report.notes)
