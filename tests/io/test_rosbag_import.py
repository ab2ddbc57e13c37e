"""``seaspline import rosbag``: the real Water Linked A50 recordings (both DVL topics give the
same pings and ranges, the imported dive replays), synthetic ROS 2 (sqlite3, MCAP) and ROS 1
bags written here from a simulated dive (positions, attitude and ranges come back to 1e-9,
which checks the REP-103 conversions against scipy's independent rotations), the dead
reckoning fallback, the refusal without a heading, time offsets and damaged bags."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from rosbags.highlevel import AnyReader
from rosbags.rosbag1 import Writer as Writer1
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Writer2
from scipy.spatial.transform import Rotation
from tests.shared_data import DATA

from seaspline.cli.parser import main
from seaspline.errors import NoHeadingError, RosbagError, SeasplineError
from seaspline.frames import attitude_from_ros_quaternion, ros_quaternion_from_attitude
from seaspline.io import ros_msgs as rm
from seaspline.io.dive import Dive, read_dive
from seaspline.io.rosbag_import import import_rosbag
from seaspline.io.waterlinked import VelocityReport, parse_report
from seaspline.sim.dive import SimConfig, simulate_dive

BAGS = sorted((DATA / "waterlinked").glob("*.bag"))
needs_bags = pytest.mark.skipif(
    not BAGS, reason=f"Water Linked recordings not found in {DATA / 'waterlinked'}"
)
T0_NS = 1_765_000_000 * 1_000_000_000


# --- REP-103 conversions against scipy -------------------------------------------------


def _rep103_quaternion(heading_deg: float, pitch_deg: float, roll_deg: float) -> np.ndarray:
    """REP-103 orientation (x, y, z, w) built independently: ROS yaw is counter-clockwise
    from east (90 - heading), ROS pitch about the left axis is bow down (-pitch), roll about
    forward is the same; intrinsic Z-Y-X."""
    r = Rotation.from_euler("ZYX", [90.0 - heading_deg, -pitch_deg, roll_deg], degrees=True)
    return np.asarray(r.as_quat())  # scipy's order is x, y, z, w


@pytest.mark.parametrize(
    ("heading", "pitch", "roll"), [(90.0, 0.0, 0.0), (0.0, 0.0, 0.0), (90.0, 20.0, 0.0), (237.0, -12.0, 25.0)]
)
def test_ros_quaternion_maps_to_compass_attitude(heading: float, pitch: float, roll: float) -> None:
    q = _rep103_quaternion(heading, pitch, roll)
    h, p, r = attitude_from_ros_quaternion(q)
    assert h[0] == pytest.approx(heading, abs=1e-9)
    assert p[0] == pytest.approx(pitch, abs=1e-9)
    assert r[0] == pytest.approx(roll, abs=1e-9)
    back = ros_quaternion_from_attitude([heading], [pitch], [roll])[0]
    assert abs(abs(float(np.dot(back, q))) - 1.0) < 1e-12  # same rotation (q and -q)


def test_identity_orientation_faces_east_and_positive_ros_pitch_is_bow_down() -> None:
    h, p, r = attitude_from_ros_quaternion([0.0, 0.0, 0.0, 1.0])
    assert (h[0], p[0], r[0]) == pytest.approx((90.0, 0.0, 0.0), abs=1e-12)
    s, c = np.sin(np.radians(5.0)), np.cos(np.radians(5.0))
    h, p, _ = attitude_from_ros_quaternion([0.0, s, 0.0, c])  # +10 deg about FLU y (left)
    assert (h[0], p[0]) == pytest.approx((90.0, -10.0), abs=1e-12)


# --- Bags written from a simulated dive ------------------------------------------------


@pytest.fixture(scope="module")
def sim_dive(tmp_path_factory: pytest.TempPathFactory) -> Dive:
    """A 60 s simulated dive whose attitude is replaced by one that exercises the conversion:
    heading exactly 90 deg for the first third, pitch up to +-25 deg, roll up to +-15 deg."""
    d = read_dive(
        simulate_dive(
            SimConfig(site="soquel-4", duration_s=60.0, seed=3), tmp_path_factory.mktemp("sim") / "dive"
        )
    )
    s = d.samples
    n = len(s)
    s.heading_deg[: n // 3] = 90.0
    s.pitch_deg[:] = 25.0 * np.sin(s.t_s / 7.0)
    s.roll_deg[:] = 15.0 * np.cos(s.t_s / 5.0)
    return d


def _unit_vectors(d: Dive) -> np.ndarray:
    """The dive's beams as unit vectors in the DVL frame (x forward, y starboard, z down)."""
    az = np.radians([b.azimuth_deg for b in d.meta.beams])
    tilt = np.radians([b.tilt_deg for b in d.meta.beams])
    return np.column_stack([np.sin(tilt) * np.cos(az), np.sin(tilt) * np.sin(az), np.cos(tilt)])


