"""Every config key reaches what it configures (issue 14, item 4): set it to another allowed value
and what the stages are built with changes. Three keys once stopped short (the histogram filter's
field mixture and start spread, `likelihood`'s sensor keys, the beam-model start's mixture); the
tests beside those fixes check the models themselves, this one that no key is left unread."""

from __future__ import annotations

import math
from typing import Any

import pytest

from pipeline.config import SECTIONS, Key, check_partial, effective
from pipeline.stages.calibrate import calibrate_options
from pipeline.stages.evaluate import evaluate_options
from pipeline.stages.filter import filter_options
from pipeline.stages.ingest import ingest_options
from pipeline.stages.map import map_options
from pipeline.stages.motion import motion_fit_options, motion_options
from pipeline.stages.review import review_options
from pipeline.stages.sensor import sensor_fit_options

#: What a key's consumer needs set to be used at all (a histogram-only key, a pose given in full,
#: a stage that is on).
CONTEXT: dict[tuple[str, str], dict[str, dict[str, Any]]] = {
    ("filter", "resolution"): {"filter": {"method": "histogram"}},
    ("filter", "headings"): {"filter": {"method": "histogram"}},
    ("filter", "x"): {"filter": {"y": 1.0, "theta": 0.5}},
    ("filter", "y"): {"filter": {"x": 1.0, "theta": 0.5}},
    ("filter", "theta"): {"filter": {"x": 1.0, "y": 1.0}},
    ("calibrate", "rounds"): {"calibrate": {"enabled": True}},
    ("calibrate", "lag"): {"calibrate": {"enabled": True}},
    ("sensor", "do_beamskip"): {"sensor": {"model": "likelihood_field_prob"}},
    **{("sensor", k): {"sensor": {"model": "likelihood_field_prob", "do_beamskip": True}}
       for k in ("beam_skip_distance", "beam_skip_threshold", "beam_skip_error_threshold")},
}
#: Weights that must sum to 1: each moves against a partner, and the built model must hold both.
PARTNER = {("sensor", "z_hit"): "z_rand", ("sensor", "z_short"): "z_hit", ("sensor", "z_max"): "z_hit",
           ("sensor", "z_rand"): "z_hit", ("sensor", "field_z_hit"): "field_z_rand",
           ("sensor", "field_z_rand"): "field_z_hit"}


#: Choices that name the default's model: nav2's likelihood_field_prob is the field with beam
#: skipping allowed (sensor.do_beamskip), the same model while that is off.
SAME_MODEL = {("sensor", "model", "likelihood_field_prob")}


def other_values(key: Key) -> list[Any]:
    """Allowed values other than the default: every other choice, else one."""
    d = key.default
    if key.choices:
        return [c for c in key.choices if c != d]
    if isinstance(d, bool):
        return [not d]
    if isinstance(d, int):
        return [d + 1 if key.hi is None or d + 1 <= key.hi else d - 1]
    if isinstance(d, float):
        if math.isnan(d):
            return [0.5]
        v = d * 0.5 if d > 0 else 0.5
        return [v if key.lo is None or v > key.lo else (d + (key.hi if key.hi is not None else 2 * d + 1)) / 2]
    return ["other"]


def built(conf: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """What each stage is built with under ``conf``."""
    return {
        "ingest": ingest_options(conf), "map": map_options(conf), "motion": motion_options(conf),
        "motion_fit": motion_fit_options(conf), "sensor_fit": sensor_fit_options(conf),
        "calibrate": calibrate_options(conf), "filter": filter_options(conf),
        "evaluate": evaluate_options(conf), "review": review_options(conf),
    }


KEYS = [(s, k, v) for s, keys in SECTIONS.items() for k in keys if (s, k) not in PARTNER
        for v in other_values(keys[k]) if (s, k, v) not in SAME_MODEL]


@pytest.mark.parametrize(("section", "key", "value"), KEYS, ids=[f"{s}.{k}={v}" for s, k, v in KEYS])
def test_every_key_changes_what_a_stage_is_built_with(section: str, key: str, value: Any) -> None:
    context = CONTEXT.get((section, key), {})
    changed = {sec: dict(keys) for sec, keys in context.items()}
    changed.setdefault(section, {})[key] = value
    before, after = built(effective(check_partial(context))), built(effective(check_partial(changed)))
    assert before != after, f"{section}.{key} = {value!r} changed nothing a stage is built with"


@pytest.mark.parametrize(("section", "key"), list(PARTNER), ids=[f"{s}.{k}" for s, k in PARTNER])
def test_every_weight_reaches_the_sensor_models(section: str, key: str) -> None:
    partner = PARTNER[(section, key)]
    d = effective({})[section]
    delta = 0.04
    conf = effective(check_partial({section: {key: d[key] + delta, partner: d[partner] - delta}}))
    method, options = filter_options(conf)
    cfg = options["cfg"]
    if key.startswith("field_"):
        got = {"field_z_hit": cfg.field.z_hit, "field_z_rand": cfg.field.z_rand}
        histogram = filter_options(effective(conf, {"filter": {"method": "histogram"}}))[1]["field"]
        assert {"field_z_hit": histogram.z_hit, "field_z_rand": histogram.z_rand} == pytest.approx(got)
    else:
        assert cfg.beam is not None
        got = {k: getattr(cfg.beam, k) for k in ("z_hit", "z_short", "z_max", "z_rand")}
    assert got[key] == pytest.approx(d[key] + delta) and got[partner] == pytest.approx(d[partner] - delta)
    assert method == "mcl"
