"""``bayeslog evaluate`` on a simulated run whose estimate is the reference moved by a known offset."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

from cli.main import app
from pipeline.store import load_ingest, write_table, write_tum
from pipeline.types import Poses
from tests.conftest import simulated_run

runner = CliRunner()


@pytest.fixture(scope="module")
def run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return simulated_run(tmp_path_factory.mktemp("evaluate"), seed=4, steps=120)


def _fake_filter(run: Path, offset: tuple[float, float], var: float = 0.01) -> np.ndarray:
    """RUN/filter/trajectory.parquet: the reference at the scan times, shifted by ``offset`` in
    the world frame, with covariance var * I."""
    data = load_ingest(run)
    assert data.scans is not None and data.reference is not None
    t = data.scans.t
    ref = np.column_stack([np.interp(t, data.reference.t, data.reference.xyt[:, k]) for k in range(3)])
    cols: dict[str, np.ndarray] = {"t": t, "x": ref[:, 0] + offset[0], "y": ref[:, 1] + offset[1], "theta": ref[:, 2]}
    for p in "xyt":
        for q in "xyt":
            cols[f"cov_{p}{q}"] = np.full(t.shape, var if p == q else 0.0)
    (run / "filter").mkdir(exist_ok=True)
    write_table(run / "filter" / "trajectory.parquet", cols)
    return ref


def test_known_offset_gives_known_errors(run: Path) -> None:
    _fake_filter(run, (0.1, 0.0))
    r = runner.invoke(app, ["evaluate", str(run), "--json"])
    assert r.exit_code == 0, r.output
    m = json.loads(r.stdout)
    assert m["ate"]["rmse"] == pytest.approx(0.1, abs=1e-9)
    assert m["ate"]["max"] == pytest.approx(0.1, abs=1e-9)
    assert m["ate"]["heading_rmse_deg"] == pytest.approx(0.0, abs=1e-9)
    assert m["rpe"]["rmse"] == pytest.approx(0.0, abs=1e-9)  # a world-frame shift moves no relative pose
    assert m["rpe"]["pairs"] > 3
    assert m["nees"] == pytest.approx(1.0, abs=1e-9)  # 0.1^2 / 0.01
    assert m["convergence"]["converged"] and m["convergence"]["fraction_converged"] == 1.0
    assert m["convergence"]["time_to_converge_s"] == 0.0
    saved = json.loads((run / "evaluate" / "metrics.json").read_text())
    assert saved["ate"] == m["ate"]
    assert (run / "evaluate" / "trajectories.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    e = pq.read_table(run / "evaluate" / "errors.parquet").column("translation_error").to_numpy()
    assert np.allclose(e, 0.1)
    close = m["beam_agreement"]["share"]

    aligned = json.loads(runner.invoke(app, ["evaluate", str(run), "--align", "--json"]).stdout)
    assert aligned["ate"]["rmse"] < 1e-9 and aligned["alignment"]["x"] == pytest.approx(-0.1, abs=1e-9)

    _fake_filter(run, (0.0, 0.6))
    far = json.loads(runner.invoke(app, ["evaluate", str(run), "--json"]).stdout)
    assert far["ate"]["rmse"] == pytest.approx(0.6, abs=1e-9)
    assert not far["convergence"]["converged"] and far["convergence"]["fraction_converged"] == 0.0
    assert far["beam_agreement"]["share"] < close - 0.2  # the scans no longer meet the walls


def test_tum_reference_is_matched_by_time(run: Path, tmp_path: Path) -> None:
    ref = _fake_filter(run, (0.0, 0.0))
    t = load_ingest(run).scans.t  # type: ignore[union-attr]
    tum = tmp_path / "ref.tum"
    write_tum(tum, Poses(t + 0.004, ref[:, 0] + 0.2, ref[:, 1], ref[:, 2]))
    m = json.loads(runner.invoke(app, ["evaluate", str(run), "--reference", str(tum), "--json"]).stdout)
    assert m["matched"] == t.shape[0] and m["ate"]["rmse"] == pytest.approx(0.2, abs=1e-6)
    r = runner.invoke(app, ["evaluate", str(run), "--reference", str(tum), "--max-diff", "0.001"])
    assert r.exit_code == 2 and "--max-diff" in r.output and "Traceback" not in r.output


def test_bad_options_are_exit_2(run: Path) -> None:
    _fake_filter(run, (0.0, 0.0))
    for args, word in ((["--delta-unit", "s"], "--delta-unit"), (["--delta", "1.5", "--delta-unit", "frames"], "--delta")):
        r = runner.invoke(app, ["evaluate", str(run), *args])
        assert r.exit_code == 2 and word in r.output, r.output


def test_without_a_filter_is_exit_2(tmp_path: Path) -> None:
    r = runner.invoke(app, ["evaluate", str(tmp_path)])
    assert r.exit_code == 2 and "bayeslog filter" in r.output


def test_a_reference_from_another_stream_is_matched_by_time(run: Path) -> None:
    _fake_filter(run, (0.1, 0.0))
    m = json.loads(runner.invoke(app, ["evaluate", str(run), "--json"]).stdout)
    assert m["association"] == "by time, within 0.01 s"


def test_the_scans_own_reference_is_paired_by_scan(tmp_path: Path) -> None:
    """A GMapping log (laser poses = reference) where three scans repeat the stamp before: a
    search by time can tell neither those scans nor their reference poses apart; the rows can."""
    from pipeline.stages.ingest import ingest

    lines = []
    stamps = [10.0 + 0.2 * j for j in range(20)]
    for j in (1, 7, 13):
        stamps[j] = stamps[j - 1]
    for j in range(20):
        ts = f"{stamps[j]:.1f}"
        lines.append(f"FLASER 2 1 2 {0.5 * j} 0 0 {0.5 * j} 0 0 {ts} h {ts}\nNEFF 10\n")
    log = tmp_path / "pairs.gfs.log"
    log.write_text("".join(lines))
    meta = ingest(log, tmp_path / "run")
    assert meta["reference_per_scan"] is True and meta["stamps"]["clock"] == "ok"
    run = tmp_path / "run"
    t = load_ingest(run).scans.t  # type: ignore[union-attr]
    ref = pq.read_table(run / "ingest" / "scans.parquet").column("ref_x").to_numpy()
    np.testing.assert_array_equal(ref, 0.5 * np.arange(20))  # row by row, not the pair's last
    x = 0.5 * np.arange(20)
    cols = {"t": t, "x": x, "y": np.full(20, 0.3), "theta": np.zeros(20)}
    (run / "filter").mkdir()
    write_table(run / "filter" / "trajectory.parquet", cols)
    m = json.loads(runner.invoke(app, ["evaluate", str(run), "--json"]).stdout)
    assert m["association"].startswith("by scan") and m["matched"] == 20 and m["unmatched"] == 0
    assert m["ate"]["rmse"] == pytest.approx(0.3, abs=1e-12) and m["ate"]["max"] == pytest.approx(0.3, abs=1e-12)
    # by time, the second pose of each pair finds its stamp taken: three poses unmatched
    from pipeline.evaluate import associate

    assert associate(t, t)[0].size == 17


def test_scan_rows_follow_the_scans_in_order() -> None:
    from pipeline.evaluate import scan_rows

    t_scan = np.array([1.0, 1.0, 2.0, 3.0, 3.0])
    ok = np.array([False, True, True, True, True])
    assert scan_rows(t_scan[ok], t_scan, ok).tolist() == [1, 2, 3, 4]  # type: ignore[union-attr]
    assert scan_rows(t_scan, t_scan).tolist() == [0, 1, 2, 3, 4]  # type: ignore[union-attr]
    assert scan_rows(np.array([2.0, 3.0]), t_scan).tolist() == [2, 3]  # type: ignore[union-attr]
    assert scan_rows(np.array([3.0, 2.0]), t_scan) is None  # out of order: not the scans
    assert scan_rows(np.array([2.5]), t_scan) is None


def test_the_reference_is_exported_as_tum_for_evo(run: Path) -> None:
    from pipeline.store import read_tum

    ref = load_ingest(run).reference
    assert ref is not None
    back = read_tum(run / "ingest" / "reference.tum")
    np.testing.assert_allclose(back.t, ref.t, atol=1e-9)
    np.testing.assert_allclose(back.xyt, ref.xyt, atol=1e-6)


def test_another_tool_s_estimate_is_scored_by_the_same_metrics(run: Path, tmp_path: Path) -> None:
    """--estimate: a TUM file at its own times (here 7 Hz, not the scans' 5 Hz), the reference moved
    by 0.15 m; scored into RUN/evaluate-amcl_pose/, the filter's RUN/evaluate/ left as it was."""
    _fake_filter(run, (0.0, 0.0))
    assert runner.invoke(app, ["evaluate", str(run)]).exit_code == 0
    before = (run / "evaluate" / "metrics.json").read_bytes()
    ref = load_ingest(run).reference
    assert ref is not None
    t = np.arange(ref.t[0], ref.t[-1], 1 / 7)
    xyt = np.column_stack([np.interp(t, ref.t, ref.xyt[:, k]) for k in range(3)])
    tum = tmp_path / "amcl_pose.tum"
    write_tum(tum, Poses(t, xyt[:, 0] + 0.15, xyt[:, 1], xyt[:, 2]))
    r = runner.invoke(app, ["evaluate", str(run), "--estimate", str(tum), "--max-diff", "0.2", "--json"])
    assert r.exit_code == 0, r.output
    m = json.loads(r.stdout)
    # pairs one to one, nearest in time (as evo associates): about one per reference pose; the
    # estimate, interpolated, differs from its pair by the robot's motion over the gap (<= 0.1 s)
    assert m["estimate"] == str(tum) and m["matched"] >= ref.t.shape[0] - 2
    assert m["matched"] + m["unmatched"] == t.shape[0]
    assert m["ate"]["median"] == pytest.approx(0.15, abs=0.06) and m["nees"] is None
    assert m["beam_agreement"]["scans"] > 100  # carried to the scans by interpolation
    assert json.loads((run / "evaluate-amcl_pose" / "metrics.json").read_text())["ate"] == m["ate"]
    assert (run / "evaluate" / "metrics.json").read_bytes() == before
    bad = tmp_path / "bad.tum"
    bad.write_text("1.0 2.0 3.0\n")
    r = runner.invoke(app, ["evaluate", str(run), "--estimate", str(bad)])
    assert r.exit_code == 2 and "bad.tum" in r.output and "Traceback" not in r.output
