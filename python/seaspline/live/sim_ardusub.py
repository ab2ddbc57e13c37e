"""The simulated vehicle's autopilot: ArduSub over MAVLink, and the pilot's GCS beside it.

:class:`SimArduSub` sends HEARTBEAT (MAV_TYPE_SUBMARINE, the simulated arming and mode, ALT_HOLD
at the start) and SYSTEM_TIME at 1 Hz of simulated time, ATTITUDE and LOCAL_POSITION_NED at
each sample's time (``time_boot_ms`` the simulated time); every SET_ATTITUDE_TARGET,
GIMBAL_MANAGER_SET_PITCHYAW (or MAV_CMD_DO_MOUNT_CONTROL) and STATUSTEXT it receives is kept
(:class:`Received`). As ArduSub: a SET_ATTITUDE_TARGET counts only with the throttle-ignore
bit, only armed in ALT_HOLD or SURFTRAK, and holds 5 s; mode and arming change on request
(SET_MODE, MAV_CMD_DO_SET_MODE, MAV_CMD_COMPONENT_ARM_DISARM).

The pilot's GCS (system 255): MANUAL_CONTROL every step, the yaw stick ``r`` and the buttons
as the scheduled :class:`seaspline.live.sim_events.SimEvent` s say (how a test moves the
stick).
"""

from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from seaspline.live.mavlink_out import mavutil  # MAVLink 2 (set up there)
from seaspline.live.safety import ALT_HOLD, COMMANDED_MODES
from seaspline.live.sim_clock import EPOCH_S

if TYPE_CHECKING:
    from seaspline.live.sim_vertical import SimVertical

mav = mavutil.mavlink


@dataclass
class Received:
    """Messages the simulated vehicle got, with the simulated time they arrived."""

    attitude_targets: list[tuple[float, float, int]] = field(default_factory=list)
    #: The monotonic wall time each attitude target arrived, s.
    attitude_target_wall_s: list[float] = field(default_factory=list)
    gimbal_pitch_deg: list[tuple[float, float]] = field(default_factory=list)
    status: list[str] = field(default_factory=list)


