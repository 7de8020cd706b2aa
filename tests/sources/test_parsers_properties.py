"""Property tests for every text parser: whatever the input, a result or the project's own error.

Each parser (CARMEN, CMU log, Mines log, CMU ``.dat`` map, map_server YAML and PGM, TUM
trajectories, config TOML, ``--set`` values) is fed generated input, part well-formed and part
garbled. The property: it returns, or it raises the project's error (``BadInputError``;
``BadConfigError`` for config values) with a one-line message that names the file (and the
line, where the problem is a line's). Any other exception escaping is a bug.

The last test keeps a 300-file mutation fuzz of real CARMEN logs (slices of the shared
datasets, and one the project's writer makes) with a fixed seed.
"""

from __future__ import annotations

import gzip
import json
import math
import re
from collections import Counter
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar

import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from pipeline.config import SECTIONS, load_partial, parse_set, read_value, split_assignment
from pipeline.errors import BadConfigError, BadInputError, BayeslogError
from pipeline.maps.mapserver import load_cmu_map, load_map_server_checked, read_pgm
from pipeline.sources import carmen, cmu, mines
from pipeline.sources.base import ReadOptions
from pipeline.sources.carmen import CarmenLineError, CarmenReader, write_carmen
from pipeline.sources.cmu import CmuLineError, CmuReader
from pipeline.sources.mines import MinesLineError, MinesReader
from pipeline.sources.registry import guess_format
from pipeline.sources.synthetic import box_room_log
from pipeline.stages.ingest import read_log
from pipeline.store import read_tum
from tests.conftest import dataset

T = TypeVar("T")

#: Moderate example counts (the suite runs on 2 cores); no deadline (first calls import a lot).
FAST = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
LINE = re.compile(r"^line (\d+)$")


# -- the property ----------------------------------------------------------------------------


def one_line(message: str) -> None:
    assert message and message.splitlines() == [message], f"not one line: {message!r}"


def check_error(err: BayeslogError, path: Path | str, *, n_lines: int | None = None) -> None:
    """``err`` is one line, starts with ``path``; a ``line N`` place is a line of the file."""
    msg = str(err)
    one_line(msg)
    assert msg.startswith(f"{path}: "), f"does not name {path}: {msg!r}"
    if isinstance(err, BadInputError) and err.where is not None and n_lines is not None:
        m = LINE.match(err.where)
        if m:
            assert 1 <= int(m.group(1)) <= n_lines + 1, (err.where, n_lines)


def outcome(
    call: Callable[[], T],
    path: Path | str,
    *,
    n_lines: int | None = None,
    errors: tuple[type[BayeslogError], ...] = (BadInputError,),
) -> T | BayeslogError:
    """The call's result, or the project's error after checking its message; anything else
    propagates (and fails the test)."""
    try:
        return call()
    except errors as err:
        check_error(err, path, n_lines=n_lines)
        return err


def read_three_ways(path: Path, fmt: str, reader: Callable[[Path], Any], n_lines: int) -> None:
    """The log read as ingest reads it, with --skip-bad, and as `info` summarises it: each a
    result or the project's one-line error naming the file and a line of it."""
    outcome(lambda: read_log(path, format=fmt), path, n_lines=n_lines)
    outcome(lambda: read_log(path, format=fmt, options=ReadOptions(skip_bad=True)), path, n_lines=n_lines)
    outcome(lambda: reader(path).info(ReadOptions()), path, n_lines=n_lines)


def write(folder: Path, name: str, data: bytes | str) -> Path:
    path = folder / name
    path.write_bytes(data.encode("latin-1") if isinstance(data, str) else data)
    return path


def n_lines_of(data: bytes) -> int:
    return data.count(b"\n") + 1


# -- tokens ----------------------------------------------------------------------------------

junk = st.sampled_from(
    ["nan", "-nan", "inf", "-inf", "1e999", "-0", "0x10", "1_0", "+", "-", ".", "e", "h", "pippo", "1.2.3",
     "#", "O", "L", "FLASER", "\x0b", "\x1c", "5\x0c6"]
)
small_int = st.integers(-2, 6).map(str)
number = st.floats(allow_nan=True, allow_infinity=True).map(repr)
token = st.one_of(small_int, small_int, number, junk)


# -- CARMEN ----------------------------------------------------------------------------------

