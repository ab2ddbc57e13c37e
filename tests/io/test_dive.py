"""Dive folder round trip and validation errors (file, line, column named)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from seaspline.errors import DiveFormatError
from seaspline.io.dive import DiveMeta, Samples, read_dive, write_dive


def small_dive(tmp_path: Path, n: int = 20) -> Path:
    rng = np.random.default_rng(0)
    t = np.arange(n, dtype=np.float64) * 0.2
    ranges = rng.uniform(2, 5, (n, 4))
    ranges[3, 1] = np.nan
    s = Samples(
        t,
        rng.normal(size=n) * 1e3,
        rng.normal(size=n),
        -50 + rng.normal(size=n),
        rng.uniform(0, 360, n),
        rng.normal(size=n),
        rng.normal(size=n),
        ranges,
        altitude_m=rng.uniform(2, 4, n),
    )
    meta = DiveMeta(
        site="unit",
        rate_hz=5.0,
        crs="EPSG:32610",
        site_box_m=(0.0, 0.0, 10.0, 10.0),
        extra={"operator": "test"},
    )
    return write_dive(tmp_path / "dive", meta, s)


def test_round_trip_is_exact(tmp_path: Path) -> None:
    d = small_dive(tmp_path)
    dive = read_dive(d)
    again = write_dive(tmp_path / "again", dive.meta, dive.samples)
    dive2 = read_dive(again)
    assert dive2.meta == dive.meta
    for name in ("t_s", "east_m", "north_m", "up_m", "heading_deg", "pitch_deg", "roll_deg", "altitude_m"):
        np.testing.assert_array_equal(getattr(dive2.samples, name), getattr(dive.samples, name))
    np.testing.assert_array_equal(dive2.samples.ranges_m, dive.samples.ranges_m)
    assert np.isnan(dive.samples.ranges_m[3, 1])
    assert dive.meta.extra == {"operator": "test"}
    assert dive.samples.pilot_heading_deg is None
    assert (d / "samples.csv").read_text() == (again / "samples.csv").read_text()


def edit_csv(d: Path, line: int, col: str, value: str) -> None:
    rows = (d / "samples.csv").read_text().splitlines()
    header = rows[0].split(",")
    cells = rows[line - 1].split(",")
    cells[header.index(col)] = value
    rows[line - 1] = ",".join(cells)
    (d / "samples.csv").write_text("\n".join(rows) + "\n")


def test_missing_column(tmp_path: Path) -> None:
    d = small_dive(tmp_path)
    text = (d / "samples.csv").read_text().replace("range3_m", "range_three")
    (d / "samples.csv").write_text(text)
    with pytest.raises(DiveFormatError, match=r"samples.csv:1 column 'range3_m': missing column"):
        read_dive(d)


def test_time_not_increasing(tmp_path: Path) -> None:
    d = small_dive(tmp_path)
    edit_csv(d, 6, "t_s", "0.1")
    with pytest.raises(
        DiveFormatError, match=r"samples.csv:6 column 't_s': time must increase: 0.1 after 0.6"
    ):
        read_dive(d)


def test_nan_position_and_bad_number(tmp_path: Path) -> None:
    d = small_dive(tmp_path)
    edit_csv(d, 4, "north_m", "nan")
    with pytest.raises(DiveFormatError, match=r"samples.csv:4 column 'north_m': must be finite"):
        read_dive(d)
    d = small_dive(tmp_path / "b")
    edit_csv(d, 7, "range2_m", "12,5")
    with pytest.raises(DiveFormatError, match=r"samples.csv:7: expected 12 fields, got 13"):
        read_dive(d)
    d = small_dive(tmp_path / "c")
    edit_csv(d, 7, "range2_m", "abc")
    with pytest.raises(DiveFormatError, match=r"samples.csv:7 column 'range2_m': not a number: 'abc'"):
        read_dive(d)


def test_bad_beams_and_format(tmp_path: Path) -> None:
    d = small_dive(tmp_path)
    meta = json.loads((d / "dive.json").read_text())
    meta["dvl"]["beams"] = [{"azimuth_deg": 45.0}]
    (d / "dive.json").write_text(json.dumps(meta))
    with pytest.raises(DiveFormatError, match=r"dvl\.beams must list at least 3 beams"):
        read_dive(d)
    meta["dvl"]["beams"] = [{"azimuth_deg": 45.0, "tilt_deg": 30}] * 3 + [{"azimuth_deg": 1.0}]
    (d / "dive.json").write_text(json.dumps(meta))
    with pytest.raises(DiveFormatError, match=r"dvl.beams\[3\] needs azimuth_deg and tilt_deg"):
        read_dive(d)
    meta["format"] = "seaspline-dive/9"
    (d / "dive.json").write_text(json.dumps(meta))
    with pytest.raises(DiveFormatError, match="unknown format 'seaspline-dive/9'"):
        read_dive(d)
    with pytest.raises(DiveFormatError, match="not a dive folder"):
        read_dive(tmp_path / "nowhere")
