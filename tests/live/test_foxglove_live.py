"""``seaspline live --foxglove``'s server (seaspline.live.foxglove_live) against a real
WebSocket client on loopback speaking the Foxglove WebSocket protocol: what a subscriber
decodes (with the advertised schemas, not the server's code) equals what was published; a
client that never reads does not hold the publisher; close() frees the port."""

from __future__ import annotations

import asyncio
import base64
import json
import math
import socket
import struct
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import websockets
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from websockets.typing import Subprotocol

from seaspline._core import SplineTerrainMap
from seaspline.errors import FoxgloveLiveError
from seaspline.frames import ros_quaternion_from_attitude
from seaspline.live.foxglove_live import FoxgloveLive

SUBPROTOCOLS = [Subprotocol("foxglove.sdk.v1"), Subprotocol("foxglove.websocket.v1")]
HEADING_DEG, PITCH_DEG, ROLL_DEG = 90.0, 5.0, -2.0


def _wait(cond: Any, what: str, timeout_s: float = 10.0) -> None:
    """Wait for a server-side state change (a subscription arriving), polling."""
    end = time.monotonic() + timeout_s
    while not cond():
        if time.monotonic() > end:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.01)


def _decoder(channel: dict[str, Any]) -> Any:
    """A protobuf message class from the advertised FileDescriptorSet (base64)."""
    assert channel["encoding"] == "protobuf" and channel["schemaEncoding"] == "protobuf"
    fds = descriptor_pb2.FileDescriptorSet.FromString(base64.b64decode(channel["schema"]))
    pool = descriptor_pool.DescriptorPool()
    for f in fds.file:
        pool.Add(f)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(channel["schemaName"]))


async def _hello(ws: Any) -> dict[str, dict[str, Any]]:
    """serverInfo then advertise: topic -> advertised channel."""
    info = json.loads(await ws.recv())
    assert info["op"] == "serverInfo"
    channels: dict[str, dict[str, Any]] = {}
    while "/vehicle/pose" not in channels or "/command" not in channels:
        msg = json.loads(await asyncio.wait_for(ws.recv(), 5.0))
        if msg["op"] == "advertise":
            channels.update({c["topic"]: c for c in msg["channels"]})
    return channels


def _message_data(frame: bytes | str) -> tuple[int, int, bytes]:
    """A binary messageData frame: (subscription id, log time ns, payload)."""
    assert isinstance(frame, bytes), f"a text frame where a binary one was expected: {frame!r}"
    assert frame[0] == 1, f"opcode {frame[0]}"
    sub, t_ns = struct.unpack_from("<IQ", frame, 1)
    return sub, t_ns, frame[13:]


def test_subscriber_decodes_pose_and_command_as_published() -> None:
    fg = FoxgloveLive(port=0)
    try:
        assert fg.url.startswith("ws://127.0.0.1:")
        rng = np.random.default_rng(3)
        pings = [(1000.0 + i * 0.2, rng.normal(size=3) * 10.0) for i in range(5)]
        cmds = [
            (
                t,
                40.0 + i,
                25.0 - i,
                1.5 + 0.1 * i,
                i % 2 == 0,
                "" if i % 2 == 0 else "heading sigma too large",
            )
            for i, (t, _) in enumerate(pings)
        ]

        async def client() -> tuple[list[Any], list[dict[str, Any]]]:
            async with websockets.connect(fg.url, subprotocols=SUBPROTOCOLS) as ws:
                assert ws.subprotocol in SUBPROTOCOLS
                adv = await _hello(ws)
                assert adv["/vehicle/pose"]["schemaName"] == "foxglove.PoseInFrame"
                assert adv["/command"]["encoding"] == "json"
                pose_cls = _decoder(adv["/vehicle/pose"])
                subs = [{"id": 1, "channelId": adv["/vehicle/pose"]["id"]}]
                subs.append({"id": 2, "channelId": adv["/command"]["id"]})
                await ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
                await asyncio.to_thread(
                    _wait, lambda: fg.ch.pose.has_sinks() and fg.ch.command.has_sinks(), "subscriptions"
                )

                def publish() -> None:
                    for (t, p), c in zip(pings, cmds, strict=True):
                        fg.ping(t, p, (HEADING_DEG, PITCH_DEG, ROLL_DEG), np.eye(3), [10.0, math.nan, 12.0])
                        fg.command(t, c[1], c[2], c[3], [0.0, 0.0, 1.0], c[4], c[5], tilt_sigma_deg=0.5)

                await asyncio.to_thread(publish)
                poses: list[Any] = []
                commands: list[dict[str, Any]] = []
                while len(poses) < len(pings) or len(commands) < len(cmds):
                    sub, t_ns, payload = _message_data(await asyncio.wait_for(ws.recv(), 5.0))
                    if sub == 1:
                        m = pose_cls.FromString(payload)
                        assert t_ns == round(pings[len(poses)][0] * 1e9)
                        poses.append(m)
                    else:
                        assert sub == 2
                        commands.append(json.loads(payload))
                return poses, commands

        poses, commands = asyncio.run(client())
        q = ros_quaternion_from_attitude([HEADING_DEG], [PITCH_DEG], [ROLL_DEG])[0]
        for (t, p), m in zip(pings, poses, strict=True):
            assert m.frame_id == "world"
            assert m.timestamp.seconds * 10**9 + m.timestamp.nanos == round(t * 1e9)
            pos = m.pose.position
            np.testing.assert_array_equal([pos.x, pos.y, pos.z], p)
            o = m.pose.orientation
            np.testing.assert_allclose([o.x, o.y, o.z, o.w], q, rtol=0, atol=1e-15)
        for c, got in zip(cmds, commands, strict=True):
            assert got == {
                "t_s": c[0],
                "heading_deg": c[1],
                "tilt_deg": c[2],
                "heading_sigma_deg": c[3],
                "tilt_sigma_deg": 0.5,
                "valid": True,
                "sent": c[4],
                "reason": c[5],
            }
        assert fg.stats.pings == len(pings) and fg.stats.commands == len(cmds)
    finally:
        fg.close()


