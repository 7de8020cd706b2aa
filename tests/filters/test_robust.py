"""Issue 11's filter for logs nobody tuned: tempering, the beams' weight, cluster dominance,
the lost test and re-localization after a kidnapping, collapse reports."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from cli.main import app
from pipeline.filters.mcl import Mcl, MclConfig, beam_weight, unexplained_bound_z_hit
from pipeline.filters.moments import weighted_covariance
from pipeline.filters.tempering import tempering_exponent
from pipeline.maps.mapserver import load_map
from pipeline.simulate import simulate_scenario
from pipeline.stages.convert import write_log
from pipeline.stages.filter import collapse_summary, filter_warnings, position_errors
from pipeline.stages.ingest import ingest
from pipeline.stages.simulate import OFFICE_MAP

runner = CliRunner()


def test_tempering_exponent_by_hand() -> None:
    # Two particles of equal prior weight, log-likelihoods 0 and -10: with q = exp(-10 beta)
    # the conditional ESS share is (1 + q)^2 / (2 (1 + q^2)); 0.75 at q = 2 - sqrt(3).
    prior = np.log([0.5, 0.5])
    beta = tempering_exponent(prior, np.array([0.0, -10.0]), 0.75)
    assert beta == pytest.approx(-math.log(2 - math.sqrt(3)) / 10, rel=1e-6)
    # A flat likelihood takes nothing away: the whole scan goes in.
    assert tempering_exponent(prior, np.array([-3.0, -3.0]), 0.99) == 1.0
    # The prior's own unevenness is not the scan's fault: uneven prior, flat scan.
    assert tempering_exponent(np.log([0.99, 0.01]), np.array([1.0, 1.0]), 0.9) == 1.0


def test_beam_weight() -> None:
    assert beam_weight(60) == pytest.approx(12 / 60)
    assert beam_weight(6) == 1.0  # never more than the beams there are
    assert beam_weight(60, 30) == pytest.approx(0.5)
    assert beam_weight(0) == 1.0


def _engine(n: int = 4) -> Mcl:
    grid = load_map(OFFICE_MAP)
    return Mcl.build(grid, MclConfig(), angles=np.zeros(1), range_max=8.0, rng=np.random.default_rng(0))


def test_weighted_covariance_is_unbiased_for_reliability_weights() -> None:
    # Two equal weights at x = -1 and 1: the sample variance with n = 2 is 2 (not the plug-in 1).
    mean, cov = weighted_covariance(np.array([[-1.0, 0.0, 0.1], [1.0, 0.0, -0.1]]), np.array([0.5, 0.5]))
    np.testing.assert_allclose(mean, [0.0, 0.0, 0.0], atol=1e-12)
    assert cov[0, 0] == pytest.approx(2.0) and cov[2, 2] == pytest.approx(0.02) and cov[1, 1] == 0.0
    # Weights (0.9, 0.1): plug-in variance 4 (0.9)(0.1) = 0.36, over 1 - 0.82 = 0.18: 2.
    _, cov = weighted_covariance(np.array([[-1.0, 0.0, 0.0], [1.0, 0.0, 0.0]]), np.array([0.9, 0.1]))
    assert cov[0, 0] == pytest.approx(2.0)
    # Many equal weights: the plug-in estimate times N / (N - 1).
    x = np.random.default_rng(0).normal(0, 1, (1000, 3))
    _, cov = weighted_covariance(x, np.full(1000, 1e-3))
    np.testing.assert_allclose(cov[:2, :2], np.cov(x[:, :2].T), rtol=1e-9)


def test_dominant_share() -> None:
    m = _engine()
    m.particles = np.array([[2.0, 2.0, 0.0]] * 50 + [[12.0, 2.0, 0.0]] * 50) + np.r_[np.zeros((99, 3)), [[0.3, 0, 0]]]
    m.logw = np.log(np.full(100, 0.01))
    assert m.dominant_share() == pytest.approx(0.5, abs=0.011)
    w = np.r_[np.full(50, 0.95 / 50), np.full(50, 0.05 / 50)]
    m.logw = np.log(w)
    assert m.dominant_share() == pytest.approx(0.95)


def test_collapse_summary() -> None:
    cov = np.stack([np.eye(3) * 0.01, np.zeros((3, 3)), np.eye(3) * 0.01])
    s = collapse_summary(np.array([400.0, 1.0, 3.0]), np.array([500, 500, 500]), cov, np.array([True, True, False]))
    assert s == {"updates": 2, "low_ess_updates": 1, "min_ess": 1.0, "singular_covariances": 1}
    # A low ESS alone (broad motion noise, sharp scans) is no warning; singular covariances are.
    low = {"updates": 1000, "low_ess_updates": 990, "min_ess": 1.0, "singular_covariances": 9}
    assert filter_warnings({"collapse": low}) == []
    warned = filter_warnings({"collapse": {**low, "singular_covariances": 10}})
    assert len(warned) == 1 and "10 of 1000 poses have a singular covariance" in warned[0]


def test_a_trajectory_that_jumps_after_its_start_decided_is_a_warning() -> None:
    # robotdata1 from scan 460, seed 2 (a start nobody had worked on): the pass from the end's line
    # joined the forward one 31 m away, and nothing said so
    one = {"scan": 689, "jump_m": 31.47, "odometry_m": 0.04}
    w = filter_warnings({"jumps": [one]})
    assert w == ["the trajectory jumps at scan 689 (31.5 m; the odometry 0.04 m): the poses on either side are two "
                 "places, and one of them is wrong unless the robot was carried there (meta.json: jumps)"]
    many = filter_warnings({"jumps": [{**one, "scan": k} for k in range(5)]})
    assert len(many) == 1 and many[0].startswith("the trajectory jumps at scans 0 (31.5 m") and " ...: " in many[0]
    assert filter_warnings({"jumps": []}) == []


def test_a_loss_the_retrace_explains_from_the_start_is_no_divergence() -> None:
    # Lost at scans 18 and 45 during a global start, and the re-localized place, traced back, fits
    # the log from its first scan: the loss was the start's (diverged, the warnings and
    # --fail-on-divergence agree on it), while a place traced back that was lost going back (the
    # robot was carried) keeps the loss.
    from pipeline.stages.filter import lost_kept

    back = {"first_scan": 0, "lost": False, "from_scan": 0, "to_scan": 1500, "scans": 1501, "gain": 789.3, "from": "end"}
    meta = {"lost_at_scans": [18, 45], "relocalized_at_scans": [18, 45], "retraced_back": back}
    assert lost_kept(meta) == [] and filter_warnings(meta) == []
    carried = {**meta, "retraced_back": {**back, "lost": True, "first_scan": 30}}
    assert lost_kept(carried) == [18, 45]
    assert filter_warnings(carried)[0].startswith("filter lost track at scans 18, 45; re-localized 2 times")
    # the pass from the end replaced scans 10-20: the loss at 18 is not the trajectory's
    assert lost_kept({**carried, "reverse_pass": {"taken": [[10, 20]]}}) == [45]


@pytest.fixture(scope="module", params=[0, 1])
def kidnapped(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, int]:
    tmp = tmp_path_factory.mktemp(f"kidnap{request.param}")
    sim = simulate_scenario(
        load_map(OFFICE_MAP), np.random.default_rng(request.param), steps=300, kidnap_at=150
    )
    write_log(sim.log, tmp / "k.mcap", "mcap")
    ingest(tmp / "k.mcap", tmp / "run")
    return tmp / "run", 150


@pytest.mark.slow
def test_a_kidnapped_robot_is_found_again_within_30_scans(kidnapped: tuple[Path, int]) -> None:
    run, k = kidnapped
    r = runner.invoke(app, ["filter", str(run), "--init", "reference", "--json", "--seed", "1"])
    assert r.exit_code == 0, r.output
    meta = json.loads(r.stdout)
    # the reference-free test fires soon after the jump, and only then
    assert meta["diverged"] is True and k < meta["lost_at_scans"][0] <= k + 15
    assert meta["relocalized_at_scans"][0] == meta["lost_at_scans"][0]
    e = position_errors(run)
    assert np.all(e[: k + 1] < 0.3)  # tracking before (the scan of step k is the last before the carry)
    # offline, the place found, traced back in time, fits from the kidnapping on and not before it
    # (seeds 0, 1: lost going back at scans 146, 149; retraced from 150, 151)
    back = meta["retraced_back"]
    assert back["lost"] and k - 10 <= back["first_scan"] <= k <= back["from_scan"] <= k + 2, back
    assert np.all(e[k + 1 :] < 0.3), f"retraced, not within 0.3 m after the kidnapping: {np.nanmax(e[k + 1:]):.2f} m"
    assert "lost track at scan" in r.stderr  # the log has a jump: a warning still
    # the jump check tracked across the carry from either side, each track lost: the jump stays
    tried = meta["jump_check"]["tried"]
    assert tried and k <= tried[0]["scan"] <= k + 2 and tried[0]["taken"] is None, tried
    assert [sd["lost"] for sd in tried[0]["sides"]] == [True, True], tried
    assert [j["scan"] for j in meta["jumps"]] == [tried[0]["scan"]], meta["jumps"]
    assert meta["warnings"][0].startswith(f"filter lost track at scan {meta['lost_at_scans'][0]}")  # for scripts too
    # online (no retrace), the filter itself is back within 30 scans
    r = runner.invoke(app, ["filter", str(run), "--init", "reference", "--json", "--seed", "1", "--set",
                            "filter.retrace=false"])
    assert r.exit_code == 0 and json.loads(r.stdout)["retraced_back"] is None, r.output
    e = position_errors(run)
    assert np.all(e[k + 30 :] < 0.3), f"not back within 0.3 m 30 scans after the kidnapping: {np.nanmax(e[k + 30:]):.2f} m"
    # told not to re-localize, it stays lost and says so
    r = runner.invoke(app, ["filter", str(run), "--init", "reference", "--json", "--set", "filter.relocalize=false"])
    meta = json.loads(r.stdout)
    assert meta["diverged"] is True and meta["relocalized_at_scans"] == []
    assert np.nanmedian(position_errors(run)[k + 30 :]) > 3.0


def test_kld_counts_the_predicted_particles_not_the_resampled_copies() -> None:
    grid = load_map(OFFICE_MAP)
    cfg = MclConfig(min_particles=100, max_particles=5000, global_init="uniform")
    m = Mcl.build(grid, cfg, angles=np.zeros(1), range_max=8.0, rng=np.random.default_rng(0))
    # a collapsed set: copies of one pose, one KLD bin
    m.particles = np.tile([5.0, 5.0, 0.0], (1000, 1))
    m.logw = np.full(1000, -math.log(1000))
    assert m._kld_count(m.particles) == 100  # what counting the copies would keep
    m._resample()
    assert m.particles.shape[0] == 5000  # the pool waits for the motion update
    m.last_odom = np.array([0.0, 0.0, 0.0])
    # 1 m and 0.8 rad with alphas 0.2: the predicted set spreads over many bins
    est = m.step(np.array([1.0, 0.0, 0.8]), np.array([np.nan]))
    assert est.updated and 100 < m.particles.shape[0] <= 5000
    assert m.particles.shape[0] == m._kld_count(m.particles)


@pytest.mark.parametrize(("range_sigma", "lo", "hi"), [(0.02, 0.1, 0.11), (0.3, 0.12, 0.4)])
def test_the_field_is_refitted_while_tracking(range_sigma: float, lo: float, hi: float) -> None:
    """A scanner far sharper than the configured 0.2 m gets a sharp field (and a better track);
    a noisy one a broad field; a global start goes back to the configured field."""
    from pipeline.sensors.params import BeamParams

    grid = load_map(OFFICE_MAP)
    beam = BeamParams(z_hit=0.9, z_short=0.04, z_max=0.03, z_rand=0.03, sigma_hit=range_sigma)
    sim = simulate_scenario(grid, np.random.default_rng(3), steps=250, beam=beam)
    log, ref = sim.log, sim.log.reference
    assert ref is not None
    errors = {}
    for refit in (False, True):
        m = Mcl.build(grid, MclConfig(refit=refit), angles=log.scans.angles, range_max=log.scans.range_max,
                      mount=log.scans.mount, rng=np.random.default_rng(0))
        m.init_pose(ref.xyt[0], (0.05, 0.05, 0.05))
        est = np.array([m.step(o, r).pose for o, r in zip(log.scans.odom, log.scans.ranges, strict=True)])
        errors[refit] = float(np.sqrt(np.mean(np.sum((est[:, :2] - ref.xyt[:, :2]) ** 2, axis=1))))
    assert m.fits, "never refitted"
    _, sigma, z_hit = m.fits[-1]
    assert lo <= sigma <= hi and 0.5 <= z_hit <= unexplained_bound_z_hit(m.cfg.field, sigma) + 1e-12
    assert m.likelihood_field.log_p.max() != m._configured.log_p.max()  # type: ignore[union-attr]
    if range_sigma < 0.05:
        assert errors[True] < errors[False]
    m.init_global()
    m.step(log.scans.odom[-1] + [0.5, 0, 0], log.scans.ranges[-1])
    assert m.likelihood_field is m._configured


def test_a_refitted_field_makes_an_unexplained_beam_cost_no_more_than_the_configured_one() -> None:
    """At the defaults (z_hit 0.95, sigma 0.2 m, capped at 2 m) an unexplained beam costs
    log(1 + 0.95 * 4 / (0.05 sqrt(2 pi) 0.2)) = 5.03 nats; a refit to 0.1 m may keep z_hit / z_rand
    at 19 x 0.1 / 0.2 = 9.5 (z_hit 9.5 / 10.5 = 0.9048), not the 0.99 the fit at the estimate asks
    for (7.4 nats)."""
    from pipeline.sensors.params import FieldParams

    def cost(p: FieldParams) -> float:  # log p(d = 0) - log p(d = max_dist): the bound of FieldParams
        return float(p.log_density(np.array([0.0]))[0] - p.log_density(np.array([p.max_dist]))[0])

    c = FieldParams()
    assert cost(c) == pytest.approx(math.log(1 + 0.95 * 4 / (0.05 * math.sqrt(2 * math.pi) * 0.2)), rel=1e-3)
    assert cost(c) == pytest.approx(5.03, abs=0.01)
    z = unexplained_bound_z_hit(c, 0.1)
    assert z == pytest.approx(9.5 / 10.5)
    sharp = FieldParams(z_hit=z, z_rand=1 - z, sigma_hit=0.1)
    assert cost(sharp) == pytest.approx(cost(c), rel=1e-3)
    assert cost(FieldParams(z_hit=0.99, z_rand=0.01, sigma_hit=0.1)) == pytest.approx(7.4, abs=0.05)
    assert unexplained_bound_z_hit(c, 0.2) == pytest.approx(0.95)  # the configured sigma: the configured z_hit
    assert unexplained_bound_z_hit(FieldParams(z_hit=1.0, z_rand=0.0), 0.1) == 1.0


def test_heaviest_cluster_sorted_and_dense_agree(monkeypatch: pytest.MonkeyPatch) -> None:
    """Three clumps (weights 0.5, 0.3, 0.2): the heaviest one's particles, whichever way the
    cells are counted, and its heading across the -pi/pi seam."""
    import pipeline.filters.moments as mom

    rng = np.random.default_rng(5)
    centres = np.array([[10.0, 5.0, np.pi - 0.05], [-20.0, 3.0, 0.0], [4.0, 40.0, 1.0]])
    p = np.concatenate([c + rng.normal(0, [0.05, 0.05, 0.03], size=(k, 3)) for c, k in zip(centres, (500, 300, 200), strict=True)])
    p[:, 2] = (p[:, 2] + np.pi) % (2 * np.pi) - np.pi
    w = np.full(1000, 1e-3)
    dense = mom.heaviest_cluster(p, w, 0.5, 0.5)
    monkeypatch.setattr(mom, "DENSE_CELLS", 1)
    np.testing.assert_array_equal(mom.heaviest_cluster(p, w, 0.5, 0.5), dense)
    assert dense[:500].all() and not dense[500:].any()


def test_moments_take_headings_of_any_size() -> None:
    """Headings many turns out of range give the moments of their wrapped values; an infinite
    one gives NaN, not a hang."""
    p = np.array([[0.0, 0.0, 0.1 + 40 * np.pi], [1.0, 0.0, -0.1 - 6 * np.pi], [2.0, 1.0, 0.3]])
    w = np.array([0.2, 0.3, 0.5])
    wrapped = p.copy()
    wrapped[:, 2] = (wrapped[:, 2] + np.pi) % (2 * np.pi) - np.pi
    for a, b in zip(weighted_covariance(p, w), weighted_covariance(wrapped, w), strict=True):
        np.testing.assert_allclose(a, b, atol=1e-9)
    p[0, 2] = np.inf
    assert np.isnan(weighted_covariance(p, w)[1][2, 2])


def test_the_engine_s_defaults_are_the_config_s() -> None:
    """MclConfig() and what the config's defaults give agree on every setting (one default each),
    but the robot model, which the config resolves from the log ("auto"), and the beam mixture,
    which the engine leaves None for the defaults."""
    import dataclasses

    from pipeline.config import defaults
    from pipeline.sensors.params import BeamParams
    from pipeline.stages.filter import mcl_config
    from pipeline.stages.motion import DEFAULT_ODOMETRY_ALPHA

    engine, config = MclConfig(), mcl_config(defaults())
    assert engine.alpha == config.alpha == DEFAULT_ODOMETRY_ALPHA
    assert config.robot_model == "auto" and engine.beam is None and config.beam == BeamParams()
    differ = [f.name for f in dataclasses.fields(MclConfig) if getattr(engine, f.name) != getattr(config, f.name)]
    assert differ == ["robot_model", "beam"], differ


def _walled_engine(**cfg: object) -> Mcl:
    """A 10 m x 10 m free room (0.1 m cells) with a wall along x = 5 m; beams along +x."""
    from pipeline.types import GridMap

    occ = np.zeros((100, 100))
    occ[:, 50] = 1.0
    grid = GridMap(occ, 0.1)
    return Mcl.build(grid, MclConfig(**cfg), angles=np.zeros(4), range_max=8.0,  # type: ignore[arg-type]
                     rng=np.random.default_rng(0))


def test_contradiction_counts_beams_through_walls_not_short_ones() -> None:
    """From x = 2 m facing the wall at 5 m (its cells start at 5.0): a reading of 3 m fits, 1.5 m is
    an object the map lacks (short, no contradiction), 4 m and 6 m go through the wall; 3 sigma_hit
    (0.6 m) past the cast range is the line."""
    m = _walled_engine()
    z = np.array([3.0, 1.5, 4.0, 6.0])
    poses = np.array([[2.0, 5.0, 0.0], [4.5, 5.0, 0.0], [2.0, 5.0, math.pi]])
    through = m.contradiction(poses, z, np.zeros(4))
    # from 4.5 m the wall is 0.5 m away: all four go through; facing away, no wall is in range
    np.testing.assert_allclose(through, [0.5, 1.0, 0.0])


def test_beam_skip_mask_by_hand() -> None:
    from pipeline.sensors.likelihood_field import beam_skip_mask

    near = np.array([[True, False, True], [True, False, False], [True, True, False], [False, False, False]])
    w = np.array([0.4, 0.3, 0.2, 0.1])
    # shares of the belief near a wall: 0.9, 0.2, 0.4
    keep = beam_skip_mask(near, w, threshold=0.3, error_threshold=0.9)
    np.testing.assert_array_equal(keep, [True, False, True])
    # two of three skipped is more than 0.5: every beam is scored
    assert beam_skip_mask(near, w, threshold=0.5, error_threshold=0.5).all()


def test_beam_skipping_leaves_out_what_the_belief_does_not_explain() -> None:
    """With do_beamskip, a beam that no particle puts near a wall adds nothing; without, it costs
    every particle the field's floor."""
    on, off = _walled_engine(do_beamskip=True), _walled_engine(do_beamskip=False)
    for m in (on, off):
        m.init_pose(np.array([2.0, 5.0, 0.0]), (0.05, 0.05, 0.01))
    z = np.array([3.0, 3.0, 3.0, 1.0])  # three beams on the wall, one at an unmapped object
    ll_on, used_on = on._measurement(z, np.zeros(4))
    ll_off, used_off = off._measurement(z, np.zeros(4))
    assert (used_on, used_off) == (3, 4)
    lp, _ = off.likelihood_field.beam_log_likelihoods(off.particles, z, np.zeros(4))
    np.testing.assert_allclose(ll_on, lp[:, :3].sum(axis=1), rtol=1e-6)
    np.testing.assert_allclose(ll_off, lp.sum(axis=1), rtol=1e-5)


