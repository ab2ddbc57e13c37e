"""``seaspline batch summary``: one row per (dive, settings) with the flattened metrics, as CSV
and Parquet, and the sweep-plot page."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pyarrow.parquet as pq

from seaspline.batch.archive import find_dives
from seaspline.batch.summary import flatten, write_summary
from seaspline.batch.tasks import TaskSpec, run_task


def test_flatten() -> None:
    assert flatten({"a": {"b": [1, 2], "c": None}, "d": "x"}) == {
        "a.b.0": 1,
        "a.b.1": 2,
        "a.c": None,
        "d": "x",
    }


def test_summary_table_and_page(archive6: Path, tmp_path: Path) -> None:
    out = tmp_path / "batch"
    dive = find_dives(archive6)[0]
    for value in ("2", "16"):  # 16 sorts after 2 by value, not before it as text
        spec = TaskSpec(dive, (f"sigma_z_m={value}",), out / dive.name / f"sigma_z_m={value}", out)
        assert run_task(spec).status == "done"
    (out / dive.name / ".sigma_z_m=9.abc.tmp").mkdir()  # an unfinished write: not a row
    lines = write_summary(out, tmp_path / "t.csv")
    assert lines[0].startswith(f"{tmp_path / 't.csv'}: 2 rows")
    rows = list(csv.DictReader((tmp_path / "t.csv").open()))
    assert [r["settings"] for r in rows] == ["sigma_z_m=2", "sigma_z_m=16"]
    assert [float(r["set.sigma_z_m"]) for r in rows] == [2.0, 16.0]
    metrics = json.loads((out / dive.name / "sigma_z_m=16" / "metrics.json").read_text())
    key = "smoothness.spline.p95_change_5s_deg"
    assert float(rows[1][key]) == metrics["smoothness"]["spline"]["p95_change_5s_deg"]
    assert float(rows[1]["filter.final_bias_m.2"]) == metrics["filter"]["final_bias_m"][2]
    page = (tmp_path / "t.csv.html").read_text()
    assert "vs sigma_z_m" in page and "plotly" in page.lower()
    write_summary(out, tmp_path / "t.parquet")
    # Each table has its own page: the .parquet's does not replace the .csv's.
    assert (tmp_path / "t.parquet.html").is_file() and (tmp_path / "t.csv.html").read_text() == page
    table = pq.read_table(tmp_path / "t.parquet").to_pylist()
    assert [r[key] for r in table] == [float(r[key]) for r in rows]