CARMEN_KINDS = [*carmen.LASER_KINDS, "ODOM", "TRUEPOS", "ROBOTVELOCITY", "PARAM", "NEFF", "SYNC", "odom", "#"]
PARAM_NAMES = st.sampled_from(
    ["robot_front_laser_max", "robot_rear_laser_max", "robot_frontlaser_offset", "robot_frontlaser_side_offset",
     "robot_rearlaser_angular_offset", "simulator_num_readings"]
)
GOOD_CARMEN = [
    "PARAM robot_front_laser_max 50 nohost 0",
    "ODOM 0 0 0 0 0 0 1.0 h 1.0",
    "FLASER 3 1.0 2.0 3.0 0 0 0 0 0 0 1.5 h 1.5",
    "ODOM 0.1 0 0 0 0 0 2.0 h 2.0",
    "ROBOTLASER1 0 -1.57 3.14 1.57 80 0.01 0 3 1 2 3 0 0 0 0 0 0 0 0 0 0 0 0 2.5 h 2.5",
    "RAWLASER1 0 -1.57 3.14 1.57 80 0.01 0 3 1 2 3 0 2.6 h 2.6",
    "TRUEPOS 0 0 0 0 0 0 2.7 h 2.7",
    "ROBOTVELOCITY 0.1 0 2.8 h 2.8",
    "NEFF 12.5",
]


@st.composite
def carmen_line(draw: st.DrawFn) -> str:
    """A CARMEN-shaped line: a message name, often a plausible count, then fields, some junk."""
    kind = draw(st.sampled_from(CARMEN_KINDS))
    if kind == "PARAM":
        return " ".join([kind, draw(PARAM_NAMES), *draw(st.lists(token, max_size=3))])
    n = draw(st.integers(-1, 4))
    fields = draw(st.lists(st.one_of(small_int, small_int, number), max_size=28))
    for _ in range(draw(st.sampled_from([0, 0, 1, 2]))):  # mostly numbers: the deeper branches
        fields.insert(draw(st.integers(0, len(fields))), draw(junk))
    if kind in ("FLASER", "RLASER"):
        fields = [str(n), *fields]
    elif kind.startswith(("ROBOTLASER", "RAWLASER")):
        fields = [*fields[:7], str(n), *fields[7:]]
    return " ".join([kind, *fields])


@settings(max_examples=400, deadline=None)
@given(st.one_of(carmen_line(), st.text(max_size=80)))
@example("FLASER 1 5 0 0 0 0 0 0 1.0")  # found: ZeroDivisionError
def test_carmen_lines_parse_or_fail_with_a_one_line_line_error(line: str) -> None:
    try:
        carmen.parse_line(line)
    except CarmenLineError as err:
        one_line(str(err))


@FAST
@given(st.lists(st.one_of(st.sampled_from(GOOD_CARMEN), carmen_line()), max_size=12), st.booleans())
@example(["PARAM robot_front_laser_max abc", "FLASER 2 1 2 0 0 0 0 0 0 1.0"], False)  # found: ValueError
@example(["RAWLASER1 0 0 0 0 0 0 0 0 0 0"], False)  # found: ValueError (range limit 0)
def test_carmen_logs_read_or_fail_naming_the_file_and_line(
    tmp_path_factory: pytest.TempPathFactory, lines: list[str], gz: bool
) -> None:
    data = ("\n".join(lines) + "\n").encode("ascii")
    path = write(tmp_path_factory.mktemp("carmen"), "log.clf.gz" if gz else "log.clf",
                 gzip.compress(data) if gz else data)
    read_three_ways(path, "carmen", CarmenReader, n_lines_of(data))


def edit_fields(draw: st.DrawFn, fields: list[str], at: Callable[[list[str]], st.SearchStrategy[int]]) -> None:
    """Up to three edits of ``fields`` in place, each at an index drawn from ``at(fields)``: a field
    replaced by a token, deleted, or a token inserted (at the end, when the index is past it)."""
    for _ in range(draw(st.integers(0, 3))):
        i = draw(at(fields))
        action = draw(st.sampled_from(["replace", "delete", "insert"]))
        if action == "replace" and i < len(fields):
            fields[i] = draw(token)
        elif action == "delete" and i < len(fields):
            del fields[i]
        else:
            fields.insert(i, draw(token))


# -- CMU log ---------------------------------------------------------------------------------

L_FIELDS = ["-94.2", "-139.9", "-1.34", "-88.5", "-164.3", "-1.34", *(["66"] * cmu.N_BEAMS), "0.5"]