def test_tempering_exponent_is_the_same_by_either_sum() -> None:
    # One exponential a particle (exp(max - prior) computed once) and two, for a prior too
    # uneven for the first (a particle of weight 0 beside the set: the same problem).
    from pipeline.filters import tempering

    rng = np.random.default_rng(2)
    prior = rng.normal(0, 1.0, 3000)
    prior -= np.log(np.exp(prior).sum())
    ll = -rng.gamma(2.0, 20.0, 3000)
    one = tempering.tempering_exponent(prior, ll, 0.5)
    assert 0 < one < 1
    two = tempering.tempering_exponent(np.append(prior, -np.inf), np.append(ll, -5.0), 0.5)
    assert two == pytest.approx(one, abs=2e-9)
    for beta in (0.0, 0.01, one, 1.0):
        by_one = tempering._log_share(prior, ll, beta, np.exp(prior.max() - prior), prior.max())
        assert by_one == pytest.approx(tempering._log_share(prior, ll, beta, np.empty(0), prior.max()), abs=1e-12)
    # the share it keeps is the share asked for
    share = math.exp(2 * np.logaddexp.reduce(prior + one * ll) - np.logaddexp.reduce(prior + 2 * one * ll))
    assert share == pytest.approx(0.5, rel=1e-6) and share >= 0.5 - 1e-12
