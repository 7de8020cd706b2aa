"""bayeslog calibrate: the models fitted back on a simulated log with known noise, no reference used."""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest
from ruamel.yaml import YAML
from typer.testing import CliRunner

from cli.main import app
from pipeline.config import load_partial
from pipeline.stages.ingest import ingest
from pipeline.stages.simulate import OFFICE_MAP
from pipeline.store import load_ingest

runner = CliRunner()
TRUE_ALPHA = (0.05, 0.01, 0.02, 0.005)
TRUE_SIGMA = 0.05


@pytest.fixture(scope="module")
def calibrated(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, list[str]]:
    """`bayeslog calibrate LOG --map MAP -o RUN` on a 300-step office log; the run and the --set
    items of its start."""
    tmp = tmp_path_factory.mktemp("calibrate")
    log = tmp / "sim.mcap"
    noise = [f"motion.alpha{i + 1}={a}" for i, a in enumerate(TRUE_ALPHA)] + [f"sensor.sigma_hit={TRUE_SIGMA}"]
    r = runner.invoke(app, ["simulate", str(OFFICE_MAP), "-o", str(log), "--seed", "2", "--steps", "300",
                            *[x for kv in noise for x in ("--set", kv)]])
    assert r.exit_code == 0, r.output
    ingest(log, tmp / "peek")
    ref = load_ingest(tmp / "peek").reference
    assert ref is not None
    # the start is given (a global start works too, and costs more); nothing else of the reference is used
    x, y, th = ref.xyt[0]
    start = ["--set", "filter.init=pose", "--set", f"filter.x={x}", "--set", f"filter.y={y}", "--set", f"filter.theta={th}"]
    # EM starts from alphas twice the truth (from the defaults, 4-20x, it takes 8-10 rounds: bench/calibrate.py)
    start += [x for i, a in enumerate(TRUE_ALPHA) for x in ("--set", f"motion.alpha{i + 1}={2 * a}")]
    # an update at every scan: the alphas per scan, as the simulator's noise is per step
    start += ["--set", "filter.update_min_d=0", "--set", "filter.update_min_a=0"]
    run = tmp / "run"
    r = runner.invoke(app, ["calibrate", str(log), "--map", str(OFFICE_MAP), "-o", str(run), "--rounds", "3", "-q", *start])
    assert r.exit_code == 0, r.output
    assert "round 3: alpha" in r.output or "converged after" in r.output
    assert (run / "map" / "map.yaml").exists() and not (run / "filter").exists()  # it stops after calibrate
    return run, start


@pytest.mark.slow
def test_the_sensor_models_are_recovered(calibrated: tuple[Path, list[str]]) -> None:
    """The simulator's beam mixture is the default one (0.85, 0.05, 0.05, 0.05) with sigma 0.05:
    measured at 300 steps, round 3: z weights within 0.005, sigma_hit 0.0498, the field's 0.0485."""
    conf = load_partial(calibrated[0] / "calibrate" / "params.toml")  # a config file of the usual form
    s = conf["sensor"]
    for k, truth in (("z_hit", 0.85), ("z_short", 0.05), ("z_max", 0.05), ("z_rand", 0.05)):
        assert abs(s[k] - truth) < 0.03, (k, s[k])
    assert abs(s["sigma_hit"] / TRUE_SIGMA - 1) < 0.15
    assert abs(s["field_sigma_hit"] / TRUE_SIGMA - 1) < 0.15


def test_the_alphas_move_to_the_truth_round_by_round(calibrated: tuple[Path, list[str]]) -> None:
    """From twice the simulator's alphas, round 1 (the configured filter, a tempered scan) finds
    them higher still; EM brings them down, and the result is the limit of rounds 2 and 3's EM
    steps. Measured on this 300-step log: round 1 0.0812, 0.0179, 0.0364, 0.0084; round 3 0.0569,
    0.0110, 0.0231, 0.0106; its limit 0.0550, 0.0110, 0.0174, 0.0106. Over simulator seeds 2-7
    (2026-12-23, on another CPU than the figures above, whose float rounding gives another
    particle sample; with the refit's z_hit bounded) round 3 was 1.04-1.41x the truth for
    alpha1-3 and the limit 0.58-1.41x (seed 2: 1.15, 1.20, 1.11 and 0.74, 0.98, 1.08), so both are
    held to 45 %: on a 300-step log the issue's 25 % is not met seed by seed (bench/calibrate.py
    measures it over seeds and 800 steps). alpha4 is not identifiable on this route (fitted at the
    true poses of 800-step logs it is 1.2-3.3x off too), so it is held to a factor of 3 only."""
    run = calibrated[0]
    meta = json.loads((run / "calibrate" / "meta.json").read_text())
    first, last = meta["rounds"][0]["alpha"], meta["rounds"][-1]["alpha"]
    for i in range(3):
        assert abs(math.log(last[i] / TRUE_ALPHA[i])) < abs(math.log(first[i] / TRUE_ALPHA[i])), (i, first, last)
        assert abs(last[i] / TRUE_ALPHA[i] - 1) < 0.45, (i, last)
    assert 1 / 3 < last[3] / TRUE_ALPHA[3] < 3, last
    # the result is round 3's: the limit of rounds 2 and 3's EM steps (em_limit)
    result = [meta["result"]["motion"][f"alpha{i}"] for i in range(1, 5)]
    assert meta["rounds"][-1]["limit"] == pytest.approx(result)
    for i in range(3):
        assert abs(result[i] / TRUE_ALPHA[i] - 1) < 0.45, (i, result)
    conf = load_partial(run / "calibrate" / "params.toml")
    assert [conf["motion"][f"alpha{i}"] for i in range(1, 5)] == pytest.approx(result)
    nav2 = YAML(typ="safe").load((run / "calibrate" / "nav2_amcl.yaml").read_text())
    p = nav2["amcl"]["ros__parameters"]
    assert p["alpha1"] == pytest.approx(result[0]) and p["sigma_hit"] == pytest.approx(conf["sensor"]["field_sigma_hit"])