@st.composite
def cmu_line(draw: st.DrawFn) -> str:
    kind = draw(st.sampled_from(["O", "L", "L", "X", "#", "o"]))
    fields = list(L_FIELDS) if kind == "L" else ["1", "2", "0.1", "0.5"]
    edit_fields(draw, fields, lambda f: st.integers(0, len(f)))
    return " ".join([kind, *fields])


@settings(max_examples=200, deadline=None)
@given(st.one_of(cmu_line(), st.text(max_size=60)))
def test_cmu_lines_parse_or_fail_with_a_one_line_line_error(line: str) -> None:
    try:
        cmu.parse_line(line)
    except CmuLineError as err:
        one_line(str(err))


@FAST
@given(st.lists(cmu_line(), max_size=8))
def test_cmu_logs_read_or_fail_naming_the_file_and_line(
    tmp_path_factory: pytest.TempPathFactory, lines: list[str]
) -> None:
    data = ("\n".join(lines) + "\n").encode("ascii")
    path = write(tmp_path_factory.mktemp("cmu"), "robotdata.log", data)
    read_three_ways(path, "cmu", CmuReader, n_lines_of(data))


# -- Mines rover log -------------------------------------------------------------------------


def mines_fields(t: int) -> list[str]:
    head = [str(t), "0", "29221", "25178", *(["0"] * (mines.FIRST_RANGE - 4))]
    return [*head, *(["1500"] * mines.N_BEAMS), "0"]


@st.composite
def mines_line(draw: st.DrawFn) -> str:
    fields = mines_fields(draw(st.integers(0, 10**7)))
    edit_fields(draw, fields, lambda f: st.sampled_from([0, 1, 2, 3, 5, mines.FIRST_RANGE, 400, len(f) - 1]))
    if draw(st.booleans()):
        fields = fields[: draw(st.integers(0, len(fields)))]
    return " ".join(fields)


@settings(max_examples=150, deadline=None)
@given(st.one_of(mines_line(), st.text(max_size=60)))
def test_mines_lines_parse_or_fail_with_a_one_line_line_error(line: str) -> None:
    try:
        mines.parse_line(line)
    except MinesLineError as err:
        one_line(str(err))


@FAST
@given(st.lists(mines_line(), max_size=5))
def test_mines_logs_read_or_fail_naming_the_file_and_line(
    tmp_path_factory: pytest.TempPathFactory, lines: list[str]
) -> None:
    data = ("\n".join(lines) + "\n").encode("ascii")
    path = write(tmp_path_factory.mktemp("mines"), "exp1.dat", data)
    read_three_ways(path, "mines", MinesReader, n_lines_of(data))


# -- any bytes, any text reader --------------------------------------------------------------


@FAST
@given(st.binary(max_size=300), st.sampled_from(["carmen", "cmu", "mines", None]))
def test_arbitrary_bytes_as_a_text_log(tmp_path_factory: pytest.TempPathFactory, data: bytes, fmt: str | None) -> None:
    path = write(tmp_path_factory.mktemp("bytes"), "log.txt", data)
    outcome(lambda: guess_format(path), path)
    outcome(lambda: read_log(path, format=fmt), path, n_lines=n_lines_of(data))


# -- CMU .dat map ----------------------------------------------------------------------------

CELL = st.sampled_from(["0", "1", "0.5", "-1", "0.25", "7.5", "-0.5", "nan", "inf", "x", "1e-3"])
CMU_HEADERS = st.sampled_from(
    ["robot_specifications->resolution 10", "robot_specifications->resolution 0",
     "robot_specifications->resolution -5", "robot_specifications->resolution nan",
     "robot_specifications->resolution inf", "robot_specifications->resolution abc",
     "robot_specifications->resolution", "global_map[0]: 3 3", "robot_specifications->global_mapsize_x 800"]
)


@st.composite
def cmu_map_text(draw: st.DrawFn) -> bytes:
    width = draw(st.integers(1, 4))
    rows = [" ".join(draw(st.lists(CELL, min_size=width, max_size=width + draw(st.integers(0, 1)))))
            for _ in range(draw(st.integers(0, 4)))]
    head = draw(st.lists(CMU_HEADERS, max_size=2))
    text = "\n".join([*head, *rows]) + "\n"
    return text.encode() + draw(st.sampled_from([b"", b"\xff\xfe", b"\x00", b"0 0 0"]))


