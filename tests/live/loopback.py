"""The loopback pair every whole-loop test uses: ``sim-vehicle`` serving a dive and a live
loop connected to it (Water Linked JSON on TCP, MAVLink on UDP), and the replay check."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from seaspline.live.loop import LiveConfig, LiveLoop
from seaspline.live.safety import SafetySettings
from seaspline.live.sim_vehicle import SimEvent, SimVehicle, free_udp_port
from seaspline.live.sources import DvlSource
from seaspline.replay.config import RunConfig


def loopback_pair(
    dive: Path | None,
    *,
    speed: float = 8.0,
    obey: bool = False,
    events: tuple[SimEvent, ...] = (),
    **live: Any,
) -> tuple[SimVehicle, LiveLoop]:
    """A simulated vehicle and a live loop on free loopback ports; ``live`` overrides the
    :class:`LiveConfig` defaults used here (online map at 100 cp/km, heading+tilt, a 45 deg
    sigma limit so the early pings are commanded)."""
    udp = free_udp_port()
    sim = SimVehicle(
        dive, speed=speed, dvl_port=0, mavlink=f"udpout:127.0.0.1:{udp}", obey=obey, events=events
    )
    cfg: dict[str, Any] = {
        "command": "heading+tilt",
        "run": RunConfig(init="online", cp_per_km=100.0),
        "safety": SafetySettings(max_heading_sigma_deg=45.0),
    }
    cfg.update(live)
    loop = LiveLoop(
        LiveConfig(
            dvl=DvlSource("waterlinked", host="127.0.0.1", port=sim.dvl_port),
            mavlink=f"udpin:127.0.0.1:{udp}",
            **cfg,
        )
    )
    return sim, loop


def assert_replay_equals_live(live_cmds: list[Any], replay_cmds: list[Any]) -> None:
    """The replay of a recording gives the live commands: validity, heading and normal to 1e-9."""
    assert len(replay_cmds) == len(live_cmds)
    for a, b in zip(live_cmds, replay_cmds, strict=True):
        assert a.valid == b.valid
        if a.valid:
            assert abs(math.remainder(a.heading_deg - b.heading_deg, 360.0)) < 1e-9
            np.testing.assert_allclose(a.normal, b.normal, atol=1e-9)
