"""VehicleState from MAVLink messages as pymavlink encodes and decodes them: frames (NED to
ENU, yaw to compass heading), armed and mode from the autopilot's heartbeat only, pilot yaw
from the GCS's MANUAL_CONTROL outside the deadband only, NaN attitude refused."""

from __future__ import annotations

import math
import os

os.environ.setdefault("MAVLINK20", "1")

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav

from seaspline.live.vehicle import VehicleState, camtilt_pitch_deg


def _wire(msg: mav.MAVLink_message, system: int, component: int) -> mav.MAVLink_message:
    """``msg`` packed by a sender with these ids and parsed back, as a link would give it."""
    sender = mav.MAVLink(None, srcSystem=system, srcComponent=component)
    data = msg.pack(sender)
    return mav.MAVLink(None).decode(bytearray(data))


def test_frames_modes_and_the_pilot_override() -> None:
    enc = mav.MAVLink(None)
    v = VehicleState()
    v.update(_wire(enc.heartbeat_encode(12, 3, 128 | 1, 2, 4), 1, 1), 10.0)
    assert v.armed and v.custom_mode == 2 and v.heartbeat_t_s == 10.0
    # A heartbeat from another component (a camera) does not count as the autopilot's.
    v.update(_wire(enc.heartbeat_encode(30, 8, 0, 0, 4), 1, 100), 11.0)
    assert v.armed and v.heartbeat_t_s == 10.0
    v.update(_wire(enc.attitude_encode(0, 0.1, -0.05, -math.pi / 2, 0, 0, 0), 1, 1), 12.0)
    assert v.heading_deg == pytest.approx(270.0) and v.roll_deg == pytest.approx(math.degrees(0.1))
    v.update(_wire(enc.local_position_ned_encode(0, 10.0, -4.0, 25.0, 0, 0, 0), 1, 1), 12.5)
    assert (v.east_m, v.north_m, v.up_m) == pytest.approx((-4.0, 10.0, -25.0))
    v.update(_wire(enc.gps_global_origin_encode(366000000, -1219000000, 0), 1, 1), 13.0)
    assert v.origin_latitude_deg == pytest.approx(36.6) and v.origin_longitude_deg == pytest.approx(-121.9)
    v.update(_wire(enc.vfr_hud_encode(0, 0, 90, 0, -31.5, 0), 1, 1), 13.5)
    assert v.depth_m == pytest.approx(31.5)
    # Pilot yaw: only from the GCS id and only outside the deadband.
    v.update(_wire(enc.manual_control_encode(1, 0, 0, 500, 50, 0), 255, 190), 14.0)
    assert not v.pilot_yawed_since(0.0)
    v.update(_wire(enc.manual_control_encode(1, 0, 0, 500, 600, 0), 42, 1), 14.5)
    assert not v.pilot_yawed_since(0.0)
    v.update(_wire(enc.manual_control_encode(1, 0, 0, 500, -600, 0), 255, 190), 15.0)
    assert v.pilot_yawed_since(15.0) and not v.pilot_yawed_since(15.1)
    v.update(_wire(enc.attitude_encode(0, math.nan, 0, 0, 0, 0, 0), 1, 1), 16.0)
    assert v.rejected == 1 and v.attitude_t_s == 12.0
    assert v.counts is not None and v.counts["MANUAL_CONTROL"] == 3


def test_camtilt_is_kept_and_means_the_mount_pitch_it_was_sent_for() -> None:
    link = mav.MAVLink(None, srcSystem=1, srcComponent=1)
    v = VehicleState()
    for pitch in (-90.0, -45.0, 0.0, 30.0):
        # ArduSub's formula (GCS_MAVLINK_Sub::send_info) for a servo spanning -90..30 deg.
        n = 2.0 * (pitch + 90.0) / 120.0 - 1.0
        msg = link.named_value_float_encode(0, b"CamTilt", 1.0 - (n / 2.0 + 0.5))
        msg.pack(link)
        v.update(mav.MAVLink(None).decode(msg.get_msgbuf()), 5.0)
        assert camtilt_pitch_deg(v.camtilt, (-90.0, 30.0)) == pytest.approx(pitch, abs=1e-4)
    assert v.camtilt_t_s == 5.0
