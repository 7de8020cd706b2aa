"""Typed configuration: a section per stage, TOML in, ``--set section.key=value`` overrides.

Every key has a type (that of its default), an allowed range or set of choices, and one line
of help; ``bayeslog config`` prints them. Layers are applied in order: the defaults, then
what a fit wrote into the run (``RUN/motion_fit/fit.toml``, ``RUN/sensor/params.toml``), then
the user's config file, then ``--set``: a key the user sets is always the one used, and a
fit fills in only the keys the user left alone.

A layer is a *partial* config ({section: {key: value}}) whose values have been checked;
``effective`` lays partials over the defaults.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pipeline.errors import BadConfigError, BadInputError

Config = dict[str, dict[str, Any]]


@dataclass(frozen=True)
class Key:
    """One setting: its default (which gives its type), the allowed values, and why it exists."""

    default: bool | int | float | str
    help: str
    lo: float | None = None
    hi: float | None = None
    choices: tuple[str, ...] | None = None
    lo_open: bool = False  # ``lo`` itself is not allowed (e.g. a standard deviation > 0)

    def allowed(self) -> str:
        if self.choices is not None:
            return "one of " + ", ".join(self.choices)
        if isinstance(self.default, bool):
            return "true or false"
        if isinstance(self.default, str):
            return "a string"
        kind = "an integer" if isinstance(self.default, int) else "a number"
        if self.lo is None and self.hi is None:
            return kind
        if self.hi is None:
            return f"{kind} {'>' if self.lo_open else '>='} {_num(self.lo)}"
        lo = "-inf" if self.lo is None else _num(self.lo)
        return f"{kind} in {'(' if self.lo_open else '['}{lo}, {_num(self.hi)}]"


def _num(x: float | None) -> str:
    assert x is not None
    return str(int(x)) if float(x).is_integer() else f"{x:g}"


def _k(default: bool | int | float | str, help: str, lo: float | None = None, hi: float | None = None,
       *, choices: tuple[str, ...] | None = None, lo_open: bool = False) -> Key:
    return Key(default, help, lo, hi, choices, lo_open)


_P = 1.0  # probabilities: [0, 1]

SECTIONS: dict[str, dict[str, Key]] = {
    "ingest": {
        "format": _k("auto", "input format; auto guesses from the suffix and the first bytes",
                     choices=("auto", "ros1", "ros2", "mcap", "carmen", "cmu", "mines")),
        "scan_topic": _k("", "LaserScan topic or CARMEN laser message (FLASER, ROBOTLASER1, ...); empty: the only one"),
        "odom_topic": _k("", "Odometry topic; empty: the only one"),
        "reference_topic": _k("", "ground-truth poses (Odometry, PoseStamped); empty: none unless obvious"),
        "cmd_vel_topic": _k("", "velocity commands (Twist, TwistStamped); empty: none unless obvious"),
        "estimate_topic": _k("", "another localizer's poses to score (e.g. /amcl_pose: PoseWithCovarianceStamped, "
                             "PoseStamped, Odometry), kept as RUN/ingest/estimate.parquet; empty: none"),
        "base_frame": _k("", "robot base frame; empty: the odometry's child frame"),
        "laser_max_range": _k(0.0, "laser range limit [m]; 0: the one the log states (nav2 laser_max_range, "
                              "whose -1 is this 0)", 0.0, 1000.0),
        "skip_bad": _k(False, "skip (and count) unreadable messages instead of stopping"),
        "reference_from_laser": _k(False, "CARMEN: take the laser lines' robot poses (FLASER: odom_x odom_y "
                                 "odom_theta, the second triple) as the reference (corrected logs)"),
        "wheel_radius": _k(0.0, "wheel radius [m] for encoder logs; 0: the format's default", 0.0, 10.0),
        "wheel_separation": _k(0.0, "wheel separation [m] for encoder logs; 0: the format's default", 0.0, 10.0),
        "ticks_per_revolution": _k(0.0, "encoder ticks per wheel turn; 0: the format's default", 0.0),
    },
    "map": {
        "source": _k("auto", "auto: --map/map.file if given, else the log's map, else built from the reference",
                     choices=("auto", "file", "log", "build")),
        "file": _k("", "a map_server YAML, ROS map or CMU .dat to load (what --map gives)"),
        "build_poses": _k("reference", "poses to build the map from: reference, odometry, or a TUM file"),
        "resolution": _k(0.05, "cell size of a built map [m]", 0.001, 10.0),
        "hit_band": _k(0.0, "range noise of a built map's hit band [m]; 0: measured from the scans (at least half a cell)",
                       0.0, 10.0),
        "restore_below": _k(0.6, "a built map puts back the walls of scans it explains poorly: those with a share of "
                            "endpoints on its walls under this fraction of the median scan's (their walls erased by "
                            "other visits' beams: poses inconsistent between visits, or a room changed); 0: none", 0.0, 0.99),
    },
    "motion": {
        "model": _k("odometry", "motion model (Probabilistic Robotics ch. 5)", choices=("odometry", "velocity")),
        "noise": _k("normal", "noise law of the motion model", choices=("normal", "triangular")),
        "alpha1": _k(0.2, "odometry noise: rotation from rotation (nav2 alpha1; ROS 1 amcl odom_alpha1)", 0.0),
        "alpha2": _k(0.2, "rotation from translation (nav2 alpha2)", 0.0),
        "alpha3": _k(0.05, "translation from translation (nav2 alpha3; nav2's 0.2 lets a set drift along "
                     "a corridor)", 0.0),
        "alpha4": _k(0.05, "translation from rotation (nav2 alpha4; 0.2 in nav2)", 0.0),
        "alpha5": _k(0.2, "omni model: strafe from translation (nav2 alpha5)", 0.0),
        "robot_model_type": _k("auto", "odometry model, nav2's robot_model_type: differential, omni (a holonomic "
                               "base: noise along, across and in turn) or auto (omni when the odometry moves "
                               "sideways, 30 degrees or more off its heading, for over 20 % of its travel; with differential, a single "
                               "sideways step is sampled as omni); nav2's plugin names are taken too",
                               choices=("auto", "differential", "omni", "nav2_amcl::DifferentialMotionModel",
                                        "nav2_amcl::OmniMotionModel")),
        "backwards": _k(True, "the filter's odometry noise scales with a rotation's distance from 0 or pi, as nav2's "
                        "differential model (reverse driving and turns in place are not huge rotations); false: the book's"),
        "fit": _k(False, "fit alpha1..alpha4 (and alpha5 with the omni model) to the reference poses (when the log has them) for the filter"),
        "noise_refit": _k(True, "while tracking, the filter scales alpha1..alpha5 down (to a tenth at most) to four "
                          "times the noise its own estimate's motion shows against the odometry (the 90th percentile "
                          "of its last 50 updates); back to the configured alphas on a global start or a loss "
                          "(differential model only)"),
        "sample_particles": _k(1000, "particles of motion sample", 1, 10_000_000),
        "sample_every": _k(1, "keep the samples of every K-th step", 1),
        "seed": _k(0, "seed of motion sample", 0),
    },
    "sensor": {
        "model": _k("likelihood_field", "the filter's measurement model, nav2's laser_model_type: likelihood_field "
                    "(fast), likelihood_field_prob (the same, with do_beamskip) or beam (ray casting)",
                    choices=("likelihood_field", "likelihood_field_prob", "beam")),
        "max_beams": _k(60, "beams used per scan by the sensor model (fit and filter)", 1, 100_000),
        "z_hit": _k(0.85, "beam model: weight of the measurement noise", 0.0, _P),
        "z_short": _k(0.05, "beam model: weight of unexpected objects", 0.0, _P),
        "z_max": _k(0.05, "beam model: weight of max-range readings", 0.0, _P),
        "z_rand": _k(0.05, "beam model: weight of random readings", 0.0, _P),
        "sigma_hit": _k(0.2, "beam model: measurement noise [m]", 0.0, 100.0, lo_open=True),
        "lambda_short": _k(0.1, "beam model: rate of unexpected objects [1/m]", 0.0, 1000.0, lo_open=True),
        "max_width": _k(0.05, "beam model: width of the max-range point mass [m]", 0.0, 10.0, lo_open=True),
        "field_z_hit": _k(0.95, "likelihood field: weight of the Gaussian around the nearest wall", 0.0, _P),
        "field_z_rand": _k(0.05, "likelihood field: weight of random readings", 0.0, _P),
        "field_sigma_hit": _k(0.2, "likelihood field: standard deviation [m] (nav2 sigma_hit)", 0.0, 100.0,
                              lo_open=True),
        "field_max_dist": _k(2.0, "likelihood field: distances capped here [m]: bounds an unexplained beam's cost "
                             "(nav2 laser_likelihood_max_dist)", 0.0, 100.0, lo_open=True),
        "field_refit": _k(True, "while tracking, the filter refits field_sigma_hit and field_z_hit to its last "
                          "updates' endpoints (a global start uses the configured ones)"),
        "independent_beams": _k(0.0, "the scan counts as this many independent beams (its log-likelihood is "
                                "scaled by this / beams used); 0: 12", 0.0, 100_000.0),
        "do_beamskip": _k(False, "model likelihood_field_prob, while tracking: skip the beams the belief does not "
                          "explain (nav2 do_beamskip)"),
        "beam_skip_distance": _k(0.5, "... a beam is explained where its endpoint is within this of a wall [m]",
                                 0.0, 100.0, lo_open=True),
        "beam_skip_threshold": _k(0.3, "... for at least this share of the belief", 0.0, 1.0),
        "beam_skip_error_threshold": _k(0.9, "... but if more than this share of the beams would be skipped, "
                                        "every beam is scored", 0.0, 1.0),
        "fit": _k(False, "fit the sensor model to the reference poses (when the log has them) for the filter"),
    },
    "filter": {
        "method": _k("mcl", "Monte Carlo localization or grid (histogram) localization", choices=("mcl", "histogram")),
        "init": _k("global", "global: anywhere in free space; pose: filter.x/y/theta; reference: the first reference pose",
                   choices=("global", "pose", "reference")),
        "x": _k(math.nan, "initial x [m] with init = pose"),
        "y": _k(math.nan, "initial y [m] with init = pose"),
        "theta": _k(math.nan, "initial heading [rad] with init = pose"),
        "std_xy": _k(0.25, "a pose start's standard deviation [m]", 0.0, 100.0),
        "std_theta": _k(0.26, "a pose start's standard deviation in heading [rad]", 0.0, 10.0),
        "global_init": _k("beam", "global start (and re-localization): beam (the beam model's best poses for the "
                          "scan), or uniform", choices=("uniform", "beam")),
        "global_particles": _k(50_000, "particles of a global start, before KLD-sampling shrinks the set", 1, 100_000_000),
        "max_particles": _k(5000, "most particles while tracking (KLD-sampling's upper bound; nav2's name; nav2's "
                            "2000 lost ACES for 367 scans, 3 seeds)", 1, 100_000_000),
        "min_particles": _k(500, "fewest particles (nav2 min_particles)", 1, 100_000_000),
        "resampler": _k("low_variance", "resampling scheme",
                        choices=("low_variance", "systematic", "stratified", "multinomial", "residual")),
        "update_min_d": _k(0.1, "update after this much travel [m] (nav2 update_min_d; nav2's 0.25 is for "
                           "a robot's CPU, offline more updates localize sooner)", 0.0, 1000.0),
        "update_min_a": _k(0.1, "... or this much turn [rad] (nav2 update_min_a)", 0.0, 10.0),
        "global_ess": _k(0.5, "a global start tempers each scan so that this share of the particles stays "
                         "effective, until one cluster dominates", 0.0, 1.0, lo_open=True),
        "proposal_ess": _k(0.01, "while tracking, a scan that leaves fewer than this share of the particles "
                           "effective is far sharper than the motion noise: as many particles again are drawn around "
                           "its peak near the belief (a mixture proposal); 0: the motion model's samples alone",
                           0.0, 1.0),
        "hypotheses": _k(8, "when a global localization is decided, this many of the places that lost keep a few "
                         "particles of their own, and the one whose scans' evidence overtakes the tracked set's "
                         "takes over (a mixture of particle filters); 0: the decided place alone", 0, 100),
        "retrace": _k(True, "offline: the trajectory is the line of the place tracked at the log's end, traced back "
                      "(a hypothesis that took over late replaces the tracked set's poses before then); false: "
                      "each update's own estimate"),
        "reverse_pass": _k(True, "offline, after a global start: the log is localized again from its end backwards; "
                           "where the two trajectories are not at one place (over 0.5 m apart), the one that explains "
                           "those scans better (by the margin of a switch) is the answer; two at two places over the "
                           "log within the margin are a warning"),
        "place_check": _k(True, "offline, after a global start: the whole trajectory, moved rigidly, is scored at "
                          "every pose of the map at once (correlative search); a place elsewhere that fits its scans "
                          "better by more than the margin of a switch is tracked again both ways from its middle pose "
                          "and taken if it explains the log better, by the field and the beam model together, each in "
                          "its own noise; one about as good as ours, or better, is a warning"),
        "stretch_check": _k(True, "offline, after a global start: each stretch of 40 updates, moved rigidly within 3 m "
                            "and 6 degrees of where it is, is scored; where a move fits its scans better by more than "
                            "the margin of a switch, the log is tracked again from there both ways until it rejoins "
                            "ours, and the stretches it explains better by that margin are taken"),
        "jump_check": _k(True, "offline, last: where the trajectory jumps more than 1 m against the odometry, the log "
                         "is tracked across the jump from the pose on either side until it rejoins ours, and the "
                         "stretches a track that never lost track explains better by the margin of a switch are "
                         "taken (a robot carried there loses that track)"),
        "two_filter": _k(False, "offline, after a global start and the pass from the end: at every row where the two "
                          "passes are settled at one place, the pose is their fusion (two-filter smoothing: the "
                          "forward belief has seen the scans up to the row, the reverse one those after it), its "
                          "covariance bounded for any correlation between them"),
        "walls": _k(True, "a particle whose motion crosses an occupied cell is all but ruled out (motion and "
                    "maps, Probabilistic Robotics 5.6)"),
        "cluster_radius": _k(0.5, "... dominates: holds cluster_weight of the weight within this [m]", 0.0, 100.0,
                             lo_open=True),
        "cluster_angle": _k(0.5, "... and within this of its heading [rad]", 0.0, 3.15, lo_open=True),
        "cluster_weight": _k(0.9, "... that share; then KLD-sampling may shrink the set", 0.0, 1.0, lo_open=True),
        "lost_window": _k(5, "lost: the mean beam agreement of this many updates ...", 1, 10_000),
        "lost_ratio": _k(0.8, "... falls below this share of its running average", 0.0, 1.0),
        "relocalize": _k(True, "when lost, start a global localization again (global_init)"),
        "relocalize_keep": _k(0.9, "... keeping this share of the weight on the particles tracked so far",
                              0.0, 1.0),
        "recovery_alpha_slow": _k(0.0, "augmented MCL: slow average's rate; 0: off", 0.0, 1.0),
        "recovery_alpha_fast": _k(0.0, "augmented MCL: fast average's rate; 0: off", 0.0, 1.0),
        "resolution": _k(0.2, "histogram: cell size [m]", 0.001, 100.0),
        "headings": _k(36, "histogram: heading bins", 1, 3600),
        "seed": _k(0, "the same seed gives bit-identical outputs", 0),
        "every": _k(10, "keep the particles of every K-th scan (for the review)", 1),
        "smoother_lag": _k(10, "also write the fixed-lag smoothed trajectory (RUN/filter/smoothed.*): each update's "
                           "pose from the particles of this many updates later, traced back; 0: off", 0, 1000),
        "fail_on_divergence": _k(False, "exit 1 when the filter stops explaining the scans"),
    },
    "calibrate": {
        "enabled": _k(False, "bayeslog run: calibrate the alphas and sensor models without reference poses "
                      "(RUN/calibrate/) and filter with them (the fits from reference poses, and your own keys, win)"),
        "rounds": _k(10, "most rounds of localize / fit", 1, 50),
        "lag": _k(10, "the smoother's lag [scans]", 1, 200),
    },
    "evaluate": {
        "reference": _k("", "reference trajectory: empty for the run's, or a TUM file"),
        "align": _k(False, "SE(2)-align the estimate to the reference before the ATE"),
        "max_diff": _k(0.01, "largest stamp difference to pair poses [s]", 0.0, 1000.0),
        "delta": _k(1.0, "RPE step", 0.0, lo_open=True),
        "delta_unit": _k("m", "RPE step unit: metres of path or frames", choices=("m", "frames")),
        "converged_within": _k(0.3, "converged: position error below this [m]", 0.0, 1000.0, lo_open=True),
        "converged_heading": _k(10.0, "... and heading error below this [deg]", 0.0, 180.0, lo_open=True),
        "beam_within": _k(0.1, "beam agreement: endpoint within this of a wall [m]", 0.0, 100.0, lo_open=True),
    },
    "review": {
        "enabled": _k(True, "write RUN/review.rrd"),
        "every": _k(1, "log every K-th scan", 1),
        "max_particles": _k(2000, "particles drawn per kept step (thinned with the seed; 0: none)", 0, 100_000_000),
        "seed": _k(0, "seed of the thinning", 0),
        "likelihood": _k(True, "at each step the filter kept particles, the scan's likelihood map under the filter's "
                         "field (0.3 m cells, best of 36 headings), a layer world/likelihood/coarse"),
    },
}

# Keys users reach for in the wrong section, and where they live.
_HINTS = {
    ("filter", "alpha1"): "the filter's motion noise is motion.alpha1..alpha4",
    ("filter", "alpha2"): "the filter's motion noise is motion.alpha1..alpha4",
    ("filter", "alpha3"): "the filter's motion noise is motion.alpha1..alpha4",
    ("filter", "alpha4"): "the filter's motion noise is motion.alpha1..alpha4",
    ("filter", "sigma_hit"): "the likelihood field's sigma is sensor.field_sigma_hit",
    ("filter", "max_beams"): "beams per scan are sensor.max_beams",
    ("filter", "particles"): "renamed filter.max_particles, nav2's name",
    ("filter", "model"): "the measurement model is sensor.model",
    ("ingest", "max_range"): "renamed ingest.laser_max_range, nav2's name",
}

# Values renamed to nav2's, and what they are now.
_VALUE_HINTS = {
    ("sensor", "model", "field"): "renamed likelihood_field, nav2's laser_model_type",
}


def defaults() -> Config:
    """Every section with its defaults."""
    return {s: {k: key.default for k, key in keys.items()} for s, keys in SECTIONS.items()}


def _shown(name: str) -> str:
    """A name from the user as a message shows it: as typed, or quoted with escapes when it
    holds a line break or another unprintable character (messages are one line)."""
    return name if name.isprintable() else repr(name)


def check_value(section: str, key: str, value: Any, where: str = "") -> Any:
    """``value`` as the key's type, or a BadConfigError naming the key and what is allowed."""
    if section not in SECTIONS:
        raise BadConfigError(f"{where}[{_shown(section)}]: unknown section; expected one of {', '.join(SECTIONS)}")
    keys = SECTIONS[section]
    if key not in keys:
        hint = _HINTS.get((section, key))
        raise BadConfigError(
            f"{where}{section}.{_shown(key)}: unknown key; "
            + (f"{hint}" if hint else f"expected one of {', '.join(keys)}")
        )
    spec = keys[key]
    bad = BadConfigError(f"{where}{section}.{key} = {value!r}: expected {spec.allowed()}")
    d = spec.default
    if isinstance(d, bool):
        if not isinstance(value, bool):
            raise bad
        return value
    if isinstance(d, str):
        if not isinstance(value, str) or (spec.choices is not None and value not in spec.choices):
            hint = _VALUE_HINTS.get((section, key, value)) if isinstance(value, str) else None
            if hint:
                raise BadConfigError(f"{where}{section}.{key} = {value!r}: {hint}")
            raise bad
        return value
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise bad
    if isinstance(d, int):
        if isinstance(value, float) and not value.is_integer():
            raise bad
        value = int(value)
    else:
        value = float(value)
        if math.isinf(value) or (math.isnan(value) and not math.isnan(float(d))):
            raise bad
    if not math.isnan(value):
        if spec.lo is not None and (value < spec.lo or (spec.lo_open and value == spec.lo)):
            raise bad
        if spec.hi is not None and value > spec.hi:
            raise bad
    return value


