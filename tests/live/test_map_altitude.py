"""Terrain-following altitude (docs/live.md "Terrain-following altitude"): ArduSub's SURFTRAK
and ALT_HOLD as modelled in seaspline.live.ardusub_vertical, fed in process by the map's
guarded range, and one DISTANCE_SENSOR / depth target through pymavlink on loopback UDP."""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np
import pytest

from seaspline.live.ardusub_vertical import (
    PITCH_270,
    ArduSubVertical,
    RangeStatus,
    VerticalController,
    VerticalParams,
)
from seaspline.live.map_altitude import BeamRelief, MapAltitude, min_beam_vertical_m
from seaspline.live.mavlink_out import DEPTH_ONLY_TYPE_MASK, MavlinkCommander, mavutil
from seaspline.live.safety import ALT_HOLD
from seaspline.live.sim_vehicle import free_udp_port
from seaspline.live.sim_vertical import SimVertical
from seaspline.live.terrain_follow import FollowConfig, follow_terrain

ROUGH = "rocky-reef"


def _run(feed: str, **kw: object) -> dict[str, Any]:
    cfg = FollowConfig(site=ROUGH, feed=feed, speed_m_s=0.3, duration_s=120.0, **kw)  # type: ignore[arg-type]
    metrics: dict[str, Any] = follow_terrain(cfg)["metrics"]
    return metrics


def test_surftrak_rangefinder_rules_as_coded() -> None:
    v = ArduSubVertical("surftrak", up_m=-20.0)
    # Wrong orientation: refused; no reading for 0.5 s: no data.
    assert not v.distance_sensor(0.0, 300, 0, 5000, orientation=0)
    v.advance(0.6)
    assert v.rangefinder.status is RangeStatus.NO_DATA and v.rangefinder_target_m < 0
    # Three good reads make it healthy; the first healthy reading sets the target (reset filter).
    v.distance_sensor(0.6, 300, 0, 5000, PITCH_270)
    v.advance(0.8)
    assert v.rangefinder.valid_count >= 3 and v.state.alt_healthy
    assert v.rangefinder_target_m == pytest.approx(3.0)
    # A held reading keeps counting until the MAVLink timeout, then SURFTRAK keeps its target.
    v.advance(1.2)
    assert v.rangefinder.status is RangeStatus.NO_DATA and v.rangefinder_target_m == pytest.approx(3.0)
    # A target below the rangefinder's minimum is refused (and resets), as set_rangefinder_target_cm.
    assert not v.set_rangefinder_target_cm(5.0) and v.rangefinder_target_m < 0
    # Above SURFTRAK_DEPTH no target is set.
    w = ArduSubVertical("surftrak", up_m=-0.2)
    for k in range(10):
        w.distance_sensor(0.05 * k, 300, 0, 5000, PITCH_270)
        w.advance(0.05 * (k + 1))
    assert w.rangefinder_target_m < 0


def test_surftrak_holds_the_range_over_a_step() -> None:
    """The seabed rises 1 m: the vehicle climbs within the speed limit and settles at the target
    (after an overshoot: the filtered range lags the vehicle's own climb, so the terrain estimate
    rises with it; measured 2026-12-25 0.48 m with the log-fitted 0.8 /s and 1.9 s lag, 0.24 m
    with the earlier 1.0 /s and 0.3 s, 0.77 m while the acceleration limit was wrongly applied:
    see test_the_vertical_controller_reaches_its_acceleration_limit)."""
    v = ArduSubVertical("surftrak", up_m=-20.0, target_m=3.0)
    ground, t = -23.0, 0.0
    ups = []
    while t < 60.0:
        if t > 10.0:
            ground = -22.0
        v.distance_sensor(t, round((v.up_m - ground) * 100), 0, 5000, PITCH_270)
        t += 0.2
        v.advance(t)
        ups.append(v.up_m)
    speeds = np.abs(np.diff(ups)) / 0.2
    assert v.up_m - ground == pytest.approx(3.0, abs=0.05)
    assert speeds.max() <= v.p.max_speed_up_m_s + 1e-6


@pytest.mark.parametrize("dt_s", [0.02, 0.005])
def test_the_vertical_controller_reaches_its_acceleration_limit(dt_s: float) -> None:
    """A 5 m depth step: the vehicle's acceleration comes near ``max_accel_m_s2`` and never
    over it, whatever the controller's step (the limit once applied to the demand relative to
    the lagging vehicle's velocity, bounding it by max_accel * dt / velocity_tau: 0.067 m/s^2
    at 1 m/s^2, 0.02 s, 0.3 s, and 0.017 m/s^2 at 0.005 s)."""
    p = VerticalParams(control_dt_s=dt_s, velocity_tau_s=0.3)  # a lag the limit shows through
    c = VerticalController(p, up_m=-20.0)
    c.pos_desired_m = -15.0
    vel = []
    for _ in range(round(10.0 / dt_s)):
        c.step(dt_s)
        vel.append(c.vel_m_s)
    accel = np.diff(vel) / dt_s
    assert 0.7 * p.max_accel_m_s2 < accel.max() <= p.max_accel_m_s2 + 1e-9  # measured 0.81-0.82
    assert max(vel) == pytest.approx(p.max_speed_up_m_s, abs=1e-6)


