"""The Water Linked DVL protocol and reader against the real A50 recordings in
shared/data/waterlinked (raw TCP JSON lines in ``/dvl/json_data``, read with rosbags):
every line parses, its ranges equal the ROS driver's ``/dvl/data`` message of the same
report, the beam geometry is the one the data imply, and served byte for byte by a
loopback TCP server that splits lines across reads, cuts one and drops the connection, the
reader yields exactly the reports of parsing the lines directly, less the cut one."""

from __future__ import annotations

import contextlib
import itertools
import json
import math
import socket
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from tests.shared_data import DATA

from seaspline.errors import WaterLinkedFormatError
from seaspline.frames import beam_vectors_body
from seaspline.io.waterlinked import (
    A50_BEAMS,
    DeadReckoningReport,
    VelocityReport,
    parse_report,
)
from seaspline.live.dvl_reader import Received, WaterLinkedReader

BAGS = sorted((DATA / "waterlinked").glob("*.bag"))
needs_bags = pytest.mark.skipif(
    not BAGS, reason=f"Water Linked recordings not found in {DATA / 'waterlinked'}"
)


def _topic(bag: Path, topic: str) -> list[object]:
    from rosbags.highlevel import AnyReader

    with AnyReader([bag]) as r:
        cons = [c for c in r.connections if c.topic == topic]
        return [r.deserialize(raw, c.msgtype) for c, _, raw in r.messages(connections=cons)]


def _json_lines(bag: Path) -> list[bytes]:
    return [m.data.encode() for m in _topic(bag, "/dvl/json_data")]  # type: ignore[attr-defined]


@needs_bags
@pytest.mark.parametrize("bag", BAGS, ids=lambda p: p.name)
def test_every_line_parses_and_matches_the_ros_driver(bag: Path) -> None:
    reports = [parse_report(line) for line in _json_lines(bag)]
    assert reports and all(isinstance(r, VelocityReport) and r.format == "json_v3" for r in reports)

    # The same report on both topics: same time since the previous one and same velocity.
    def key(t: float, vx: float) -> tuple[float, float]:
        return (round(t, 5), round(vx, 7))

    by_key = {key(r.time_ms, r.vx_m_s): r for r in reports if isinstance(r, VelocityReport)}
    matched = 0
    for msg in _topic(bag, "/dvl/data"):
        r = by_key.get(key(msg.time, msg.velocity.x))  # type: ignore[attr-defined]
        if r is None:
            continue
        matched += 1
        driver = np.array([b.distance if b.valid and b.distance > 0 else np.nan for b in msg.beams])  # type: ignore[attr-defined]
        np.testing.assert_array_equal(r.ranges_m, driver)
        assert r.velocity_valid == msg.velocity_valid  # type: ignore[attr-defined]
    assert matched >= len(reports) - 1


@needs_bags
def test_beam_geometry_is_what_the_recordings_imply() -> None:
    # Each transducer's velocity is the DVL velocity along its beam: regress to find the beam.
    v, b = [], []
    for bag in BAGS:
        for r in map(parse_report, _json_lines(bag)):
            if isinstance(r, VelocityReport) and r.velocity_valid and r.beam_valid.all():
                v.append([r.vx_m_s, r.vy_m_s, r.vz_m_s])
                b.append(r.beam_velocity_m_s)
    fitted = np.linalg.lstsq(np.asarray(v), np.asarray(b), rcond=None)[0].T  # (4, 3)
    fitted /= np.linalg.norm(fitted, axis=1)[:, None]
    nominal = beam_vectors_body([x.azimuth_deg for x in A50_BEAMS], [x.tilt_deg for x in A50_BEAMS])
    angles = np.degrees(np.arccos(np.clip(np.sum(fitted * nominal, axis=1), -1, 1)))
    assert (angles < 3.0).all(), angles


