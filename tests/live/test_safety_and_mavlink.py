"""The command gate (each safety rule on its own), the heading slew, and the MAVLink
messages as a pymavlink peer decodes them over loopback UDP: ArduSub's rules (yaw-only
quaternion, body rates and throttle ignored with bit 6 set, heartbeat as an onboard
controller, gimbal pitch in radians, names of at most 10 characters)."""

from __future__ import annotations

import math

import pytest
from pymavlink import mavutil

from seaspline.live.mavlink_out import YAW_ONLY_TYPE_MASK, MavlinkCommander, yaw_quaternion
from seaspline.live.safety import ALT_HOLD, CommandGate, HeadingSlew, LinkState, SafetySettings
from seaspline.live.sim_vehicle import free_udp_port

GOOD = LinkState(
    now_s=100.0,
    heartbeat_t_s=99.5,
    armed=True,
    custom_mode=ALT_HOLD,
    dvl_t_s=99.9,
    dvl_good_t_s=99.9,
    nav_t_s=99.9,
    command_valid=True,
    heading_held=False,
    heading_sigma_deg=2.0,
    pilot_yaw_input=False,
)


def test_all_rules_holding_sends() -> None:
    assert CommandGate().decide(GOOD).send


@pytest.mark.parametrize(
    ("change", "reason"),
    [
        ({"heartbeat_t_s": 97.0}, "heartbeat"),
        ({"heartbeat_t_s": math.nan}, "heartbeat"),
        ({"armed": False}, "disarmed"),
        ({"custom_mode": 19}, "mode is not"),
        ({"dvl_t_s": 98.9}, "DVL stale"),
        ({"dvl_good_t_s": 97.5}, "valid beams"),
        ({"nav_t_s": 98.0}, "navigation"),
        ({"command_valid": False}, "no valid command"),
        ({"heading_held": True}, "slope"),
        ({"heading_sigma_deg": 35.0}, "sigma"),
        ({"heading_sigma_deg": math.nan}, "sigma"),
    ],
)
def test_each_failing_rule_stops_sending_and_says_why(change: dict[str, object], reason: str) -> None:
    d = CommandGate().decide(GOOD._replace(**change))  # type: ignore[arg-type]
    assert not d.send and reason in d.reason


def test_pilot_yaw_input_latches_until_re_enabled() -> None:
    gate = CommandGate()
    assert not gate.decide(GOOD._replace(pilot_yaw_input=True)).send
    d = gate.decide(GOOD._replace(now_s=101.0))
    assert not d.send and "pilot" in d.reason  # stays released though the stick is centred
    gate.enable()
    assert gate.decide(GOOD).send


def test_heading_slew_rate_and_offset_limits() -> None:
    slew = HeadingSlew(SafetySettings(slew_deg_s=10.0, max_offset_deg=90.0))
    assert slew.step(0.0, 30.0, 350.0) == pytest.approx(350.0)  # first step starts at the vehicle
    assert slew.step(1.0, 30.0, 350.0) == pytest.approx(0.0)  # 10 deg/s across north
    assert slew.step(1.5, 30.0, 350.0) == pytest.approx(5.0)
    far = HeadingSlew(SafetySettings(slew_deg_s=1000.0, max_offset_deg=90.0))
    far.step(0.0, 0.0, 0.0)
    assert far.step(1.0, 170.0, 0.0) == pytest.approx(90.0)  # never 90+ deg from the vehicle


def test_messages_decode_by_ardusub_rules_over_loopback() -> None:
    port = free_udp_port()
    vehicle = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", dialect="ardupilotmega")
    cmd = MavlinkCommander(f"udpout:127.0.0.1:{port}", target_system=1, target_component=1)
    try:
        cmd.heartbeat()
        cmd.send_heading(123.0)
        assert cmd.send_tilt(120.0) == pytest.approx(-90.0)  # clamped to the mount's range
        cmd.send_tilt(60.0)
        cmd.named_float("SSHdg", 123.0)
        cmd.status("seaspline: commanding")
        got: dict[str, list[object]] = {}
        for _ in range(50):
            m = vehicle.recv_match(blocking=True, timeout=1.0)
            if m is None:
                break
            got.setdefault(m.get_type(), []).append(m)
            if len(got.get("STATUSTEXT", [])) >= 1:
                break
    finally:
        cmd.close()
        vehicle.close()
    hb = got["HEARTBEAT"][0]
    assert hb.type == mavutil.mavlink.MAV_TYPE_ONBOARD_CONTROLLER  # type: ignore[attr-defined]
    sat = got["SET_ATTITUDE_TARGET"][0]
    assert sat.type_mask == YAW_ONLY_TYPE_MASK and sat.type_mask & 64  # type: ignore[attr-defined]
    w, x, y, z = sat.q  # type: ignore[attr-defined]
    assert x == 0.0 and y == 0.0
    assert math.degrees(2.0 * math.atan2(z, w)) == pytest.approx(123.0, abs=1e-4)
    pitches = [math.degrees(m.pitch) for m in got["GIMBAL_MANAGER_SET_PITCHYAW"]]  # type: ignore[attr-defined]
    assert pitches == pytest.approx([-90.0, -60.0], abs=1e-4)
    nvf = got["NAMED_VALUE_FLOAT"][0]
    assert nvf.name == "SSHdg" and nvf.value == pytest.approx(123.0)  # type: ignore[attr-defined]
    with pytest.raises(ValueError, match="1-10"):
        MavlinkCommander.named_float(cmd, "SeasplineHdg", 1.0)
    assert yaw_quaternion(0.0) == [1.0, 0.0, 0.0, 0.0]
