"""CARMEN parser and reader: known lines, generated round trips, malformed-line fuzzing."""

from __future__ import annotations

import contextlib
import gzip
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pipeline.errors import BadInputError
from pipeline.sources.base import ReadOptions
from pipeline.sources.builder import LogBuilder
from pipeline.sources.carmen import (
    CarmenLineError,
    CarmenReader,
    Laser,
    Odom,
    Other,
    Param,
    TruePos,
    format_odom,
    format_robotlaser,
    format_truepos,
    parse_line,
)
from pipeline.stages.ingest import read_log


def test_flaser_new_form() -> None:
    rec = parse_line("FLASER 3 1.5 2.25 81.91 0.1 0.2 0.3 1.1 1.2 1.3 1134864629.895182 b21 0.086295")
    assert isinstance(rec, Laser)
    assert rec.kind == "FLASER" and rec.t == 1134864629.895182
    np.testing.assert_array_equal(rec.ranges, np.float32([1.5, 2.25, 81.91]))
    assert rec.laser_pose == (0.1, 0.2, 0.3) and rec.robot_pose == (1.1, 1.2, 1.3)
    # Three beams over 180 degrees: -90, 0, +90.
    assert rec.angle_min == -math.pi / 2 and rec.angle_increment == pytest.approx(math.pi / 2)


def test_flaser_old_form_with_one_timestamp_and_180_beams() -> None:
    ranges = " ".join(["1.0"] * 180)
    rec = parse_line(f"FLASER 180 {ranges} 1 2 3 4 5 6 12.5")
    assert isinstance(rec, Laser) and rec.t == 12.5
    assert rec.angle_increment == pytest.approx(math.pi / 180)  # 180 beams: 1 deg steps from -90


def test_robotlaser1_reads_geometry_and_poses() -> None:
    line = (
        "ROBOTLASER1 0 -1.570796 3.150447 0.008727 80.000000 0.010000 0 3 4.0 5.0 6.0 "
        "0 0.5 0.6 0.7 0.4 0.6 0.7 0.0 0.0 0.0 0.0 0.0 1134864642.914187 b21 0.430003"
    )
    rec = parse_line(line)
    assert isinstance(rec, Laser)
    assert rec.angle_min == -1.570796 and rec.angle_increment == 0.008727 and rec.max_range == 80.0
    assert rec.laser_pose == (0.5, 0.6, 0.7) and rec.robot_pose == (0.4, 0.6, 0.7)
    assert rec.t == 1134864642.914187


def test_rawlaser_odom_truepos_param_and_others() -> None:
    raw = parse_line("RAWLASER1 0 -1.5 3.0 0.5 30.0 0.01 0 3 1 2 3 2 9 9 77.5 host 77.6")
    assert isinstance(raw, Laser) and raw.t == 77.5 and raw.laser_pose is None
    odom = parse_line("ODOM 1 2 0.5 0.3 -0.1 0 12.0 host 12.0")
    assert odom == Odom(12.0, 1, 2, 0.5, 0.3, -0.1, 0)
    tp = parse_line("TRUEPOS 1 2 3 4 5 6 9.5 host 9.5")
    assert tp == TruePos(9.5, (1, 2, 3), (4, 5, 6))
    assert parse_line("PARAM robot_front_laser_max 50 1134863807.659323 b21 1") == Param(
        "robot_front_laser_max", "50"
    )
    assert parse_line("NEFF 14.8") == Other("NEFF")
    assert parse_line("# a comment") is None and parse_line("   ") is None


@pytest.mark.parametrize(
    "line, words",
    [
        ("FLASER 3 1 2", "expected 3 ranges"),
        ("FLASER 2 1 2 0 0 0 0 0 0", "expected a timestamp"),
        ("FLASER x 1 2", "reading count"),
        ("ODOM 1 2 3", "ODOM x y theta"),
        ("ODOM 1 2 three 0 0 0 5", "expected numbers"),
        ("12 34 56", "expected a CARMEN message name"),
        ("FLASER 1 1.0 0 0 0 0 0 0 5 host", "timestamp host logger_timestamp"),
    ],
)
def test_malformed_lines_say_what_was_expected(line: str, words: str) -> None:
    with pytest.raises(CarmenLineError, match=words):
        parse_line(line)


