"""``seaspline import waterlinked``: a Water Linked DVL's raw JSON lines as a dive, every
protocol version the live loop reads. The real lines are the A50's own, taken out of the
shared ROS 1 bags with ``rosbags`` (not this project's reader); the bag's driver messages are
the independent reference for the ranges."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from tests.shared_data import DATA

from seaspline.cli import main
from seaspline.errors import NoHeadingError, WaterLinkedFormatError
from seaspline.io.dive import read_dive
from seaspline.io.waterlinked import A50_BEAMS
from seaspline.io.waterlinked_import import import_waterlinked
from seaspline.live.sim_vehicle import EPOCH_S, velocity_line

BAG = DATA / "waterlinked" / "dvl.bag"


def _bag_lines() -> tuple[list[str], np.ndarray]:
    """The bag's /dvl/json_data lines and, per line, the driver message's ranges (/dvl/data)."""
    if not BAG.exists():
        pytest.skip(f"shared data not found: {BAG}")
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    lines, ranges = [], []
    with AnyReader([BAG], default_typestore=get_typestore(Stores.ROS1_NOETIC)) as r:
        conns = {c.topic: c for c in r.connections}
        for conn, _, raw in r.messages(connections=[conns["/dvl/json_data"]]):
            msg: Any = r.deserialize(raw, conn.msgtype)
            lines.append(msg.data)
        try:
            driver = [conns["/dvl/data"]]
        except KeyError:
            pytest.skip(f"{BAG} has no /dvl/data")
        for conn, _, raw in r.messages(connections=driver):
            m: Any = r.deserialize(raw, conn.msgtype)
            row = [math.nan] * 4
            for b in m.beams:
                if b.valid and b.distance > 0:
                    row[b.id] = b.distance
            ranges.append(row)
    return lines, np.array(ranges)


def test_the_a50s_own_lines_import_with_the_drivers_ranges(tmp_path: Path) -> None:
    lines, driver_ranges = _bag_lines()
    raw = tmp_path / "dvl.jsonl"
    raw.write_text("\n".join(lines) + "\n")
    s = import_waterlinked(raw, tmp_path / "dive", assume_heading_deg=0.0)
    d = read_dive(tmp_path / "dive")
    # Every velocity report is a sample (the DVL's clock increases), with the driver's ranges.
    assert s.pings == len(lines) == len(driver_ranges) and len(d.samples) == s.samples
    assert s.dropped_time == 0 and s.time_source == "the DVL's time_of_validity"
    np.testing.assert_allclose(d.samples.ranges_m, driver_ranges, rtol=1e-6, equal_nan=True)
    # No position_local in this stream: the velocity integrated with the assumed heading.
    assert "assumed heading" in s.position_source and d.meta.navigation == "dead_reckoned"
    assert np.isfinite(d.samples.east_m).all() and np.ptp(d.samples.east_m) > 0.1


def test_the_recorders_wrapper_and_json_v1_lines_give_the_same_ranges(tmp_path: Path) -> None:
    lines, driver_ranges = _bag_lines()
    # As `seaspline live --record` keeps them (raw/dvl.jsonl): the receive time is the clock.
    wrapped = tmp_path / "recorded.jsonl"
    wrapped.write_text(
        "".join(json.dumps({"t_receive_s": 100.0 + 0.1 * i, "line": x}) + "\n" for i, x in enumerate(lines))
    )
    a = import_waterlinked(wrapped, tmp_path / "a", assume_heading_deg=0.0)
    assert a.samples == len(lines)
    # As json_v1 firmware sends them: no type, no time stamps, no covariance; the reports'
    # own 'time' (ms since the previous) is then the clock.
    v1 = tmp_path / "v1.jsonl"
    stripped = []
    for x in lines:
        obj = json.loads(x)
        for key in ("type", "time_of_validity", "time_of_transmission", "covariance"):
            obj.pop(key, None)
        obj["format"] = "json_v1"
        stripped.append(json.dumps(obj))
    v1.write_text("\n".join(stripped) + "\n")
    b = import_waterlinked(v1, tmp_path / "b", assume_heading_deg=0.0)
    assert b.formats == ("json_v1",) and "'time'" in b.time_source and b.samples == len(lines)
    for folder in ("a", "b"):
        got = read_dive(tmp_path / folder).samples.ranges_m
        np.testing.assert_allclose(got, driver_ranges, rtol=1e-6, equal_nan=True)
    t_v1 = read_dive(tmp_path / "b").samples.t_s
    want = np.cumsum([json.loads(x)["time"] for x in lines]) * 1e-3
    np.testing.assert_allclose(t_v1, want, rtol=1e-9)


def test_position_local_is_the_navigation(tmp_path: Path) -> None:
    """A stream with the DVL's dead reckoning (v2+): positions interpolated at the pings by its
    ts (x forward at reset = north, y east, z down; yaw the heading); the beams turned by the
    stream's get_config reply, as live records it."""
    reply = {
        "type": "response",
        "response_to": "get_config",
        "success": True,
        "error_message": "",
        "result": {"speed_of_sound": 1500, "mounting_rotation_offset": 45, "range_mode": "auto"},
        "format": "json_v3",
    }
    out = [json.dumps(reply).encode() + b"\n"]
    for i in range(50):
        t = 0.2 * i
        if i % 5 == 0:  # a dead-reckoning report every second, moving north-east
            pose = {
                "type": "position_local",
                "ts": EPOCH_S + t,
                "x": 0.1 * t,
                "y": 0.05 * t,
                "z": 20.0,
                "std": 0.1,
                "roll": 1.0,
                "pitch": -2.0,
                "yaw": 30.0,
                "status": 0,
                "format": "json_v3",
            }
            out.append(json.dumps(pose).encode() + b"\n")
        out.append(velocity_line(t, [3.0, 3.1, 3.2, 3.3], 2.9))
    f = tmp_path / "v3.jsonl"
    f.write_bytes(b"".join(out))
    s = import_waterlinked(f, tmp_path / "dive")
    d = read_dive(tmp_path / "dive").samples
    inside = d.t_s <= EPOCH_S + 9.0
    assert s.dead_reckoning_reports == 10 and "position_local" in s.position_source
    np.testing.assert_allclose(d.north_m[inside], 0.1 * (d.t_s[inside] - EPOCH_S), atol=1e-6)
    np.testing.assert_allclose(d.east_m[inside], 0.05 * (d.t_s[inside] - EPOCH_S), atol=1e-6)
    assert np.allclose(d.up_m, -20.0) and np.allclose(d.heading_deg, 30.0) and np.allclose(d.pitch_deg, -2.0)
    beams = read_dive(tmp_path / "dive").meta.beams
    assert s.mounting_rotation_deg == 45.0
    assert [b.azimuth_deg for b in beams] == [(a.azimuth_deg + 45.0) % 360.0 for a in A50_BEAMS]


def test_without_navigation_or_ranges_it_says_why(tmp_path: Path) -> None:
    f = tmp_path / "v.jsonl"
    f.write_bytes(b"".join(velocity_line(0.2 * i, [3.0] * 4, 2.9) for i in range(10)))
    with pytest.raises(NoHeadingError, match="assume-heading-deg"):
        import_waterlinked(f, tmp_path / "a")
    assert main(["import", "waterlinked", str(f), "--out", str(tmp_path / "b")]) == 2
    assert not (tmp_path / "a").exists() and not (tmp_path / "b").exists()
    junk = tmp_path / "junk.jsonl"
    junk.write_text('{"speed": 1}\nnot json\n')
    with pytest.raises(WaterLinkedFormatError, match="no velocity report with a range"):
        import_waterlinked(junk, tmp_path / "c", assume_heading_deg=0.0)
    assert (
        main(["import", "waterlinked", str(f), "--out", str(tmp_path / "d"), "--assume-heading-deg", "90"])
        == 0
    )
    assert read_dive(tmp_path / "d").samples.heading_deg[0] == 90.0
