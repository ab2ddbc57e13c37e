"""``python -m benches targets``: the misses it marks are the targets of docs/results.md, it
draws a PNG, and a result without truth is refused by name."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from benches.targets import draw, main, misses_2m, misses_10m, read_targets


def _result(
    root: Path, name: str, spline: tuple[float, float], dvl_2m: float, pilot: tuple[float, float]
) -> Path:
    out = root / name
    out.mkdir()
    perp = {
        "within_2m": {
            "spline": {"median": spline[0]},
            "dvl": {"median": dvl_2m},
            "pilot": {"median": pilot[0]},
        },
        "within_10m": {"spline": {"median": spline[1]}, "pilot": {"median": pilot[1]}},
    }
    bounds = {"at_survey_heading_2m": {"median": 0.5}}
    (out / "metrics.json").write_text(
        json.dumps({"truth": {"perpendicularity_deg": perp, "bounds_deg": bounds}})
    )
    return out


def test_misses_are_the_targets_and_the_figure_is_written(tmp_path: Path) -> None:
    # 2 m: above min(DVL-local, pilot) misses, even when below the other; 10 m: above the pilot.
    hit = read_targets(_result(tmp_path, "hit", (1.0, 0.5), 1.2, (1.5, 0.6)))
    low_dvl = read_targets(_result(tmp_path, "low-dvl", (1.0, 0.7), 0.9, (1.5, 0.6)))
    low_pilot = read_targets(_result(tmp_path, "low-pilot", (1.0, 0.5), 1.5, (0.9, 0.6)))
    assert not misses_2m(hit) and not misses_10m(hit)
    assert misses_2m(low_dvl) and misses_10m(low_dvl)
    assert misses_2m(low_pilot) and not misses_10m(low_pilot)
    # 10 m: above its own prior (the DEM's 10 m plane) misses too; without a DEM no prior rule.
    worse = _result(tmp_path, "worse-than-prior", (1.0, 0.5), 1.2, (1.5, 0.6))
    m = json.loads((worse / "metrics.json").read_text())
    m["truth"]["perpendicularity_deg"]["within_10m"]["dem_plane_10m"] = {"median": 0.4}
    (worse / "metrics.json").write_text(json.dumps(m))
    below_prior = read_targets(worse)
    assert below_prior.prior_10m_deg == 0.4 and misses_10m(below_prior) and not misses_2m(below_prior)
    png = tmp_path / "fig.png"
    draw([hit, low_dvl, low_pilot], png)
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_a_result_without_truth_is_refused(tmp_path: Path) -> None:
    (tmp_path / "log").mkdir()
    (tmp_path / "log" / "metrics.json").write_text(json.dumps({"filter": {}}))
    with pytest.raises(SystemExit, match="no truth"):
        main([str(tmp_path / "log"), "--out", str(tmp_path / "f.png")])