def test_the_guard_never_lets_the_map_range_exceed_the_beams() -> None:
    src = MapAltitude(source="map")
    dirs = np.array([[0.27, 0.27, -0.92], [-0.27, 0.27, -0.92], [-0.27, -0.27, -0.92], [0.27, -0.27, -0.92]])
    ranges = np.array([3.2, 2.0, np.nan, 3.3])

    class Deep:  # a map 5 m below the vehicle
        def intersect(self, o: object, d: object, max_range_m: float = 0.0) -> object:
            return type("H", (), {"range_m": np.array([5.0])})()

    s = src.ping(0.0, np.zeros(3), dirs, ranges, 2.8, Deep())
    assert s.range_m == pytest.approx(min_beam_vertical_m(ranges, dirs)) and s.source == "map-guarded"
    # No map: the DVL's altitude, flagged and counted.
    s = src.ping(0.2, np.zeros(3), dirs, ranges, 2.8, None)
    assert s.source == "dvl-fallback" and s.range_m == 2.8 and src.fallbacks == 1


def test_beam_relief_recovers_a_map_offset_and_slope_and_forgets_old_hits() -> None:
    """Hits 1 m above a planar map, on ground tilted across the track: the residual at a point
    inside the hits is the plane's (brute force: the plane's height less the map's), and hits
    older than the window are not used."""
    from seaspline._core import SplineSurface

    x = np.linspace(-50.0, 50.0, 101)
    ee, _ = np.meshgrid(x, x)
    surface = SplineSurface.fit_dem(x, x, -10.0 + 0.1 * ee, 50.0)
    relief = BeamRelief(window_s=8.0)
    rng = np.random.default_rng(5)
    for i in range(40):
        hits = np.column_stack([0.06 * i + rng.uniform(-1.2, 1.2, 4), rng.uniform(-1.2, 1.2, 4), np.zeros(4)])
        hits[:, 2] = -9.0 + 0.1 * hits[:, 0] + 0.2 * hits[:, 1]
        relief.add(0.2 * i, hits)
    for north in (0.0, 0.5, -0.7):
        dz, n = relief.at(8.0, np.array([2.0, north]), surface)
        assert n >= 100 and dz == pytest.approx(1.0 + 0.2 * north, abs=2e-3)
    assert math.isnan(relief.at(30.0, np.array([2.0, 0.0]), surface)[0])  # all older than 8 s
    assert math.isnan(relief.at(8.0, np.array([40.0, 0.0]), surface)[0])  # nothing near


def test_map_fed_surftrak_never_exceeds_the_guard_over_a_rough_site() -> None:
    m = _run("map")
    assert m["guard_violations"] == 0 and m["fallbacks"] == 0
    assert m["min_altitude_m"] > 2.0  # target 3 m (measured 2026-12-25 2.80; 2.70 before the log fit)


@pytest.mark.slow
@pytest.mark.parametrize("fault", [(3.0, 0.0, 0.0), (0.0, 0.0, -2.0), (3.0, 0.0, -2.0)])
def test_a_wrong_map_cannot_take_surftrak_below_the_guard(fault: tuple[float, float, float]) -> None:
    m = _run("map", map_fault_m=fault)
    assert m["guard_violations"] == 0
    assert m["min_altitude_m"] > 2.0  # measured 2026-12-25 2.80 each, as the right map (2.70 before)


@pytest.mark.slow
@pytest.mark.xfail(
    strict=True,
    reason="measured 2026-12-25 with the log-fitted vertical model: map-fed RMS 0.48 m vs raw 0.15 m, "
    "the guard cutting 583 of 600 pings (before the fit 0.47 vs 0.12 m, 586; docs/results.md)",
)
def test_map_fed_surftrak_halves_the_raw_altitude_error() -> None:
    raw, mapped = _run("dvl"), _run("map")
    assert mapped["rms_m"] <= 0.5 * raw["rms_m"]


