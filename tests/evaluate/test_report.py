"""``bayeslog report``: the runs' metrics in one table."""

from __future__ import annotations

import json
from pathlib import Path

import pandas as pd
from typer.testing import CliRunner

from cli.main import app

runner = CliRunner()


def _metrics(run: Path, **m: object) -> Path:
    (run / "evaluate").mkdir(parents=True)
    (run / "evaluate" / "metrics.json").write_text(json.dumps({"stage": "evaluate", "poses": 10, **m}))
    return run


def test_table_json_and_csv(tmp_path: Path) -> None:
    a = _metrics(tmp_path / "a", reference="r", ate={"rmse": 0.125, "max": 0.5, "heading_rmse_deg": 1.5},
                 convergence={"converged": True, "time_to_converge_s": 2.0, "fraction_converged": 0.75})
    b = _metrics(tmp_path / "b", reference=None, beam_agreement={"share": 0.875})
    (tmp_path / "c").mkdir()
    r = runner.invoke(app, ["report", str(a), str(b), str(tmp_path / "c"), "--json", "--csv", str(tmp_path / "t.csv")])
    assert r.exit_code == 0, r.output
    rows = json.loads(r.stdout)
    assert [row["run"] for row in rows] == [str(a), str(b)]
    assert rows[0]["ate_rmse_m"] == 0.125 and rows[0]["converged"] is True and rows[0]["beam_agreement"] is None
    assert rows[1]["ate_rmse_m"] is None and rows[1]["beam_agreement"] == 0.875
    assert "skipped 1 run(s)" in r.stderr and str(tmp_path / "c") in r.stderr
    df = pd.read_csv(tmp_path / "t.csv")
    assert df.shape[0] == 2 and df.loc[0, "fraction_converged"] == 0.75
    text = runner.invoke(app, ["report", str(a), str(b)]).stdout.splitlines()
    assert len(text) == 3 and text[1].split()[:3] == [str(a), "10", "0.125"] and "yes" in text[1]


def test_no_metrics_or_bad_metrics_is_exit_2(tmp_path: Path) -> None:
    (tmp_path / "empty").mkdir()
    r = runner.invoke(app, ["report", str(tmp_path / "empty")])
    assert r.exit_code == 2 and "bayeslog evaluate" in r.output
    bad = tmp_path / "bad" / "evaluate"
    bad.mkdir(parents=True)
    (bad / "metrics.json").write_text("{not json")
    r = runner.invoke(app, ["report", str(tmp_path / "bad")])
    assert r.exit_code == 2 and str(bad / "metrics.json") in r.output and "Traceback" not in r.output
