"""The ROS map_server format: a YAML file beside a PGM image (row 0 of the image is the top)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from pipeline.errors import BadInputError
from pipeline.types import GridMap

OCCUPIED_THRESH = 0.65
FREE_THRESH = 0.196


def map_to_pgm(grid: GridMap) -> np.ndarray:
    """Trinary PGM pixels as map_saver writes them: 0 occupied, 254 free, 205 unknown."""
    occ = grid.occupancy
    img = np.full(occ.shape, 205, dtype=np.uint8)
    known = np.isfinite(occ)
    img[known & (occ >= OCCUPIED_THRESH)] = 0
    img[known & (occ <= FREE_THRESH)] = 254
    return np.flipud(img)


def save_map_server(grid: GridMap, yaml_path: Path) -> None:
    """Write ``name.yaml`` and ``name.pgm`` (trinary), each to a temporary name first."""
    pgm_path = yaml_path.with_suffix(".pgm")
    img = map_to_pgm(grid)
    h, w = img.shape
    tmp_pgm = pgm_path.with_name(pgm_path.name + ".tmp")
    with open(tmp_pgm, "wb") as f:
        f.write(f"P5\n# bayeslog\n{w} {h}\n255\n".encode("ascii"))
        f.write(img.tobytes())
    ox, oy, oyaw = grid.origin
    text = (
        f"image: {pgm_path.name}\nmode: trinary\nresolution: {grid.resolution:.9g}\n"
        f"origin: [{ox:.9g}, {oy:.9g}, {oyaw:.9g}]\nnegate: 0\n"
        f"occupied_thresh: {OCCUPIED_THRESH}\nfree_thresh: {FREE_THRESH}\n"
    )
    tmp_yaml = yaml_path.with_name(yaml_path.name + ".tmp")
    tmp_yaml.write_text(text, encoding="ascii")
    os.replace(tmp_pgm, pgm_path)
    os.replace(tmp_yaml, yaml_path)


def read_pgm(path: Path) -> np.ndarray:
    """A binary (P5) or ASCII (P2) PGM image as uint8/uint16 rows, top row first."""
    data = path.read_bytes()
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
    magic, w, h, maxval = tokens[0], int(tokens[1]), int(tokens[2]), int(tokens[3])
    if magic == b"P5":
        dtype = np.uint8 if maxval < 256 else np.dtype(">u2")
        body = np.frombuffer(data, dtype=dtype, count=w * h, offset=i + 1)
        return body.reshape(h, w)
    if magic == b"P2":
        return np.array(data[i:].split()[: w * h], dtype=np.int64).reshape(h, w)
    raise BadInputError(path, "byte 0", f"expected a PGM image (P5 or P2), found {magic[:4]!r}")
