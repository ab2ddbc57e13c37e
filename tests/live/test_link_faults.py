"""Live link faults, through the whole loop with ``sim-vehicle`` at 8x: the DVL's
connection dropped and re-made, the DVL sending garbage for 10 s, MAVLink silent for 10 s, a
second vehicle's heartbeats on the link, and a DVL clock 3 years off. The loop keeps running,
stops commanding while a safety rule fails, resumes when the inputs are good again, and says
why (STATUSTEXT)."""

from __future__ import annotations

import threading
from pathlib import Path

import numpy as np
import pytest
from tests.live.loopback import loopback_pair

from seaspline.io.dive import read_dive
from seaspline.live.safety import SafetySettings
from seaspline.live.sim_vehicle import EPOCH_S, SimEvent, simulate_for_vehicle

SPEED = 8.0
DVL_DROP_S = 50.0
GARBAGE = (80.0, 90.0)
MAVLINK_LOST = (110.0, 120.0)
FOREIGN = (140.0, 160.0)
THREE_YEARS_S = 3 * 365.25 * 86400.0


@pytest.mark.slow
def test_the_loop_rides_out_link_faults_and_resumes(tmp_path: Path) -> None:
    dive = simulate_for_vehicle(tmp_path / "sim", "soquel-4", seed=3, duration_s=190.0)
    events = (
        SimEvent(DVL_DROP_S, "dvl_drop", 0.0),
        SimEvent(GARBAGE[0], "dvl_garbage", GARBAGE[1] - GARBAGE[0]),
        SimEvent(MAVLINK_LOST[0], "mavlink_pause", MAVLINK_LOST[1] - MAVLINK_LOST[0]),
        SimEvent(FOREIGN[0], "foreign_heartbeat", FOREIGN[1] - FOREIGN[0]),
    )
    sim, live = loopback_pair(
        dive,
        obey=True,
        events=events,
        command="heading",
        record=tmp_path / "rec",
        # The timeouts are wall-clock: scaled to the 8x simulation (0.25 s is 2 s simulated).
        safety=SafetySettings(
            max_heading_sigma_deg=45.0, heartbeat_timeout_s=0.25, dvl_timeout_s=0.125, nav_timeout_s=0.125
        ),
    )
    sim.dvl_clock_offset_s = THREE_YEARS_S
    stop = threading.Event()
    th = sim.start(stop)
    summary = live.run(stop)
    th.join(timeout=30.0)
    t = np.array([t for t, _, _ in sim.received.attitude_targets])
    assert len(t) > 100
    # The loop kept running to the end of the dive, on the DVL's (3 years off) clock.
    rec = read_dive(tmp_path / "rec").samples
    assert rec.t_s[-1] - rec.t_s[0] > 180.0 and rec.t_s[0] >= EPOCH_S + THREE_YEARS_S
    reader = live.dvl.reader  # type: ignore[attr-defined]
    assert reader.lines.stats.connects == 2  # the drop was re-made
    assert reader.bad_lines > 20  # the garbage was counted
    # Commanding resumed after each fault ...
    for end in (DVL_DROP_S, GARBAGE[1], MAVLINK_LOST[1]):
        assert ((t > end) & (t < end + 8.0)).any(), f"no command within 8 s after {end} s"
    # ... and stopped while the DVL sent garbage or MAVLink was silent (each detected within
    # its timeout: 1 s and 2 s simulated, plus a control period), judged on what the loop
    # decided at each ping's own time (a loaded machine delays delivery, not that).
    rows = np.genfromtxt(
        tmp_path / "rec" / "live_commands.csv", delimiter=",", names=True, dtype=None, encoding="utf-8"
    )
    sent_t = rows["t_s"][rows["sent"] == 1] - EPOCH_S - THREE_YEARS_S
    assert not ((sent_t > GARBAGE[0] + 1.5) & (sent_t < GARBAGE[1] - 1.0)).any()
    assert not ((sent_t > MAVLINK_LOST[0] + 2.5) & (sent_t < MAVLINK_LOST[1] - 1.0)).any()
    # The second vehicle's heartbeats (disarmed, MANUAL) were not taken for ours.
    assert ((t > FOREIGN[0] + 3.0) & (t < FOREIGN[1])).sum() > 10
    said = " | ".join(sim.received.status)
    assert "DVL stale" in said and "commanding" in said
    assert "vehicle heartbeat stale" in summary.not_sent or any("stale" in r for r in summary.not_sent)