f32 = st.floats(0.0, 100.0, allow_nan=False, width=32)
num = st.floats(-1e6, 1e6, allow_nan=False)
stamp = st.floats(0, 2e9, allow_nan=False).map(lambda t: round(t, 6))


@given(
    st.lists(f32, min_size=1, max_size=400),
    num,
    num,
    num,
    num,
    num,
    num,
    stamp,
    st.floats(-3.2, 0),
    st.floats(1e-4, 0.1),
)
def test_robotlaser_round_trip(ranges, lx, ly, lt, rx, ry, rt, t, a0, da) -> None:  # type: ignore[no-untyped-def]
    r = np.asarray(ranges, dtype=np.float32)
    las = Laser("ROBOTLASER1", t, r, a0, da, 50.0, (lx, ly, lt), (rx, ry, rt))
    back = parse_line(format_robotlaser(las))
    assert isinstance(back, Laser)
    np.testing.assert_array_equal(back.ranges, r)
    assert back.laser_pose == (lx, ly, lt) and back.robot_pose == (rx, ry, rt)
    assert back.t == pytest.approx(t, abs=1e-6)
    assert back.angle_min == pytest.approx(a0, abs=1e-8) and back.angle_increment == pytest.approx(
        da, rel=1e-8
    )


@given(num, num, num, num, num, stamp)
def test_odom_and_truepos_round_trip(x, y, th, tv, rv, t) -> None:  # type: ignore[no-untyped-def]
    o = Odom(t, x, y, th, tv, rv, 0.0)
    back = parse_line(format_odom(o))
    assert isinstance(back, Odom) and (back.x, back.y, back.theta, back.tv, back.rv) == (x, y, th, tv, rv)
    assert back.t == pytest.approx(t, abs=1e-6)
    tp = parse_line(format_truepos(TruePos(t, (x, y, th), (tv, rv, 0.0))))
    assert isinstance(tp, TruePos) and tp.true_pose == (x, y, th)


@settings(max_examples=300)
@given(st.text(alphabet=st.characters(min_codepoint=32, max_codepoint=126), max_size=200))
def test_fuzzed_lines_fail_only_with_our_error(text: str) -> None:
    for line in (text, "FLASER " + text, "ROBOTLASER1 " + text, "ODOM " + text, "RAWLASER2 " + text):
        with contextlib.suppress(CarmenLineError):
            parse_line(line)


@settings(max_examples=50, deadline=None)
@given(st.integers(0, 6), st.text(alphabet="0123456789 .-eXF", max_size=40))
def test_fuzzed_log_errors_name_the_line(pos: int, junk: str) -> None:
    good = [
        "ODOM 0 0 0 0 0 0 1.0 h 1.0",
        "FLASER 2 1.0 2.0 0 0 0 0 0 0 1.5 h 1.5",
        "ODOM 0.1 0 0 0 0 0 2.0 h 2.0",
        "FLASER 2 1.0 2.0 0.1 0 0 0.1 0 0 2.5 h 2.5",
        "ODOM 0.2 0 0 0 0 0 3.0 h 3.0",
    ]
    lines = [*good[:pos], "FLASER " + junk, *good[pos:]]
    import tempfile

    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "f.clf"
        path.write_text("\n".join(lines) + "\n")
        try:
            read_log(path, format="carmen")
        except BadInputError as err:
            import re

            assert str(err).startswith(f"{path}: line ") and re.search(r": line \d+: ", str(err))