def test_versions_garbage_and_dead_reckoning() -> None:
    v1 = {
        "type": "velocity",
        "vx": 0.1,
        "vy": 0.0,
        "vz": 0.0,
        "fom": 0.002,
        "altitude": 3.0,
        "velocity_valid": True,
        "status": 0,
        "transducers": [
            {"id": i, "velocity": 0.0, "distance": d, "rssi": -30.0, "nsd": -90.0, "beam_valid": ok}
            for i, (d, ok) in enumerate([(3.2, True), (-1.0, False), (3.3, True), (3.1, False)])
        ],
    }
    r = parse_report(json.dumps(v1))
    assert isinstance(r, VelocityReport) and r.covariance is None and r.time_of_validity_us is None
    np.testing.assert_array_equal(r.ranges_m, [3.2, np.nan, 3.3, np.nan])
    assert r.valid_beams == 2 and r.format == "json_v1"
    dr = parse_report(
        '{"type":"position_local","ts":1.5,"x":1,"y":2,"z":3,"std":0.1,"roll":0,"pitch":1,"yaw":90,'
        '"status":0,"format":"json_v3.2"}'
    )
    assert isinstance(dr, DeadReckoningReport) and dr.yaw_deg == 90.0
    for bad in (b"not json", b"[1,2]", b'{"type":"velocity"}', b'{"type":"nope"}', b"\xff\xfe"):
        with pytest.raises(WaterLinkedFormatError):
            parse_report(bad)
    broken = dict(v1, transducers=v1["transducers"][:3])  # type: ignore[index]
    with pytest.raises(WaterLinkedFormatError, match="transducers"):
        parse_report(json.dumps(broken))
    # json_v1 firmware: velocity reports without a "type" (Water Linked's json_v1 fields, with
    # its "time" in ms since the last report); an object that is not one is named.
    untyped = {k: v for k, v in v1.items() if k != "type"} | {"time": 106.3, "format": "json_v1"}
    r1 = parse_report(json.dumps(untyped))
    assert isinstance(r1, VelocityReport) and r1.format == "json_v1" and r1.time_ms == 106.3
    np.testing.assert_array_equal(r1.ranges_m, [3.2, np.nan, 3.3, np.nan])
    with pytest.raises(WaterLinkedFormatError, match="no 'type' and not a json_v1 velocity report"):
        parse_report('{"vx": 0.1, "status": 0}')


