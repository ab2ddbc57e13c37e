"""End to end over loopback: ``sim-vehicle`` serves a simulated soquel-4 dive (Water Linked
JSON on TCP, ArduSub MAVLink on UDP) at 8x real time, the live loop maps it, commands heading
and tilt through the safety gate and records; then the recording replays with
``run_dive`` to the live commands (to 1e-9), and the simulated vehicle has received only
commands by ArduSub's rules."""

from __future__ import annotations

import math
import socket
import threading
from pathlib import Path

import numpy as np
import pytest

from seaspline.io.dive import read_dive
from seaspline.live.loop import LiveConfig, LiveLoop
from seaspline.live.sim_vehicle import SimVehicle, simulate_for_vehicle
from seaspline.live.sources import DvlSource
from seaspline.replay.config import RunConfig
from seaspline.replay.pipeline import run_dive


def _free_udp_port() -> int:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = int(s.getsockname()[1])
    s.close()
    return port


@pytest.mark.slow
def test_sim_vehicle_and_live_loop_over_loopback_replay_to_the_live_commands(tmp_path: Path) -> None:
    dive = simulate_for_vehicle(tmp_path / "sim", "soquel-4", seed=3, duration_s=120.0)
    udp = _free_udp_port()
    sim = SimVehicle(dive, speed=8.0, dvl_port=0, mavlink=f"udpout:127.0.0.1:{udp}")
    live = LiveLoop(
        LiveConfig(
            dvl=DvlSource("waterlinked", host="127.0.0.1", port=sim.dvl_port),
            mavlink=f"udpin:127.0.0.1:{udp}",
            command="heading+tilt",
            record=tmp_path / "rec",
            run=RunConfig(init="online", cp_per_km=100.0),
        )
    )
    stop = threading.Event()
    result: dict[str, object] = {}

    def serve() -> None:
        result["received"] = sim.run()
        stop.set()

    th = threading.Thread(target=serve, daemon=True)
    th.start()
    summary = live.run(stop)
    th.join(timeout=30.0)
    received = result["received"]
    assert summary.step is not None and summary.recorded > 0.9 * 600
    # The vehicle got heading targets with the throttle-ignore bit, and camera pitches.
    targets = received.attitude_targets  # type: ignore[attr-defined]
    assert summary.commands_sent > 20 and len(targets) >= 0.8 * summary.commands_sent
    assert all(mask & 64 for _, _, mask in targets)
    assert received.gimbal_pitch_deg  # type: ignore[attr-defined]
    assert any("commanding" in s for s in received.status)  # type: ignore[attr-defined]
    # The recording is a dive, and replaying it gives the live commands.
    rec = read_dive(tmp_path / "rec")
    assert len(rec.samples) == summary.recorded
    replay = run_dive(rec, RunConfig(init="online", cp_per_km=100.0))
    live_cmds = summary.step.rec.spline
    assert len(replay.records.spline) == len(live_cmds)
    for a, b in zip(live_cmds, replay.records.spline, strict=True):
        assert a.valid == b.valid
        if a.valid:
            assert abs(math.remainder(a.heading_deg - b.heading_deg, 360.0)) < 1e-9
            np.testing.assert_allclose(a.normal, b.normal, atol=1e-9)