def _messages(
    d: Dive, store: Any, nav: str = "odometry", with_dvl_velocity: bool = False
) -> list[tuple[str, str, int, Any]]:
    """(topic, type, t_ns, message) for every sample: the DVL and the navigation."""
    s = d.samples
    unit = _unit_vectors(d)
    out = []
    for i in range(len(s)):
        t_ns = T0_NS + round(s.t_s[i] * 1e9)
        q = _rep103_quaternion(s.heading_deg[i], s.pitch_deg[i], s.roll_deg[i])
        pos = (s.east_m[i], s.north_m[i], s.up_m[i])
        out.append(
            (
                "/dvl/velocity_report",
                rm.DVL_MARINE,
                t_ns,
                rm.dvl(store, t_ns, "dvl_link", s.ranges_m[i], unit),
            )
        )
        if nav == "odometry":
            out.append(
                (
                    "/odometry/filtered",
                    rm.ODOMETRY,
                    t_ns,
                    rm.odometry(store, t_ns, "map", "base_link", pos, q),
                )
            )
        elif nav == "pose":
            out.append(("/nav/pose", rm.POSE_STAMPED, t_ns, rm.pose_stamped(store, t_ns, "map", pos, q)))
        elif nav == "posecov":
            msg = rm.pose_with_covariance_stamped(store, t_ns, "map", pos, q)
            out.append(("/usbl/pose", rm.POSE_COV_STAMPED, t_ns, msg))
    return out


def _write_ros2(path: Path, messages: list[tuple[str, str, int, Any]], plugin: StoragePlugin) -> Path:
    store = rm.typestore()
    with Writer2(path, version=9, storage_plugin=plugin) as w:
        conns: dict[str, Any] = {}
        for topic, msgtype, t_ns, msg in messages:
            if topic not in conns:
                conns[topic] = w.add_connection(topic, msgtype, typestore=store)
            w.write(conns[topic], t_ns, store.serialize_cdr(msg, msgtype))
    return path


def _write_ros1(path: Path, messages: list[tuple[str, str, int, Any]]) -> Path:
    store = rm.typestore(ros1=True)
    with Writer1(path) as w:
        conns: dict[str, Any] = {}
        for topic, msgtype, t_ns, msg in messages:
            if topic not in conns:
                conns[topic] = w.add_connection(topic, msgtype, typestore=store)
            w.write(conns[topic], t_ns, store.serialize_ros1(msg, msgtype))
    return path


