"""The nav2_amcl files bayeslog writes: every key one of nav2's, of nav2's type, as ROS 2's YAML
readers take it (YAML 1.2, and 1.1 as PyYAML in nav2's launch files reads it)."""

from __future__ import annotations

import json
import re
import warnings
from pathlib import Path
from typing import Any

import pytest
from ruamel.yaml import YAML
from ruamel.yaml.error import MantissaNoDotYAML1_1Warning
from typer.testing import CliRunner

from cli.main import app
from pipeline.filters.mcl import MclConfig
from pipeline.nav2 import amcl_parameters, amcl_yaml, yaml_float
from pipeline.sensors.params import FieldParams
from pipeline.stages.ingest import ingest
from pipeline.stages.simulate import OFFICE_MAP

runner = CliRunner()

#: nav2_amcl's parameters and their types, from nav2's configuration guide
#: (docs.nav2.org/configuration/packages/configuring-amcl.html).
NAV2_AMCL = {
    "alpha1": "double", "alpha2": "double", "alpha3": "double", "alpha4": "double", "alpha5": "double",
    "base_frame_id": "string", "beam_skip_distance": "double", "beam_skip_error_threshold": "double",
    "beam_skip_threshold": "double", "do_beamskip": "bool", "global_frame_id": "string",
    "lambda_short": "double", "laser_likelihood_max_dist": "double", "laser_max_range": "double",
    "laser_min_range": "double", "laser_model_type": "string", "set_initial_pose": "bool",
    "initial_pose": "Pose2D", "max_beams": "int", "max_particles": "int", "min_particles": "int",
    "odom_frame_id": "string", "pf_err": "double", "pf_z": "double", "recovery_alpha_fast": "double",
    "recovery_alpha_slow": "double", "resample_interval": "int", "robot_model_type": "string",
    "save_pose_rate": "double", "sigma_hit": "double", "tf_broadcast": "bool", "transform_tolerance": "double",
    "update_min_a": "double", "update_min_d": "double", "z_hit": "double", "z_max": "double",
    "z_rand": "double", "z_short": "double", "always_reset_initial_pose": "bool", "scan_topic": "string",
    "map_topic": "string", "first_map_only": "bool",
}
LASER_MODELS = {"beam", "likelihood_field", "likelihood_field_prob"}
ROBOT_MODELS = {"nav2_amcl::DifferentialMotionModel", "nav2_amcl::OmniMotionModel"}
PY_TYPE = {"double": float, "int": int, "bool": bool, "string": str}


def load_as_ros(text: str) -> dict[str, Any]:
    """The parameters under ``amcl: ros__parameters``, read as YAML 1.2 and as YAML 1.1 (a float
    without a dot in its mantissa, which PyYAML reads as a string, fails the test)."""
    y = YAML(typ="safe", pure=True)
    modern = y.load(text)
    with warnings.catch_warnings():
        warnings.simplefilter("error", MantissaNoDotYAML1_1Warning)
        old = y.load("%YAML 1.1\n---\n" + text)
    assert modern == old
    assert list(modern) == ["amcl"] and list(modern["amcl"]) == ["ros__parameters"]
    params: dict[str, Any] = modern["amcl"]["ros__parameters"]
    return params


def check_against_nav2(text: str) -> dict[str, Any]:
    params = load_as_ros(text)
    for key, value in params.items():
        assert key in NAV2_AMCL, f"{key} is not a nav2_amcl parameter"
        want = PY_TYPE[NAV2_AMCL[key]]
        # bool is an int to Python, and an int is not a double to ROS 2
        assert type(value) is want, f"{key}: {value!r} is {type(value).__name__}, nav2 wants {NAV2_AMCL[key]}"
        if want is float:
            line = re.search(rf"^\s+{key}: (\S+)$", text, re.MULTILINE)
            assert line and "." in line.group(1), f"{key}: {line.group(1) if line else None} has no dot"
    assert params["laser_model_type"] in LASER_MODELS and params["robot_model_type"] in ROBOT_MODELS
    return params