class _Server:
    """A loopback DVL: serves ``lines`` in random chunks; after ``cut_at`` lines it sends
    half of the next one and drops the connection, then accepts again and goes on after the
    cut line. Answers get_config."""

    def __init__(self, lines: list[bytes], cut_at: int, garbage: bytes = b"") -> None:
        self.lines, self.cut_at, self.garbage = lines, cut_at, garbage
        self.sock = socket.create_server(("127.0.0.1", 0))
        self.port = self.sock.getsockname()[1]
        self.commands: list[bytes] = []
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _serve(self, conn: socket.socket, payload: bytes, rng: np.random.Generator) -> None:
        conn.settimeout(0.5)
        with contextlib.suppress(TimeoutError):
            self.commands.append(conn.recv(4096))
        reply = b'{"type":"response","response_to":"get_config","success":true,"error_message":"",'
        reply += b'"result":{"speed_of_sound":1475,"range_mode":"auto"},"format":"json_v3"}\n'
        payload = reply + payload
        i = 0
        while i < len(payload):
            k = int(rng.integers(1, 400))
            conn.sendall(payload[i : i + k])
            i += k
        conn.close()

    def _run(self) -> None:
        rng = np.random.default_rng(5)
        first = b"\n".join(self.lines[: self.cut_at]) + b"\n" + self.garbage
        cut = self.lines[self.cut_at]
        conn, _ = self.sock.accept()
        self._serve(conn, first + cut[: len(cut) // 2], rng)
        conn, _ = self.sock.accept()
        self._serve(conn, b"\n".join(self.lines[self.cut_at + 1 :]) + b"\n", rng)
        time.sleep(0.5)
        self.sock.close()


@needs_bags
def test_reader_over_a_dropping_loopback_server_yields_every_whole_line() -> None:
    lines = _json_lines(BAGS[-1])
    cut_at = len(lines) // 2
    server = _Server(lines, cut_at, garbage=b"\x00garbage line\n")
    want = [parse_report(line) for k, line in enumerate(lines) if k != cut_at]
    reader = WaterLinkedReader("127.0.0.1", server.port, backoff_s=(0.05, 0.2))
    got: list[Received] = []
    deadline = time.monotonic() + 30.0
    for rec in reader.reports(stop=lambda: len(got) >= len(want) or time.monotonic() > deadline):
        got.append(rec)
    reader.close()
    assert len(got) == len(want)
    for rec, ref in zip(got, want, strict=True):
        assert isinstance(ref, VelocityReport) and isinstance(rec.report, VelocityReport)
        np.testing.assert_array_equal(rec.report.ranges_m, ref.ranges_m)
        assert rec.report.time_ms == ref.time_ms
    times = [r.t_receive_s for r in got]
    assert all(b >= a for a, b in itertools.pairwise(times))
    assert reader.lines.stats.broken_lines == 1
    assert reader.lines.stats.connects == 2
    assert reader.bad_lines == 1 and "JSON" in reader.last_error
    assert reader.config == {"speed_of_sound": 1475, "range_mode": "auto"}
    assert all(b'"get_config"' in c for c in server.commands[:2])


def test_an_endless_line_is_dropped_with_bounded_memory() -> None:
    from seaspline.live.lines import TcpLineReader

    srv = socket.create_server(("127.0.0.1", 0))
    port = srv.getsockname()[1]

    def serve() -> None:
        conn, _ = srv.accept()
        conn.sendall(b"x" * 3_000_000 + b"\nok line\n")
        time.sleep(0.3)
        conn.close()
        srv.close()

    threading.Thread(target=serve, daemon=True).start()
    reader = TcpLineReader("127.0.0.1", port, max_line_bytes=100_000)
    got: list[bytes] = []
    deadline = time.monotonic() + 10.0
    for _, line in reader.lines(stop=lambda: bool(got) or time.monotonic() > deadline):
        got.append(line)
    reader.close()
    assert got == [b"ok line"]
    assert reader.stats.oversized_lines == 1


def _v1_line(i: int) -> bytes:
    """A json_v1 velocity report as older A50 firmware sends it: no ``type``, no time stamps
    (Water Linked's json_v1 fields)."""
    d = 3.0 + 0.01 * i
    report = {
        "time": 106.3,
        "vx": 0.1,
        "vy": 0.0,
        "vz": 0.01,
        "fom": 0.002,
        "altitude": d * 0.92,
        "velocity_valid": True,
        "status": 0,
        "format": "json_v1",
        "transducers": [
            {
                "id": k,
                "velocity": 0.0,
                "distance": d + 0.01 * k,
                "rssi": -30.0,
                "nsd": -90.0,
                "beam_valid": True,
            }
            for k in range(4)
        ],
    }
    return json.dumps(report).encode()


def test_a_json_v1_stream_over_tcp_gives_pings() -> None:
    from seaspline.live.dvl_input import DvlPing, WaterLinkedInput

    lines = [_v1_line(i) for i in range(40)]
    server = _Server(lines, cut_at=20)
    dvl = WaterLinkedInput("127.0.0.1", server.port)
    pings: list[DvlPing] = []
    deadline = time.monotonic() + 30.0
    for e in dvl.events(lambda: len(pings) >= 39 or time.monotonic() > deadline):
        if isinstance(e, DvlPing):
            pings.append(e)
    dvl.close()
    # Every whole line (the cut one is lost with its connection) is a ping with four ranges.
    assert len(pings) == 39 and all(p.valid_beams == 4 for p in pings)
    assert pings[0].ranges_m == pytest.approx((3.0, 3.01, 3.02, 3.03))
    # ... and the get_config reply of each of the two connections.
    assert dvl.reader.counts.parsed == 39 + 2 and "41 parsed" in dvl.input_line()


def test_a_stream_of_unusable_lines_is_named_in_a_warning(caplog: pytest.LogCaptureFixture) -> None:
    from seaspline.live.dvl_reader import SILENT_UNUSABLE_LINES, SILENT_UNUSABLE_S

    # Lines that are JSON objects but no report this parser knows (another device's output).
    lines = [json.dumps({"speed": 0.1 * i, "depth": 3.0}).encode() for i in range(30)]
    server = _Server(lines, cut_at=15)
    reader = WaterLinkedReader("127.0.0.1", server.port)
    deadline = time.monotonic() + 5.0
    with caplog.at_level("WARNING", logger="seaspline.live.dvl_reader"):
        for _ in reader.reports(lambda: reader.counts.read >= 29 or time.monotonic() > deadline):
            pass
    reader.close()
    warned = [r.getMessage() for r in caplog.records if "cannot use" in r.getMessage()]
    # Once a connection (the server drops the first one half-way), naming the kind, at the first
    # of SILENT_UNUSABLE_LINES lines or SILENT_UNUSABLE_S of them (within the 2 s a user waits).
    assert len(warned) == reader.lines.stats.connects == 2, warned
    assert "no 'type' and not a json_v1 velocity report" in warned[0]
    n_in_row = int(warned[0].split(": ", 1)[1].split(" in a row")[0])
    assert n_in_row <= SILENT_UNUSABLE_LINES and SILENT_UNUSABLE_S <= 2.0
    c = reader.counts
    assert c.parsed == 2 and c.read >= 29 and sum(c.unusable.values()) == c.read - 2  # 2 replies
    assert "2 parsed" in c.line() and "unusable" in c.line()


def test_nav_dvl_on_json_v1_firmware_says_it_has_no_navigation(caplog: pytest.LogCaptureFixture) -> None:
    from seaspline.live.loop import NO_DVL_POSE_PINGS, LiveConfig, LiveLoop
    from seaspline.live.sim_vehicle import free_udp_port
    from seaspline.live.sources import DvlSource

    server = _Server([_v1_line(i) for i in range(40)], cut_at=20)
    loop = LiveLoop(
        LiveConfig(
            dvl=DvlSource("waterlinked", host="127.0.0.1", port=server.port),
            mavlink=f"udpin:127.0.0.1:{free_udp_port()}",
            nav="dvl",
            duration_s=3.0,
        )
    )
    with caplog.at_level("WARNING", logger="seaspline.live.loop"):
        summary = loop.run()
    # The pings arrive (json_v1 is read), none can be placed, and the loop says why.
    assert summary.pings == 39 and summary.skipped_no_navigation == 39 and summary.recorded == 0
    warned = [r.getMessage() for r in caplog.records if "--nav dvl" in r.getMessage()]
    assert len(warned) == 1 and f"{NO_DVL_POSE_PINGS} pings" in warned[0] and "--nav mavlink" in warned[0]


def test_nav_dvl_on_json_v1_integrates_its_velocity_with_the_mavlink_attitude(
    caplog: pytest.LogCaptureFixture, tmp_path: Path
) -> None:
    """json_v1 firmware sends no position_local: with the vehicle's ATTITUDE over MAVLink
    (heading 90, east), --nav dvl integrates the DVL's 0.1 m/s forward velocity, says so, and
    records the pings moving east at that speed."""
    from seaspline.io.dive import read_dive
    from seaspline.live.loop import LiveConfig, LiveLoop
    from seaspline.live.mavlink_out import mavutil
    from seaspline.live.sim_vehicle import free_udp_port
    from seaspline.live.sources import DvlSource

    dvl_server = socket.create_server(("127.0.0.1", 0))
    udp = free_udp_port()
    stop = threading.Event()

    def serve_dvl() -> None:
        conn, _ = dvl_server.accept()
        with conn:
            for i in range(60):
                if stop.is_set():
                    return
                conn.sendall(_v1_line(i) + b"\n")
                time.sleep(0.05)

    def serve_attitude() -> None:
        link = mavutil.mavlink_connection(f"udpout:127.0.0.1:{udp}", source_system=1, source_component=1)
        t0 = time.monotonic()
        while not stop.is_set():
            link.mav.attitude_send(int((time.monotonic() - t0) * 1000), 0.0, 0.0, math.radians(90.0), 0, 0, 0)
            time.sleep(0.02)
        link.close()

    threads = [threading.Thread(target=f, daemon=True) for f in (serve_dvl, serve_attitude)]
    for th in threads:
        th.start()
    loop = LiveLoop(
        LiveConfig(
            dvl=DvlSource("waterlinked", host="127.0.0.1", port=int(dvl_server.getsockname()[1])),
            mavlink=f"udpin:127.0.0.1:{udp}",
            nav="dvl",
            duration_s=3.5,
            record=tmp_path / "rec",
        )
    )
    try:
        with caplog.at_level("WARNING", logger="seaspline.live.loop"):
            summary = loop.run()
    finally:
        stop.set()
        dvl_server.close()
    warned = [r.getMessage() for r in caplog.records if "--nav dvl" in r.getMessage()]
    assert len(warned) == 1 and "integrating its velocity" in warned[0], warned
    assert summary.dead_reckoned > 40 and summary.recorded == summary.dead_reckoned
    s = read_dive(tmp_path / "rec").samples
    # json_v1 has no time stamps: the receive time, about 0.05 s a line; east at 0.1 m/s.
    moved = s.east_m[-1] - s.east_m[0]
    dt = s.t_s[-1] - s.t_s[0]
    assert moved == pytest.approx(0.1 * dt, rel=0.1) and np.abs(s.north_m).max() < 1e-6
    assert np.allclose(s.heading_deg, 90.0)