def _write(tmp_path: Path, text: str, name: str = "log.clf") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def test_reader_merges_laser_poses_into_odometry(tmp_path: Path) -> None:
    p = _write(
        tmp_path,
        "PARAM robot_frontlaser_offset 0.25 nohost 0\n"
        "ODOM 0 0 0 0.5 0 0 10.0 h 10.0\n"
        "FLASER 3 1 2 3 9 9 9 0.05 0 0 10.1 h 10.1\n"
        "ODOM 0.1 0 0 0.5 0 0 10.2 h 10.2\n"
        "TRUEPOS 5 5 1 0 0 0 10.15 h 10.15\n"
        "SONAR 1 2 3\n",
    )
    loaded = read_log(p)
    o = loaded.data.odometry
    np.testing.assert_allclose(o.t, [10.0, 10.1, 10.2])
    np.testing.assert_allclose(o.x, [0.0, 0.05, 0.1])
    s = loaded.data.scans
    assert s is not None and s.odom.tolist() == [[0.05, 0.0, 0.0]]
    assert s.mount == (0.25, 0.0, 0.0) and s.range_max == 80.0
    assert loaded.data.reference is not None and loaded.data.reference.x.tolist() == [5.0]
    assert loaded.report.extra["not_used"] == {"SONAR": 1}


def test_time_going_backwards_is_an_error_with_the_line(tmp_path: Path) -> None:
    p = _write(tmp_path, "ODOM 0 0 0 0 0 0 10.0 h 1\nODOM 0 0 0 0 0 0 12.0 h 1\nODOM 0 0 0 0 0 0 5.0 h 1\n")
    with pytest.raises(BadInputError, match=r"line 3: odometry: time goes backwards by 7 s"):
        read_log(p)
    loaded = read_log(p, options=ReadOptions(skip_bad=True))
    assert len(loaded.data.odometry) == 2 and loaded.skip_counts == {"odometry time": 1}
    assert loaded.skipped[0]["where"] == "line 3"


def test_small_reordering_is_sorted_and_counted(tmp_path: Path) -> None:
    p = _write(tmp_path, "ODOM 0 0 0 0 0 0 10.0 h 1\nODOM 2 0 0 0 0 0 10.5 h 1\nODOM 1 0 0 0 0 0 10.2 h 1\n")
    loaded = read_log(p)
    np.testing.assert_allclose(loaded.data.odometry.t, [10.0, 10.2, 10.5])
    np.testing.assert_allclose(loaded.data.odometry.x, [0, 1, 2])
    assert loaded.stats["odometry"]["reordered"] == 1


def test_malformed_line_is_an_error_and_skip_bad_lists_it(tmp_path: Path) -> None:
    p = _write(tmp_path, "ODOM 0 0 0 0 0 0 10.0 h 1\nFLASER 3 1 2\nODOM 0 0 0 0 0 0 11.0 h 1\n")
    with pytest.raises(BadInputError) as err:
        read_log(p)
    assert str(err.value).startswith(f"{p}: line 2: FLASER: expected 3 ranges")
    loaded = read_log(p, options=ReadOptions(skip_bad=True))
    assert loaded.skipped == [
        {
            "where": "line 2",
            "kind": "malformed line",
            "reason": "FLASER: expected 3 ranges and 6 pose values, got 2 fields",
        }
    ]


