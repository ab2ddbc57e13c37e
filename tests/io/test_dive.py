"""Dive folder round trip and validation errors (file, line, column named)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from numpy.typing import NDArray

from seaspline.errors import DiveFormatError
from seaspline.io.dive import DiveMeta, Samples, read_dive, write_dive


def small_dive(tmp_path: Path, n: int = 20, segment: NDArray[np.int64] | None = None) -> Path:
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
        segment=segment,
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
    assert dive.samples.segment is None and dive.meta.navigation is None
    np.testing.assert_array_equal(dive.samples.segment_ids, np.zeros(20, dtype=np.int64))
    assert (d / "samples.csv").read_text() == (again / "samples.csv").read_text()
    assert "segment" not in (d / "samples.csv").read_text().splitlines()[0]
    assert "navigation" not in json.loads((d / "dive.json").read_text())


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


def test_time_not_increasing_and_nan_pose_are_read_as_data_faults(tmp_path: Path) -> None:
    # The replay's input screen drops and counts them (tests/replay/test_screen.py).
    d = small_dive(tmp_path)
    edit_csv(d, 6, "t_s", "0.1")
    edit_csv(d, 4, "north_m", "nan")
    edit_csv(d, 5, "pitch_deg", "")
    s = read_dive(d).samples
    assert s.t_s[4] == 0.1 and math.isnan(s.north_m[2]) and math.isnan(s.pitch_deg[3])


def test_infinite_position_missing_time_and_bad_number(tmp_path: Path) -> None:
    d = small_dive(tmp_path)
    edit_csv(d, 4, "north_m", "inf")
    with pytest.raises(DiveFormatError, match=r"samples.csv:4 column 'north_m': must be finite"):
        read_dive(d)
    d = small_dive(tmp_path / "t")
    edit_csv(d, 4, "t_s", "nan")
    with pytest.raises(DiveFormatError, match=r"samples.csv:4 column 't_s': must be finite"):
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
    with pytest.raises(DiveFormatError, match="not a dive folder: no such file or folder"):
        read_dive(tmp_path / "nowhere")
    (tmp_path / "log.pd0").write_bytes(b"\x7f\x7f")
    with pytest.raises(DiveFormatError, match=r"but a file; .* seaspline import pd0\|rosbag"):
        read_dive(tmp_path / "log.pd0")
    (tmp_path / "empty").mkdir()
    with pytest.raises(DiveFormatError, match=r"dive.json: missing \(a dive folder needs dive.json"):
        read_dive(tmp_path / "empty")


SEGMENTS = np.array([0] * 7 + [1] * 5 + [3] * 8, dtype=np.int64)


def test_segment_column_round_trip(tmp_path: Path) -> None:
    d = small_dive(tmp_path, segment=SEGMENTS)
    header = (d / "samples.csv").read_text().splitlines()[0].split(",")
    assert header[-1] == "segment"
    rows = (d / "samples.csv").read_text().splitlines()[1:]
    assert [r.split(",")[-1] for r in rows] == [str(v) for v in SEGMENTS]  # written as integers
    dive = read_dive(d)
    assert dive.samples.segment is not None and dive.samples.segment.dtype == np.int64
    np.testing.assert_array_equal(dive.samples.segment, SEGMENTS)
    np.testing.assert_array_equal(dive.samples.segment_ids, SEGMENTS)
    again = write_dive(tmp_path / "again", dive.meta, dive.samples)
    assert (d / "samples.csv").read_text() == (again / "samples.csv").read_text()


def test_segment_column_accepts_integral_floats_and_a_start_above_zero(tmp_path: Path) -> None:
    d = small_dive(tmp_path, segment=SEGMENTS + 2)
    edit_csv(d, 2, "segment", "2.0")
    edit_csv(d, 21, "segment", " 5 ")
    seg = read_dive(d).samples.segment_ids
    assert seg[0] == 2 and seg[-1] == 5 and seg.dtype == np.int64


@pytest.mark.parametrize(
    ("line", "value", "message"),
    [
        (5, "1.5", r"samples.csv:5 column 'segment': must be an integer >= 0, got '1.5'"),
        (6, "nan", r"samples.csv:6 column 'segment': must be an integer >= 0, got 'nan'"),
        (7, "", r"samples.csv:7 column 'segment': must be an integer >= 0, got ''"),
        (3, "-1", r"samples.csv:3 column 'segment': must be an integer >= 0, got '-1'"),
        (4, "one", r"samples.csv:4 column 'segment': must be an integer >= 0, got 'one'"),
        (4, "inf", r"samples.csv:4 column 'segment': must be an integer >= 0, got 'inf'"),
        # Lines 9-13 hold segment 1 and lines 14-21 segment 3.
        (10, "0", r"samples.csv:10 column 'segment': segment must not decrease: 0 after 1"),
        (14, "4", r"samples.csv:15 column 'segment': segment must not decrease: 3 after 4"),
        (20, "2", r"samples.csv:20 column 'segment': segment must not decrease: 2 after 3"),
    ],
)
def test_bad_segment_values(tmp_path: Path, line: int, value: str, message: str) -> None:
    d = small_dive(tmp_path, segment=SEGMENTS)
    read_dive(d)  # valid before the edit
    edit_csv(d, line, "segment", value)
    with pytest.raises(DiveFormatError, match=message):
        read_dive(d)


def test_write_rejects_bad_segments(tmp_path: Path) -> None:
    with pytest.raises(DiveFormatError, match="non-decreasing"):
        small_dive(tmp_path, segment=SEGMENTS[::-1].copy())
    with pytest.raises(DiveFormatError, match="must be 20 integers"):
        small_dive(tmp_path, segment=SEGMENTS[:5])


def test_navigation_key_round_trip_and_validation(tmp_path: Path) -> None:
    d = small_dive(tmp_path)
    dive = read_dive(d)
    for nav in ("absolute", "dead_reckoned"):
        dive.meta.navigation = nav
        again = write_dive(tmp_path / nav, dive.meta, dive.samples)
        assert json.loads((again / "dive.json").read_text())["navigation"] == nav
        back = read_dive(again).meta
        assert back.navigation == nav and back.extra == {"operator": "test"}
    raw = json.loads((d / "dive.json").read_text())
    raw["navigation"] = "usbl"
    (d / "dive.json").write_text(json.dumps(raw))
    with pytest.raises(
        DiveFormatError, match=r"dive.json: navigation must be one of absolute, dead_reckoned"
    ):
        read_dive(d)


def test_a_cut_last_row_is_dropped_with_a_warning(tmp_path: Path) -> None:
    from seaspline.io.dive import CutRowWarning

    d = small_dive(tmp_path, n=5)
    text = (d / "samples.csv").read_text()
    (d / "samples.csv").write_text(text + "123.0,1.0,2")  # a crash mid-row: no final newline
    with pytest.warns(CutRowWarning, match="cut short"):
        dive = read_dive(d)
    assert len(dive.samples) == 5
    # The same short row followed by a newline is damage, not a cut: an error.
    (d / "samples.csv").write_text(text + "123.0,1.0,2\n")
    with pytest.raises(DiveFormatError, match="truncated"):
        read_dive(d)


def test_beam_geometry_and_world_hits_are_the_per_ping_rotation(tmp_path: Path) -> None:
    from seaspline.frames import body_to_world, world_hits_m

    path = small_dive(tmp_path)
    meta = json.loads((path / "dive.json").read_text())
    meta.setdefault("dvl", {})["offset_body_m"] = [0.4, -0.2, 0.3]
    (path / "dive.json").write_text(json.dumps(meta))
    dive = read_dive(path)
    s = dive.samples
    body, dvl_pos, dirs = dive.beam_geometry()
    hits = world_hits_m(dvl_pos, s.ranges_m, dirs)
    assert hits.shape == (len(s), 4, 3)
    for i in range(len(s)):
        rot = body_to_world(s.heading_deg[i], s.pitch_deg[i], s.roll_deg[i])[0]
        origin = s.position_m[i] + rot @ np.array([0.4, -0.2, 0.3])
        np.testing.assert_allclose(dvl_pos[i], origin, atol=1e-12)
        for k in range(4):
            want = origin + s.ranges_m[i, k] * (rot @ body[k])
            np.testing.assert_allclose(hits[i, k], want, atol=1e-9)
        # One ping alone gives the same hits.
        np.testing.assert_array_equal(world_hits_m(dvl_pos[i], s.ranges_m[i], dirs[i]), hits[i])
    assert np.isnan(hits[3, 1]).all() and np.isfinite(hits[3, 0]).all()
    # The dive's first beam (azimuth 45 deg, forward-starboard; 30 deg off vertical) in the body
    # frame (forward, starboard, down), and, level and facing north, north-east and down in ENU
    # (starboard is east, down is -up).
    np.testing.assert_allclose(
        body[0], [0.5 * math.sqrt(0.5), 0.5 * math.sqrt(0.5), math.sqrt(3) / 2], atol=1e-12
    )
    level = body_to_world(0.0, 0.0, 0.0)[0]
    np.testing.assert_allclose(
        level @ body[0], [0.5 * math.sqrt(0.5), 0.5 * math.sqrt(0.5), -math.sqrt(3) / 2], atol=1e-12
    )
