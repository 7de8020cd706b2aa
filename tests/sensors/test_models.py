"""Beam model and likelihood field: normalisation, hand-computed values, bad parameters."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from scipy import integrate

from pipeline.errors import BadConfigError
from pipeline.sensors.beam import beam_density, beam_log_likelihood, select_beams
from pipeline.sensors.likelihood_field import LikelihoodField
from pipeline.sensors.params import BeamParams, FieldParams
from pipeline.types import GridMap

P = BeamParams(z_hit=0.7, z_short=0.1, z_max=0.1, z_rand=0.1, sigma_hit=0.3, lambda_short=0.5, max_width=0.05)


@pytest.mark.parametrize("z_exp", [0.0, 0.05, 1.0, 5.0, 9.9, 10.0, 12.0])
def test_beam_density_integrates_to_one(z_exp: float) -> None:
    f = lambda z: float(beam_density(z, z_exp, 10.0, P))  # noqa: E731
    pts = sorted({0.0, min(z_exp, 10.0), 9.95, 10.0})
    total = sum(integrate.quad(f, a, b, limit=200)[0] for a, b in itertools.pairwise(pts) if b > a)
    assert total == pytest.approx(1.0, abs=1e-6)


def test_beam_density_by_hand() -> None:
    # z = 2, z* = 2.5, z_max = 10: hit = N(2; 2.5, 0.3^2) / eta; short = lam e^{-lam 2} / (1 - e^{-lam 2.5}).
    eta = 0.5 * (math.erf((10 - 2.5) / (0.3 * math.sqrt(2))) - math.erf(-2.5 / (0.3 * math.sqrt(2))))
    hit = math.exp(-0.5 * (0.5 / 0.3) ** 2) / (math.sqrt(2 * math.pi) * 0.3) / eta
    short = 0.5 * math.exp(-1.0) / (1 - math.exp(-1.25))
    expected = 0.7 * hit + 0.1 * short + 0.1 * 0.1
    assert float(beam_density(2.0, 2.5, 10.0, P)) == pytest.approx(expected, rel=1e-12)
    # A max-range reading: the point mass (1 / width) plus the hit tail at z_max... and inf reads as z_max.
    assert float(beam_density(np.inf, 9.0, 10.0, P)) == pytest.approx(float(beam_density(10.0, 9.0, 10.0, P)))


def test_scan_log_likelihood_and_subsampling() -> None:
    z = np.array([1.0, 2.0, np.nan, np.inf])
    z_exp = np.array([[1.0, 2.0, 3.0, 4.0], [2.0, 2.0, 3.0, 10.0]])
    ll = beam_log_likelihood(z, z_exp, 10.0, P)
    manual = [
        np.log(beam_density(z[[0, 1, 3]].clip(max=10), z_exp[i, [0, 1, 3]], 10.0, P)).sum() for i in range(2)
    ]
    np.testing.assert_allclose(ll, manual)
    assert select_beams(180, 30).tolist()[:3] == [0, 6, 12] and len(select_beams(180, 30)) == 30
    assert select_beams(10, None).tolist() == list(range(10))


@pytest.mark.parametrize(
    "kw, words",
    [
        ({"z_hit": 0.5}, "must sum to 1"),
        ({"z_hit": 0.9, "z_rand": -0.05}, "sensor.z_rand = -0.05: weights must be >= 0"),
        ({"sigma_hit": 0.0}, "sensor.sigma_hit = 0.0: must be > 0"),
        ({"lambda_short": float("nan")}, "finite"),
    ],
)
def test_bad_beam_parameters(kw: dict[str, float], words: str) -> None:
    with pytest.raises(BadConfigError, match=words):
        BeamParams(**kw)


def test_unknown_sensor_key() -> None:
    with pytest.raises(BadConfigError, match=r"sensor\.z_huh: unknown key"):
        BeamParams.from_dict({"z_huh": 1.0})


def test_likelihood_field_by_hand() -> None:
    occ = np.zeros((20, 20))
    occ[10, 15] = 1.0  # one obstacle cell, centre (1.55, 1.05) at 0.1 m cells
    occ[0, 0] = np.nan  # one unknown cell
    g = GridMap(occ, 0.1)
    fp = FieldParams(z_hit=0.9, z_rand=0.1, sigma_hit=0.2, max_dist=2.0)
    lf = LikelihoodField.build(g, fp, z_max=5.0)
    peak = 0.9 * 2 / (math.sqrt(2 * math.pi) * 0.2)  # the half-normal at d = 0
    floor = 0.1 / 2.0  # z_rand over the 2 m cap
    # A robot at (1.05, 1.05) facing +x; a beam of 0.5 m ends on the obstacle's centre (d = 0).
    ll = lf.log_likelihood([[1.05, 1.05, 0.0]], [0.5], [0.0])
    assert ll[0] == pytest.approx(math.log(peak + floor), rel=1e-6)
    # 0.3 m: the endpoint cell (1.35, 1.05) is 2 cells from the obstacle.
    d = 0.2
    ll = lf.log_likelihood([[1.05, 1.05, 0.0]], [0.3], [0.0])
    assert ll[0] == pytest.approx(math.log(peak * math.exp(-0.5 * (d / 0.2) ** 2) + floor), rel=1e-6)
    # Max-range and NaN beams are skipped; off the map and unknown cells get the floor.
    assert lf.log_likelihood([[1.05, 1.05, 0.0]], [5.0, np.nan], [0.0, 0.1])[0] == 0.0
    assert lf.log_likelihood([[1.05, 1.05, 0.0]], [3.0], [0.0])[0] == pytest.approx(math.log(floor))
    assert lf.log_likelihood([[0.05, 0.05, 0.0]], [0.001], [0.0])[0] == pytest.approx(math.log(floor))
    # The cost of an unexplained beam is bounded, whatever the scanner's range: log(peak/floor).
    assert fp.floor == pytest.approx(math.log(floor))
    far = FieldParams(z_hit=0.9, z_rand=0.1, sigma_hit=0.2, max_dist=2.0).log_density([2.5, 50.0])
    assert far == pytest.approx([math.log(peak * math.exp(-0.5 * 100) + floor)] * 2)
    # Many poses at once, mount included.
    many = lf.log_likelihood([[1.05, 1.05, 0.0], [0.55, 1.05, 0.0]], [0.5], [0.0], mount=(0.5, 0.0, 0.0))
    assert many[1] == pytest.approx(math.log(peak + floor), rel=1e-6)


def test_likelihood_field_with_other_params_is_a_new_build() -> None:
    occ = np.zeros((30, 40))
    occ[5:8, 10:30] = 1.0
    occ[20:, :4] = np.nan
    g = GridMap(occ, 0.05, (1.0, -2.0, 0.3))
    a = LikelihoodField.build(g, FieldParams(sigma_hit=0.2), z_max=8.0)
    sharp = FieldParams(z_hit=0.8, z_rand=0.2, sigma_hit=0.04)
    b, c = a.with_params(sharp), LikelihoodField.build(g, sharp, z_max=8.0)
    np.testing.assert_allclose(b.log_p, c.log_p, atol=1e-6)
    assert b.outside == c.outside and b.pad == c.pad
    assert np.abs(b.log_p - a.log_p).max() > 1.0  # it did change
    # The particles' kernel sums each pose's beams in beam order (the floats the filter's
    # trajectories were written with), for a build and a refit alike, off the map too.
    rng = np.random.default_rng(2)
    poses = np.column_stack([rng.uniform(0.5, 3.0, 300), rng.uniform(-2.0, 0.5, 300), rng.uniform(-3, 3, 300)])
    poses[:5, :2] += [[40.0, 0.0], [-40.0, 0.0], [0.0, 40.0], [0.0, -40.0], [1e12, -1e12]]
    poses[5] = np.nan
    ranges, angles = rng.uniform(0.05, 3.0, 40), np.linspace(-1.5, 1.5, 40)
    for f in (a, b, c):
        lp, _ = f.beam_log_likelihoods(poses, ranges, angles)
        in_order = np.cumsum(lp, axis=1, dtype=np.float64)[:, -1]
        np.testing.assert_array_equal(f.log_likelihood(poses, ranges, angles), in_order)
        off = np.cumsum(np.full(ranges.size, np.float32(f.outside)), dtype=np.float64)[-1]
        assert np.all(f.log_likelihood(poses[:6], ranges, angles) == off)  # the outside ring


def test_a_map_too_large_for_the_field_is_refused() -> None:
    from pipeline.errors import BadInputError

    # 46,341^2 > 2^31: the field's kernel indexes cells by int32 (no memory: a broadcast map)
    huge = GridMap(np.broadcast_to(np.float64(0.0), (46_341, 46_341)), 0.05, (0.0, 0.0, 0.0))
    with pytest.raises(BadInputError, match=r"46341 x 46341 cells.*coarser resolution"):
        LikelihoodField.build(huge, FieldParams(), z_max=8.0)
    LikelihoodField.build(GridMap(np.zeros((40, 30)), 0.05, (0.0, 0.0, 0.0)), FieldParams(), z_max=8.0)


def test_fast_beam_likelihood_is_the_reference() -> None:
    from pipeline.sensors.beam import beam_log_likelihood_fast

    rng = np.random.default_rng(0)
    z = np.concatenate([rng.uniform(0, 10, 50), [10.0, np.inf, np.nan, 12.0, 0.0]])
    z_exp = rng.uniform(0, 10, (40, z.shape[0]))
    z_exp[0, :5] = 0.0
    np.testing.assert_allclose(
        beam_log_likelihood_fast(z, z_exp, 10.0, P), beam_log_likelihood(z, z_exp, 10.0, P), rtol=1e-10
    )


def test_range_table_beam_model_is_the_cast_one() -> None:
    """The table-driven beam model (blocked kernel) against the beam model on expected ranges cast
    from the same cells: beams along table directions, no mount, z* rounded to the table's step;
    a cell whose laser would sit in a wall scores -inf."""
    from pipeline.maps.draw import office_floor
    from pipeline.maps.grid import cell_centres, free_mask
    from pipeline.maps.raycast import RangeTable, RayCaster
    from pipeline.sensors.beam import TABLE_STEP, beam_log_likelihood_fast, beam_log_likelihood_table

    g = office_floor()
    caster = RayCaster.build(g)
    free = free_mask(g, 0.25)
    table = RangeTable.build(caster, free, max_range=8.0)
    rng = np.random.default_rng(4)
    rc = np.argwhere(free)[rng.choice(int(free.sum()), 5000, replace=False)]  # > 2 blocks of cells
    rows = np.concatenate([rc[:, 0], [0]]).astype(np.int64)  # the map's border: not free
    cols = np.concatenate([rc[:, 1], [0]]).astype(np.int64)
    heading = np.deg2rad(37.0)
    angles = np.deg2rad(np.arange(-90.0, 91.0, 5.0))
    z = rng.uniform(0.1, 9.0, angles.shape[0])
    got = beam_log_likelihood_table(table, rows, cols, heading, z, angles, P)
    xy = cell_centres(g, rc[:, 0], rc[:, 1])
    poses = np.column_stack([xy, np.full(xy.shape[0], heading)])
    z_exp = caster.cast_scan(poses, angles, max_range=8.0).astype(np.float32).astype(np.float64)
    z_exp = np.minimum(np.floor(z_exp / TABLE_STEP + 0.5), round(8.0 / TABLE_STEP)) * TABLE_STEP
    want = beam_log_likelihood_fast(np.minimum(z, 8.0), z_exp, 8.0, P)
    np.testing.assert_allclose(got[:-1], want, rtol=1e-6, atol=1e-6)
    assert got[-1] == -np.inf


def test_a_shared_range_table_is_the_built_one_and_is_rebuilt_when_anything_it_depends_on_changes() -> None:
    from dataclasses import replace

    from pipeline.maps.draw import office_floor
    from pipeline.maps.grid import free_mask
    from pipeline.maps.raycast import RangeTable, RayCaster

    g = office_floor()
    free = free_mask(g, 0.25)
    first = RangeTable.shared(g, free, directions=36, max_range=8.0)
    built = RangeTable.build(RayCaster.build(g), free, directions=36, max_range=8.0)
    np.testing.assert_array_equal(first.steps, built.steps)
    np.testing.assert_array_equal(first.index, built.index)
    # an equal map (another object) reuses it; the engines sharing it cannot change it
    again = RangeTable.shared(replace(g, occupancy=g.occupancy.copy()), free.copy(), directions=36, max_range=8.0)
    assert again is first
    with pytest.raises(ValueError, match="read-only"):
        again.steps[0, 0] = 1
    # one wall cell more, another origin, another range or fewer directions: cast again
    walled = g.occupancy.copy()
    r, c = np.argwhere(free)[len(np.argwhere(free)) // 2]
    walled[r, c] = 1.0
    others = [
        RangeTable.shared(replace(g, occupancy=walled), free, directions=36, max_range=8.0),
        RangeTable.shared(replace(g, origin=(0.5, 0.0, 0.0)), free, directions=36, max_range=8.0),
        RangeTable.shared(g, free, directions=36, max_range=6.0),
        RangeTable.shared(g, free, directions=18, max_range=8.0),
    ]
    assert all(o is not first for o in others)
    assert not np.array_equal(others[0].steps, first.steps)
    assert others[2].steps.max() <= round(6.0 / 0.01) < first.steps.max()