def test_the_values_that_came_out_as_int_and_str_are_floats() -> None:
    # issue 12: f"{v:.6g}" wrote 0, 1 and 1e-06, which ROS 2 rejects for double parameters
    cfg = MclConfig(field=FieldParams(z_hit=1.0, z_rand=0.0), recovery_alpha_slow=1e-6, recovery_alpha_fast=0.1)
    params = check_against_nav2(amcl_yaml(amcl_parameters(cfg), comments=["a header"]))
    assert params["z_hit"] == 1.0 and params["z_rand"] == 0.0 and params["recovery_alpha_slow"] == 1e-6
    assert [yaml_float(v) for v in (1e-6, 1e20, 0.0, -3.0, 2.5e-10)] == ["1.0e-06", "1.0e+20", "0.0", "-3.0", "2.5e-10"]


def test_the_model_names_are_nav2_s() -> None:
    assert amcl_parameters(MclConfig())["laser_model_type"] == "likelihood_field"
    assert amcl_parameters(MclConfig(do_beamskip=True))["laser_model_type"] == "likelihood_field_prob"
    beam = amcl_parameters(MclConfig(measurement="beam", field=FieldParams(sigma_hit=0.3)))
    assert beam["laser_model_type"] == "beam" and beam["sigma_hit"] == 0.3
    p = amcl_parameters(MclConfig(alpha=(0.1, 0.2, 0.3, 0.4), max_particles=2000, update_min_d=0.25))
    assert (p["alpha1"], p["alpha4"], p["max_particles"], p["update_min_d"]) == (0.1, 0.4, 2000, 0.25)


@pytest.fixture(scope="module")
def simulated(tmp_path_factory: pytest.TempPathFactory) -> Path:
    tmp = tmp_path_factory.mktemp("nav2")
    r = runner.invoke(app, ["simulate", str(OFFICE_MAP), "-o", str(tmp / "s.mcap"), "--seed", "4", "--steps", "120"])
    assert r.exit_code == 0, r.output
    ingest(tmp / "s.mcap", tmp / "run")
    return tmp / "run"


def test_the_filter_writes_what_it_ran_with(simulated: Path) -> None:
    r = runner.invoke(app, ["filter", str(simulated), "--init", "reference", "--set", "motion.alpha1=0.15",
                            "--set", "filter.max_particles=1500", "--json"])
    assert r.exit_code == 0, r.output
    text = (simulated / "filter" / "nav2_amcl.yaml").read_text()
    params = check_against_nav2(text)
    meta = json.loads((simulated / "filter" / "meta.json").read_text())
    assert params["alpha1"] == 0.15 and params["max_particles"] == 1500
    assert params["sigma_hit"] == meta["config"]["field"]["sigma_hit"] and params["max_beams"] == meta["config"]["max_beams"]
    if meta["field_refits"]:  # the refit's last field is in the header for the user to take
        assert f"sigma_hit {meta['field_refits'][-1]['sigma_hit']:.4g}" in text


def test_the_sensor_fit_file_holds_the_fitted_models_and_alphas(simulated: Path) -> None:
    r = runner.invoke(app, ["motion", "fit", str(simulated), "--reference", "reference", "--json"])
    assert r.exit_code == 0, r.output
    motion = json.loads(r.stdout)
    r = runner.invoke(app, ["sensor", "fit", str(simulated), "--json"])
    assert r.exit_code == 0, r.output
    fit = json.loads(r.stdout)
    params = check_against_nav2((simulated / "sensor" / "nav2_amcl.yaml").read_text())
    assert params["laser_model_type"] == "likelihood_field"  # the filter's default model, not "beam"
    assert params["sigma_hit"] == pytest.approx(fit["likelihood_field"]["sigma_hit"])
    assert params["z_short"] == pytest.approx(fit["sensor"]["z_short"])
    assert [params[f"alpha{i}"] for i in range(1, 5)] == pytest.approx([motion[f"alpha{i}"] for i in range(1, 5)])
    r = runner.invoke(app, ["sensor", "fit", str(simulated), "--set", "sensor.model=beam", "--json"])
    params = check_against_nav2((simulated / "sensor" / "nav2_amcl.yaml").read_text())
    assert params["laser_model_type"] == "beam"
    assert params["sigma_hit"] == pytest.approx(fit["sensor"]["sigma_hit"])