class SimArduSub:
    """ArduSub's MAVLink side on ``mavlink`` (a pymavlink connection string, system 1); see
    the module docstring. :meth:`receive` runs in a thread until ``stop`` is set."""

    def __init__(self, mavlink: str, stop: threading.Event) -> None:
        self.link: Any = mavutil.mavlink_connection(
            mavlink, source_system=1, source_component=1, dialect="ardupilotmega"
        )
        self._stop = stop
        self.received = Received()
        self.custom_mode = ALT_HOLD
        self.armed = True
        #: The simulated time of the step being flown, s: what arrives is stamped with it.
        self.t_s = 0.0
        self._last_beat = -math.inf
        self._target: tuple[float, float] | None = None  # (sim time received, heading)
        self.tilt_deg: float | None = None  # the last gimbal pitch received, as depression
        #: The local frame's origin in the terrain's CRS (east, north m) and as WGS 84
        #: (latitude, longitude deg), when the terrain has a CRS.
        self.origin_en = (0.0, 0.0)
        self.origin_ll: tuple[float, float] | None = None
        #: The vertical mode flying the height (sim-vehicle --vertical; None: held).
        self.vertical: SimVertical | None = None

    def receive(self) -> None:
        """Take in what arrives over MAVLink until stopped (a thread): attitude targets, gimbal
        pitches, mode and arming requests and status texts; the rest goes to the vertical mode."""
        while not self._stop.is_set():
            try:
                m = self.link.recv_match(blocking=True, timeout=0.2)
            except Exception:  # garbage on the link never stops the simulated autopilot
                continue
            if m is None:
                continue
            kind = m.get_type()
            if kind == "SET_ATTITUDE_TARGET" and m.type_mask & mav.ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE:
                w, _, _, z = m.q
                yaw = math.degrees(2.0 * math.atan2(z, w)) % 360.0
                self.received.attitude_targets.append((self.t_s, yaw, int(m.type_mask)))
                self.received.attitude_target_wall_s.append(time.monotonic())
                # ArduSub takes the target only armed and in a mode that applies it.
                if self.armed and self.custom_mode in COMMANDED_MODES:
                    self._target = (self.t_s, yaw)
            elif kind == "GIMBAL_MANAGER_SET_PITCHYAW":
                self.received.gimbal_pitch_deg.append((self.t_s, math.degrees(m.pitch)))
                self.tilt_deg = -math.degrees(m.pitch)
            elif kind == "COMMAND_LONG":
                self._command_long(m)
            elif kind == "SET_MODE" and m.target_system == 1:
                self.custom_mode = int(m.custom_mode)
            elif kind == "STATUSTEXT":
                self.received.status.append(str(m.text))
            elif self.vertical is not None:  # DISTANCE_SENSOR, depth targets (sim_vertical)
                self.vertical.handle_message(m, self.armed, self.custom_mode)

    def _command_long(self, m: Any) -> None:
        if m.command == mav.MAV_CMD_DO_MOUNT_CONTROL:
            self.received.gimbal_pitch_deg.append((self.t_s, float(m.param1)))
            self.tilt_deg = -float(m.param1)
        elif m.command == mav.MAV_CMD_DO_SET_MODE:
            self.custom_mode = int(m.param2)
        elif m.command == mav.MAV_CMD_COMPONENT_ARM_DISARM:
            self.armed = bool(m.param1)

    def set_origin(self, crs: str, east_m: float, north_m: float) -> None:
        """Centre the local frame (LOCAL_POSITION_NED) on ``east_m, north_m`` of ``crs`` and
        report that point as GPS_GLOBAL_ORIGIN."""
        from pyproj import Transformer

        lon, lat = Transformer.from_crs(crs, "EPSG:4326", always_xy=True).transform(east_m, north_m)
        self.origin_en, self.origin_ll = (east_m, north_m), (float(lat), float(lon))

    def heartbeat(self) -> None:
        """Our HEARTBEAT: a submarine, ArduPilot, the simulated arming and mode."""
        base = mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (mav.MAV_MODE_FLAG_SAFETY_ARMED if self.armed else 0)
        self.link.mav.heartbeat_send(
            mav.MAV_TYPE_SUBMARINE,
            mav.MAV_AUTOPILOT_ARDUPILOTMEGA,
            base,
            self.custom_mode,
            mav.MAV_STATE_ACTIVE,
        )

    def manual_control(self, r: int, buttons: int) -> None:
        """The pilot's GCS: MANUAL_CONTROL from system 255 (yaw stick, buttons)."""
        self.link.mav.srcSystem = 255
        try:
            self.link.mav.manual_control_send(1, 0, 0, 500, r, buttons)
        finally:
            self.link.mav.srcSystem = 1

    def goal_heading(self, t_s: float, pilot_deg: float) -> float:
        """ArduSub's rule: a target with the throttle-ignore bit holds for 5 s (armed, in a
        commanded mode), else the pilot's heading."""
        fresh = (
            self._target is not None
            and t_s - self._target[0] < 5.0
            and self.armed
            and self.custom_mode in COMMANDED_MODES
        )
        return self._target[1] if fresh and self._target is not None else pilot_deg

    def send_1hz(self, t_s: float, mavlink_up: bool, foreign: bool) -> None:
        """At simulated ``t_s``, once a simulated second: another vehicle's HEARTBEAT while
        ``foreign``; ours, SYSTEM_TIME, GPS_GLOBAL_ORIGIN, CamTilt and RFTarget while
        ``mavlink_up``."""
        if foreign and t_s - self._last_beat >= 1.0:
            # Another vehicle on the link: its HEARTBEATs must not be taken for ours.
            self.link.mav.srcSystem = 2
            try:
                self.link.mav.heartbeat_send(
                    mav.MAV_TYPE_SUBMARINE,
                    mav.MAV_AUTOPILOT_ARDUPILOTMEGA,
                    mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                    19,
                    3,
                )
            finally:
                self.link.mav.srcSystem = 1
        if mavlink_up and t_s - self._last_beat >= 1.0:
            self.heartbeat()
            # The autopilot's clock (its RTC set, as BlueOS sets it from the topside).
            self.link.mav.system_time_send(round((EPOCH_S + t_s) * 1e6), int(t_s * 1000.0))
            if self.origin_ll is not None:
                lat, lon = self.origin_ll
                self.link.mav.gps_global_origin_send(round(lat * 1e7), round(lon * 1e7), 0)
            if self.tilt_deg is not None:
                # ArduSub's CamTilt: the tilt servo's output, normalised to 0..1, for a
                # mount spanning -90..30 deg (the commander's default clamp).
                n = 2.0 * (-self.tilt_deg + 90.0) / 120.0 - 1.0
                self.link.mav.named_value_float_send(int(t_s * 1000.0), b"CamTilt", 1.0 - (n / 2.0 + 0.5))
            if self.vertical is not None:  # ArduSub's RFTarget (GCS_MAVLink_Sub.cpp send_info)
                rf = self.vertical.rangefinder_target_m
                self.link.mav.named_value_float_send(int(t_s * 1000.0), b"RFTarget", rf)
            self._last_beat = t_s

    def send_navigation(
        self, t_s: float, position_enu_m: tuple[float, float, float], attitude_deg: tuple[float, float, float]
    ) -> None:
        """ATTITUDE and LOCAL_POSITION_NED (from the local frame's origin) at simulated ``t_s``."""
        heading, pitch, roll = attitude_deg
        boot_ms = int(t_s * 1000.0)
        self.link.mav.attitude_send(
            boot_ms, math.radians(roll), math.radians(pitch), math.radians(heading), 0.0, 0.0, 0.0
        )
        east, north, up = position_enu_m
        east, north = east - self.origin_en[0], north - self.origin_en[1]
        self.link.mav.local_position_ned_send(boot_ms, north, east, -up, 0.0, 0.0, 0.0)