def test_a_run_directory_is_calibrated_in_place(calibrated: tuple[Path, list[str]], tmp_path: Path) -> None:
    run = tmp_path / "run"
    shutil.copytree(calibrated[0], run)
    r = runner.invoke(app, ["calibrate", str(run), "--rounds", "1", "--json", *calibrated[1]])
    assert r.exit_code == 0, r.output
    meta = json.loads(r.stdout)
    assert len(meta["rounds"]) == 1 and meta["converged"] is False  # one round cannot tell


def test_bad_input_is_one_line_and_exit_2(tmp_path: Path) -> None:
    r = runner.invoke(app, ["calibrate", str(tmp_path / "nothing.mcap"), "-o", str(tmp_path / "run")])
    assert r.exit_code == 2 and "Traceback" not in r.output and "no such log" in r.output, r.output
    r = runner.invoke(app, ["calibrate", str(tmp_path / "nothing.mcap")])
    assert r.exit_code == 2 and "-o RUN" in r.output, r.output


def test_a_run_with_calibrate_enabled_filters_with_the_calibrated_values(tmp_path: Path) -> None:
    """fitted_layer: RUN/calibrate/params.toml when calibrate.enabled, under the reference fits
    (motion fit's alphas win) and the user's own keys."""
    from pipeline.config import parse_set
    from pipeline.stages.run import fitted_layer

    (tmp_path / "calibrate").mkdir()
    (tmp_path / "calibrate" / "params.toml").write_text(
        "[motion]\nalpha1 = 0.01\nalpha2 = 0.02\n[sensor]\nfield_sigma_hit = 0.03\nz_hit = 0.7\n")
    (tmp_path / "motion_fit").mkdir()
    (tmp_path / "motion_fit" / "fit.toml").write_text("[motion]\nalpha2 = 0.5\n")
    assert fitted_layer(tmp_path, parse_set([])) == {}
    got = fitted_layer(tmp_path, parse_set(["calibrate.enabled=true"]))
    assert got == {"motion": {"alpha1": 0.01, "alpha2": 0.02}, "sensor": {"field_sigma_hit": 0.03, "z_hit": 0.7}}
    got = fitted_layer(tmp_path, parse_set(["calibrate.enabled=true", "motion.fit=true"]))
    assert got["motion"] == {"alpha1": 0.01, "alpha2": 0.5} and got["sensor"]["z_hit"] == 0.7


def test_em_limit_is_the_limit_of_a_geometric_sequence() -> None:
    """theta_k = theta* + c rho^k: three iterates give theta* exactly (rho 0.5 and 0.7, both
    directions), and the distance to it."""
    from pipeline.filters.calibration import em_limit

    star, c, rho = np.array([-3.0, -4.6]), np.array([0.8, -0.5]), np.array([0.5, 0.7])
    t = [star + c * rho**k for k in range(3)]
    limit, distance = em_limit(*t)
    assert limit == pytest.approx(star, abs=1e-12)
    assert distance == pytest.approx(np.abs(t[2] - star), abs=1e-12)


def test_em_limit_leaves_noise_and_caps_slow_creep() -> None:
    """A step that turned back stays where it is (distance: that step); a ratio of 0.95 is taken
    as MAX_RATIO and the jump capped at MAX_JUMP, while the distance says how far the creep has to go;
    steps that grow do not jump."""
    from pipeline.filters.calibration import MAX_JUMP, MAX_RATIO, em_limit

    limit, distance = em_limit(np.array([0.0]), np.array([0.1]), np.array([0.05]))
    assert limit[0] == 0.05 and distance[0] == pytest.approx(0.05)
    limit, distance = em_limit(np.array([0.0]), np.array([-0.1]), np.array([-0.195]))
    assert limit[0] == pytest.approx(-0.195 - 0.095 * MAX_RATIO / (1 - MAX_RATIO))
    assert distance[0] == pytest.approx(0.095 * 0.95 / 0.05)
    limit, _ = em_limit(np.array([0.0]), np.array([-1.0]), np.array([-1.9]))
    assert limit[0] == pytest.approx(-1.9 - MAX_JUMP)
    limit, distance = em_limit(np.array([0.0]), np.array([0.01]), np.array([0.03]))
    assert limit[0] == 0.03 and distance[0] == pytest.approx(0.02 * MAX_RATIO / (1 - MAX_RATIO))


def test_em_limit_does_not_extrapolate_steps_within_the_noise() -> None:
    """Two steps of 3.5 % and 3.4 % the same way (ratio 0.96) are Monte Carlo noise below a 5 %
    noise level: no jump, distance the last step; above it they would jump."""
    from pipeline.filters.calibration import em_limit

    t = [np.array([0.0]), np.array([-0.035]), np.array([-0.069])]
    limit, distance = em_limit(*t, noise=0.048)
    assert limit[0] == pytest.approx(-0.069) and distance[0] == pytest.approx(0.034)
    limit, _ = em_limit(*t)
    assert limit[0] < -0.069 - 0.1