def test_truncated_gzip_log(tmp_path: Path) -> None:
    body = "".join(f"ODOM {i * 0.01} 0 0 0 0 0 {i * 0.1:.1f} h 0\n" for i in range(5000)).encode()
    raw = gzip.compress(body)
    p = tmp_path / "cut.log.gz"
    p.write_bytes(raw[: len(raw) // 2])
    with pytest.raises(BadInputError, match="compressed stream is damaged or cut short"):
        read_log(p)
    loaded = read_log(p, options=ReadOptions(skip_bad=True))
    assert 0 < len(loaded.data.odometry) < 5000 and loaded.skip_counts == {"truncated": 1}


def test_gmapping_output_uses_laser_poses(tmp_path: Path) -> None:
    p = _write(
        tmp_path,
        "ODOM 0 0 0 0 0 0 1.0 pippo 1.0\n"
        "FLASER 2 1 2 0.6 0.1 0.2 0.6 0.1 0.2 1.1 pippo 1.1\n"
        "ODOM 0.6 0.1 0.2 0 0 0 0 pippo 0\n"
        "NEFF 15\n",
        name="x.gfs.log",
    )
    b = LogBuilder(p)
    rep = CarmenReader(p).read(b, ReadOptions())
    data, _ = b.finish(time_base=rep.time_base)
    assert rep.extra["dialect"] == "gmapping" and rep.extra["not_used"]["ODOM"] == 2
    assert data.reference is not None and data.reference.xyt.tolist() == [[0.6, 0.1, 0.2]]
    assert data.odometry.xyt.tolist() == [[0.6, 0.1, 0.2]]


def test_rawlaser_scans_get_interpolated_odometry(tmp_path: Path) -> None:
    p = _write(
        tmp_path,
        "ODOM 0 0 0 0 0 0 10.0 h 10.0\n"
        "RAWLASER1 0 -1.5 3.0 1.5 30.0 0.01 0 3 1 2 3 0 10.5 h 10.5\n"
        "ODOM 1 0 0 0 0 0 11.0 h 11.0\n"
        "RAWLASER1 0 -1.5 3.0 1.5 30.0 0.01 0 3 1 2 3 0 11.5 h 11.5\n",
    )
    loaded = read_log(p)
    s = loaded.data.scans
    assert s is not None and s.range_max == 30.0
    np.testing.assert_allclose(s.angles, [-1.5, 0.0, 1.5])
    np.testing.assert_allclose(s.odom[0], [0.5, 0.0, 0.0])
    assert np.isnan(s.odom[1]).all()  # after the last odometry: refused, not extrapolated
    assert loaded.stats["scans"]["odometry_extrapolation_refused"] == 1


# -- degenerate clocks ------------------------------------------------------------------


def _rawlaser(t: str) -> str:
    return f"RAWLASER1 0 -1.5 3.0 1.5 30.0 0.01 0 3 1 2 3 0 {t} h {t}\n"


def test_g_rounded_stamps_fall_back_to_line_order(tmp_path: Path) -> None:
    # %g keeps 6 digits: 13 ODOM and 12 RAWLASER1 lines, O S O S ... O, the first ten of
    # each kind at 1.01893e+09. The odometry moves 0.1 m per ODOM line.
    lines = []
    for k in range(13):
        stamp = "1.01893e+09" if k < 10 else "1.01894e+09"
        lines.append(f"ODOM {0.1 * k:.1f} 0 0 0 0 0 {stamp} h {stamp}\n")
        if k < 12:
            lines.append(_rawlaser(stamp))
    p = _write(tmp_path, "".join(lines))
    loaded = read_log(p)
    s, o = loaded.data.scans, loaded.data.odometry
    assert s is not None and len(s) == 12 and len(o) == 13
    # No usable step between stamps: scans at the default 10 Hz, each ODOM line halfway
    # between its neighbouring scans; the first line keeps the log's first stamp.
    np.testing.assert_allclose(o.t - 1.01893e9, 0.1 * np.arange(13), atol=1e-6)
    np.testing.assert_allclose(s.t - 1.01893e9, 0.05 + 0.1 * np.arange(12), atol=1e-6)
    # so the odometry interpolated at each scan is halfway between the lines around it
    np.testing.assert_allclose(s.odom[:, 0], 0.05 + 0.1 * np.arange(12), atol=1e-6)  # stamps at 1e9: 2e-7 s
    assert loaded.stats["scans"]["odometry_interpolated"] == 12
    st = loaded.report.stamps
    assert st is not None and st["clock"] == "degenerate" and st["fallback"] == "line order"
    assert st["rate_hz"] == 10.0 and st["anchor"] == "RAWLASER1" and st["retimed"] == 25
    assert st["streams"]["RAWLASER1"]["repeats"] == 10 and st["streams"]["RAWLASER1"]["longest_run"] == 10
    assert st["streams"]["ODOM"]["repeats"] == 11
    assert st["streams"]["ODOM"]["degenerate"] == ["repeats"]
    assert loaded.data.time_base == "epoch"
    assert any(n.startswith("stamps: RAWLASER1: 10 of 12 stamps repeat") for n in loaded.report.notes)


def test_a_wrap_to_4_29e9_mid_log_keeps_the_good_rate(tmp_path: Path) -> None:
    # 20 FLASER lines at 5 Hz from 100 s; lines 7 and 13 carry a wrapped 4.29497e+09 (which
    # today's check calls "time goes backwards" at the line after).
    stamps = [f"{100.0 + 0.2 * j:.1f}" for j in range(20)]
    stamps[7] = stamps[13] = "4.29497e+09"
    body = "".join(
        f"FLASER 2 1 2 {0.5 * j} 0 0 {0.5 * j} 0 0 {ts} h {ts}\n" for j, ts in enumerate(stamps)
    )
    p = _write(tmp_path, body + "NEFF 10\n" * 20, name="w.gfs.log")  # GMapping: a NEFF line per scan
    loaded = read_log(p)
    s = loaded.data.scans
    assert s is not None and len(s) == 20
    # the rate comes from the 15 steps between good stamps: 0.2 s; every scan in its place
    np.testing.assert_allclose(s.t, 100.0 + 0.2 * np.arange(20), atol=1e-9)
    st = loaded.report.stamps
    assert st is not None and st["streams"]["FLASER"]["wrapped"] == 2
    assert st["rate_hz"] == pytest.approx(5.0) and st["start"] == 100.0
    assert loaded.data.time_base == "log_start"
    ref = loaded.data.reference
    assert ref is not None and ref.x.tolist() == [0.5 * j for j in range(20)]
    assert loaded.report.reference_per_scan


def test_negative_stamps_are_timed_from_zero(tmp_path: Path) -> None:
    # F O F O ...: 12 FLASER at -50 + 0.25 j, an ODOM 0.1 s after each
    lines = []
    for j in range(12):
        t = -50.0 + 0.25 * j
        lines.append(f"FLASER 2 1 2 {j} 0 0 {j} 0 0 {t} h {t}\n")
        lines.append(f"ODOM {j + 0.5} 0 0 0 0 0 {t + 0.1:.2f} h {t + 0.1:.2f}\n")
    p = _write(tmp_path, "".join(lines))
    loaded = read_log(p)
    s, o = loaded.data.scans, loaded.data.odometry
    assert s is not None
    # 4 Hz from the scans' steps; a negative first stamp is no time base: the log starts at 0
    np.testing.assert_allclose(s.t, 0.25 * np.arange(12), atol=1e-12)
    odom_lines = o.t[np.isin(o.x, np.arange(12) + 0.5)]
    np.testing.assert_allclose(odom_lines, 0.25 * np.arange(12) + 0.125, atol=1e-12)
    st = loaded.report.stamps
    assert st is not None and st["streams"]["FLASER"]["negative"] == 12 and st["start"] == 0.0
    assert st["rate_hz"] == pytest.approx(4.0)
    assert loaded.data.time_base == "log_start"


def test_a_good_log_keeps_its_stamps(tmp_path: Path) -> None:
    lines = []
    stamps = [1134864629.895182 + 0.2 * j for j in range(10)]
    stamps[4], stamps[5] = stamps[5], stamps[4]  # a small reordering: sorted and counted
    for j, ts in enumerate(stamps):
        lines.append(f"ODOM {j} 0 0 0 0 0 {ts - 0.05:.6f} h {ts - 0.05:.6f}\n")
        lines.append(f"FLASER 2 1 2 {j} 0 0 {j} 0 0 {ts:.6f} h {ts:.6f}\n")
    p = _write(tmp_path, "".join(lines))
    loaded = read_log(p)
    s = loaded.data.scans
    assert s is not None
    np.testing.assert_array_equal(s.t, np.sort([float(f"{ts:.6f}") for ts in stamps]))
    assert loaded.stats["scans"]["reordered"] == 1
    st = loaded.report.stamps
    assert st is not None and st["clock"] == "ok" and "fallback" not in st
    assert st["streams"]["FLASER"]["degenerate"] == [] and st["streams"]["FLASER"]["count"] == 10
    assert not any(n.startswith("stamps") for n in loaded.report.notes)


def test_one_bad_stamp_in_a_good_log_is_still_an_error(tmp_path: Path) -> None:
    body = "".join(f"FLASER 2 1 2 {j} 0 0 {j} 0 0 {10.0 + j} h 0\n" for j in range(8))
    p = _write(tmp_path, body.replace("FLASER 2 1 2 5 0 0 5 0 0 15.0", "FLASER 2 1 2 5 0 0 5 0 0 3.0"))
    with pytest.raises(BadInputError, match=r"line 6: scans: time goes backwards by 11 s"):
        read_log(p)
    loaded = read_log(p, options=ReadOptions(skip_bad=True))
    assert loaded.data.scans is not None and len(loaded.data.scans) == 7
    assert loaded.skip_counts == {"scans time": 1} and loaded.skipped[0]["where"] == "line 6"
    assert loaded.report.stamps is not None and loaded.report.stamps["clock"] == "ok"


def test_degenerate_stamps_reach_meta_json_and_stderr(tmp_path: Path) -> None:
    import json

    from typer.testing import CliRunner

    from cli.main import app

    body = "".join(f"FLASER 2 1 2 {j} 0 0 {j} 0 0 1.13486e+09 h 1.13486e+09\n" for j in range(6))
    p = _write(tmp_path, body)
    r = CliRunner().invoke(app, ["ingest", str(p), "-o", str(tmp_path / "run"), "--reference-from-laser"])
    assert r.exit_code == 0, r.output
    assert "note: stamps: FLASER: 5 of 6 stamps repeat the one before (up to 6 in a row)" in r.stderr
    meta = json.loads((tmp_path / "run" / "ingest" / "meta.json").read_text())
    assert meta["stamps"]["clock"] == "degenerate" and meta["stamps"]["retimed"] == 6
    assert meta["reference_per_scan"] is True
    assert any(n.startswith("stamps: FLASER") for n in meta["notes"])


def test_real_g_rounded_log_goes_through_and_evaluates_by_scan(tmp_path: Path) -> None:
    """radish-corrected/csail-corrected: 406 FLASER lines with two distinct %g stamps."""
    from pipeline.stages.evaluate import evaluate_run
    from pipeline.stages.ingest import ingest
    from pipeline.store import load_ingest, load_scan_poses, write_table
    from tests.conftest import dataset

    log = dataset("radish-corrected/csail-corrected.log.gz")
    run = tmp_path / "run"
    meta = ingest(log, run, options=ReadOptions(reference_from_laser=True))
    st = meta["stamps"]
    assert st["clock"] == "degenerate" and st["streams"]["FLASER"]["count"] == 406
    assert st["streams"]["FLASER"]["repeats"] == 404 and st["rate_hz"] == 10.0
    assert st["start"] == 1134860000.0 and meta["reference_per_scan"] is True
    t, odom, ref = load_scan_poses(run)
    np.testing.assert_allclose(np.diff(t), 0.1, atol=1e-6)
    assert ref is not None and np.array_equal(ref, odom)  # GMapping: the laser poses are both
    # an estimate = the reference moved 0.25 m in y: paired by scan, every pose, error 0.25 m
    data = load_ingest(run)
    assert data.scans is not None
    cols = {"t": t, "x": ref[:, 0], "y": ref[:, 1] + 0.25, "theta": ref[:, 2]}
    (run / "filter").mkdir()
    write_table(run / "filter" / "trajectory.parquet", cols)
    m = evaluate_run(run)
    assert m["association"].startswith("by scan") and m["matched"] == 406
    assert m["ate"]["rmse"] == pytest.approx(0.25, abs=1e-9)


def test_streamed_scans_take_their_own_reference_row_by_row(tmp_path: Path) -> None:
    """3,000 GMapping scans (more than one sink batch), every 100th repeating the stamp before:
    the reference written while reading is each scan's own pose, and nothing is read twice."""
    import pyarrow.parquet as pq

    from pipeline.stages.ingest import ingest

    stamps = [100.0 + 0.1 * j for j in range(3000)]
    for j in range(100, 3000, 100):
        stamps[j] = stamps[j - 1]
    body = "".join(f"FLASER 2 1 2 {0.01 * j} 0 0 {0.01 * j} 0 0 {ts:.1f} h 0\nNEFF 3\n" for j, ts in enumerate(stamps))
    p = _write(tmp_path, body, name="big.gfs.log")
    meta = ingest(p, tmp_path / "run")
    assert meta["scans_streamed"] is True and meta["stamps"]["clock"] == "ok"
    table = pq.read_table(tmp_path / "run" / "ingest" / "scans.parquet")
    np.testing.assert_array_equal(table.column("ref_x").to_numpy(), 0.01 * np.arange(3000))