@pytest.mark.parametrize("fault", [(0.0, 0.0, -2.0), (3.0, 0.0, -2.0)])
def test_a_wrong_map_cannot_take_althold_below_the_min_altitude(fault: tuple[float, float, float]) -> None:
    """ALT_HOLD on a map 2 m too deep (and shifted 3 m): the beams' residuals put it back on the
    ground (measured 2026-12-25 with the log-fitted vertical model: 2.39 m least altitude, as on
    the right map; 2.35 m before the fit); read as it is, the floor over the beams' ground alone
    let the vehicle down to 0.83 m (0.39-0.61 m before the fit, 0.92-0.95 m with the acceleration
    fix alone)."""
    m = _run("althold", map_fault_m=fault)
    assert m["min_altitude_m"] >= 1.0 and m["rms_m"] < 0.5
    plain = _run("althold", map_fault_m=fault, beam_relief=False)
    assert plain["min_altitude_m"] < m["min_altitude_m"] - 0.5


def test_distance_sensor_and_depth_target_over_loopback_udp() -> None:
    """The commander's messages, encoded by pymavlink, decoded by the simulated ArduSub."""
    port = free_udp_port()
    peer = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", dialect="ardupilotmega")
    link = MavlinkCommander(f"udpout:127.0.0.1:{port}")
    sim = SimVertical("surftrak", "mavlink")
    alt = SimVertical("althold", "mavlink")
    try:
        got: list[object] = []
        deadline = time.monotonic() + 10.0
        while len(got) < 2 and time.monotonic() < deadline:
            link.send_distance_sensor(2.734, 5, 5000)
            link.send_depth_target(-31.5)
            m = peer.recv_match(
                type=["DISTANCE_SENSOR", "SET_POSITION_TARGET_GLOBAL_INT"], blocking=True, timeout=0.5
            )
            if m is not None and m.get_type() not in {g.get_type() for g in got}:  # type: ignore[attr-defined]
                got.append(m)
        assert len(got) == 2
        for m in got:
            sim.handle_message(m, True, 21)
            alt.handle_message(m, True, ALT_HOLD)
        ds = next(m for m in got if m.get_type() == "DISTANCE_SENSOR")  # type: ignore[attr-defined]
        assert (ds.current_distance, ds.orientation, ds.min_distance, ds.max_distance) == (273, 25, 5, 5000)  # type: ignore[attr-defined]
        tgt = next(m for m in got if m.get_type() == "SET_POSITION_TARGET_GLOBAL_INT")  # type: ignore[attr-defined]
        assert tgt.type_mask == DEPTH_ONLY_TYPE_MASK and not tgt.type_mask & 4  # type: ignore[attr-defined]
        # SURFTRAK takes the range; ALT_HOLD takes the depth (another mode would not).
        sim.up_at(0.0, np.zeros(2), -30.0)
        sim.up_at(0.3, np.zeros(2), -30.0)
        assert sim.model is not None and sim.model.rangefinder.distance_m == pytest.approx(2.73)
        alt.up_at(0.0, np.zeros(2), -30.0)
        alt.up_at(0.1, np.zeros(2), -30.0)
        assert alt.model is not None and alt.model.ctrl.pos_desired_m == pytest.approx(-31.5)
        ignored = SimVertical("althold", "mavlink")
        ignored.handle_message(tgt, True, 21)
        assert ignored.depth_targets_ignored == 1 and math.isfinite(ds.current_distance)  # type: ignore[attr-defined]
    finally:
        link.close()
        peer.close()


@pytest.mark.parametrize("vertical", ["surftrak", "althold"])
def test_sim_vehicle_flies_its_vertical_modes_from_the_command_line(vertical: str, tmp_path: Any) -> None:
    """``seaspline sim-vehicle --vertical ...`` end to end with a DVL client (a plain socket):
    it runs and exits 0 (it once died on a name imported for typing only)."""
    import socket
    import threading

    from seaspline.cli import main

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = int(s.getsockname()[1])
    result: dict[str, int] = {}
    argv = [
        "sim-vehicle",
        "--site",
        "soquel-4",
        "--duration-s",
        "3",
        "--speed",
        "20",
        "--dvl-port",
        str(port),
    ]
    argv += ["--mavlink", f"udpout:127.0.0.1:{free_udp_port()}", "--out", str(tmp_path / "out")]
    argv += ["--vertical", vertical, "--rangefinder", "mavlink"]
    th = threading.Thread(target=lambda: result.update(rc=main(argv)), daemon=True)
    th.start()
    deadline = time.monotonic() + 30.0
    client = None
    while client is None and time.monotonic() < deadline:
        try:
            client = socket.create_connection(("127.0.0.1", port), timeout=1.0)
        except OSError:
            time.sleep(0.1)
    th.join(timeout=60.0)
    if client is not None:
        client.close()
    assert result.get("rc") == 0