@FAST
@given(st.one_of(cmu_map_text(), st.binary(max_size=80)))
def test_cmu_maps_load_or_fail_naming_the_file(tmp_path_factory: pytest.TempPathFactory, data: bytes) -> None:
    path = write(tmp_path_factory.mktemp("cmumap"), "wean.dat", data)
    grid = outcome(lambda: load_cmu_map(path), path, n_lines=n_lines_of(data))
    if not isinstance(grid, BayeslogError):
        assert math.isfinite(grid.resolution) and grid.resolution > 0


# -- PGM -------------------------------------------------------------------------------------


@st.composite
def pgm_bytes(draw: st.DrawFn) -> bytes:
    magic = draw(st.sampled_from([b"P5", b"P5", b"P2", b"P2", b"P6", b"P", b""]))
    dims = [draw(st.one_of(st.integers(-1, 4).map(lambda v: str(v).encode()), st.sampled_from([b"x", b"1e2", b"99999999999999999999"])))
            for _ in range(2)]
    maxval = draw(st.sampled_from([b"0", b"1", b"255", b"256", b"65535", b"65536", b"-1", b"z"]))
    comment = draw(st.sampled_from([b"", b"\n# a comment\n", b"#", b" #x\r"]))
    sep = draw(st.sampled_from([b" ", b"\n", b"\t", b"\r\n"]))
    head = sep.join([magic, comment + dims[0], dims[1], maxval]) + draw(st.sampled_from([b"\n", b" ", b""]))
    if magic == b"P2":
        body = b" ".join(draw(st.lists(st.one_of(st.integers(-3, 70000).map(lambda v: str(v).encode()),
                                                 st.sampled_from([b"ab", b"1.5", b"99999999999999999999", b"\xff"])),
                                       max_size=20)))
    else:
        body = draw(st.binary(max_size=40))
    return head + body


@FAST
@given(st.one_of(pgm_bytes(), st.binary(max_size=60)))
def test_pgm_images_read_or_fail_naming_the_file(tmp_path_factory: pytest.TempPathFactory, data: bytes) -> None:
    path = write(tmp_path_factory.mktemp("pgm"), "map.pgm", data)
    img = outcome(lambda: read_pgm(path), path)
    if not isinstance(img, BayeslogError):
        assert img.ndim == 2 and img.size > 0


# -- map_server YAML -------------------------------------------------------------------------

YAML_VALUE = st.one_of(
    st.none(), st.booleans(), st.integers(-3, 300), st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from(["trinary", "scale", "raw", "bogus", "", "m.pgm", "missing.pgm", "m.png", "dir.pgm", ".", "a" * 300]),
    st.lists(st.one_of(st.integers(-2, 2), st.floats(-5, 5), st.booleans(), st.text(max_size=3)), max_size=4),
    st.dictionaries(st.text(max_size=3), st.integers(), max_size=2),
)
MAP_KEYS = ["image", "resolution", "origin", "mode", "negate", "occupied_thresh", "free_thresh"]
GOOD_YAML: dict[str, Any] = {"image": "m.pgm", "resolution": 0.05, "origin": [0.0, 0.0, 0.0], "mode": "trinary",
                             "negate": 0, "occupied_thresh": 0.65, "free_thresh": 0.196}


@st.composite
def map_yaml(draw: st.DrawFn) -> bytes:
    doc = dict(GOOD_YAML)
    for key in draw(st.lists(st.sampled_from(MAP_KEYS), max_size=3)):
        if draw(st.booleans()):
            doc[key] = draw(YAML_VALUE)
        else:
            doc.pop(key, None)
    # JSON is YAML; nan and inf as YAML spells them
    text = json.dumps(doc).replace("NaN", ".nan").replace("-Infinity", "-.inf").replace("Infinity", ".inf")
    return text.encode() + draw(st.sampled_from([b"", b"\n", b"\xff", b"\n: x", b"\n\t- [", b"\nimage: m.pgm"]))


@FAST
@given(st.one_of(map_yaml(), st.binary(max_size=80), st.text(max_size=80).map(str.encode)), st.sampled_from([b"good", b"bad"]))
def test_map_server_maps_load_or_fail_naming_the_file(
    tmp_path_factory: pytest.TempPathFactory, data: bytes, pgm: bytes
) -> None:
    folder = tmp_path_factory.mktemp("yaml")
    write(folder, "m.pgm", b"P5\n3 2\n255\n" + bytes([0, 205, 254, 254, 0, 100]) if pgm == b"good" else b"P5 3 2 255\nab")
    write(folder, "m.png", b"\x89PNG")
    (folder / "dir.pgm").mkdir()
    path = write(folder, "map.yaml", data)
    images = [str(folder / name) for name in ("m.pgm", "m.png", "dir.pgm")]
    try:
        load_map_server_checked(path)
    except BadInputError as err:
        # the YAML's problems name the YAML (and its line), the image's own name the image
        assert err.path in (str(path), *images), str(err)
        check_error(err, err.path, n_lines=n_lines_of(data) if err.path == str(path) else None)


