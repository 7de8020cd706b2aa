"""The ROS map_server format: a YAML file beside an image (row 0 of the image is the top).

The image is a PGM (read here), or any picture Pillow reads (PNG, JPEG, BMP, ...: 8- or 16-bit
grey, RGB, with or without alpha, palette). As nav2's map_io does, a pixel's shade is the mean of
its red, green and blue in [0, 1] (in ``trinary`` mode an image with alpha averages its opacity
in as a fourth channel); ``p = 1 - shade`` (``shade`` with ``negate: 1``); in ``trinary`` mode p > occupied_thresh is occupied, p < free_thresh free, the
rest unknown; in ``scale`` mode a pixel that is not opaque is unknown, the others keep p (map_server reports a rescaling of it,
99 (p - free) / (occ - free), between the thresholds; p is the quantity our models use); in
``raw`` mode ``round(255 shade)`` is the occupancy in percent, above 100 unknown. The grid's occupancy
is a probability per cell, NaN where unknown, row 0 at the bottom.

Saving writes ``trinary`` when every known cell is 0 or 1 (as map_saver does), else ``raw``
(occupancy in percent, 255 unknown), so that probabilities survive a round trip to 1 %.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from pipeline.errors import BadInputError
from pipeline.store import atomic_path, read_text_file
from pipeline.types import GridMap

OCCUPIED_THRESH = 0.65
FREE_THRESH = 0.196
MODES = ("trinary", "scale", "raw")


def map_to_pgm(grid: GridMap) -> tuple[np.ndarray, str]:
    """The PGM pixels (top row first) and the mode that represents ``grid`` best."""
    occ = grid.occupancy
    known = np.isfinite(occ)
    binary = bool(np.all((occ[known] == 0.0) | (occ[known] == 1.0)))
    if binary:
        img = np.full(occ.shape, 205, dtype=np.uint8)
        img[known & (occ >= 0.5)] = 0
        img[known & (occ < 0.5)] = 254
        return np.flipud(img), "trinary"
    img = np.full(occ.shape, 255, dtype=np.uint8)
    img[known] = np.clip(np.round(occ[known] * 100.0), 0, 100).astype(np.uint8)
    return np.flipud(img), "raw"


def save_map_server(grid: GridMap, yaml_path: Path, *, picture: bool = False) -> None:
    """Write ``name.yaml`` and ``name.pgm``, each to a temporary name first; with ``picture``
    also ``name.png`` (:func:`pipeline.maps.picture.save_map_png`), the map as a person sees it."""
    pgm_path = yaml_path.with_suffix(".pgm")
    img, mode = map_to_pgm(grid)
    h, w = img.shape
    ox, oy, oyaw = grid.origin
    head = ""
    if mode == "raw":
        # a graded map (a built one: occupancy probabilities, not 0/100): trinary would lose the
        # grades the filter reads, scale the unknown cells (a PGM has no alpha)
        head = ("# mode raw: each pixel is the occupancy in percent (0 free ... 100 occupied, 255 unknown), the\n"
                "# grades kept; so an image viewer shows free space black."
                + (f" {yaml_path.with_suffix('.png').name} is the picture.\n" if picture else "\n"))
    text = head + (
        f"image: {pgm_path.name}\nmode: {mode}\nresolution: {grid.resolution:.9g}\n"
        f"origin: [{ox:.9g}, {oy:.9g}, {oyaw:.9g}]\nnegate: 0\n"
        f"occupied_thresh: {OCCUPIED_THRESH}\nfree_thresh: {FREE_THRESH}\n"
    )
    # the image renamed into place before the YAML that names it
    with atomic_path(yaml_path) as tmp_yaml, atomic_path(pgm_path) as tmp_pgm:
        with open(tmp_pgm, "wb") as f:
            f.write(f"P5\n# bayeslog\n{w} {h}\n255\n".encode("ascii"))
            f.write(img.tobytes())
        tmp_yaml.write_text(text, encoding="ascii")
        if picture:
            from pipeline.maps.picture import save_map_png

            save_map_png(grid, yaml_path.with_suffix(".png"))


def read_pgm(path: Path) -> np.ndarray:
    """A binary (P5) or ASCII (P2) PGM image as integer rows, top row first."""
    return _read_pgm(path)[0]


def _read_pgm(path: Path) -> tuple[np.ndarray, int]:
    """:func:`read_pgm`'s rows and the image's maxval."""
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise BadInputError(path, None, "the map image does not exist") from None
    except OSError as err:
        raise BadInputError(path, None, f"cannot read the map image: {err.strerror}") from err
    tokens: list[bytes] = []
    i = 0
    while len(tokens) < 4:
        while i < len(data) and data[i : i + 1].isspace():
            i += 1
        if data[i : i + 1] == b"#":
            while i < len(data) and data[i : i + 1] not in (b"\n", b"\r"):
                i += 1
            continue
        j = i
        while j < len(data) and not data[j : j + 1].isspace():
            j += 1
        if j == i:
            raise BadInputError(path, "header", "expected a PGM header 'P5 width height maxval'")
        tokens.append(data[i:j])
        i = j
    magic = tokens[0]
    if magic not in (b"P5", b"P2"):
        raise BadInputError(path, "byte 0", f"expected a PGM image (P5 or P2), found {magic[:4]!r}")
    try:
        w, h, maxval = int(tokens[1]), int(tokens[2]), int(tokens[3])
    except ValueError:
        raise BadInputError(
            path, "header", f"width, height and maxval must be integers, got {tokens[1:]!r}"
        ) from None
    if w <= 0 or h <= 0 or not 0 < maxval < 65536:
        raise BadInputError(path, "header", f"bad size {w} x {h} or maxval {maxval}")
    if magic == b"P5":
        dtype = np.dtype(np.uint8) if maxval < 256 else np.dtype(">u2")
        need = w * h * dtype.itemsize
        if len(data) - (i + 1) < need:
            raise BadInputError(
                path, "pixels", f"expected {w} x {h} pixels ({need} bytes), found {len(data) - i - 1}"
            )
        pix = np.frombuffer(data, dtype=dtype, count=w * h, offset=i + 1).reshape(h, w).astype(np.int64)
        return pix, maxval
    vals = data[i:].split()
    if len(vals) < w * h:
        raise BadInputError(path, "pixels", f"expected {w * h} pixel values, found {len(vals)}")
    pixels = np.empty(w * h, dtype=np.int64)
    for k, v in enumerate(vals[: w * h]):
        try:
            pixels[k] = int(v)
        except (ValueError, OverflowError) as err:
            raise BadInputError(
                path, f"pixel {k + 1}", f"expected an integer 0..{maxval}, got {v[:20]!r}"
            ) from err
    return pixels.reshape(h, w), maxval


#: Image suffixes read by our own PGM reader; every other one goes to Pillow.
PGM_SUFFIXES = (".pgm", ".pnm")


def read_map_image(path: Path) -> tuple[np.ndarray, np.ndarray | None]:
    """The image's shade (mean of red, green and blue, in [0, 1]) and its opacity in [0, 1]
    (None without an alpha channel), top row first."""
    if path.suffix.lower() in PGM_SUFFIXES:
        pix, maxval = _read_pgm(path)
        return pix / float(maxval), None
    from PIL import Image, UnidentifiedImageError

    try:
        with Image.open(path) as img:
            img.load()
            mode = img.mode
            if mode in ("I;16", "I;16B", "I;16L", "I"):
                # 16-bit grey: the largest value is white, as GraphicsMagick scales it
                return np.asarray(img, dtype=np.float64) / 65535.0, None
            has_alpha = "A" in img.getbands() or "transparency" in img.info
            rgba = np.asarray(img.convert("RGBA" if has_alpha else "RGB"), dtype=np.float64) / 255.0
    except FileNotFoundError:
        raise BadInputError(path, None, "the map image does not exist") from None
    except UnidentifiedImageError:
        raise BadInputError(path, None, "not an image Pillow can read (map_server reads PGM, PNG, BMP, JPEG...)") from None
    except (OSError, ValueError, Image.DecompressionBombError) as err:
        raise BadInputError(path, None, f"cannot read the map image: {err}") from err
    shade = rgba[..., :3].mean(axis=-1)
    return shade, (rgba[..., 3] if has_alpha else None)


def _load_yaml(path: Path) -> dict[str, Any]:
    from ruamel.yaml import YAML, YAMLError

    text = read_text_file(path, "a map_server YAML file", missing="no such map file")
    try:
        doc = YAML(typ="safe").load(text)
    except YAMLError as err:
        mark = getattr(err, "problem_mark", None)
        position = getattr(err, "position", None)  # a ReaderError (a character YAML refuses) has no mark
        where = (f"line {mark.line + 1}" if mark is not None
                 else f"line {text.count(chr(10), 0, position) + 1}" if isinstance(position, int) else None)
        problem = getattr(err, "problem", None) or getattr(err, "reason", None) or str(err)
        if isinstance(getattr(err, "character", None), int):
            problem = f"{problem} (character {chr(err.character)!r})"  # type: ignore[attr-defined]
        # one line: the library's messages may run over several
        raise BadInputError(path, where, f"not valid YAML: {' '.join(str(problem).split())}") from err
    if not isinstance(doc, dict):
        raise BadInputError(path, None, "expected a map_server YAML mapping (image, resolution, origin, ...)")
    return doc


#: The grey map_saver writes for unknown cells (p = 0.196 in trinary mode, not negated).
MAP_SAVER_UNKNOWN = 205
#: Warn when at least this share of a map's cells are that grey and read as free.
GREY_FREE_WARN = 0.01


def load_map_server(yaml_path: Path) -> GridMap:
    """A map_server YAML + image as a grid of occupancy probabilities."""
    return load_map_server_checked(yaml_path)[0]


def load_map_server_checked(yaml_path: Path) -> tuple[GridMap, list[str]]:
    """:func:`load_map_server`, and what a user should hear about the map: a free_thresh above
    0.196 reads map_saver's unknown grey (205) as free space, where particles then start and
    through which the field sees no walls (the TurtleBot4 map, free_thresh 0.25: 1.22 M cells)."""
    doc = _load_yaml(yaml_path)

    def key(name: str, default: Any = None) -> Any:
        if name not in doc:
            if default is None:
                raise BadInputError(
                    yaml_path, f"key {name}", "missing; map_server maps need image, resolution, origin"
                )
            return default
        return doc[name]

    def number(name: str, default: Any = None) -> float:
        value = key(name, default)
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise BadInputError(yaml_path, f"key {name}", f"expected a number, got {value!r}")
        return float(value)

    image = yaml_path.parent / str(key("image"))
    resolution = number("resolution")
    if not (resolution > 0 and math.isfinite(resolution)):
        raise BadInputError(yaml_path, "key resolution", f"must be > 0 m, got {resolution}")
    origin = key("origin")
    # map_server reads three numbers, and refuses two
    if (not isinstance(origin, list) or len(origin) != 3
            or any(isinstance(v, bool) or not isinstance(v, int | float) for v in origin)):
        raise BadInputError(yaml_path, "key origin", f"expected three numbers [x, y, yaw], got {origin!r}")
    ox, oy, oyaw = (float(v) for v in origin)
    if not all(math.isfinite(v) for v in (ox, oy, oyaw)):
        raise BadInputError(yaml_path, "key origin", f"expected three finite numbers, got {origin!r}")
    mode = str(key("mode", "trinary"))
    if mode not in MODES:
        raise BadInputError(yaml_path, "key mode", f"expected one of {', '.join(MODES)}, got {mode!r}")
    negate_value = key("negate", 0)
    if negate_value not in (0, 1):  # true and false are 1 and 0
        raise BadInputError(yaml_path, "key negate", f"expected 0 or 1, got {negate_value!r}")
    negate = int(negate_value)
    occ_t = number("occupied_thresh", OCCUPIED_THRESH)
    free_t = number("free_thresh", FREE_THRESH)
    if not 0 <= free_t <= occ_t <= 1:
        raise BadInputError(
            yaml_path,
            "key free_thresh",
            f"need 0 <= free_thresh ({free_t}) <= occupied_thresh ({occ_t}) <= 1",
        )
    try:
        found = image.exists()
    except OSError as err:  # e.g. a name too long for the file system
        raise BadInputError(yaml_path, "key image", f"points to {str(image)[:200]!r}: {err.strerror}") from err
    if not found:
        raise BadInputError(yaml_path, "key image", f"points to {image}, which does not exist")
    if image.is_dir():  # an empty name is the YAML's own folder
        raise BadInputError(yaml_path, "key image", f"points to {image}, a folder; expected an image")
    shade, opacity = read_map_image(image)
    shade, opacity = np.flipud(shade), None if opacity is None else np.flipud(opacity)
    occ = _occupancy(shade, opacity, mode, negate, occ_t, free_t)
    warnings = []
    grey = (np.round(shade * 255) == MAP_SAVER_UNKNOWN) & (occ == 0.0)
    if not negate and mode != "raw" and grey.sum() >= GREY_FREE_WARN * shade.size:
        warnings.append(
            f"{yaml_path}: free_thresh {free_t:g} reads {int(grey.sum())} cells of grey {MAP_SAVER_UNKNOWN} "
            f"(map_saver's unknown) as free space ({grey.mean():.0%} of the map); set free_thresh to 0.196 or "
            "less to keep them unknown"
        )
    return GridMap(occ, resolution, (ox, oy, oyaw)), warnings


def _occupancy(
    shade: np.ndarray, opacity: np.ndarray | None, mode: str, negate: int, occ_t: float, free_t: float
) -> np.ndarray:
    if mode == "raw":
        percent = np.round(shade * 255.0)
        return np.where(percent > 100, np.nan, percent / 100.0)
    if mode == "trinary" and opacity is not None:
        # map_io averages the opacity in as a fourth channel: a transparent white pixel is grey
        shade = (3.0 * shade + opacity) / 4.0
    p = shade if negate else 1.0 - shade
    occupied, free = p > occ_t, p < free_t
    if mode == "trinary":
        return np.where(occupied, 1.0, np.where(free, 0.0, np.nan))
    return p if opacity is None else np.where(opacity < 1.0, np.nan, p)


#: The CMU course's maps (wean.dat) are 800 x 800 cells.
CMU_MAP_SIZE = 800


def load_cmu_map(path: Path) -> GridMap:
    """The CMU 16-831 map (``wean.dat``): rows of free-probabilities in [0, 1], -1 unknown.

    10 cm cells; row 0 of the file is the top of the map (largest y). An optional text header
    (``robot_specifications->...`` lines) is skipped.
    """
    return load_cmu_map_checked(path)[0]


def load_cmu_map_checked(path: Path) -> tuple[GridMap, list[str]]:
    """:func:`load_cmu_map`, and a warning when the map is not the course's 800 x 800 cells
    (a map cut or joined by hand, or another format read as this one)."""
    rows = []
    lines = read_text_file(
        path, "a CMU map (free probability per cell, -1 unknown)", missing="no such map file"
    ).split("\n")
    resolution = 0.1
    for i, line in enumerate(lines, start=1):
        s = line.strip()
        if not s:
            continue
        if s.startswith(("robot_specifications", "global_map")):
            if "resolution" in s:
                try:
                    resolution = float(s.split()[-1]) / 100.0
                except ValueError:
                    resolution = math.nan
                if not 0 < resolution < math.inf:
                    raise BadInputError(path, f"line {i}", f"expected a resolution in cm > 0, got {s[:80]!r}")
            continue
        try:
            rows.append(np.array(s.split(), dtype=np.float64))
        except ValueError:
            raise BadInputError(
                path, f"line {i}", "expected numbers (free probability per cell, -1 unknown)"
            ) from None
    if not rows:
        raise BadInputError(path, None, "no map rows")
    width = rows[0].shape[0]
    for k, r in enumerate(rows):
        if r.shape[0] != width:
            raise BadInputError(
                path, f"row {k + 1}", f"has {r.shape[0]} cells, expected {width} as the first row"
            )
    grid = np.stack(rows)
    bad = ~(((grid >= 0) & (grid <= 1)) | (grid == -1))  # NaN too
    if bad.any():
        row, col = (int(v) for v in np.argwhere(bad)[0])
        raise BadInputError(path, f"map row {row + 1}, column {col + 1}",
                            f"cell {grid[row, col]:g}: expected a free probability in [0, 1], or -1 (unknown); "
                            f"{int(bad.sum())} such cells")
    warnings = []
    if grid.shape != (CMU_MAP_SIZE, CMU_MAP_SIZE):
        warnings.append(f"{path}: {grid.shape[0]} rows of {grid.shape[1]} cells, not the {CMU_MAP_SIZE} x "
                        f"{CMU_MAP_SIZE} of the CMU course's maps; read as given (row 1 the top, "
                        f"{resolution:g} m cells, the origin at the bottom left)")
    free = np.flipud(grid)
    occ = np.where(free < 0, np.nan, 1.0 - free)
    return GridMap(occ, resolution, (0.0, 0.0, 0.0)), warnings


def load_map(path: Path) -> GridMap:
    """Any supported map: a map_server YAML, or a CMU ``.dat``."""
    return load_map_checked(path)[0]


def load_map_checked(path: Path) -> tuple[GridMap, list[str]]:
    """:func:`load_map`, and what a user should hear about the map."""
    if path.suffix.lower() in (".yaml", ".yml"):
        return load_map_server_checked(path)
    if path.suffix.lower() == ".dat":
        return load_cmu_map_checked(path)
    raise BadInputError(path, None, "unknown map format: expected a map_server .yaml or a CMU .dat")