REPORT_TABLE = "fitted"


def check_partial(raw: dict[str, Any], where: str = "") -> Config:
    """A checked partial config from a parsed TOML document or ``--set`` items.

    A ``[section.fitted]`` sub-table (what a fit wrote about itself) is skipped: a fit's
    output is a config file that also says how the fit went.
    """
    out: Config = {}
    for section, keys in raw.items():
        if not isinstance(keys, dict):
            raise BadConfigError(f"{where}{_shown(section)}: a key outside any [section]; expected a table")
        for key, value in keys.items():
            if key == REPORT_TABLE and isinstance(value, dict):
                continue
            out.setdefault(section, {})[key] = check_value(section, key, value, where)
        if section not in SECTIONS:  # an empty unknown table
            raise BadConfigError(f"{where}[{_shown(section)}]: unknown section; expected one of {', '.join(SECTIONS)}")
    return out


def effective(*layers: Config) -> Config:
    """The defaults with each partial laid over them in order."""
    conf = defaults()
    for layer in layers:
        for section, keys in layer.items():
            conf[section].update(keys)
    return conf


def load_toml(path: Path) -> dict[str, Any]:
    try:
        return tomllib.loads(path.read_text(encoding="utf-8"))
    except UnicodeDecodeError as err:
        raise BadInputError(path, f"byte {err.start}", "not UTF-8 text; expected a TOML file") from None
    except FileNotFoundError:
        raise BadInputError(path, None, "no such config file") from None
    except IsADirectoryError:
        raise BadInputError(path, None, "is a folder, expected a TOML file") from None
    except tomllib.TOMLDecodeError as err:
        raise BadInputError(path, None, f"not valid TOML: {err}") from None
    except RecursionError as err:  # tomllib recurses into nested arrays and inline tables
        raise BadInputError(path, None, "not valid TOML: arrays or tables nested too deeply") from err


