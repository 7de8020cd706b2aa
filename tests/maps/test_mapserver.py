"""Map I/O: map_server modes by hand, round trips, the CMU map's row order, bad input."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from cli.main import app
from pipeline.errors import BadInputError
from pipeline.maps.grid import cell_centres, world_to_cell
from pipeline.maps.mapserver import load_cmu_map, load_map, load_map_server, save_map_server
from pipeline.types import GridMap
from tests.conftest import dataset


def _pgm(path: Path, rows: list[list[int]]) -> None:
    a = np.asarray(rows, dtype=np.uint8)
    path.write_bytes(f"P5\n# test\n{a.shape[1]} {a.shape[0]}\n255\n".encode() + a.tobytes())


def _yaml(path: Path, mode: str = "trinary", negate: int = 0, extra: str = "") -> Path:
    path.write_text(
        f"image: m.pgm\nmode: {mode}\nresolution: 0.5\norigin: [1.0, -2.0, 0.25]\nnegate: {negate}\n"
        f"occupied_thresh: 0.65\nfree_thresh: 0.25\n{extra}"
    )
    return path


PIX = [[0, 100, 205], [254, 255, 60]]  # top row first


def test_modes_by_hand(tmp_path: Path) -> None:
    _pgm(tmp_path / "m.pgm", PIX)
    p = (255 - np.array(PIX, dtype=float)) / 255  # [[1, .608, .196], [.004, 0, .765]]
    tri = load_map_server(_yaml(tmp_path / "t.yaml"))
    # Row 0 of the grid is the image's bottom row.
    np.testing.assert_array_equal(tri.occupancy, [[0.0, 0.0, 1.0], [1.0, np.nan, 0.0]])
    scale = load_map_server(_yaml(tmp_path / "s.yaml", "scale"))
    np.testing.assert_allclose(scale.occupancy, np.flipud(p))
    raw = load_map_server(_yaml(tmp_path / "r.yaml", "raw"))
    np.testing.assert_allclose(raw.occupancy, [[np.nan, np.nan, 0.6], [0.0, 1.0, np.nan]])
    neg = load_map_server(_yaml(tmp_path / "n.yaml", "trinary", negate=1))
    np.testing.assert_array_equal(neg.occupancy, [[1.0, 1.0, 0.0], [0.0, np.nan, 1.0]])
    assert tri.resolution == 0.5 and tri.origin == (1.0, -2.0, 0.25)


def test_round_trips(tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    occ = rng.uniform(0, 1, (30, 40))
    occ[rng.uniform(size=occ.shape) < 0.2] = np.nan
    g = GridMap(occ, 0.05, (-3.0, 4.5, 0.1))
    save_map_server(g, tmp_path / "p.yaml")
    back = load_map_server(tmp_path / "p.yaml")
    assert "mode: raw" in (tmp_path / "p.yaml").read_text()
    np.testing.assert_allclose(back.occupancy, occ, atol=0.005)
    assert np.array_equal(np.isnan(back.occupancy), np.isnan(occ)) and back.origin == g.origin
    binary = GridMap(np.where(np.isnan(occ), np.nan, np.round(occ)), 0.05)
    save_map_server(binary, tmp_path / "b.yaml")
    assert "mode: trinary" in (tmp_path / "b.yaml").read_text()
    np.testing.assert_array_equal(load_map_server(tmp_path / "b.yaml").occupancy, binary.occupancy)


def test_a_graded_map_says_why_it_is_raw_and_comes_with_a_picture(tmp_path: Path) -> None:
    from PIL import Image

    occ = np.array([[0.0, 0.3, 1.0], [np.nan, 0.7, 0.1]])  # row 0 is the map's bottom
    save_map_server(GridMap(occ, 0.1), tmp_path / "g.yaml", picture=True)
    text = (tmp_path / "g.yaml").read_text()
    assert text.startswith("# mode raw:") and "g.png is the picture" in text
    np.testing.assert_allclose(load_map_server(tmp_path / "g.yaml").occupancy, occ)  # the comment reads as YAML
    px = np.asarray(Image.open(tmp_path / "g.png").convert("RGB"))
    assert px.shape == (2, 3, 3)
    # the top row of the picture is the map's top (row 1): unknown blue-grey, a wall, free white
    assert tuple(px[0, 0]) == (217, 224, 237) and tuple(px[0, 1]) == (0, 0, 0) and tuple(px[0, 2]) == (255, 255, 255)
    assert tuple(px[1, 0]) == (255, 255, 255) and tuple(px[1, 2]) == (0, 0, 0)
    assert tuple(px[1, 1]) == (178, 178, 178)  # in between: grey by probability, (1 - 0.3) 255 = 178.5 rounded to even
    # a binary map is trinary, which every viewer shows right: no comment needed
    save_map_server(GridMap(np.array([[0.0, 1.0]]), 0.1), tmp_path / "b.yaml")
    assert not (tmp_path / "b.yaml").read_text().startswith("#") and not (tmp_path / "b.png").exists()


def test_world_and_cells_with_a_rotated_origin() -> None:
    g = GridMap(np.zeros((10, 20)), 0.5, (1.0, 2.0, np.pi / 2))
    xy = cell_centres(g, [3], [7])
    np.testing.assert_allclose(xy, [[1.0 - 3.5 * 0.5, 2.0 + 7.5 * 0.5]])
    r, c = world_to_cell(g, xy)
    assert (r[0], c[0]) == (3, 7)


def test_cmu_map_rows_and_probabilities() -> None:
    path = dataset("wean-hall/wean.dat")
    g = load_cmu_map(path)
    assert g.occupancy.shape == (800, 800) and g.resolution == 0.1
    first_file_row = np.array(path.read_text().splitlines()[0].split(), dtype=float)
    top = g.occupancy[-1]  # the file's first row is the map's top
    np.testing.assert_array_equal(np.isnan(top), first_file_row < 0)
    np.testing.assert_allclose(top[first_file_row >= 0], 1 - first_file_row[first_file_row >= 0])
    known = np.isfinite(g.occupancy)
    # Probabilities are kept: there are cells between the usual thresholds.
    assert ((g.occupancy > 0.2) & (g.occupancy < 0.4) & known).sum() > 1000


def test_a_cmu_map_cell_outside_0_1_and_not_minus_1_is_refused_by_row_and_column(tmp_path: Path) -> None:
    good = "0 0.5 1\n-1 0.25 0\n"
    (tmp_path / "ok.dat").write_text(good)
    g = load_cmu_map(tmp_path / "ok.dat")
    assert np.isnan(g.occupancy[0, 0]) and g.occupancy[1, 1] == 0.5  # file row 2 is the map's bottom
    for text, where in (("0 0.5 1\n-1 7.5 0\n", "map row 2, column 2: cell 7.5"),
                        ("0 -0.5 1\n-1 0.25 0\n", "map row 1, column 2: cell -0.5")):
        (tmp_path / "bad.dat").write_text(text)
        with pytest.raises(BadInputError, match=where):
            load_cmu_map(tmp_path / "bad.dat")


def test_real_map_server_map() -> None:
    g = load_map(dataset("turtlebot4-mac/maps/mac_1st_floor_final.yaml"))
    assert g.occupancy.shape == (1706, 903) and g.resolution == 0.03 and g.origin == (-1.12, -39.4, 0.0)
    assert (g.occupancy == 1.0).sum() == 16871


@pytest.mark.parametrize(
    "extra_yaml, make_pgm, words",
    [
        ("", False, "key image: points to"),
        ("", "P7\n2 2\n255\n", "expected a PGM image"),
        ("", "P5\n2 2\n255\n\x00", "expected 2 x 2 pixels"),
    ],
)
def test_bad_maps(tmp_path: Path, extra_yaml: str, make_pgm: str | bool, words: str) -> None:
    y = _yaml(tmp_path / "m.yaml", extra=extra_yaml)
    if make_pgm:
        (tmp_path / "m.pgm").write_bytes(str(make_pgm).encode())
    with pytest.raises(BadInputError, match=words):
        load_map_server(y)


def test_bad_keys(tmp_path: Path) -> None:
    _pgm(tmp_path / "m.pgm", PIX)
    y = tmp_path / "z.yaml"
    for text, words in (
        ("resolution: 0\norigin: [0, 0, 0]", "key resolution: must be > 0 m"),
        ("resolution: .inf\norigin: [0, 0, 0]", "key resolution: must be > 0 m"),
        ("resolution: 0.1\norigin: [0, 0, 0]\nmode: fancy", "key mode"),
        ("resolution: 0.1", "key origin: missing"),
        ("resolution: 0.1\norigin: [0, .nan, 0]", "key origin: expected three finite numbers"),
    ):
        y.write_text(f"image: m.pgm\n{text}\n")
        with pytest.raises(BadInputError, match=words):
            load_map_server(y)
    # values map_server refuses: each one line naming the key (a ValueError traceback before)
    for bad, words in (
        ("negate: maybe", "key negate: expected 0 or 1, got 'maybe'"),
        ("negate: 2", "key negate: expected 0 or 1"),
        ("occupied_thresh: high", "key occupied_thresh: expected a number, got 'high'"),
        ("resolution: fine", "key resolution: expected a number"),
    ):
        text = "image: m.pgm\nresolution: 0.1\norigin: [0, 0, 0]\n"
        key = bad.split(":")[0]
        lines = [line for line in text.splitlines() if not line.startswith(key)] + [bad]
        y.write_text("\n".join(lines) + "\n")
        with pytest.raises(BadInputError, match=words):
            load_map_server(y)
    for origin in ("[1.0, 2.0]", "[1, 2, zero]", "3"):
        y.write_text(f"image: m.pgm\nresolution: 0.1\norigin: {origin}\n")
        with pytest.raises(BadInputError, match="key origin: expected three numbers"):
            load_map_server(y)
    y.write_text("image: m.pgm\nresolution: 0.1\norigin: [0, 0, 0]\nnegate: true\n")
    assert load_map_server(y).resolution == 0.1  # true is 1, as YAML and map_server read it


def test_map_load_cli(tmp_path: Path) -> None:
    r = CliRunner().invoke(
        app, ["map", "load", str(dataset("wean-hall/wean.dat")), str(tmp_path / "run"), "--json"]
    )
    assert r.exit_code == 0, r.output
    back = load_map_server(tmp_path / "run" / "map" / "map.yaml")
    np.testing.assert_allclose(
        back.occupancy, load_cmu_map(dataset("wean-hall/wean.dat")).occupancy, atol=0.005
    )
    y = tmp_path / "bad.yaml"
    y.write_text("image: nothere.pgm\nresolution: 0.1\norigin: [0, 0, 0]\n")
    r = CliRunner().invoke(app, ["map", "load", str(y), str(tmp_path / "run2")])
    assert r.exit_code == 2 and "nothere.pgm, which does not exist" in r.stderr
    assert not (tmp_path / "run2" / "map").exists()


def test_a_free_thresh_that_reads_map_saver_s_unknown_grey_as_free_is_warned_of(tmp_path: Path) -> None:
    from pipeline.maps.mapserver import load_map_server_checked

    _pgm(tmp_path / "m.pgm", PIX)  # one cell of 205 in six
    grid, warnings = load_map_server_checked(_yaml(tmp_path / "t.yaml"))  # free_thresh 0.25: 205 (p 0.196) is free
    assert grid.occupancy[1, 2] == 0.0
    assert len(warnings) == 1 and "reads 1 cells of grey 205" in warnings[0] and "0.196" in warnings[0]
    lower = tmp_path / "low.yaml"
    lower.write_text(_yaml(tmp_path / "x.yaml").read_text().replace("free_thresh: 0.25", "free_thresh: 0.19"))
    grid, warnings = load_map_server_checked(lower)
    assert np.isnan(grid.occupancy[1, 2]) and warnings == []
    r = CliRunner().invoke(app, ["map", "load", str(tmp_path / "t.yaml"), str(tmp_path / "run")])
    assert r.exit_code == 0 and "warning:" in r.stderr and "free_thresh 0.25" in r.stderr


def test_the_turtlebot_map_is_warned_of() -> None:
    from pipeline.maps.mapserver import load_map_server_checked

    _, warnings = load_map_server_checked(dataset("turtlebot4-mac/maps/mac_1st_floor_final.yaml"))
    assert len(warnings) == 1 and "reads 1220114 cells of grey 205" in warnings[0]


def _image_yaml(tmp_path: Path, image: str, mode: str) -> Path:
    y = tmp_path / f"{Path(image).stem}-{mode}.yaml"
    y.write_text(f"image: {image}\nmode: {mode}\nresolution: 0.5\norigin: [0, 0, 0]\n"
                 "negate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.25\n")
    return y


@pytest.mark.parametrize("mode", ["trinary", "scale", "raw"])
def test_grey_png_and_bmp_maps_read_as_the_same_pgm(tmp_path: Path, mode: str) -> None:
    from PIL import Image

    _pgm(tmp_path / "m.pgm", PIX)
    want = load_map_server(_image_yaml(tmp_path, "m.pgm", mode)).occupancy
    a = np.asarray(PIX, dtype=np.uint8)
    Image.fromarray(a, "L").save(tmp_path / "m.png")
    Image.fromarray(a, "L").save(tmp_path / "m.bmp")
    Image.fromarray(np.stack([a, a, a], axis=-1), "RGB").save(tmp_path / "rgb.png")
    # 16-bit grey: 257 x v is v / 255 of white, as GraphicsMagick scales it
    Image.fromarray(a.astype(np.uint16) * 257).save(tmp_path / "m16.png")
    for image in ("m.png", "m.bmp", "rgb.png", "m16.png"):
        got = load_map_server(_image_yaml(tmp_path, image, mode)).occupancy
        np.testing.assert_allclose(got, want, err_msg=image)


def test_colour_and_alpha_pixels_as_map_io_reads_them(tmp_path: Path) -> None:
    from PIL import Image

    # shade = mean of r, g, b (trinary: and the opacity, as a fourth channel); p = 1 - shade.
    # Opaque black: occupied. Opaque red: p = 2/3 in scale, but trinary's shade is (1 + 0 + 0 + 1) / 4,
    # p = 0.5: unknown. Opaque white: free. White with alpha 0: trinary shade 3/4, p = 0.25, not
    # below free_thresh 0.25: unknown; scale: not opaque, unknown.
    px = np.array([[[0, 0, 0, 255], [255, 0, 0, 255]],
                   [[255, 255, 255, 255], [255, 255, 255, 0]]], dtype=np.uint8)  # top row first
    Image.fromarray(px, "RGBA").save(tmp_path / "c.png")
    tri = load_map_server(_image_yaml(tmp_path, "c.png", "trinary")).occupancy
    np.testing.assert_array_equal(tri, [[0.0, np.nan], [1.0, np.nan]])  # row 0 the image's bottom
    scale = load_map_server(_image_yaml(tmp_path, "c.png", "scale")).occupancy
    np.testing.assert_allclose(scale, [[0.0, np.nan], [1.0, 2 / 3]])
    # without alpha, red is occupied in trinary too
    Image.fromarray(px[..., :3], "RGB").save(tmp_path / "rgb.png")
    rgb = load_map_server(_image_yaml(tmp_path, "rgb.png", "trinary")).occupancy
    np.testing.assert_array_equal(rgb, [[0.0, 0.0], [1.0, 1.0]])
    # a palette PNG with a transparent entry reads as its colours do
    pal = Image.fromarray(np.array([[0, 1], [2, 2]], dtype=np.uint8), "P")
    pal.putpalette([0, 0, 0, 255, 255, 255, 205, 205, 205])
    pal.info["transparency"] = 2
    pal.save(tmp_path / "p.png", transparency=2)
    got = load_map_server(_image_yaml(tmp_path, "p.png", "scale")).occupancy
    np.testing.assert_allclose(got, [[np.nan, np.nan], [1.0, 0.0]])


def test_a_jpeg_map_keeps_its_walls_and_free_space(tmp_path: Path) -> None:
    from PIL import Image

    # 8 x 8 blocks (JPEG's own): flat blocks survive compression within a few grey levels
    blocks = np.kron(np.array([[0, 254], [128, 0]], dtype=np.uint8), np.ones((8, 8), dtype=np.uint8))
    Image.fromarray(blocks, "L").save(tmp_path / "m.jpg", quality=90)
    occ = load_map_server(_image_yaml(tmp_path, "m.jpg", "trinary")).occupancy
    want = np.flipud(np.where(blocks == 0, 1.0, np.where(blocks == 254, 0.0, np.nan)))
    np.testing.assert_array_equal(occ, want)


@pytest.mark.parametrize("content, words", [
    (b"not an image at all", "not an image Pillow can read"),
    (None, "cannot read the map image"),
])
def test_a_bad_png_is_one_line_naming_it(tmp_path: Path, content: bytes | None, words: str) -> None:
    from PIL import Image

    if content is None:  # a PNG cut in half
        Image.fromarray(np.random.default_rng(0).integers(0, 255, (64, 64), dtype=np.uint8), "L").save(
            tmp_path / "m.png")
        content = (tmp_path / "m.png").read_bytes()[:2000]
    (tmp_path / "m.png").write_bytes(content)
    with pytest.raises(BadInputError, match=words) as err:
        load_map_server(_image_yaml(tmp_path, "m.png", "trinary"))
    assert "m.png" in str(err.value) and "\n" not in str(err.value)


def test_a_cmu_map_not_800_square_is_warned_of_and_read(tmp_path: Path) -> None:
    from pipeline.maps.mapserver import load_cmu_map_checked

    (tmp_path / "small.dat").write_text("0 0.5 1\n-1 0.25 0\n")
    grid, warnings = load_cmu_map_checked(tmp_path / "small.dat")
    assert grid.occupancy.shape == (2, 3)
    assert len(warnings) == 1 and "2 rows of 3 cells, not the 800 x 800" in warnings[0]
    r = CliRunner().invoke(app, ["map", "load", str(tmp_path / "small.dat"), str(tmp_path / "run")])
    assert r.exit_code == 0 and "not the 800 x 800" in r.stderr
    assert load_cmu_map_checked(dataset("wean-hall/wean.dat"))[1] == []
