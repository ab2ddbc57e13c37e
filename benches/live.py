"""Live latency: a DVL line received -> its ping recorded, stepped, gated and the MAVLink
command written, over loopback with ``sim-vehicle`` (soquel-4, 100 cp/km, 5 Hz pings served
at 2x real time). The peer in the same run: the replay of the same recording (the step
alone, without sockets or recording), so the ratio is what live I/O adds."""

from __future__ import annotations

import tempfile
import threading
from pathlib import Path

import numpy as np

from seaspline.io.dive import read_dive
from seaspline.live.loop import LiveConfig, LiveLoop
from seaspline.live.safety import SafetySettings
from seaspline.live.sim_vehicle import SimVehicle, free_udp_port, simulate_for_vehicle
from seaspline.live.sources import DvlSource
from seaspline.replay.config import RunConfig
from seaspline.replay.pipeline import run_dive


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