def load_partial(path: Path) -> Config:
    """A TOML config file as a checked partial."""
    return check_partial(load_toml(path), f"{path}: ")


def split_assignment(item: str, option: str, expected: str) -> tuple[str, str, str]:
    """``section.key=text`` as (section, key, text), each stripped; a BadConfigError naming
    ``option`` and what was ``expected`` when a part is missing."""
    lhs, eq, rhs = item.partition("=")
    section, dot, key = lhs.strip().partition(".")
    section, key = section.strip(), key.strip()
    if not eq or not dot or not section or not key:
        raise BadConfigError(f"{option} {_shown(item)}: expected {expected}")
    return section, key, rhs.strip()


def read_value(text: str) -> Any:
    """A value as ``--set`` reads it: TOML when it parses (1000, 0.1, true, "a"), else the bare string."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except (tomllib.TOMLDecodeError, RecursionError):  # nested too deeply for tomllib: not a value
        return text


def parse_set(items: list[str]) -> Config:
    """``section.key=value`` strings as a checked partial (values read as TOML, else as strings)."""
    raw: dict[str, dict[str, Any]] = {}
    for item in items:
        section, key, text = split_assignment(item, "--set", "section.key=value")
        raw.setdefault(section, {})[key] = read_value(text)
    return check_partial(raw, "--set ")


def user_layers(config: Path | None = None, overrides: list[str] | None = None) -> Config:
    """What the user asked for: the config file, then ``--set``, as one partial."""
    out: Config = {}
    for layer in ([load_partial(config)] if config is not None else []) + [parse_set(overrides or [])]:
        for section, keys in layer.items():
            out.setdefault(section, {}).update(keys)
    return out


def resolve(config: Path | None = None, overrides: list[str] | None = None) -> Config:
    """Defaults, then the config file, then ``--set``."""
    return effective(user_layers(config, overrides))


def _plain(v: Any) -> Any:
    """A value TOML can hold: numpy scalars as Python's, tables and lists element by element."""
    if isinstance(v, dict):
        return {k: _plain(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [_plain(x) for x in v]
    return v.item() if hasattr(v, "item") and not isinstance(v, str | bytes) else v


def toml_text(doc: dict[str, Any], comments: list[str] | None = None) -> str:
    """``doc`` (tables of keys, sub-tables too) as TOML text (tomli-w), below ``comments`` as # lines."""
    import tomli_w

    head = "".join(f"# {c}\n" if c else "#\n" for c in comments or [])
    return head + tomli_w.dumps(_plain(doc))


def toml_value(v: Any) -> str:
    """One value as TOML writes it (``true``, ``0.2``, ``"beam"``, ``nan``)."""
    return toml_text({"v": v})[len("v = "):].rstrip("\n")


def describe(values: Config | None = None) -> str:
    """Every section and key with a comment, and its default (or ``values``' value): what
    ``bayeslog config`` prints, a TOML file that reads back as those values."""
    lines = [
        "# bayeslog configuration: the defaults. Copy what you change into a file for --config,"
        if values is None
        else "# bayeslog configuration: effective values (defaults, then --config, then --set).",
        "# or give it on the command line as --set section.key=value. Unknown keys are errors.",
    ]
    for section, keys in SECTIONS.items():
        lines.append("")
        lines.append(f"[{section}]")
        for name, spec in keys.items():
            lines.append(f"# {spec.help} ({spec.allowed()})")
            lines.append(f"{name} = {toml_value(spec.default if values is None else values[section][name])}")
    return "\n".join(lines) + "\n"


def describe_defaults() -> str:
    """Every key with its default and a comment."""
    return describe()
