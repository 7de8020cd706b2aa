"""The other hypotheses of a decided global start (pipeline.filters.hypotheses)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from pipeline.filters.hypotheses import (
    Hypothesis,
    apart,
    distinct_modes,
    hypothesis_moments,
    merge_same_places,
    thin,
    thin_rows,
    weigh,
)
from pipeline.filters.mcl import log_ess, logsumexp
from pipeline.filters.moments import weighted_covariance
from pipeline.filters.resampling import resampler, row_resampler
from tests.conftest import filter_json, late_error, wean_from


def _blob(rng: np.random.Generator, at: tuple[float, float, float], n: int) -> np.ndarray:
    return np.asarray(at) + rng.normal(0.0, [0.05, 0.05, 0.02], (n, 3))


def _set(weights: dict[tuple[float, float, float], float], n: int = 400) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(0)
    parts = [_blob(rng, at, n) for at in weights]
    lw = np.concatenate([np.full(n, math.log(w / n)) for w in weights.values()])
    return np.concatenate(parts), lw - np.log(np.exp(lw).sum())


def test_the_other_places_heaviest_first_with_their_shares_and_none_beside_the_decided_one() -> None:
    # 0.6 decided at the origin; 0.05 only 0.5 m beside it (its own spread, not another place);
    # 0.25 five metres on; 0.1 at the origin turned round (a corridor's other direction)
    p, lw = _set({(0.0, 0.0, 0.0): 0.6, (0.5, 0.0, 0.0): 0.05, (5.0, 0.0, 0.0): 0.25, (0.0, 0.0, math.pi): 0.1})
    modes = distinct_modes(p, lw, radius=0.5, angle=0.5, separation=(2.0, 1.0), most=5, min_log_share=-700.0)
    assert len(modes) == 2
    (m1, s1), (m2, s2) = modes
    assert s1 == pytest.approx(math.log(0.25), abs=1e-9) and s2 == pytest.approx(math.log(0.1), abs=1e-9)
    assert np.allclose(p[m1, 0], 5.0, atol=0.3) and np.allclose(np.abs(p[m2, 2]), math.pi, atol=0.2)
    # at most ``most``; none below the share floor
    assert len(distinct_modes(p, lw, radius=0.5, angle=0.5, separation=(2.0, 1.0), most=1, min_log_share=-700.0)) == 1
    assert len(distinct_modes(p, lw, radius=0.5, angle=0.5, separation=(2.0, 1.0), most=5,
                              min_log_share=math.log(0.2))) == 1


def test_without_skipping_the_heaviest_and_away_from_given_poses() -> None:
    p, lw = _set({(0.0, 0.0, 0.0): 0.6, (5.0, 0.0, 0.0): 0.3, (10.0, 0.0, 0.0): 0.1})
    modes = distinct_modes(p, lw, radius=0.5, angle=0.5, separation=(2.0, 1.0), most=5, min_log_share=-700.0,
                           skip_heaviest=False, away_from=[np.array([5.2, 0.1, 0.1])])
    assert [round(math.exp(s), 6) for _, s in modes] == [0.6, 0.1]


def test_a_decided_start_keeps_a_place_a_door_s_spacing_from_the_decided_one() -> None:
    """robotdata1 from its scan 400: the start decided for a place 1.7-2 m along the corridor from
    the consensus's, and the true place, as far from it, was not another place while places had
    to be 2 m apart (0 of 3 seeds right, 1 of 10 at 6294fa5); 1 m apart (a cluster's diameter,
    2 x cluster_radius), 3 of 3. Here: 0.92 of the weight decided, 0.08 of it 1.5 m on."""
    from pipeline.filters.mcl import HYPOTHESIS_PRIOR, Mcl, MclConfig
    from pipeline.types import GridMap

    grid = GridMap(np.zeros((100, 100)), 0.1, (-5.0, -5.0, 0.0))
    m = Mcl.build(grid, MclConfig(), angles=np.zeros(1), range_max=10.0, rng=np.random.default_rng(0))
    m.particles, m.logw = _set({(0.0, 0.0, 0.0): 0.92, (1.5, 0.0, 0.0): 0.08})
    m.hold = m.particles.shape[0]
    m._keep_others(m.logw)
    assert len(m.others) == 1
    h = m.others[0]
    assert np.allclose(h.centre()[:2], [1.5, 0.0], atol=0.05)
    assert h.log_odds == pytest.approx(max(HYPOTHESIS_PRIOR, math.log(0.08 / 0.92)), abs=0.05)


def test_apart_wraps_the_heading() -> None:
    a, b = np.array([0.0, 0.0, math.pi - 0.1]), np.array([0.5, 0.0, -math.pi + 0.1])
    assert not apart(a, b, (2.0, 1.0))  # 0.2 rad apart across the wrap, 0.5 m
    assert apart(a, np.array([0.0, 0.0, 0.0]), (2.0, 1.0))
    assert apart(a, np.array([2.5, 0.0, math.pi - 0.1]), (2.0, 1.0))


def test_copies_of_one_place_become_one_hypothesis_holding_their_odds() -> None:
    def at(x: float, y: float, th: float, odds: float) -> Hypothesis:
        return Hypothesis(np.array([[x, y, th]]), np.zeros(1), odds)

    hyps = [at(5.0, 0.0, 0.0, -3.0), at(0.0, 0.0, 0.0, -1.0), at(5.4, 0.3, 0.2, -2.0),  # 0 and 2: one place
            at(5.0, 0.0, 1.0, -4.0)]  # 5 m on, but another heading: another place
    kept = merge_same_places(hyps, [h.centre() for h in hyps], (1.0, 0.5))
    assert [h.log_odds for h in kept] == pytest.approx([-1.0, math.log(math.exp(-2) + math.exp(-3)), -4.0])
    assert kept[1].particles is hyps[2].particles and kept[0] is hyps[1] and kept[2] is hyps[3]  # the likelier copy's set, the order kept
    assert [h.log_odds for h in hyps] == [-3.0, -1.0, -2.0, -4.0]  # the hypotheses given are left as they were
    assert merge_same_places([], [], (1.0, 0.5)) == []


def test_thin_draws_by_weight_and_a_hypothesis_centre_is_its_weighted_mean() -> None:
    rng = np.random.default_rng(3)
    p = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [2.0, 0.0, 0.0]])
    lw = np.log(np.array([0.2, 0.3, 0.5]))
    got, glw = thin(p, lw - 1000.0, 10_000, resampler("low_variance"), rng)  # scale-free: unnormalised logs
    share = [(got[:, 0] == x).mean() for x in (0.0, 1.0, 2.0)]
    assert share == pytest.approx([0.2, 0.3, 0.5], abs=1e-3)
    assert np.allclose(glw, -math.log(10_000))
    assert Hypothesis(p, lw, 0.0).centre()[0] == pytest.approx(0.2 * 0 + 0.3 * 1 + 0.5 * 2)


def test_hypotheses_weighed_and_thinned_together_are_each_weighed_and_thinned_alone() -> None:
    """All of them in one call, bit for bit what one call each gives (the engine's trajectories must
    not change with how they are batched); a set no particle of which explains the scan is marked."""
    rng = np.random.default_rng(5)
    k, n = 6, 50
    p = rng.normal(size=(k, n, 3))
    lw = rng.normal(size=(k, n)) * 3.0
    lw -= np.array([logsumexp(r) for r in lw])[:, None]
    ll = rng.normal(size=(k, n)) * 40.0
    ll[3] = -np.inf
    totals, new, ess = weigh(lw, ll)
    for j in range(k):
        total = logsumexp(lw[j] + ll[j])
        assert totals[j] == total or (j == 3 and totals[j] == -np.inf)
        if j != 3:
            np.testing.assert_array_equal(new[j], lw[j] + ll[j] - total)
            assert ess[j] == log_ess(lw[j] + ll[j] - total)
    assert np.isnan(ess[3]) and np.isnan(new[3]).all()
    keep = [0, 1, 2, 4, 5]
    one, rows = np.random.default_rng(9), np.random.default_rng(9)
    expect = [thin(p[j], new[j], 30, resampler("low_variance"), one) for j in keep]
    got_p, got_w = thin_rows(p[keep], new[keep], 30, row_resampler("low_variance"), rows)
    for j, (ep, ew) in enumerate(expect):
        np.testing.assert_array_equal(got_p[j], ep)
        np.testing.assert_array_equal(got_w[j], ew)
    hyps = [Hypothesis(p[j], new[j], 0.0) for j in keep]
    means, covs = hypothesis_moments(hyps)
    for h, m, c in zip(hyps, means, covs, strict=True):
        np.testing.assert_array_equal(m, h.centre())
        np.testing.assert_array_equal(c, weighted_covariance(h.particles, np.exp(h.logw))[1])


@pytest.mark.long
@pytest.mark.slow
def test_wean_hall_1_started_at_scan_250_is_localized_by_the_place_that_lost_its_first_scans(tmp_path: Path) -> None:
    """robotdata1 from its 250th scan on: a global localization the first 50 scans decide for a
    place 16 m along the corridor, facing the other way. Measured (3 seeds each): with no other
    hypotheses every seed stayed there or worse (0 of 3 in the right place); with them a place that
    lost takes over at scan 52-58 (3 of 3). Since the beam start keeps its best candidates heading
    by heading (one heading's scores in memory at a time), 8 seeds: every one switched at scan 54-64, and 7 of 8 end
    within 0.5 m (median late error 0.10-0.35 m); seed 2 switched away at scan 414 and back at 444
    (0.73 m). With the hypotheses' floor and the retraced trajectory (bench/localization.py, seeds
    0-2): 3 of 3 right, within 0.5 m from scan 411 on (before it our place along the corridor is
    0.4-0.8 m from the consensus's, whether a hypothesis's 200 particles hold it or, tried, a whole
    set tracks it again)."""
    from typer.testing import CliRunner

    from cli.main import app
    from tests.conftest import dataset

    runner = CliRunner()
    run = wean_from(runner, tmp_path, 1, 250)
    consensus = dataset("wean-hall-consensus/robotdata1.tum")
    late = []
    for seed in (1, 2, 3):
        # the hypotheses' answer, not the pass from the end's (tests/filters/test_reverse.py)
        r = runner.invoke(app, ["filter", str(run), "--init", "global", "--seed", str(seed), "--json",
                                "--set", "filter.reverse_pass=false", "--set", "filter.place_check=false",
                                "--set", "filter.stretch_check=false"])
        assert r.exit_code == 0, r.output
        meta = json.loads(r.stdout)
        assert meta["switched_at_scans"], seed
        # a change of mind retraced over is a note, not a warning: the whole log decided
        assert meta["retraced"]["scans"] and "changed its mind" in meta["notes"][0], seed
        assert not any("changed its mind" in w for w in meta["warnings"]), seed
        assert "bayeslog: note: filter changed its mind" in r.stderr and "warning: filter changed" not in r.stderr
        assert json.loads((run / "filter" / "meta.json").read_text())["notes"] == meta["notes"]
        late.append(late_error(run, consensus))
    assert sum(e < 0.5 for e in late) >= 2 and max(late) < 1.5, late
    # the hypotheses alone: the place check after the pass would move this run too (to 1.19 m). At
    # the configured motion noise: scaled to the log's (motion.noise_refit), seed 1 ends right without
    # them too (0.33 m; 5.5 m at the configured noise)
    r = runner.invoke(app, ["filter", str(run), "--init", "global", "--seed", "1", "--set", "filter.hypotheses=0",
                            "--set", "filter.reverse_pass=false", "--set", "filter.place_check=false",
                            "--set", "filter.stretch_check=false", "--set", "motion.noise_refit=false"])
    assert r.exit_code == 0, r.output
    assert late_error(run, consensus) > 1.5  # seeds 1-6 without them: 1.9-10.6 m


def test_a_switch_is_said_on_stderr_with_its_scans() -> None:
    from pipeline.stages.filter import filter_notes, filter_warnings

    assert filter_warnings({"switched_at_scans": []}) == [] == filter_notes({"switched_at_scans": []})
    # a trajectory that jumps where the filter changed its mind is a warning ...
    (line,) = filter_warnings({"switched_at_scans": [54, 58]})
    assert "changed its mind at scans 54, 58" in line and "filter.hypotheses" in line and "jumps there" in line
    assert filter_notes({"switched_at_scans": [54, 58]}) == []
    # ... one retraced over is a note: the whole log decided, the result is not in doubt
    retraced = {"switched_at_scans": [54, 58], "retraced": {"updates": 3, "scans": 7}}
    assert filter_warnings(retraced) == []
    (line,) = filter_notes(retraced)
    assert "retraced over 7 scans (filter.retrace)" in line and "jumps" not in line


def test_a_place_not_decided_at_the_end_is_said_and_a_decided_one_is_not() -> None:
    from pipeline.stages.filter import filter_warnings

    near = {"x": 1.0, "y": 2.0, "theta": 0.5, "log_odds": -4.0}
    (line,) = filter_warnings({"other_hypotheses": [near, {**near, "log_odds": -50.0}]})
    assert "not decided" in line and "(1.00, 2.00, 0.50)" in line and "-4.0" in line
    assert filter_warnings({"other_hypotheses": [{**near, "log_odds": -10.5}]}) == []
    assert filter_warnings({"other_hypotheses": []}) == []


def test_the_place_likeliest_at_the_end_of_the_log_is_the_answer() -> None:
    """An online filter switches to another place only once it leads by HYPOTHESIS_SWITCH; offline,
    a place ahead at all at the end of the log is the likelier one (robotdata1 from scan 520: 2 of
    10 seeds ended with another place at log odds +5 and +6 and reported the tracked one)."""
    from pipeline.filters.mcl import HYPOTHESIS_SWITCH, Mcl, MclConfig
    from pipeline.types import GridMap

    grid = GridMap(np.zeros((100, 100)), 0.1, (-5.0, -5.0, 0.0))
    m = Mcl.build(grid, MclConfig(), angles=np.zeros(1), range_max=10.0, rng=np.random.default_rng(0))
    m.particles, m.logw = _set({(0.0, 0.0, 0.0): 1.0})
    rng = np.random.default_rng(1)
    far, near = _blob(rng, (3.0, 0.0, 0.0), 200), _blob(rng, (-3.0, 0.0, 0.0), 200)
    flat = np.full(200, -math.log(200))
    m.others = [Hypothesis(far, flat, -2.0, ident=m.lineage.birth(0, 0))]
    assert m.decide_at_end() is None and m.ident == 0  # behind: the tracked set stays the answer
    assert 0 < 4.5 < HYPOTHESIS_SWITCH
    m.others.append(Hypothesis(near, flat, 4.5, ident=m.lineage.birth(0, 0)))
    assert m.decide_at_end() == pytest.approx(4.5)
    assert m.ident == 2 and np.allclose(m.particles[:, :2].mean(axis=0), [-3.0, 0.0], atol=0.05)
    # the tracked set is now a hypothesis, and every log odds is against the new place
    odds = sorted((round(h.log_odds, 6), round(float(h.centre()[0]))) for h in m.others)
    assert odds == [(-6.5, 3), (-4.5, 0)]


def test_a_lineage_traces_the_last_place_back_through_the_sets_it_split_from() -> None:
    from pipeline.filters.hypotheses import Lineage

    lin = Lineage()
    # place 0: the global start's set, tracked at updates 0-3
    assert lin.birth(0, 2) == 1  # a hypothesis split off it at update 2
    assert lin.birth(1, 3) == 2  # ... and one off that at update 3, which is tracked at update 4
    eye = np.eye(3)
    for u in range(5):
        lin.record(0, u, np.array([0.0, 0.0, u]), eye)
        lin.tracked[u] = 0 if u < 4 else 2
        if u >= 2:
            lin.record(1, u, np.array([1.0, 0.0, u]), eye)
        if u >= 3:
            lin.record(2, u, np.array([2.0, 0.0, u]), 2 * eye)
    line = lin.trace(2)
    assert {u: at for u, (_, _, at) in line.items()} == {0: 0, 1: 0, 2: 1, 3: 2, 4: 2}
    assert all(pose[2] == u for u, (pose, _, _) in line.items())
    # the updates at which the line was not the tracked set: 2 (place 1) and 3 (place 2)
    got = lin.retraced(2)
    assert sorted(got) == [2, 3] and got[2][0][0] == 1.0 and got[3][0][0] == 2.0 and got[3][1][0, 0] == 2.0
    assert list(lin.retraced(0)) == [4]  # the first set's line differs only where place 2 was tracked


@pytest.mark.long
@pytest.mark.slow
def test_wean_hall_3_started_at_scan_450_is_the_place_its_later_scans_decide(tmp_path: Path) -> None:
    """robotdata3 from its 450th scan on: its first scan ranks the true place ~4,000th (an open
    door the map has shut); the start's tempered weights keep it, the filter decides for it, then
    switches at scan 322 to a place 6 m along the corridor that scans 300-360 favour, and back at
    scan 737 as the later scans put the true place ahead. Measured (bench/localization.py, seeds
    0-2): the retraced trajectory (the line of the place tracked at the end) is right in 3 of 3,
    within 0.5 m from scan 78-84 on; 10 of 10 at seeds 0-9. Each update's own estimate
    (``filter.retrace = false``) is 6 m off for scans 322-737 of 791."""
    from typer.testing import CliRunner

    from cli.main import app
    from tests.conftest import dataset

    runner = CliRunner()
    run = wean_from(runner, tmp_path, 3, 450)
    consensus = dataset("wean-hall-consensus/robotdata3.tum")
    for seed in (0, 1):
        _, meta = filter_json(runner, run, seed, "--set", "filter.reverse_pass=false",
                              "--set", "filter.place_check=false", "--set", "filter.stretch_check=false")  # the hypotheses' answer
        assert meta["switched_at_scans"] and meta["retraced"]["updates"] > 0, (seed, meta["retraced"])
        assert late_error(run, consensus) < 0.5, seed
    r = runner.invoke(app, ["filter", str(run), "--init", "global", "--seed", "0", "--set", "filter.retrace=false"])
    assert r.exit_code == 0, r.output
    assert late_error(run, consensus) > 1.5
