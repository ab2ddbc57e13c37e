"""The safety rules through the whole loop, on loopback with ``sim-vehicle``: each scheduled
event (the pilot's yaw stick, the re-enable button, mode MANUAL, disarming, navigation lost)
stops the heading targets (within one control period of being seen: a mode or arming change
with a HEARTBEAT, up to four of them lost or late), and commanding resumes only when the
rule holds again (after the stick: only when the operator presses the button); random bytes
on the MAVLink link are counted and ignored."""

from __future__ import annotations

import socket
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from tests.live.loopback import loopback_pair

from seaspline.live.safety import SafetySettings
from seaspline.live.sim_vehicle import EPOCH_S, SimEvent, simulate_for_vehicle

#: (start, end) of each window in which nothing may be sent (simulated s), and what causes it.
PILOT_YAW_S, BUTTON_S = 60.0, 85.0
MANUAL = (100.0, 115.0)
DISARMED = (130.0, 145.0)
NAV_LOST = (160.0, 170.0)
BUTTON = 3


@pytest.mark.slow
def test_each_rule_stops_the_targets_and_commanding_resumes_only_when_it_holds(tmp_path: Path) -> None:
    dive = simulate_for_vehicle(tmp_path / "sim", "soquel-4", seed=3, duration_s=200.0)
    events = (
        SimEvent(PILOT_YAW_S, "pilot_yaw", 2.0),
        SimEvent(BUTTON_S, "button", BUTTON),
        SimEvent(MANUAL[0], "mode", 19),
        SimEvent(MANUAL[1], "mode", 2),
        SimEvent(DISARMED[0], "armed", 0),
        SimEvent(DISARMED[1], "armed", 1),
        SimEvent(NAV_LOST[0], "nav_pause", NAV_LOST[1] - NAV_LOST[0]),
    )
    sim, live = loopback_pair(
        dive,
        obey=True,
        events=events,
        command="heading",
        # Freshness is judged on the wall clock: 0.1 s here is 0.8 s of the 8x simulation.
        safety=SafetySettings(max_heading_sigma_deg=45.0, nav_timeout_s=0.1),
        record=tmp_path / "rec",
        enable_button=BUTTON,
    )
    udp = int(live.cfg.mavlink.rsplit(":", 1)[1])  # where the garbage goes
    stop = threading.Event()
    # Garbage on the link: random datagrams to the live loop's MAVLink port throughout (a
    # datagram that starts a false frame can swallow the next real message, as on a real link).
    rng = np.random.default_rng(9)

    def garbage() -> None:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            while not stop.is_set():
                s.sendto(rng.bytes(int(rng.integers(1, 280))), ("127.0.0.1", udp))
                time.sleep(0.05)

    th = sim.start(stop)
    threading.Thread(target=garbage, daemon=True).start()
    summary = live.run(stop)
    th.join(timeout=30.0)
    t = np.array([t for t, _, _ in sim.received.attitude_targets])
    assert summary.mavlink_bad > 20 and len(t) > 50
    # What the loop decided per ping, at the ping's own (simulated) time: a loaded machine can
    # delay delivery, not the decision's basis.
    rows = np.genfromtxt(
        tmp_path / "rec" / "live_commands.csv", delimiter=",", names=True, dtype=None, encoding="utf-8"
    )
    sent_t = rows["t_s"][rows["sent"] == 1] - EPOCH_S
    # One control period (4 Hz on ping time, pings every 0.2 s) and the link: 0.5 s; at a
    # window's end a ping from just before it may be decided just after it: 1 s.
    slack, late = 0.5, 1.0

    def none_sent(start: float, end: float) -> bool:
        return not ((sent_t > start + slack) & (sent_t < end - late)).any()

    def resumed(end: float) -> bool:
        return bool(((t > end) & (t < end + 5.0)).any())

    # The pilot's stick released the vehicle until the button; nothing in between.
    assert (sent_t < PILOT_YAW_S).any()
    assert none_sent(PILOT_YAW_S, BUTTON_S) and resumed(BUTTON_S)
    # A mode or arming change is seen with the next HEARTBEAT (1 Hz, as ArduSub's; the
    # garbage may cost one or two, as it may on a real link: on a loaded machine two in a row
    # were lost, and with the tests on two workers one was seen 3.6 s after the change: 5 s
    # is four heartbeats, 0.6 s of wall clock at 8x); a navigation loss after the timeout.
    for start, end, detect in ((*MANUAL, 5.0), (*DISARMED, 5.0), (*NAV_LOST, 0.1 * 8.0)):
        late_sent = sent_t[(sent_t > start + detect + slack) & (sent_t < end - late)]
        assert none_sent(start + detect, end), (start, end, late_sent[:5])
        assert resumed(end), f"no command resumed after {end} s"
    reasons = summary.not_sent
    assert any("pilot yaw" in r for r in reasons)
    assert any("mode" in r for r in reasons) and any("disarmed" in r for r in reasons)
    assert any("navigation stale" in r for r in reasons)
    assert any("re-enabled" in s for s in sim.received.status)
