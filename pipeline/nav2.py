"""nav2_amcl's parameter file: what a filter's settings are in nav2's words, written so that ROS 2
takes it (``amcl: ros__parameters:``, every double a YAML float).

Names, types and meanings follow nav2's configuration guide (docs.nav2.org, "AMCL"). bayeslog's
filter has more than nav2 (a global start seeded by the beam model, the online refit of the field,
the lost test): those have no nav2 name and are not written. nav2 has things bayeslog does not
(frames, topics, ``tf_broadcast``): those are the robot's, not the log's, and are left to nav2's
defaults.
"""

from __future__ import annotations

import io
import os
from pathlib import Path
from typing import Any

from pipeline.filters.mcl import MclConfig
from pipeline.motion.omni import NAV2_ROBOT_MODEL_TYPE
from pipeline.sensors.params import BeamParams

#: nav2's laser_model_type for each of bayeslog's ``sensor.model`` values; with ``do_beamskip``
#: the field is nav2's ``likelihood_field_prob`` (the only nav2 model that skips beams).
LASER_MODEL = {"field": "likelihood_field", "beam": "beam"}


def amcl_parameters(cfg: MclConfig, *, laser_max_range: float = -1.0, laser_min_range: float = -1.0) -> dict[str, Any]:
    """The nav2_amcl parameters that say what ``cfg`` does, in nav2's names, units and types.

    ``laser_max_range``, ``laser_min_range``: as nav2 reads them (-1: the scanner's own)."""
    beam = cfg.beam or BeamParams(sigma_hit=cfg.field.sigma_hit)
    field = cfg.measurement == "field"
    model = "likelihood_field_prob" if field and cfg.do_beamskip else LASER_MODEL[cfg.measurement]
    a1, a2, a3, a4 = (float(a) for a in cfg.alpha)
    return {
        # Humble and later name the motion model plugins ("differential" was Foxy's)
        "robot_model_type": NAV2_ROBOT_MODEL_TYPE["omni" if cfg.robot_model == "omni" else "differential"],
        "alpha1": a1,
        "alpha2": a2,
        "alpha3": a3,
        "alpha4": a4,
        "alpha5": float(cfg.alpha5),  # the omni model's; unused by the differential one
        "laser_model_type": model,
        # the likelihood field uses z_hit, z_rand and sigma_hit; the beam model all six
        "z_hit": float(cfg.field.z_hit if field else beam.z_hit),
        "z_short": float(beam.z_short),
        "z_max": float(beam.z_max),
        "z_rand": float(cfg.field.z_rand if field else beam.z_rand),
        "sigma_hit": float(cfg.field.sigma_hit if field else beam.sigma_hit),
        "lambda_short": float(beam.lambda_short),
        "laser_likelihood_max_dist": float(cfg.field.max_dist),
        "laser_max_range": float(laser_max_range),
        "laser_min_range": float(laser_min_range),
        "max_beams": int(cfg.max_beams),
        "min_particles": int(cfg.min_particles),
        "max_particles": int(cfg.max_particles),
        "pf_err": float(cfg.pf_err),
        "pf_z": float(cfg.pf_z),
        "update_min_d": float(cfg.update_min_d),
        "update_min_a": float(cfg.update_min_a),
        "recovery_alpha_slow": float(cfg.recovery_alpha_slow),
        "recovery_alpha_fast": float(cfg.recovery_alpha_fast),
        "do_beamskip": bool(cfg.do_beamskip),
        "beam_skip_distance": float(cfg.beam_skip_distance),
        "beam_skip_threshold": float(cfg.beam_skip_threshold),
        "beam_skip_error_threshold": float(cfg.beam_skip_error_threshold),
    }


def amcl_yaml(params: dict[str, Any], *, comments: list[str] | None = None) -> str:
    """``params`` as a nav2 parameter file (``amcl: ros__parameters: ...``), ``comments`` first."""
    from ruamel.yaml import YAML

    yaml = YAML(typ="safe", pure=True)
    yaml.default_flow_style = False
    yaml.representer.add_representer(float, _represent_float)
    buf = io.StringIO()
    yaml.dump({"amcl": {"ros__parameters": params}}, buf)
    head = "".join(f"# {c}\n" for c in comments or [])
    return head + buf.getvalue()


def yaml_float(v: float) -> str:
    """A float as YAML 1.1 and 1.2 both read as one: with a dot in the mantissa (PyYAML, which
    nav2's launch files rewrite parameters with, takes ``1e-06`` for a string)."""
    if v != v:
        return ".nan"
    if v in (float("inf"), float("-inf")):
        return ".inf" if v > 0 else "-.inf"
    text = repr(float(v))
    mantissa, e, exponent = text.partition("e")
    if "." not in mantissa:
        mantissa += ".0"
    return mantissa + (e + exponent if e else "")


def _represent_float(representer: Any, v: float) -> Any:
    return representer.represent_scalar("tag:yaml.org,2002:float", yaml_float(v))


def write_amcl_yaml(path: Path, params: dict[str, Any], *, comments: list[str] | None = None) -> Path:
    """:func:`amcl_yaml` into ``path`` (a temporary name, then renamed)."""
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    tmp.write_text(amcl_yaml(params, comments=comments))
    tmp.replace(path)
    return path