def test_no_subscriber_builds_nothing_and_the_map_is_published_to_one() -> None:
    m = SplineTerrainMap(
        10.0, (0.0, 0.0), 12, plane_point=[0, 0, -20], plane_normal=[0, 0, 1], centre_en=(0, 0)
    )
    fg = FoxgloveLive(port=0, map_interval_s=5.0, mesh_max_side=20)
    try:
        fg.ping(0.0, [0.0, 0.0, -5.0], (0.0, 0.0, 0.0), np.eye(3), [1.0, 1.0, 1.0])
        fg.ping(1.0, [30.0, 20.0, -5.0], (0.0, 0.0, 0.0), np.eye(3), [1.0, 1.0, 1.0])
        assert not fg.map_surface(1.0, m)  # nobody subscribed: nothing built

        async def client() -> Any:
            async with websockets.connect(fg.url, subprotocols=SUBPROTOCOLS) as ws:
                adv = await _hello(ws)
                while "/map" not in adv:
                    adv.update({c["topic"]: c for c in json.loads(await ws.recv()).get("channels", [])})
                scene_cls = _decoder(adv["/map"])
                sub = {"op": "subscribe", "subscriptions": [{"id": 9, "channelId": adv["/map"]["id"]}]}
                await ws.send(json.dumps(sub))
                await asyncio.to_thread(_wait, fg.ch.map.has_sinks, "the /map subscription")
                assert fg.map_surface(2.0, m)
                assert not fg.map_surface(3.0, m)  # rate limit: 5 s of t_s
                _, t_ns, payload = _message_data(await asyncio.wait_for(ws.recv(), 10.0))
                assert t_ns == 2_000_000_000
                return scene_cls.FromString(payload)

        scene = asyncio.run(client())
        tri = scene.entities[0].triangles[0]
        z = np.array([p.z for p in tri.points])
        assert len(z) > 100 and len(tri.indices) > 0
        np.testing.assert_allclose(z, -20.0, atol=1e-9)  # the plane map's surface
        e = np.array([p.x for p in tri.points])
        assert e.min() == pytest.approx(-5.0) and e.max() >= 35.0 - 1e-9  # track box + 5 m
        assert fg.stats.maps_published == 1
    finally:
        fg.close()