# -- TUM trajectories ------------------------------------------------------------------------


@st.composite
def tum_text(draw: st.DrawFn) -> bytes:
    rows = []
    for i in range(draw(st.integers(0, 5))):
        fields = [f"{i * 0.1:.3f}", "1", "2", "0", "0", "0", "0", "1"]
        for _ in range(draw(st.integers(0, 2))):
            j = draw(st.integers(0, 8))
            if draw(st.booleans()) and j < len(fields):
                fields[j] = draw(token)
            else:
                fields.insert(j, draw(token))
        rows.append(draw(st.sampled_from([" ", ",", "\t"])).join(fields))
    if draw(st.booleans()):
        rows.insert(0, "# timestamp tx ty tz qx qy qz qw")
    return ("\n".join(rows) + "\n").encode() + draw(st.sampled_from([b"", b"\xff", b"\x80 1 2", b"\r\n"]))


@FAST
@given(st.one_of(tum_text(), st.binary(max_size=80)))
def test_tum_trajectories_read_or_fail_naming_the_file(tmp_path_factory: pytest.TempPathFactory, data: bytes) -> None:
    path = write(tmp_path_factory.mktemp("tum"), "ref.tum", data)
    poses = outcome(lambda: read_tum(path), path, n_lines=n_lines_of(data))
    if not isinstance(poses, BayeslogError):
        assert len(poses) > 0 and bool(np.all(np.diff(poses.t) > 0))


# -- config TOML -----------------------------------------------------------------------------

SECTION_NAMES = st.sampled_from([*SECTIONS, "fitted", "filtre", "", "a\nb"])
KEY_NAMES = st.sampled_from(sorted({k for keys in SECTIONS.values() for k in keys}) + ["fitted", "zz", "x\ny"])
TOML_VALUE = st.one_of(
    st.booleans(), st.integers(-(2**63), 2**63 - 1), st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=10), st.sampled_from(["mcl", "beam", "likelihood_field", "field", "auto"]),
    st.lists(st.integers(), max_size=3), st.dictionaries(st.text(max_size=3), st.integers(), max_size=2),
)


@st.composite
def config_doc(draw: st.DrawFn) -> bytes:
    import tomli_w

    doc: dict[str, Any] = {}
    for _ in range(draw(st.integers(0, 3))):
        section = draw(SECTION_NAMES)
        if draw(st.integers(0, 9)) == 0:
            doc[section] = draw(TOML_VALUE)  # a key outside any table
        else:
            doc[section] = draw(st.dictionaries(KEY_NAMES, TOML_VALUE, max_size=3))
    text = tomli_w.dumps(doc).encode()
    return text + draw(st.sampled_from([b"", b"\n[", b"\xff", b"\nx = [" * 3, b"\na = " + b"[" * 3000]))


@FAST
@given(st.one_of(config_doc(), st.binary(max_size=80), st.text(max_size=80).map(str.encode)))
def test_config_files_load_or_fail_naming_the_file(tmp_path_factory: pytest.TempPathFactory, data: bytes) -> None:
    path = write(tmp_path_factory.mktemp("toml"), "c.toml", data)
    outcome(lambda: load_partial(path), path, errors=(BadInputError, BadConfigError))


# -- --set section.key=value -----------------------------------------------------------------

SET_VALUE = st.one_of(
    st.text(max_size=20), st.sampled_from(["1000", "0.1", "true", '"beam"', "nan", "inf", "-1", "[1, 2]", "{a = 1}",
                                           "1\nfilter.seed = 2", "'", '"', "[" * 3000, "1979-05-27", "0x10"]),
)


@settings(max_examples=300, deadline=None)
@given(st.one_of(st.text(max_size=40),
                 st.tuples(SECTION_NAMES, st.sampled_from([".", "", ". ", ".."]), KEY_NAMES,
                           st.sampled_from(["=", " = ", "", "=="]), SET_VALUE).map("".join)))
def test_set_values_parse_or_fail_with_one_line(item: str) -> None:
    try:
        split_assignment(item, "--set", "section.key=value")
    except BadConfigError as err:
        one_line(str(err))
    try:
        parse_set([item])
    except BadConfigError as err:
        one_line(str(err))
        assert str(err).startswith("--set ")


