"""The clock check and the line-order time axis (pipeline.sources.stamps), on hand-made stamps."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from pipeline.sources.stamps import DEFAULT_RATE, check_stamps, line_order_times, nominal_rate


def test_good_stamps_are_not_degenerate() -> None:
    # 0.1 s steps, one small reordering (0.05 s back) and one pair of equal stamps
    t = [10.0, 10.1, 10.2, 10.15, 10.3, 10.3, 10.4]
    c = check_stamps(t)
    assert not c.degenerate and c.problems == ()
    assert (c.count, c.repeats, c.longest_run, c.backwards, c.negative, c.wrapped) == (7, 1, 2, 0, 0, 0)


def test_g_rounded_stamps_repeat() -> None:
    t = [1.01893e9] * 300 + [1.01894e9] * 100
    c = check_stamps(t)
    assert c.problems == ("repeats",)
    assert c.repeats == 398 and c.longest_run == 300
    assert "398 of 400 stamps repeat the one before (up to 300 in a row)" in c.describe()


def test_four_equal_stamps_in_a_row_are_still_a_clock() -> None:
    assert not check_stamps([1.0, 1.0, 1.0, 1.0, 2.0, 3.0]).degenerate
    assert check_stamps([1.0, 1.0, 1.0, 1.0, 1.0, 2.0]).problems == ("repeats",)


def test_wrapped_and_negative_stamps() -> None:
    wrapped = check_stamps([100.0, 100.2, 4.29497e9, 100.6])
    assert wrapped.problems == ("wrapped",) and wrapped.wrapped == 1
    # the jump back from the wrapped value is one jump: not a clock that resets
    assert wrapped.backwards == 1
    negative = check_stamps([-3.0, -2.0, -1.0])
    assert negative.problems == ("negative",) and negative.negative == 3


def test_one_or_two_jumps_back_are_records_three_are_a_clock() -> None:
    one = check_stamps([10.0, 11.0, 12.0, 5.0, 13.0])  # one record 7 s behind
    assert not one.degenerate and one.backwards == 1
    two = check_stamps([10.0, 11.0, 5.0, 12.0, 6.0, 13.0])
    assert not two.degenerate and two.backwards == 2
    three = check_stamps([10.0, 11.0, 5.0, 12.0, 6.0, 13.0, 7.0])
    assert three.problems == ("backwards",) and three.backwards == 3
    # within the reorder tolerance, a step back is no jump at all
    assert check_stamps([10.0, 9.5, 10.2, 9.7, 10.4, 9.9]).backwards == 0


def test_nominal_rate_from_the_good_steps() -> None:
    t = 100.0 + 0.2 * np.arange(20)
    t[7] = t[13] = 4.29497e9  # the four steps that touch them do not count
    rate, how = nominal_rate(t)
    assert rate == pytest.approx(5.0)
    assert "median of 15 usable steps" in how


def test_nominal_rate_falls_back_to_the_default() -> None:
    rate, how = nominal_rate([1.13486e9] * 300 + [1.13487e9] * 100)
    assert rate == DEFAULT_RATE == 10.0
    assert "only 0 of 399 steps" in how


def test_line_order_times_spread_records_between_anchors() -> None:
    # O S O O S O: scans (anchors) at 1 and 4, 2 Hz
    t = line_order_times([1, 4], 6, rate=2.0, start=100.0)
    # virtual anchors at -1 (-0.5 s) and 6 (1.0 s): O0 halfway to S1; O2, O3 at thirds; O5 halfway
    expected = np.array([-0.25, 0.0, 1 / 6, 2 / 6, 0.5, 0.75]) + 0.25 + 100.0
    np.testing.assert_allclose(t, expected, rtol=0, atol=1e-12)
    assert (np.diff(t) > 0).all()


def test_line_order_times_without_anchors_is_uniform() -> None:
    np.testing.assert_allclose(line_order_times([], 4, rate=4.0, start=1.0), [1.0, 1.25, 1.5, 1.75])
    with pytest.raises(ValueError):
        line_order_times([2, 1], 4, rate=4.0)


def test_a_record_written_with_each_scan_and_its_stamp_keeps_the_scan_s_time_under_line_order() -> None:
    from pipeline.sources.stamps import check_clock

    # %g stamps: every line 1.13486e+09. FLASER then its TRUEPOS, six times; ODOM lines between.
    kinds = ["ODOM", *["FLASER", "TRUEPOS", "ODOM"] * 2, *["FLASER", "TRUEPOS"] * 3, "ODOM", "FLASER", "TRUEPOS"]
    stamps = [1.13486e9] * len(kinds)
    c = check_clock(kinds, stamps, streams=["ODOM", "FLASER", "TRUEPOS"], anchor="FLASER", tolerance=1.0)
    assert c.times is not None and c.record["paired_with_anchor"] == ["TRUEPOS"]
    k = np.asarray(kinds)
    np.testing.assert_array_equal(c.times[k == "TRUEPOS"], c.times[k == "FLASER"])
    np.testing.assert_allclose(np.diff(c.times[k == "FLASER"]), 1 / DEFAULT_RATE, rtol=0, atol=1e-6)
    # the ODOM lines stay spread between the scans they lie between
    flaser = c.times[k == "FLASER"]
    odom = c.times[k == "ODOM"]
    assert flaser[0] < odom[1] < flaser[1] and flaser[1] < odom[2] < flaser[2]
    assert "TRUEPOS: one a FLASER record" in c.note
    # one TRUEPOS short, or one with another stamp: spread like any other record
    short = check_clock(kinds[:-1], stamps[:-1], streams=["ODOM", "FLASER", "TRUEPOS"], anchor="FLASER", tolerance=1.0)
    assert "paired_with_anchor" not in short.record
    other = list(stamps)
    other[2] = 1.13487e9
    apart = check_clock(kinds, other, streams=["ODOM", "FLASER", "TRUEPOS"], anchor="FLASER", tolerance=1.0)
    assert "paired_with_anchor" not in apart.record


def test_a_carmen_log_with_a_truepos_per_scan_and_g_stamps_is_evaluated_against_it(tmp_path: Path) -> None:
    from pipeline.stages.ingest import read_log

    lines = []
    for i in range(8):
        lines.append(f"FLASER 2 5 6 {i * 0.1} 0 0 {i * 0.1} 0 0 1.13486e+09 h 1.13486e+09")
        lines.append(f"TRUEPOS {i * 0.1 + 0.01} 0 0 {i * 0.1} 0 0 1.13486e+09 h 1.13486e+09")
    log = tmp_path / "g.log"
    log.write_text("\n".join(lines) + "\n")
    data = read_log(log).data
    assert data.reference is not None and data.scans is not None
    np.testing.assert_array_equal(data.reference.t, data.scans.t)
    np.testing.assert_allclose(data.reference.x, np.arange(8) * 0.1 + 0.01)