def test_a_client_that_never_reads_does_not_hold_the_publisher() -> None:
    backlog, n, k = 16, 2000, 256
    fg = FoxgloveLive(port=0, message_backlog_size=backlog)
    # Many beams make each /dvl/beams message ~14 kB, so 2000 of them (~28 MB) are far more than
    # the kernel's socket buffers hold: what the client gets after the flood is what the server
    # kept, bounded by its backlog plus those buffers.
    az = np.linspace(0.0, 2.0 * np.pi, k, endpoint=False)
    dirs = np.column_stack([0.4 * np.cos(az), 0.4 * np.sin(az), -np.ones(k)])
    dirs /= np.linalg.norm(dirs, axis=1)[:, None]
    ranges = np.full(k, 20.0)
    try:
        # A tiny receive buffer so the kernel holds little for the stuck client.
        sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
        sock.connect(("127.0.0.1", fg.port))

        async def stuck_then_drain() -> tuple[int, int, int]:
            async with websockets.connect(
                fg.url, subprotocols=SUBPROTOCOLS, sock=sock, max_queue=1, max_size=None
            ) as ws:
                adv = await _hello(ws)
                subs = [{"id": 1, "channelId": adv["/dvl/beams"]["id"]}]
                await ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
                await asyncio.to_thread(_wait, fg.ch.beams.has_sinks, "the subscription")
                # The client reads nothing while the loop publishes: the event loop is blocked in
                # this thread's calls, so not even websockets' own reader runs.
                returned = 0
                for i in range(n):
                    fg.ping(1.0 + i, [1.0, 2.0, -3.0], (10.0, 0.0, 0.0), dirs, ranges)
                    fg.command(1.0 + i, 10.0, 30.0, 1.0, [0.0, 0.0, 1.0], True, "")
                    returned += 1
                assert returned == n
                got = size = biggest = 0
                while True:
                    try:
                        frame = await asyncio.wait_for(ws.recv(), 1.0)
                    except TimeoutError:
                        break
                    got, size, biggest = got + 1, size + len(frame), max(biggest, len(frame))
                return got, size, biggest

        received, received_bytes, message_bytes = asyncio.run(stuck_then_drain())
        assert fg.stats.pings == n and fg.stats.commands == n
        wmem_max = int(Path("/proc/sys/net/ipv4/tcp_wmem").read_text().split()[2])
        # Kept for the client: the backlog, plus the server's socket send buffer (at most
        # tcp_wmem's max, doubled by the kernel's bookkeeping), the client's (4096, doubled) and one
        # message in the writer's hands.
        bound_bytes = (backlog + 1) * message_bytes + 2 * wmem_max + 2 * 4096
        print(f"stuck client: {received} of {n} messages, {received_bytes} B (bound {bound_bytes} B)")
        assert 0 < received < n // 2, (received, n)
        assert received_bytes <= bound_bytes, (received_bytes, bound_bytes)
    finally:
        fg.close()


def test_close_releases_the_port() -> None:
    fg = FoxgloveLive(port=0)
    port = fg.port
    with pytest.raises(FoxgloveLiveError, match="in use"):
        FoxgloveLive(port=port)
    fg.close()
    fg.close()  # idempotent
    again = FoxgloveLive(port=port)
    try:
        assert again.port == port
    finally:
        again.close()


@pytest.mark.slow
def test_live_loop_serves_foxglove_while_it_commands_sim_vehicle(tmp_path: Path) -> None:
    import threading

    from tests.live.loopback import loopback_pair

    from seaspline.io.dive import read_dive
    from seaspline.live.sim_vehicle import simulate_for_vehicle

    dive = simulate_for_vehicle(tmp_path / "sim", "soquel-4", seed=3, duration_s=90.0)
    sim, live = loopback_pair(dive, record=tmp_path / "rec", foxglove_port=0)
    stop = threading.Event()
    got: dict[str, Any] = {"poses": [], "commands": []}

    async def client() -> None:
        while live.foxglove is None:
            await asyncio.sleep(0.01)
        async with websockets.connect(live.foxglove.url, subprotocols=SUBPROTOCOLS) as ws:
            adv = await _hello(ws)
            pose_cls = _decoder(adv["/vehicle/pose"])
            subs = [
                {"id": 1, "channelId": adv["/vehicle/pose"]["id"]},
                {"id": 2, "channelId": adv["/command"]["id"]},
            ]
            await ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
            while not stop.is_set():
                try:
                    frame = await asyncio.wait_for(ws.recv(), 0.5)
                except TimeoutError:
                    continue
                if isinstance(frame, str):
                    continue
                sub, t_ns, payload = _message_data(frame)
                if sub == 1:
                    got["poses"].append((t_ns, pose_cls.FromString(payload)))
                else:
                    got["commands"].append(json.loads(payload))

    th_client = threading.Thread(target=lambda: asyncio.run(client()), daemon=True)
    th_client.start()
    th = sim.start(stop)
    summary = live.run(stop)
    stop.set()
    th.join(timeout=30.0)
    th_client.join(timeout=10.0)
    assert summary.commands_sent > 50
    # The client saw the dive as the loop recorded it: poses at the recorded ping times and
    # positions, and the commands with whether they were sent.
    rec = read_dive(tmp_path / "rec").samples
    by_t = {round(t * 1e9): i for i, t in enumerate(rec.t_s)}
    assert len(got["poses"]) > 0.5 * len(rec)
    for t_ns, m in got["poses"]:
        i = by_t[t_ns]
        pos = m.pose.position
        np.testing.assert_allclose(
            [pos.x, pos.y, pos.z], [rec.east_m[i], rec.north_m[i], rec.up_m[i]], atol=1e-9
        )
    assert any(c["sent"] for c in got["commands"]) and any(not c["sent"] for c in got["commands"])
