"""Live latency: a DVL line received -> its ping recorded, stepped, gated and the MAVLink
command written, over loopback with ``sim-vehicle`` (soquel-4, 100 cp/km, 5 Hz pings served
at 2x real time). The peer in the same run: the replay of the same recording (the step
alone, without sockets or recording), so the ratio is what live I/O adds. Then the same dive
with ``--foxglove``: without a client, and with a client in another process that subscribes
to every channel and never reads (the target: it raises the p99 by at most 10%)."""

from __future__ import annotations

import tempfile
import threading
from pathlib import Path

import numpy as np

from seaspline.io.dive import read_dive
from seaspline.live.loop import LiveConfig, LiveLoop
from seaspline.live.safety import SafetySettings
from seaspline.live.sim_site import simulate_for_vehicle
from seaspline.live.sim_sockets import free_udp_port
from seaspline.live.sim_vehicle import SimVehicle
from seaspline.live.sources import DvlSource
from seaspline.replay.config import RunConfig
from seaspline.replay.pipeline import run_dive

#: A Foxglove WebSocket client that subscribes to every advertised channel and never reads.
STUCK_CLIENT = """
import json, sys, time
from websockets.sync.client import connect
ws = connect(sys.argv[1], subprotocols=["foxglove.sdk.v1", "foxglove.websocket.v1"], max_size=None)
channels = []
end = time.monotonic() + 5.0
while time.monotonic() < end:
    try:
        msg = ws.recv(timeout=0.5)
    except TimeoutError:
        break
    if isinstance(msg, str) and json.loads(msg).get("op") == "advertise":
        channels += json.loads(msg)["channels"]
subs = [{"id": i, "channelId": c["id"]} for i, c in enumerate(channels)]
ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
print(len(subs), flush=True)
time.sleep(3600)
"""


def _run_live(
    root: Path, name: str, duration_s: float, speed: float, foxglove: bool, stuck_client: bool
) -> tuple[np.ndarray, int]:
    """Latencies (ms) of one live run over loopback, and the number of commands sent."""
    import subprocess
    import sys
    import time

    dive = root / "sim"
    if not dive.exists():
        simulate_for_vehicle(dive, "soquel-4", seed=5, duration_s=duration_s)
    udp = free_udp_port()
    sim = SimVehicle(dive, speed=speed, dvl_port=0, mavlink=f"udpout:127.0.0.1:{udp}")
    live = LiveLoop(
        LiveConfig(
            dvl=DvlSource("waterlinked", host="127.0.0.1", port=sim.dvl_port),
            mavlink=f"udpin:127.0.0.1:{udp}",
            command="heading+tilt",
            record=root / name,
            run=RunConfig(init="online", cp_per_km=100.0),
            safety=SafetySettings(max_heading_sigma_deg=45.0),
            foxglove_port=0 if foxglove else None,
        )
    )
    stop = threading.Event()
    client: subprocess.Popen[str] | None = None
    if stuck_client:

        def start_client() -> None:
            nonlocal client
            while live.foxglove is None:
                time.sleep(0.01)
            client = subprocess.Popen(
                [sys.executable, "-c", STUCK_CLIENT, live.foxglove.url], stdout=subprocess.PIPE, text=True
            )

        threading.Thread(target=start_client, daemon=True).start()
    th = sim.start(stop)
    summary = live.run(stop)
    th.join(timeout=30.0)
    if client is not None:
        client.kill()
    return np.asarray(summary.latency_s) * 1e3, summary.commands_sent


def main(duration_s: float = 240.0, speed: float = 2.0) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        dive = simulate_for_vehicle(root / "sim", "soquel-4", seed=5, duration_s=duration_s)
        udp = free_udp_port()
        sim = SimVehicle(dive, speed=speed, dvl_port=0, mavlink=f"udpout:127.0.0.1:{udp}")
        run = RunConfig(init="online", cp_per_km=100.0)
        live = LiveLoop(
            LiveConfig(
                dvl=DvlSource("waterlinked", host="127.0.0.1", port=sim.dvl_port),
                mavlink=f"udpin:127.0.0.1:{udp}",
                command="heading+tilt",
                record=root / "rec",
                run=run,
                # A wider sigma limit than the default 10 deg, so that the online map's early
                # pings are commanded too and the latency includes the MAVLink writes.
                safety=SafetySettings(max_heading_sigma_deg=45.0),
            )
        )
        stop = threading.Event()
        th = sim.start(stop)
        summary = live.run(stop)
        th.join(timeout=30.0)
        lat = np.asarray(summary.latency_s) * 1e3
        replay = run_dive(read_dive(root / "rec"), run)
        step = np.asarray(replay.records.latency_s) * 1e3
    print(f"live: {len(lat)} pings, {summary.commands_sent} commands sent; not sent: {summary.not_sent}")
    print(f"received -> command written: p50 {np.median(lat):.2f} ms, p99 {np.percentile(lat, 99):.2f} ms")
    print(f"replay step alone:          p50 {np.median(step):.2f} ms, p99 {np.percentile(step, 99):.2f} ms")
    print(
        f"ratio (live / step): p50 {np.median(lat) / np.median(step):.2f}x, p99 "
        f"{np.percentile(lat, 99) / np.percentile(step, 99):.2f}x"
    )
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        rows = {}
        for name, fox, stuck in (("plain", False, False), ("foxglove", True, False), ("stuck", True, True)):
            rows[name] = _run_live(root, name, duration_s, 2.0 * speed, fox, stuck)
    base = np.percentile(rows["plain"][0], 99)
    for name, (lat_ms, sent) in rows.items():
        p99 = np.percentile(lat_ms, 99)
        print(
            f"live {name:9s}: {len(lat_ms)} pings, {sent} sent; p50 {np.median(lat_ms):.2f} ms, "
            f"p99 {p99:.2f} ms ({p99 / base:.2f}x the plain run's p99)"
        )
