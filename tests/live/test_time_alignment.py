"""Time alignment (``seaspline.live.time_alignment``): each DVL ping is placed with the pose at
its time of validity, not at its arrival 0.3 s later."""

from __future__ import annotations

import math
import threading
from pathlib import Path

import numpy as np
import pytest
from tests.live.loopback import loopback_pair

from seaspline.io.dive import read_dive
from seaspline.live.sim_vehicle import EPOCH_S, simulate_for_vehicle
from seaspline.live.time_alignment import HISTORY_S, PingClock, PoseHistory


def _history(t: np.ndarray, heading: np.ndarray, east: np.ndarray) -> PoseHistory:
    h = PoseHistory()
    for i in range(len(t)):
        h.add_attitude(float(t[i]), float(heading[i]), 1.0, -2.0, 100.0 + float(t[i]))
        h.add_position(float(t[i]), float(east[i]), 5.0, -30.0, 100.0 + float(t[i]))
    return h


def test_history_interpolates_as_numpy_and_turns_the_short_way_round() -> None:
    rng = np.random.default_rng(4)
    t = np.cumsum(rng.uniform(0.05, 0.2, 120))
    east = np.cumsum(rng.normal(0, 0.1, 120))
    # A heading crossing north several times: unwrapped it is smooth, wrapped it jumps.
    unwrapped = 355.0 + np.cumsum(rng.normal(0, 3.0, 120))
    hist = _history(t, unwrapped % 360.0, east)
    q = rng.uniform(max(t[0], t[-1] - HISTORY_S + 1.0), t[-1], 200)
    for tq in q:
        got = hist.at(float(tq))
        assert got.inside
        assert got.pose[0] == pytest.approx(float(np.interp(tq, t, east)), abs=1e-9)
        want_heading = float(np.interp(tq, t, unwrapped)) % 360.0
        assert abs(math.remainder(got.pose[3] - want_heading, 360.0)) < 1e-9
        assert got.pose[4:] == (1.0, -2.0)
    # Outside the history the nearest end is held, and said.
    late = hist.at(float(t[-1]) + 1.0)
    assert not late.inside and late.pose[0] == pytest.approx(float(east[-1]))


def test_history_is_bounded_ignores_old_samples_and_forgets_a_rebooted_autopilot() -> None:
    hist = PoseHistory()
    for i in range(10_000):
        hist.add_attitude(i * 0.01, 0.0, 0.0, 0.0, i * 0.01)
    assert len(hist._attitude) <= int(HISTORY_S / 0.01) + 1
    hist.add_attitude(95.0, 90.0, 0.0, 0.0, 200.0)  # a datagram 5 s late: ignored
    assert hist.latest[0] == pytest.approx(99.99)
    hist.add_attitude(1.0, 45.0, 0.0, 0.0, 300.0)  # boot time back by 99 s: a reboot
    assert len(hist._attitude) == 1 and hist.latest == (1.0, 300.0)


def test_ping_clock_takes_the_dvl_clock_then_its_latency_then_the_configured_one() -> None:
    hist = PoseHistory()
    hist.add_attitude(100.0, 0.0, 0.0, 0.0, 5000.0)
    hist.add_position(100.0, 0.0, 0.0, 0.0, 5000.0)
    clock = PingClock(latency_s=0.25)
    unix0 = 1.7e9
    # The DVL's clock agrees with SYSTEM_TIME: its time of validity, on the boot clock.
    t, mode = clock.validity_boot_s(hist, unix0, 5000.1, unix0 + 99.8, unix0 + 100.05)
    assert mode == "dvl-clock" and t == pytest.approx(99.8)
    # Its clock three years off (never set): the arrival less its own transmission delay.
    off = 3 * 365 * 86400.0
    t, mode = clock.validity_boot_s(hist, unix0, 5000.1, unix0 + 99.8 - off, unix0 + 100.1 - off)
    assert mode == "dvl-latency" and t == pytest.approx(100.1 - 0.3)
    # Neither (json_v1, PD0): the configured latency.
    t, mode = clock.validity_boot_s(hist, math.nan, 5000.1, math.nan, math.nan)
    assert mode == "configured" and t == pytest.approx(100.1 - 0.25)
    assert clock.counts == {"dvl-clock": 1, "dvl-latency": 1, "configured": 1}
    assert PingClock().validity_boot_s(PoseHistory(), unix0, 1.0, unix0, unix0)[1] == "unaligned"
    with pytest.raises(ValueError, match="latency"):
        PingClock(latency_s=-0.1)


