"""bayeslog calibrate: the models fitted back on a simulated log with known noise, no reference used."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
from ruamel.yaml import YAML
from typer.testing import CliRunner

from cli.main import app
from pipeline.config import load_partial
from pipeline.stages.ingest import ingest
from pipeline.stages.map import load_into_run
from pipeline.stages.simulate import OFFICE_MAP
from pipeline.store import load_ingest

runner = CliRunner()
TRUE_ALPHA = (0.1, 0.05, 0.1, 0.02)
TRUE_SIGMA = 0.05


@pytest.fixture(scope="module")
def calibrated(tmp_path_factory: pytest.TempPathFactory) -> Path:
    tmp = tmp_path_factory.mktemp("calibrate")
    log = tmp / "sim.mcap"
    noise = [f"motion.alpha{i + 1}={a}" for i, a in enumerate(TRUE_ALPHA)] + [f"sensor.sigma_hit={TRUE_SIGMA}"]
    r = runner.invoke(app, ["simulate", str(OFFICE_MAP), "-o", str(log), "--seed", "2", "--steps", "300",
                            *[x for kv in noise for x in ("--set", kv)]])
    assert r.exit_code == 0, r.output
    run = tmp / "run"
    ingest(log, run)
    load_into_run(OFFICE_MAP, run)
    ref = load_ingest(run).reference
    assert ref is not None
    # the start is given (a global start works too, and costs more); nothing else of the reference is used
    x, y, th = ref.xyt[0]
    r = runner.invoke(app, ["calibrate", str(run), "--rounds", "2", "-q", "--set", "filter.init=pose",
                            "--set", f"filter.x={x}", "--set", f"filter.y={y}", "--set", f"filter.theta={th}"])
    assert r.exit_code == 0, r.output
    assert "round 2: alpha" in r.output
    return run


def test_the_sensor_models_are_recovered(calibrated: Path) -> None:
    """The simulator's beam mixture is the default one (0.85, 0.05, 0.05, 0.05) with sigma 0.05:
    measured at 300 steps, round 2: z weights within 0.006, sigma_hit 0.0510, the field's 0.0489."""
    conf = load_partial(calibrated / "calibrate" / "params.toml")  # a config file of the usual form
    s = conf["sensor"]
    for k, truth in (("z_hit", 0.85), ("z_short", 0.05), ("z_max", 0.05), ("z_rand", 0.05)):
        assert abs(s[k] - truth) < 0.03, (k, s[k])
    assert abs(s["sigma_hit"] / TRUE_SIGMA - 1) < 0.15
    assert abs(s["field_sigma_hit"] / TRUE_SIGMA - 1) < 0.15


def test_the_alphas_move_to_the_truth_round_by_round(calibrated: Path) -> None:
    """Round 1 localizes with the default alphas (0.2, 0.2, 0.05, 0.05) and a tempered scan; EM
    then moves them towards the simulator's. Not yet within 25 % in two rounds: alpha1 stays high
    (at 800 steps and 6 rounds it settles near 0.18 against 0.1; see the README)."""
    meta = json.loads((calibrated / "calibrate" / "meta.json").read_text())
    r1, r2 = (r["alpha"] for r in meta["rounds"])
    for i in (0, 2):  # alpha1 and alpha3: far off after round 1, nearer after round 2
        assert abs(math.log(r2[i] / TRUE_ALPHA[i])) < abs(math.log(r1[i] / TRUE_ALPHA[i])), (i, r1, r2)
    assert abs(r2[1] / TRUE_ALPHA[1] - 1) < 0.25  # alpha2
    conf = load_partial(calibrated / "calibrate" / "params.toml")
    assert [conf["motion"][f"alpha{i}"] for i in range(1, 5)] == pytest.approx(r2)
    nav2 = YAML(typ="safe").load((calibrated / "calibrate" / "nav2_amcl.yaml").read_text())
    p = nav2["amcl"]["ros__parameters"]
    assert p["alpha1"] == pytest.approx(r2[0]) and p["sigma_hit"] == pytest.approx(conf["sensor"]["field_sigma_hit"])


def test_a_run_without_a_map_is_refused(tmp_path: Path) -> None:
    r = runner.invoke(app, ["calibrate", str(tmp_path / "nothing")])
    assert r.exit_code == 2
    assert "Traceback" not in r.output
