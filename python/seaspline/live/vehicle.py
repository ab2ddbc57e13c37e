"""The vehicle as its MAVLink stream describes it: :class:`VehicleState` takes every message
(pymavlink objects) with its receive time and keeps what the live loop and the safety gate
need, converted once here into the project's frames (ENU metres, compass degrees;
:mod:`seaspline.frames`).

- HEARTBEAT from the autopilot (``autopilot_system``, component 1): armed
  (MAV_MODE_FLAG_SAFETY_ARMED) and the custom mode (ArduSub: 2 ALT_HOLD, 21 SURFTRAK);
- ATTITUDE: roll, pitch, yaw (NED, radians) as roll / pitch / compass heading in degrees;
- LOCAL_POSITION_NED (x north, y east, z down, from the EKF origin) as east / north / up;
  both also into :attr:`VehicleState.history` at their ``time_boot_ms``
  (:mod:`seaspline.live.time_alignment`);
- SYSTEM_TIME: ``time_unix_usec - time_boot_ms`` (when the autopilot's clock is set);
- GLOBAL_POSITION_INT and GPS_GLOBAL_ORIGIN: latitude / longitude (1e-7 deg), heights (mm);
- VFR_HUD: ``alt`` (m; below the surface, negative) as depth;
- NAMED_VALUE_FLOAT ``RFTarget``: SURFTRAK's range target, m (negative: none);
- NAMED_VALUE_FLOAT ``CamTilt``: ArduSub's camera tilt servo output, normalised to 0..1
  (``1 - (norm / 2 + 0.5)`` of the mount-tilt channel, ``GCS_MAVLINK_Sub::send_info`` in
  ``ArduPilot/ardupilot`` at commit 000430d), kept as received (:func:`camtilt_pitch_deg`
  turns it into a mount pitch for a known range);
- MANUAL_CONTROL from the GCS (``gcs_system``): the yaw axis ``r`` (-1000..1000) outside
  ``yaw_deadband`` is pilot yaw input, which releases the command (docs/live.md "Safety"),
  and a press (rising edge) of joystick button ``enable_button`` re-enables it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from seaspline.live.time_alignment import PoseHistory

NAN = math.nan
ARMED_FLAG = 128  # MAV_MODE_FLAG_SAFETY_ARMED


@dataclass
class VehicleState:
    """The latest of each quantity and when it arrived (monotonic s; NaN = never)."""

    autopilot_system: int = 1
    gcs_system: int = 255
    yaw_deadband: int = 100
    heartbeat_t_s: float = NAN
    armed: bool = False
    custom_mode: int = -1
    attitude_t_s: float = NAN
    roll_deg: float = NAN
    pitch_deg: float = NAN
    heading_deg: float = NAN
    position_t_s: float = NAN
    east_m: float = NAN
    north_m: float = NAN
    up_m: float = NAN
    global_t_s: float = NAN
    latitude_deg: float = NAN
    longitude_deg: float = NAN
    origin_latitude_deg: float = NAN
    origin_longitude_deg: float = NAN
    origin_altitude_m: float = NAN
    depth_t_s: float = NAN
    depth_m: float = NAN
    pilot_yaw_t_s: float = NAN
    camtilt: float = NAN
    camtilt_t_s: float = NAN
    #: ArduSub's SURFTRAK range target (NAMED_VALUE_FLOAT ``RFTarget``), m; NaN: none.
    rangefinder_target_m: float = NAN
    #: The joystick button (MANUAL_CONTROL ``buttons`` bit) that re-enables commanding.
    enable_button: int | None = None
    enable_press_t_s: float = NAN
    _buttons: int = 0
    #: Attitude and position on the autopilot's boot clock (the pose at a ping's validity).
    history: PoseHistory = field(default_factory=PoseHistory)
    #: SYSTEM_TIME's ``time_unix_usec - time_boot_ms``, s (NaN: none yet, or the clock unset).
    unix_minus_boot_s: float = NAN
    #: Messages seen per type, and those that could not be used (wrong fields, NaN).
    counts: dict[str, int] | None = None
    rejected: int = 0

    def update(self, msg: Any, t_s: float) -> None:
        """Take one pymavlink message received at ``t_s``."""
        if self.counts is None:
            self.counts = {}
        kind = msg.get_type()
        self.counts[kind] = self.counts.get(kind, 0) + 1
        src = msg.get_srcSystem()
        try:
            if kind == "HEARTBEAT" and src == self.autopilot_system and msg.get_srcComponent() == 1:
                self.heartbeat_t_s = t_s
                self.armed = bool(msg.base_mode & ARMED_FLAG)
                self.custom_mode = int(msg.custom_mode)
            elif kind == "ATTITUDE" and src == self.autopilot_system:
                r, p, y = float(msg.roll), float(msg.pitch), float(msg.yaw)
                if not all(map(math.isfinite, (r, p, y))):
                    self.rejected += 1
                    return
                self.roll_deg, self.pitch_deg = math.degrees(r), math.degrees(p)
                self.heading_deg = math.degrees(y) % 360.0
                self.attitude_t_s = t_s
                boot = int(msg.time_boot_ms) * 1e-3
                self.history.add_attitude(boot, self.heading_deg, self.pitch_deg, self.roll_deg, t_s)
            elif kind == "LOCAL_POSITION_NED" and src == self.autopilot_system:
                x, y, z = float(msg.x), float(msg.y), float(msg.z)
                if not all(map(math.isfinite, (x, y, z))):
                    self.rejected += 1
                    return
                self.east_m, self.north_m, self.up_m = y, x, -z
                self.position_t_s = t_s
                self.history.add_position(int(msg.time_boot_ms) * 1e-3, y, x, -z, t_s)
            elif kind == "SYSTEM_TIME" and src == self.autopilot_system:
                if int(msg.time_unix_usec) > 0:
                    self.unix_minus_boot_s = int(msg.time_unix_usec) * 1e-6 - int(msg.time_boot_ms) * 1e-3
            elif kind == "GLOBAL_POSITION_INT" and src == self.autopilot_system:
                self.latitude_deg, self.longitude_deg = msg.lat * 1e-7, msg.lon * 1e-7
                self.global_t_s = t_s
            elif kind == "GPS_GLOBAL_ORIGIN":
                self.origin_latitude_deg = msg.latitude * 1e-7
                self.origin_longitude_deg = msg.longitude * 1e-7
                self.origin_altitude_m = msg.altitude * 1e-3
            elif kind == "VFR_HUD" and src == self.autopilot_system:
                self.depth_m = -float(msg.alt)
                self.depth_t_s = t_s
            elif kind == "NAMED_VALUE_FLOAT" and src == self.autopilot_system:
                name = msg.name.decode() if isinstance(msg.name, bytes) else str(msg.name)
                name = name.rstrip("\x00")
                if name == "CamTilt" and math.isfinite(float(msg.value)):
                    self.camtilt, self.camtilt_t_s = float(msg.value), t_s
                elif name == "RFTarget" and math.isfinite(float(msg.value)):
                    # SURFTRAK's range target, m; negative when it has none.
                    self.rangefinder_target_m = float(msg.value) if msg.value > 0 else NAN
            elif kind == "MANUAL_CONTROL" and src == self.gcs_system:
                if abs(int(msg.r)) > self.yaw_deadband:
                    self.pilot_yaw_t_s = t_s
                buttons = int(msg.buttons)
                if self.enable_button is not None:
                    bit = 1 << self.enable_button
                    if buttons & bit and not self._buttons & bit:
                        self.enable_press_t_s = t_s
                self._buttons = buttons
        except (AttributeError, TypeError, ValueError):
            self.rejected += 1

    def enable_pressed_since(self, t_s: float) -> bool:
        """The re-enable button was pressed at or after ``t_s``."""
        return math.isfinite(self.enable_press_t_s) and self.enable_press_t_s >= t_s

    def pilot_yawed_since(self, t_s: float) -> bool:
        """Pilot yaw input arrived at or after ``t_s``."""
        return math.isfinite(self.pilot_yaw_t_s) and self.pilot_yaw_t_s >= t_s


def camtilt_pitch_deg(camtilt: float, pitch_range_deg: tuple[float, float]) -> float:
    """The mount pitch (degrees) that ArduSub's ``CamTilt`` value (0..1) means for a mount
    whose servo spans ``pitch_range_deg`` (MNT1_PITCH_MIN, MNT1_PITCH_MAX) without reversal:
    CamTilt = 1 - (n / 2 + 0.5) for the servo's normalised output n in [-1, 1]."""
    n = 1.0 - 2.0 * camtilt
    lo, hi = pitch_range_deg
    return lo + (n + 1.0) / 2.0 * (hi - lo)
