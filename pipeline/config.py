"""Typed configuration: a section per stage, TOML in, ``--set section.key=value`` overrides.

Only the sections the stages so far read are here: ``[sensor]`` (the beam model's
parameters, as ``sensor fit`` writes them) and ``[motion]`` (the odometry model's noise).
Unknown sections and keys are errors that name them.
"""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any

from pipeline.errors import BadConfigError, BadInputError

SECTIONS: dict[str, dict[str, Any]] = {
    "sensor": {
        "z_hit": 0.85,
        "z_short": 0.05,
        "z_max": 0.05,
        "z_rand": 0.05,
        "sigma_hit": 0.2,
        "lambda_short": 0.1,
        "max_width": 0.05,
    },
    "motion": {
        "model": "odometry",
        "noise": "normal",
        "alpha1": 0.2,
        "alpha2": 0.2,
        "alpha3": 0.2,
        "alpha4": 0.2,
    },
}


def defaults() -> dict[str, dict[str, Any]]:
    return {k: dict(v) for k, v in SECTIONS.items()}


def _coerce(section: str, key: str, value: Any, where: str) -> Any:
    default = SECTIONS[section][key]
    if isinstance(default, str):
        if not isinstance(value, str):
            raise BadConfigError(f"{where}{section}.{key} = {value!r}: expected a string")
        return value
    try:
        return float(value)
    except (TypeError, ValueError):
        raise BadConfigError(f"{where}{section}.{key} = {value!r}: expected a number") from None


def merge(
    base: dict[str, dict[str, Any]], extra: dict[str, Any], where: str = ""
) -> dict[str, dict[str, Any]]:
    """``base`` updated by ``extra`` ({section: {key: value}}), every key checked."""
    out = {k: dict(v) for k, v in base.items()}
    for section, keys in extra.items():
        if section not in SECTIONS:
            if isinstance(keys, dict):
                continue  # sections of later stages pass through untouched
            raise BadConfigError(f"{where}{section}: unknown key at the top level")
        if not isinstance(keys, dict):
            raise BadConfigError(f"{where}[{section}] must be a table")
        for key, value in keys.items():
            if key not in SECTIONS[section]:
                if isinstance(value, dict):
                    continue  # sub-tables such as [motion.fit] are reports, not settings
                raise BadConfigError(
                    f"{where}{section}.{key}: unknown key; expected one of {', '.join(SECTIONS[section])}"
                )
            out[section][key] = _coerce(section, key, value, where)
    return out


def load_toml(path: Path) -> dict[str, Any]:
    try:
        return tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise BadInputError(path, None, "no such config file") from None
    except tomllib.TOMLDecodeError as err:
        raise BadInputError(path, None, f"not valid TOML: {err}") from None


def parse_set(items: list[str]) -> dict[str, dict[str, Any]]:
    """``section.key=value`` strings as a nested dict (values parsed as TOML, else strings)."""
    out: dict[str, dict[str, Any]] = {}
    for item in items:
        if "=" not in item or "." not in item.split("=", 1)[0]:
            raise BadConfigError(f"--set {item}: expected section.key=value")
        lhs, rhs = item.split("=", 1)
        section, key = lhs.strip().split(".", 1)
        try:
            value = tomllib.loads(f"v = {rhs}")["v"]
        except tomllib.TOMLDecodeError:
            value = rhs
        out.setdefault(section, {})[key] = value
    return out


def resolve(config: Path | None = None, overrides: list[str] | None = None) -> dict[str, dict[str, Any]]:
    """Defaults, then the config file, then ``--set``."""
    conf = defaults()
    if config is not None:
        conf = merge(conf, load_toml(config), f"{config}: ")
    if overrides:
        conf = merge(conf, parse_set(overrides), "--set ")
    return conf