@settings(max_examples=200, deadline=None)
@given(SET_VALUE)
def test_read_value_reads_toml_or_keeps_the_text(text: str) -> None:
    value = read_value(text)
    assert value == text or not isinstance(value, str) or text.strip().startswith(("'", '"'))


# -- the 300-file mutation fuzz of real CARMEN logs --------------------------------------------

FUZZ_SEED = 20261215
FUZZ_FILES = 300


def _head_lines(path: Path, first: int, last: int) -> list[bytes]:
    opener = gzip.open if path.suffix == ".gz" else open
    with opener(path, "rb") as f:
        return [line.rstrip(b"\n") for i, line in enumerate(f) if first <= i < last]


def fuzz_bases(folder: Path) -> dict[str, list[bytes]]:
    """Small real logs (slices of the shared datasets) and one the project writes."""
    simulated = folder / "simulated.clf"
    write_carmen(box_room_log(np.random.default_rng(0), n_scans=6, n_beams=31), simulated)
    return {
        "intel.gfs.log": _head_lines(dataset("intel/intel.gfs.log"), 160, 200),  # ODOM, FLASER 180, NEFF
        "mit-csail.clf": _head_lines(dataset("mit-csail/mit-csail.clf"), 0, 8),  # comments, FLASER 361
        "csail.log": _head_lines(dataset("mit-csail/csail.log"), 0, 5),  # ROBOTLASER1
        "aces.log": _head_lines(dataset("radish-corrected/aces-corrected.log.gz"), 0, 155),  # PARAM, ODOM, FLASER
        "simulated.clf": simulated.read_bytes().splitlines(),  # ODOM, ROBOTLASER1, TRUEPOS, ROBOTVELOCITY
    }


JUNK_FIELDS = [b"nan", b"inf", b"-", b"1e999", b"", b"x", b"0", b"-1", b"100001", b"#"]


def mutate(lines: list[bytes], rng: np.random.Generator) -> tuple[bytes, list[str]]:
    """Apply one to three random mutations; the bytes and what was done."""
    lines = list(lines)
    done = []
    for _ in range(int(rng.integers(1, 4))):
        kind = str(rng.choice(["delete", "duplicate", "swap_lines", "swap_fields", "drop_field", "junk_field",
                               "flip_digit", "junk_bytes", "non_utf8", "truncate"]))
        done.append(kind)
        if not lines:
            lines = [b""]
        i = int(rng.integers(len(lines)))
        fields = lines[i].split(b" ")
        if kind == "delete":
            del lines[i]
        elif kind == "duplicate":
            lines.insert(i, lines[i])
        elif kind == "swap_lines":
            j = int(rng.integers(len(lines)))
            lines[i], lines[j] = lines[j], lines[i]
        elif kind == "swap_fields" and len(fields) > 1:
            a, b = (int(v) for v in rng.integers(len(fields), size=2))
            fields[a], fields[b] = fields[b], fields[a]
            lines[i] = b" ".join(fields)
        elif kind == "drop_field" and fields:
            del fields[int(rng.integers(len(fields)))]
            lines[i] = b" ".join(fields)
        elif kind == "junk_field" and fields:
            fields[int(rng.integers(len(fields)))] = JUNK_FIELDS[int(rng.integers(len(JUNK_FIELDS)))]
            lines[i] = b" ".join(fields)
        elif kind == "flip_digit":
            digits = [k for k, c in enumerate(lines[i]) if chr(c).isdigit()]
            if digits:
                k = digits[int(rng.integers(len(digits)))]
                new = b"0123456789.-e "[int(rng.integers(14))]
                lines[i] = lines[i][:k] + bytes([new]) + lines[i][k + 1 :]
        elif kind == "junk_bytes":
            k = int(rng.integers(len(lines[i]) + 1))
            top = 128 if rng.random() < 0.5 else 256  # half of them ASCII: control characters, not only bytes >= 128
            junk_bytes = rng.integers(0, top, size=int(rng.integers(1, 9))).astype(np.uint8).tobytes()
            lines[i] = lines[i][:k] + junk_bytes + lines[i][k:]
        elif kind == "non_utf8":
            k = int(rng.integers(len(lines[i]) + 1))
            lines[i] = lines[i][:k] + [b"\xff", b"\xc3\x28", b"\xe9", b"\x80\x80"][int(rng.integers(4))] + lines[i][k:]
    data = b"\n".join(lines) + b"\n"
    if "truncate" in done:
        data = data[: int(rng.integers(len(data) + 1))]
    return data, done


