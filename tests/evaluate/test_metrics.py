"""Trajectory metrics by hand and against evo on the same TUM files."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from pipeline.evaluate import ape, associate, convergence, nees, rpe
from pipeline.geometry import compose
from pipeline.store import write_tum
from pipeline.types import Poses


def _trail(n: int = 200, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    steps = np.column_stack([rng.uniform(0.05, 0.2, n), rng.normal(0, 0.01, n), rng.normal(0, 0.05, n)])
    p = [np.zeros(3)]
    for s in steps:
        p.append(compose(p[-1], s))
    return np.array(p)


def test_known_offset_gives_known_ate() -> None:
    ref = _trail()
    est = ref + [0.3, -0.4, 0.0]  # 0.5 m off everywhere
    e = ape(est, ref)
    np.testing.assert_allclose(e.translation, 0.5)
    assert ape(est, ref, align=True).translation.max() < 1e-9  # a rigid offset aligns away
    rot = ref.copy()
    rot[:, 2] += 0.1
    assert ape(rot, ref).heading.max() == pytest.approx(0.1)
    assert rpe(est, ref).translation.max() < 1e-12  # a constant offset has no relative error


def test_association_and_convergence() -> None:
    i, j = associate(np.array([0.0, 1.0, 2.004, 3.5]), np.array([0.0, 1.001, 2.0, 3.0]), max_diff=0.01)
    assert i.tolist() == [0, 1, 2] and j.tolist() == [0, 1, 2]
    t = np.arange(10.0)
    err = np.array([5, 4, 2, 0.1, 0.1, 0.5, 0.1, 0.1, 0.1, 0.1])
    c = convergence(t, err, np.zeros(10))
    assert c["converged"] and c["time_to_converge_s"] == 6.0 and c["fraction_converged"] == 0.6


def test_nees_of_a_consistent_estimate() -> None:
    rng = np.random.default_rng(1)
    ref = _trail(2000)
    cov = np.diag([0.01, 0.04, 0.001])
    est = ref + rng.multivariate_normal(np.zeros(3), cov, ref.shape[0])
    assert nees(est, ref, np.repeat(cov[None], ref.shape[0], axis=0)) == pytest.approx(3.0, rel=0.08)


def test_agrees_with_evo(tmp_path: Path) -> None:
    # evo is a dev dependency: a missing evo fails this test rather than skipping it.
    from evo.core import metrics as evo_metrics
    from evo.core import sync
    from evo.tools import file_interface

    ref = _trail(300, 2)
    rng = np.random.default_rng(3)
    est = np.array([compose(p, [rng.normal(0, 0.05), rng.normal(0, 0.05), rng.normal(0, 0.02)]) for p in ref])
    est = compose(np.array([0.5, -0.2, 0.3]), est)  # and a rigid offset, which alignment removes
    t = 1000.0 + 0.1 * np.arange(ref.shape[0])
    write_tum(tmp_path / "ref.tum", Poses(t, ref[:, 0], ref[:, 1], ref[:, 2]))
    write_tum(tmp_path / "est.tum", Poses(t, est[:, 0], est[:, 1], est[:, 2]))
    tr = file_interface.read_tum_trajectory_file(str(tmp_path / "ref.tum"))
    te = file_interface.read_tum_trajectory_file(str(tmp_path / "est.tum"))
    tr, te = sync.associate_trajectories(tr, te)
    for align in (False, True):
        a = te if not align else te.__class__(poses_se3=te.poses_se3, timestamps=te.timestamps)
        if align:
            a.align(tr, correct_scale=False)
        m = evo_metrics.APE(evo_metrics.PoseRelation.translation_part)
        m.process_data((tr, a))
        ours = ape(est, ref, align=align).translation
        assert float(np.sqrt(np.mean(ours**2))) == pytest.approx(m.get_statistic(evo_metrics.StatisticsType.rmse), abs=1e-6)
    r = evo_metrics.RPE(evo_metrics.PoseRelation.translation_part, delta=1, delta_unit=evo_metrics.Unit.frames, all_pairs=False)
    r.process_data((tr, te))
    ours = rpe(est, ref, delta=1).translation
    assert float(np.sqrt(np.mean(ours**2))) == pytest.approx(r.get_statistic(evo_metrics.StatisticsType.rmse), abs=1e-6)
    for delta, unit, evo_unit in ((5, "frames", evo_metrics.Unit.frames), (0.7, "m", evo_metrics.Unit.meters)):
        r = evo_metrics.RPE(evo_metrics.PoseRelation.translation_part, delta=delta, delta_unit=evo_unit, all_pairs=False)
        r.process_data((tr, te))
        ours = rpe(est, ref, delta=delta, unit=unit).translation
        assert ours.size == len(r.error)
        assert float(np.sqrt(np.mean(ours**2))) == pytest.approx(r.get_statistic(evo_metrics.StatisticsType.rmse), abs=1e-6)
    _ = math


def test_nees_leaves_out_singular_covariances() -> None:
    from pipeline.evaluate import nees_values

    ref = np.zeros((3, 3))
    est = np.array([[0.1, 0.0, 0.0], [0.0, 0.2, 0.0], [0.3, 0.0, 0.0]])
    cov = np.repeat(np.diag([0.01, 0.04, 0.01])[None], 3, axis=0)
    cov[2] = np.diag([0.01, 0.0, 0.01])  # a particle set collapsed onto a line
    vals, singular = nees_values(est, ref, cov)
    assert singular == 1
    assert vals.tolist() == pytest.approx([1.0, 1.0])  # 0.1^2/0.01 and 0.2^2/0.04, by hand


def test_rpe_over_metres_of_a_trajectory_with_a_nan_pose_is_an_error_naming_the_pose_not_a_hang() -> None:
    from pipeline.errors import BadInputError

    est = _trail(50)  # 51 poses
    est[20, 0] = np.nan  # a path length of NaN from pose 20 on: no pose would ever be 1 m further
    with pytest.raises(BadInputError, match=r"pose 20 of 51 is not finite"):
        rpe(est, _trail(50), delta=1.0, unit="m")