def test_jittered_arrivals_are_placed_by_the_ping_delayed_least() -> None:
    """A busy topside computer delays some pings' arrival (and some pose messages'): the
    ``dvl-latency`` rule and the boot clock take the least-delayed, not the latest."""
    rng = np.random.default_rng(11)
    hist, clock = PoseHistory(), PingClock()
    dvl_minus_boot_s = -9.4e7  # a DVL clock years off: the dvl-latency rule
    errors = []
    for i in range(400):
        t_boot = 0.05 * i  # ATTITUDE at 20 Hz, each 1-40 ms late on arrival
        hist.add_attitude(t_boot, 0.0, 0.0, 0.0, 1000.0 + t_boot + rng.uniform(0.001, 0.04))
        if i % 4 == 3:  # a ping valid 0.3 s before its transmission, 1-60 ms late on arrival
            tov = t_boot - 0.3
            arrival = 1000.0 + t_boot + rng.uniform(0.001, 0.06)
            t, mode = clock.validity_boot_s(
                hist, math.nan, arrival, tov + dvl_minus_boot_s, t_boot + dvl_minus_boot_s
            )
            assert mode == "dvl-latency"
            errors.append(t - tov)
    # After the first seconds the error is the least delays' difference, not their spread.
    late = np.abs(np.array(errors[20:]))
    assert np.max(late) < 0.01, np.max(late)
    # A DVL clock set back by 60 s (NTP at last): the offset restarts at once.
    t, _ = clock.validity_boot_s(
        hist, math.nan, 1000.0 + 20.0, 19.7 + dvl_minus_boot_s - 60.0, 20.0 + dvl_minus_boot_s - 60.0
    )
    assert t == pytest.approx(19.7, abs=0.05)


def _served_vs_recorded(tmp_path: Path, align: bool, clock_offset_s: float = 0.0) -> dict[str, float]:
    """Serve a turning dive with the A50's 0.3 s latency; the recording's heading and position
    per ping against the served pose at that ping's time of validity."""
    dive = tmp_path / "sim"
    if not dive.exists():
        simulate_for_vehicle(dive, "soquel-4", seed=3, duration_s=60.0)
    rec = tmp_path / f"rec-{align}-{clock_offset_s}"
    sim, live = loopback_pair(dive, speed=6.0, command="off", record=rec, time_align=align)
    sim.dvl_clock_offset_s = clock_offset_s
    stop = threading.Event()
    th = sim.start(stop)
    summary = live.run(stop)
    th.join(timeout=30.0)
    served = read_dive(dive).samples
    t_served = served.t_s - served.t_s[0]
    got = read_dive(rec).samples
    t_ping = got.t_s - EPOCH_S - clock_offset_s
    idx = np.searchsorted(t_served, t_ping - 1e-6)
    assert np.all(np.abs(t_served[idx] - t_ping) < 1e-3)  # each recorded ping is a served sample
    dh = np.abs((got.heading_deg - served.heading_deg[idx] + 180.0) % 360.0 - 180.0)
    de = np.hypot(got.east_m - served.east_m[idx], got.north_m - served.north_m[idx])
    late = t_ping > 5.0  # after the first SYSTEM_TIME
    return {
        "heading_median": float(np.median(dh[late])),
        "heading_p95": float(np.percentile(dh[late], 95)),
        "position_p95": float(np.percentile(de[late], 95)),
        "pings": float(len(got.t_s)),
        **{f"mode_{k}": float(v) for k, v in summary.time_alignment.items()},
    }


@pytest.mark.slow
def test_pings_are_placed_at_their_time_of_validity_over_loopback(tmp_path: Path) -> None:
    aligned = _served_vs_recorded(tmp_path, True)
    unaligned = _served_vs_recorded(tmp_path, False)
    print(f"aligned {aligned}\nunaligned {unaligned}")
    assert aligned["pings"] > 250 and unaligned["pings"] > 250
    # Unaligned, a ping takes the pose 0.3 s later: a turning vehicle's heading is off by its
    # turn over that time. Aligned, by the interpolation between two poses (none here: the
    # poses are sampled with the pings) and the millisecond of time_boot_ms.
    assert unaligned["heading_p95"] > 1.0
    assert aligned["heading_p95"] < 0.05 and aligned["position_p95"] < 0.005
    assert aligned["mode_dvl-clock"] > 0.9 * aligned["pings"]
    # A DVL whose clock was never set (years off) is aligned by its own transmission delay.
    offset = _served_vs_recorded(tmp_path, True, clock_offset_s=3 * 365 * 86400.0)
    print(f"DVL clock off {offset}")
    assert offset.get("mode_dvl-clock", 0.0) == 0.0 and offset["mode_dvl-latency"] > 0.9 * offset["pings"]
    assert offset["heading_p95"] < 0.1