def test_300_mutated_carmen_logs_read_or_fail_with_one_line_naming_file_and_line(tmp_path: Path) -> None:
    bases = fuzz_bases(tmp_path)
    names = sorted(bases)
    rng = np.random.default_rng(FUZZ_SEED)
    tally: Counter[str] = Counter()
    for k in range(FUZZ_FILES):
        name = names[int(rng.integers(len(names)))]
        data, done = mutate(bases[name], rng)
        gz = rng.random() < 0.1
        if gz:
            packed = gzip.compress(data, mtime=0)
            data_on_disk = packed[: int(rng.integers(len(packed) // 2, len(packed) + 1))]
        else:
            data_on_disk = data
        path = write(tmp_path, f"{k:03d}-{name}" + (".gz" if gz else ""), data_on_disk)
        n = n_lines_of(data)
        for result in (
            outcome(lambda: read_log(path, format="carmen"), path, n_lines=n),  # noqa: B023
            outcome(lambda: read_log(path, format="carmen", options=ReadOptions(skip_bad=True)), path, n_lines=n),  # noqa: B023
            outcome(lambda: CarmenReader(path).info(ReadOptions()), path, n_lines=n),  # noqa: B023
            outcome(lambda: guess_format(path), path),  # noqa: B023
        ):
            if isinstance(result, BadInputError):
                # a line's problem names its line; the others are about the whole file
                assert result.where is None or LINE.match(result.where) or result.where == "byte 0", (
                    done, str(result))
                if result.where is None:
                    assert re.search(r"nothing to ingest|candidate scan topics", result.problem), (done, str(result))
                tally["error"] += 1
            else:
                tally["result"] += 1
    # the mutations must both break logs and leave some readable (else the fuzz tests nothing)
    assert tally["error"] > 100 and tally["result"] > 100, tally


# -- what the properties found (each raised another exception, or a two-line message, before) --


FLASER_PAD = " 0 0 0 0 0 0 1.0"


@pytest.mark.parametrize(
    ("text", "words"),
    [
        ("FLASER 0" + FLASER_PAD, "line 1: FLASER: expected at least 2 readings over 180 degrees, got 0"),  # ZeroDivisionError
        ("RLASER 1 5" + FLASER_PAD, "line 1: RLASER: expected at least 2 readings over 180 degrees, got 1"),
        ("PARAM robot_front_laser_max abc nohost 0\nFLASER 2 1 2" + FLASER_PAD,  # ValueError at the FLASER
         "line 1: PARAM robot_front_laser_max: expected the laser's maximum range in metres (> 0), got 'abc'"),
    ],
)
def test_found_carmen_lines(tmp_path: Path, text: str, words: str) -> None:
    path = write(tmp_path, "log.clf", text + "\n")
    with pytest.raises(BadInputError) as err:
        read_log(path, format="carmen")
    assert str(err.value) == f"{path}: {words}"
    skipped = outcome(lambda: read_log(path, format="carmen", options=ReadOptions(skip_bad=True)), path)
    if "PARAM" in text:  # skipped, the FLASER reads with the default range limit
        assert not isinstance(skipped, BayeslogError) and skipped.data.scans is not None
        assert skipped.data.scans.range_max == carmen.FLASER_DEFAULT_MAX_RANGE
        # a range limit given, the PARAM is not read, so it is no error
        given = read_log(path, format="carmen", options=ReadOptions(max_range=5.0))
        assert given.data.scans is not None and given.data.scans.range_max == 5.0


def test_a_bad_range_param_that_no_scan_reads_is_no_error(tmp_path: Path) -> None:
    path = write(tmp_path, "log.clf", f"PARAM robot_front_laser_max abc nohost 0\n{GOOD_CARMEN[4]}\n")
    scans = read_log(path, format="carmen").data.scans  # ROBOTLASER1 states its own limit
    assert scans is not None and scans.range_max == 80.0


@pytest.mark.parametrize(
    ("data", "where", "words"),
    [
        (b"0 1\n1 0\n\xff\xfe\n", "line 3", "not UTF-8 text at byte 8"),  # UnicodeDecodeError
        (b"robot_specifications->resolution abc\n0 1\n", "line 1", "expected a resolution in cm > 0"),  # ValueError
        (b"robot_specifications->resolution 0\n0 1\n", "line 1", "expected a resolution in cm > 0"),  # ValueError
        (b"robot_specifications->resolution nan\n0 1\n", "line 1", "expected a resolution in cm > 0"),  # NaN m cells
    ],
)
def test_found_cmu_maps(tmp_path: Path, data: bytes, where: str, words: str) -> None:
    path = write(tmp_path, "wean.dat", data)
    with pytest.raises(BadInputError) as err:
        load_cmu_map(path)
    assert str(err.value).startswith(f"{path}: {where}: {words}")


@pytest.mark.parametrize(
    ("data", "words"),
    [
        (b"P2 2 1 255 1 ab", "pixel 2: expected an integer 0..255, got b'ab'"),  # ValueError
        (b"P2 2 1 255 1 99999999999999999999", "pixel 2: expected an integer 0..255"),  # OverflowError
    ],
)
def test_found_pgm_images(tmp_path: Path, data: bytes, words: str) -> None:
    path = write(tmp_path, "m.pgm", data)
    with pytest.raises(BadInputError) as err:
        read_pgm(path)
    assert str(err.value).startswith(f"{path}: {words}")


@pytest.mark.parametrize(
    ("data", "words"),
    [
        (b"image: m.pgm\n\xff\n", "line 2: not UTF-8 text at byte 13"),  # UnicodeDecodeError
        (b"image: m.pgm\nresolution: \x00\n", "line 2: not valid YAML: special characters are not allowed"),  # 2 lines
        (b"image: " + b"a" * 300 + b".pgm\nresolution: 1\norigin: [0, 0, 0]\n", "key image: points to"),  # OSError
        (b"image: dir.pgm\nresolution: 1\norigin: [0, 0, 0]\n", "key image: points to"),  # IsADirectoryError
        (b"image: ''\nresolution: 1\norigin: [0, 0, 0]\n", "a folder; expected an image"),  # named the folder
    ],
)
def test_found_map_server_maps(tmp_path: Path, data: bytes, words: str) -> None:
    (tmp_path / "dir.pgm").mkdir()
    path = write(tmp_path, "map.yaml", data)
    with pytest.raises(BadInputError) as err:
        load_map_server_checked(path)
    one_line(str(err.value))
    assert words in str(err.value) and str(err.value).startswith(str(tmp_path))


def test_found_tum_files(tmp_path: Path) -> None:
    path = write(tmp_path, "ref.tum", b"0 1 2 0 0 0 0 1\n\xe9\n")  # UnicodeDecodeError
    with pytest.raises(BadInputError) as err:
        read_tum(path)
    assert str(err.value).startswith(f"{path}: line 2: not UTF-8 text at byte 16")
    path = write(tmp_path, "ref.tum", b"0 1 2 0 0 0 0 1\nnan 1 2 0 0 0 0 1\n")  # read, NaN stamps and all
    with pytest.raises(BadInputError) as err:
        read_tum(path)
    assert str(err.value) == f"{path}: pose 2: timestamp nan is not a finite number"


def test_found_scan_range_limits(tmp_path: Path) -> None:
    path = write(tmp_path, "log.clf", "RAWLASER1 0 -1.57 3.14 1.57 0 0.01 0 2 1 2 0 1.0 h 1.0\n")  # ValueError
    with pytest.raises(BadInputError) as err:
        read_log(path, format="carmen")
    assert str(err.value) == f"{path}: line 1: scan range limits 0 .. 0 m: expected 0 <= range_min < range_max"


def test_found_config_values(tmp_path: Path) -> None:
    path = write(tmp_path, "c.toml", "[filter]\nseed = " + "[" * 3000 + "\n")  # RecursionError
    with pytest.raises(BadInputError, match="nested too deeply"):
        load_partial(path)
    path = write(tmp_path, "c.toml", '["a\\nb"]\nx = 1\n')  # a section named a<newline>b: two lines
    with pytest.raises(BadConfigError) as err:
        load_partial(path)
    assert str(err.value).startswith(f"{path}: ['a\\nb']: unknown section")
    assert read_value("[" * 3000) == "[" * 3000  # RecursionError
    with pytest.raises(BadConfigError, match=r"^--set filter\.seed = '\[\[\[.*: expected an integer >= 0$"):
        parse_set(["filter.seed=" + "[" * 3000])
    with pytest.raises(BadConfigError) as err:
        parse_set(["filter\n.seed"])  # two lines before
    assert str(err.value) == "--set 'filter\\n.seed': expected section.key=value"
    with pytest.raises(BadConfigError) as err:
        parse_set(["filter.se\red=1"])
    assert str(err.value).startswith("--set filter.'se\\red': unknown key")