def _ros1_store_messages(d: Dive, nav: str = "odometry") -> list[tuple[str, str, int, Any]]:
    store1 = rm.typestore(ros1=True)
    # ROS 1 Header has seq: rebuild the headers in the ROS 1 store.
    out = []
    for topic, msgtype, t_ns, msg in _messages(d, rm.typestore(), nav):
        stamp = store1.types["builtin_interfaces/msg/Time"](sec=t_ns // 10**9, nanosec=t_ns % 10**9)
        hdr = store1.types["std_msgs/msg/Header"](seq=0, stamp=stamp, frame_id=msg.header.frame_id)
        fields = {k: getattr(msg, k) for k in msg.__dataclass_fields__}
        fields["header"] = hdr
        out.append((topic, msgtype, t_ns, store1.types[msgtype](**fields)))
    return out


BAG_KINDS: dict[str, Callable[[Path, Dive], Path]] = {
    "ros2-sqlite3": lambda root, d: _write_ros2(
        root / "bag_sqlite", _messages(d, rm.typestore()), StoragePlugin.SQLITE3
    ),
    "ros2-mcap": lambda root, d: _write_ros2(
        root / "bag_mcap", _messages(d, rm.typestore(), "pose"), StoragePlugin.MCAP
    ),
    "ros1": lambda root, d: _write_ros1(root / "dive.bag", _ros1_store_messages(d)),
    "ros2-sqlite3-posecov": lambda root, d: _write_ros2(
        root / "bag_posecov", _messages(d, rm.typestore(), "posecov"), StoragePlugin.SQLITE3
    ),
}


@pytest.mark.parametrize("kind", list(BAG_KINDS))
def test_simulated_dive_round_trips_through_a_bag(kind: str, sim_dive: Dive, tmp_path: Path) -> None:
    bag = BAG_KINDS[kind](tmp_path, sim_dive)
    summary = import_rosbag(bag, tmp_path / "imported")
    got = read_dive(tmp_path / "imported")
    s, g = sim_dive.samples, got.samples
    assert len(g) == len(s) == summary.samples
    assert got.meta.navigation == "absolute"
    np.testing.assert_allclose(g.t_s, s.t_s - s.t_s[0], atol=1e-6)  # ns stamps on a Unix epoch
    for col in ("east_m", "north_m", "up_m", "pitch_deg", "roll_deg"):
        np.testing.assert_allclose(getattr(g, col), getattr(s, col), atol=1e-9, rtol=0, err_msg=col)
    dh = (g.heading_deg - s.heading_deg + 180.0) % 360.0 - 180.0
    assert np.max(np.abs(dh)) < 1e-9
    np.testing.assert_array_equal(np.isnan(g.ranges_m), np.isnan(s.ranges_m))
    np.testing.assert_allclose(g.ranges_m, s.ranges_m, atol=1e-9, rtol=0)
    for b, want in zip(got.meta.beams, sim_dive.meta.beams, strict=True):
        assert b.azimuth_deg == pytest.approx(want.azimuth_deg, abs=1e-9)
        assert b.tilt_deg == pytest.approx(want.tilt_deg, abs=1e-9)
    want_storage = {"ros2-mcap": "ROS 2 MCAP", "ros1": "ROS 1"}.get(kind, "ROS 2 sqlite3")
    assert summary.storage == want_storage
    assert summary.nav_topic == {"ros2-mcap": "/nav/pose", "ros2-sqlite3-posecov": "/usbl/pose"}.get(
        kind, "/odometry/filtered"
    )
    assert summary.beams_valid == tuple(int(v) for v in np.isfinite(s.ranges_m).sum(axis=0))


def test_time_offset_shifts_the_navigation(sim_dive: Dive, tmp_path: Path) -> None:
    bag = BAG_KINDS["ros2-sqlite3"](tmp_path, sim_dive)
    shift_s = 0.1  # half a ping interval: every ping now sits between two navigation samples
    import_rosbag(bag, tmp_path / "shifted", time_offsets_s={"/odometry/filtered": shift_s})
    g, s = read_dive(tmp_path / "shifted").samples, sim_dive.samples
    assert len(g) == len(s) - 1  # the first ping is now before the navigation starts
    want = np.interp(s.t_s[1:], s.t_s + shift_s, s.east_m)
    np.testing.assert_allclose(g.east_m, want, atol=1e-9)


def test_no_heading_is_refused_and_nothing_is_written(
    tmp_path: Path, sim_dive: Dive, capsys: pytest.CaptureFixture[str]
) -> None:
    store = rm.typestore()
    msgs = [m for m in _messages(sim_dive, store, nav="none")]
    bag = _write_ros2(tmp_path / "dvl_only", msgs, StoragePlugin.SQLITE3)
    with pytest.raises(NoHeadingError, match="--assume-heading-deg"):
        import_rosbag(bag, tmp_path / "out")
    assert not (tmp_path / "out").exists()
    assert main(["import", "rosbag", str(bag), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "no orientation" in err and "Traceback" not in err
    assert not (tmp_path / "out").exists()


def test_dead_reckoning_from_dvl_velocity_with_imu_attitude(tmp_path: Path) -> None:
    """No position topic: the vehicle goes forward at 0.5 m/s with REP-103's identity
    orientation (facing east), so it dead-reckons due east at 0.5 m/s."""
    store = rm.typestore()
    unit = np.array([[0.35, 0.35, 0.87], [-0.35, 0.35, 0.87], [-0.35, -0.35, 0.87], [0.35, -0.35, 0.87]])
    msgs = []
    t_s = np.arange(200) * 0.1
    for t in t_s:
        t_ns = T0_NS + round(t * 1e9)
        msgs.append(
            (
                "/dvl",
                rm.DVL_MARINE,
                t_ns,
                rm.dvl(store, t_ns, "dvl", [3.0, 3.1, np.nan, 3.2], unit, (0.5, 0.0, 0.0)),
            )
        )
        msgs.append(("/imu", rm.IMU, t_ns, rm.imu(store, t_ns, "imu", (0.0, 0.0, 0.0, 1.0))))
    bag = _write_ros2(tmp_path / "dr", msgs, StoragePlugin.MCAP)
    summary = import_rosbag(bag, tmp_path / "out")
    d = read_dive(tmp_path / "out")
    assert summary.navigation == d.meta.navigation == "dead_reckoned"
    assert "dead reckoning" in summary.position_source
    assert any("dead reckoning" in line for line in summary.lines())
    assert "dead reckoning" in d.meta.extra["source"]["position"]
    assert d.meta.extra["source"]["assumed_heading_deg"] is None  # the IMU's heading
    np.testing.assert_allclose(d.samples.east_m, 0.5 * (t_s - t_s[0]), atol=1e-6)
    np.testing.assert_allclose(d.samples.north_m, 0.0, atol=1e-9)
    np.testing.assert_allclose(d.samples.heading_deg, 90.0, atol=1e-9)
    assert np.isnan(d.samples.ranges_m[:, 2]).all() and summary.beams_valid == (200, 200, 0, 200)


@pytest.mark.parametrize("kind", list(BAG_KINDS))
def test_truncated_bag_is_one_line_exit_2_and_no_output(
    kind: str, sim_dive: Dive, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bag = BAG_KINDS[kind](tmp_path, sim_dive)
    files = [bag] if bag.is_file() else [p for p in bag.iterdir() if p.suffix in (".db3", ".mcap")]
    for f in files:
        data = f.read_bytes()
        f.write_bytes(data[: len(data) // 2])
    with pytest.raises(RosbagError):
        import_rosbag(bag, tmp_path / "out")
    assert main(["import", "rosbag", str(bag), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "cannot read the bag" in err and "Traceback" not in err, err
    assert not (tmp_path / "out").exists()
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".out")]


def test_wrong_topic_names_are_errors(sim_dive: Dive, tmp_path: Path) -> None:
    bag = BAG_KINDS["ros2-sqlite3"](tmp_path, sim_dive)
    with pytest.raises(RosbagError, match="no such topic"):
        import_rosbag(bag, tmp_path / "out", dvl_topic="/nope")
    with pytest.raises(RosbagError, match="not a DVL type"):
        import_rosbag(bag, tmp_path / "out", dvl_topic="/odometry/filtered")
    with pytest.raises(RosbagError, match="no such topic"):
        import_rosbag(bag, tmp_path / "out", time_offsets_s={"/nope": 1.0})


# --- The real Water Linked recordings ---------------------------------------------------


def _json_velocity_reports(bag: Path) -> list[VelocityReport]:
    with AnyReader([bag]) as r:
        cons = [c for c in r.connections if c.topic == "/dvl/json_data"]
        msgs: list[Any] = [r.deserialize(raw, c.msgtype) for c, _, raw in r.messages(connections=cons)]
    reports = [parse_report(m.data) for m in msgs]
    return [x for x in reports if isinstance(x, VelocityReport)]


@needs_bags
@pytest.mark.parametrize("bag", BAGS, ids=lambda p: p.name)
def test_real_bag_both_dvl_topics_give_the_json_ranges(bag: Path, tmp_path: Path) -> None:
    reports = _json_velocity_reports(bag)
    raw = import_rosbag(bag, tmp_path / "json", dvl_topic="/dvl/json_data", assume_heading_deg=0.0)
    driver = import_rosbag(bag, tmp_path / "driver", assume_heading_deg=0.0)
    assert driver.dvl_topic == "/dvl/data"  # auto-detected: the typed message first
    assert raw.navigation == "dead_reckoned" and "assumed" in raw.heading_source
    j, d = read_dive(tmp_path / "json").samples, read_dive(tmp_path / "driver").samples
    # Every JSON velocity report is a sample, with its ranges exactly.
    assert len(j) == len(reports) == raw.samples
    np.testing.assert_array_equal(j.ranges_m, np.array([r.ranges_m for r in reports]))
    # The driver's messages are the same pings, in order (a recording may miss one).
    assert len(j) - 1 <= len(d) <= len(j)
    i = 0
    for row in d.ranges_m:
        while not np.array_equal(j.ranges_m[i], row, equal_nan=True):
            i += 1
            assert i - len(d) < 2, "driver message with no matching JSON report"
        i += 1


@needs_bags
def test_real_bag_definition_matches_the_shipped_msg() -> None:
    with AnyReader([BAGS[0]]) as r:
        conn = next(c for c in r.connections if c.msgtype == rm.DVL_WATERLINKED_ROS1)
    _, md5 = rm.typestore(ros1=True).generate_msgdef(rm.DVL_WATERLINKED_ROS1)
    assert md5 == conn.digest


@needs_bags
def test_real_bag_imported_dive_replays(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from seaspline.replay.config import RunConfig
    from seaspline.replay.pipeline import run_dive
    from seaspline.replay.results import write_result

    bag = DATA / "waterlinked" / "dvl.bag"
    assert (
        main(["import", "rosbag", str(bag), "--out", str(tmp_path / "dive"), "--assume-heading-deg", "0"])
        == 0
    )
    out = capsys.readouterr().out
    assert "dead reckoning" in out and "/dvl/data" in out
    meta = json.loads((tmp_path / "dive" / "dive.json").read_text())
    assert meta["navigation"] == "dead_reckoned" and meta["source"]["dvl_topic"] == "/dvl/data"
    dive = read_dive(tmp_path / "dive")
    metrics = write_result(tmp_path / "result", dive, run_dive(dive, RunConfig(init="online")))
    assert metrics["samples"] == len(dive.samples)
    assert metrics["filter"]["commands_valid"] > len(dive.samples) // 2


# --- Water Linked ROS 2 driver, JSON in a ROS 2 bag, IMU preference, options ------------


def test_waterlinked_ros2_driver_vectors_are_replaced_by_the_a50_geometry(tmp_path: Path) -> None:
    from seaspline.io.rosbag_import import WL_ROS2_UNIT_VECTORS
    from seaspline.io.waterlinked import A50_BEAMS

    store = rm.typestore()
    msgs = []
    for i in range(20):
        t_ns = T0_NS + i * 100_000_000
        ranges = [1.0, np.nan, 1.2, 1.3]
        msgs.append(
            (
                "/dvl/velocity_report",
                rm.DVL_MARINE,
                t_ns,
                rm.dvl(store, t_ns, "dvl", ranges, WL_ROS2_UNIT_VECTORS),
            )
        )
        msgs.append(("/imu", rm.IMU, t_ns, rm.imu(store, t_ns, "imu", (0.0, 0.0, 0.0, 1.0))))
    summary = import_rosbag(_write_ros2(tmp_path / "wl2", msgs, StoragePlugin.SQLITE3), tmp_path / "out")
    d = read_dive(tmp_path / "out")
    assert d.meta.beams == A50_BEAMS
    assert "replaced" in summary.beam_source and "replaced" in d.meta.extra["source"]["beams"]
    assert np.isnan(d.samples.ranges_m[:, 1]).all()  # -1 ("not decoded") is no range


def _string(store: Any, text: str) -> Any:
    return store.types["std_msgs/msg/String"](data=text)


def test_json_in_a_ros2_bag_is_detected_and_other_strings_are_not(tmp_path: Path) -> None:
    store = rm.typestore()
    line = json.dumps(
        {
            "type": "velocity",
            "vx": 0.1,
            "vy": 0.0,
            "vz": 0.0,
            "fom": 0.01,
            "altitude": 2.0,
            "velocity_valid": True,
            "status": 0,
            "format": "json_v3",
            "transducers": [
                {
                    "id": k,
                    "velocity": 0.0,
                    "distance": 2.0 + 0.1 * k,
                    "rssi": -30,
                    "nsd": -90,
                    "beam_valid": True,
                }
                for k in range(4)
            ],
        }
    )
    msgs = []
    for i in range(30):
        t_ns = T0_NS + i * 200_000_000
        msgs.append(("/chatter", "std_msgs/msg/String", t_ns, _string(store, "hello")))
        msgs.append(("/dvl/json", "std_msgs/msg/String", t_ns, _string(store, line)))
    bag = _write_ros2(tmp_path / "json", msgs, StoragePlugin.MCAP)
    summary = import_rosbag(bag, tmp_path / "out", assume_heading_deg=90.0)
    assert summary.dvl_topic == "/dvl/json"
    d = read_dive(tmp_path / "out")
    assert d.meta.extra["source"]["assumed_heading_deg"] == 90.0
    np.testing.assert_allclose(d.samples.ranges_m, np.tile([2.0, 2.1, 2.2, 2.3], (30, 1)))
    # Heading 90 (east), forward 0.1 m/s: due east.
    np.testing.assert_allclose(d.samples.east_m, 0.1 * d.samples.t_s, atol=1e-6)
    np.testing.assert_allclose(d.samples.north_m, 0.0, atol=1e-9)
    with pytest.raises(SeasplineError, match="not JSON"):
        import_rosbag(bag, tmp_path / "out2", dvl_topic="/chatter", assume_heading_deg=0.0)


def test_imu_attitude_is_preferred_over_the_pose_orientation(sim_dive: Dive, tmp_path: Path) -> None:
    store = rm.typestore()
    msgs = _messages(sim_dive, store, nav="odometry")
    s = sim_dive.samples
    for i in range(len(s)):
        t_ns = T0_NS + round(s.t_s[i] * 1e9)
        msgs.append(("/imu", rm.IMU, t_ns, rm.imu(store, t_ns, "imu", _rep103_quaternion(10.0, 1.0, 2.0))))
    summary = import_rosbag(_write_ros2(tmp_path / "imu", msgs, StoragePlugin.SQLITE3), tmp_path / "out")
    g = read_dive(tmp_path / "out").samples
    assert summary.imu_topic == "/imu" and summary.heading_source.startswith("/imu")
    np.testing.assert_allclose(g.heading_deg, 10.0, atol=1e-9)
    np.testing.assert_allclose(g.east_m, s.east_m, atol=1e-9)  # the position is still the odometry's


@pytest.mark.parametrize("bad", ["/dvl", "/dvl=abc", "=1.0", "/dvl=inf"])
def test_bad_time_offset_option_is_exit_2(
    bad: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["import", "rosbag", str(tmp_path), "--out", str(tmp_path / "o"), "--time-offset", bad]) == 2
    assert "--time-offset" in capsys.readouterr().err


def test_rosbag_options_are_refused_for_pd0(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert (
        main(["import", "pd0", str(tmp_path / "x.pd0"), "--out", str(tmp_path / "o"), "--dvl-topic", "/d"])
        == 2
    )
    assert "rosbag options" in capsys.readouterr().err


def test_bag_garbled_in_the_middle_is_a_rosbag_error(sim_dive: Dive, tmp_path: Path) -> None:
    bag = BAG_KINDS["ros1"](tmp_path, sim_dive)
    data = bytearray(bag.read_bytes())
    start, length = len(data) // 3, len(data) // 5
    data[start : start + length] = np.random.default_rng(7).integers(0, 256, length, dtype=np.uint8).tobytes()
    bag.write_bytes(bytes(data))
    with pytest.raises(RosbagError):
        import_rosbag(bag, tmp_path / "out")
    assert not (tmp_path / "out").exists()