def test_a_holonomic_base_gets_the_omni_model_end_to_end(tmp_path: Path) -> None:
    # A base that drives its route facing up to 90 degrees off it (bayeslog simulate with
    # robot_model_type omni): the defaults (auto) take the omni model, track it, and the nav2
    # file says so; motion fit recovers alpha1..alpha5 from the reference.
    truth = ["motion.alpha1=0.05", "motion.alpha2=0.01", "motion.alpha3=0.02", "motion.alpha4=0.01",
             "motion.alpha5=0.02"]
    args = ["simulate", str(OFFICE_MAP), "-o", str(tmp_path / "omni.mcap"), "--seed", "3", "--steps", "400",
            "--set", "motion.robot_model_type=omni"]
    r = runner.invoke(app, [*args, *(x for kv in truth for x in ("--set", kv))])
    assert r.exit_code == 0, r.output
    ingest(tmp_path / "omni.mcap", tmp_path / "run")
    assert runner.invoke(app, ["map", "load", str(OFFICE_MAP), str(tmp_path / "run")]).exit_code == 0
    r = runner.invoke(app, ["filter", str(tmp_path / "run"), "--init", "reference", "--json"])
    assert r.exit_code == 0, r.output
    meta = json.loads((tmp_path / "run" / "filter" / "meta.json").read_text())
    assert meta["robot_model"]["robot_model_type"] == "omni" and meta["robot_model"]["chosen"]
    assert meta["robot_model"]["lateral_share"] > 0.5  # measured 0.75
    params = check_against_nav2((tmp_path / "run" / "filter" / "nav2_amcl.yaml").read_text())
    assert params["robot_model_type"] == "nav2_amcl::OmniMotionModel" and params["alpha5"] == 0.2
    r = runner.invoke(app, ["evaluate", str(tmp_path / "run"), "--json"])
    assert r.exit_code == 0, r.output
    assert json.loads(r.stdout)["ate"]["rmse"] < 0.1  # measured 0.050
    r = runner.invoke(app, ["motion", "fit", str(tmp_path / "run"), "--reference", "reference", "--json"])
    assert r.exit_code == 0, r.output
    fit = json.loads(r.stdout)
    assert fit["robot_model_type"] == "omni"
    # measured 0.0487, 0.00975, 0.0223, 0.00936, 0.0186 (400 motions)
    assert [fit[f"alpha{i}"] for i in range(1, 6)] == pytest.approx([0.05, 0.01, 0.02, 0.01, 0.02], rel=0.25)
    # the differential model forced on the same log: a sideways step reads as a quarter turn
    r = runner.invoke(app, ["motion", "fit", str(tmp_path / "run"), "--reference", "reference",
                            "--robot-model-type", "differential", "--json"])
    assert r.exit_code == 0, r.output
    diff = json.loads(r.stdout)
    assert diff["robot_model_type"] == "differential"
    assert diff["log_likelihood"]["normal"] < fit["log_likelihood"]["normal"] - 100
    # the histogram filter has the differential model only: it says so rather than ignore the omni one
    r = runner.invoke(app, ["filter", str(tmp_path / "run"), "--method", "histogram", "--init", "reference"])
    assert r.exit_code == 2 and "the histogram filter has the differential motion model only" in r.stderr
