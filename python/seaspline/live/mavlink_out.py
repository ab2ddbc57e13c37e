"""Commands to an ArduSub vehicle over MAVLink (pymavlink), by ArduSub's own rules
(docs/live.md "MAVLink output"; ``ArduSub/GCS_MAVLink_Sub.cpp`` and ``mode_althold.cpp`` in
``ArduPilot/ardupilot``):

- heading: SET_ATTITUDE_TARGET with a yaw-only quaternion (roll = pitch = 0), the body rates
  and the throttle ignored (type_mask bits 0-2 and 6: ArduSub takes an attitude target in
  ALT_HOLD and SURFTRAK only with the throttle-ignore bit), at 2-5 Hz; ArduSub holds it 5 s,
  so not sending is the release;
- camera tilt: GIMBAL_MANAGER_SET_PITCHYAW (radians, yaw NaN: unchanged) or
  MAV_CMD_DO_MOUNT_CONTROL (degrees), clamped to the mount's range;
- terrain-following altitude (:mod:`seaspline.live.map_altitude`): DISTANCE_SENSOR facing
  down (MAV_SENSOR_ROTATION_PITCH_270, what SURFTRAK reads with RNGFND1_TYPE = 10), and
  SET_POSITION_TARGET_GLOBAL_INT depth targets (ALT_HOLD takes ``alt`` when the Z-ignore bit
  is clear, as metres up from the EKF origin, whatever the frame);
- status for the pilot's GCS: NAMED_VALUE_FLOAT (names of at most 10 characters) and
  STATUSTEXT; HEARTBEAT as MAV_TYPE_ONBOARD_CONTROLLER.
"""

from __future__ import annotations

import math
import os
import time
from typing import Any

from seaspline.choices import TiltMessage

# GIMBAL_MANAGER_SET_PITCHYAW is a MAVLink 2 message: pymavlink picks the v2 dialects when
# this is set before a connection is made.
os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil

mavlink = mavutil.mavlink
__all__ = [
    "DEPTH_ONLY_TYPE_MASK",
    "YAW_ONLY_TYPE_MASK",
    "MavlinkCommander",
    "mavlink",
    "mavutil",
    "yaw_quaternion",
]

#: Ignore the three body rates and the throttle: the mask ArduSub requires (bit 6 = 64).
YAW_ONLY_TYPE_MASK = (
    mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE
    | mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE
    | mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE
    | mavlink.ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE
)
#: SET_POSITION_TARGET_GLOBAL_INT using only the altitude: every ignore bit but Z (bit 2),
#: so a mode that reads more (GUIDED) takes nothing from it (3579).
DEPTH_ONLY_TYPE_MASK = (
    mavlink.POSITION_TARGET_TYPEMASK_X_IGNORE
    | mavlink.POSITION_TARGET_TYPEMASK_Y_IGNORE
    | mavlink.POSITION_TARGET_TYPEMASK_VX_IGNORE
    | mavlink.POSITION_TARGET_TYPEMASK_VY_IGNORE
    | mavlink.POSITION_TARGET_TYPEMASK_VZ_IGNORE
    | mavlink.POSITION_TARGET_TYPEMASK_AX_IGNORE
    | mavlink.POSITION_TARGET_TYPEMASK_AY_IGNORE
    | mavlink.POSITION_TARGET_TYPEMASK_AZ_IGNORE
    | mavlink.POSITION_TARGET_TYPEMASK_YAW_IGNORE
    | mavlink.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE
)


def yaw_quaternion(heading_deg: float) -> list[float]:
    """The quaternion (w, x, y, z) of a pure yaw in NED: heading clockwise from north."""
    half = math.radians(heading_deg) / 2.0
    return [math.cos(half), 0.0, 0.0, math.sin(half)]


class MavlinkCommander:
    """A MAVLink endpoint that commands heading and camera tilt.

    Parameters
    ----------
    connection : str
        As pymavlink takes it: ``udpin:0.0.0.0:14550``, ``udpout:HOST:PORT``, ``tcp:HOST:PORT``.
    source_system, source_component : int
        This endpoint's ids (default component: MAV_COMP_ID_ONBOARD_COMPUTER).
    target_system, target_component : int
        The autopilot's.
    tilt_range_deg : tuple of float
        The mount's pitch range, degrees (the tilt is clamped to it).
    """

    def __init__(
        self,
        connection: str,
        source_system: int = 1,
        source_component: int = mavlink.MAV_COMP_ID_ONBOARD_COMPUTER,
        target_system: int = 1,
        target_component: int = 1,
        tilt_range_deg: tuple[float, float] = (-90.0, 30.0),
        tilt_message: TiltMessage = "gimbal-manager",
    ) -> None:
        self.link: Any = mavutil.mavlink_connection(
            connection,
            source_system=source_system,
            source_component=source_component,
            dialect="ardupilotmega",
        )
        self.target_system, self.target_component = target_system, target_component
        self.tilt_range_deg = tilt_range_deg
        self.tilt_message = tilt_message
        self._t0 = time.monotonic()
        self._tlog: Any = None
        self._tlog_lock: Any = None
        # The loop and its watchdog both send: one message at a time on the link (sequence
        # numbers, and a TCP link's bytes, never interleave).
        import threading

        send, send_lock = self.link.mav.send, threading.Lock()

        def locked_send(msg: Any, force_mavlink1: bool = False) -> None:
            with send_lock:
                send(msg, force_mavlink1=force_mavlink1)

        self.link.mav.send = locked_send

    def record_tlog(self, path: str | os.PathLike[str]) -> None:
        """Log every message sent, and those handed to :meth:`log_message`, to ``path``
        (appended) as a tlog: each a big-endian u64 of Unix microseconds and the message's
        bytes, the format pymavlink's logs and ``mavlogdump.py`` read. (pymavlink's own
        ``logfile`` misses what arrives on UDP links, so the receiver logs explicitly.)"""
        import threading

        self._tlog = open(path, "ab")  # noqa: SIM115 (closed in close())
        self._tlog_lock = threading.Lock()
        self.link.mav.set_send_callback(self.log_message)

    def log_message(self, msg: Any) -> None:
        """Append ``msg`` (sent or received) to the tlog when recording, stamped now."""
        if self._tlog is not None:
            import struct

            data = struct.pack(">Q", int(time.time() * 1e6)) + msg.get_msgbuf()
            with self._tlog_lock:
                self._tlog.write(data)

    def sync_tlog(self, fsync: bool) -> None:
        """Flush the tlog (and fsync it when asked)."""
        if self._tlog is not None:
            with self._tlog_lock:
                self._tlog.flush()
                if fsync:
                    os.fsync(self._tlog.fileno())

    def _boot_ms(self) -> int:
        return int((time.monotonic() - self._t0) * 1000.0) & 0xFFFFFFFF

    def heartbeat(self) -> None:
        """HEARTBEAT as an onboard controller (send at 1 Hz)."""
        self.link.mav.heartbeat_send(
            mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, mavlink.MAV_STATE_ACTIVE
        )

    def send_heading(self, heading_deg: float) -> None:
        """SET_ATTITUDE_TARGET: the absolute heading, roll = pitch = 0, rates and throttle
        ignored."""
        if not math.isfinite(heading_deg):
            raise ValueError(f"heading must be finite, got {heading_deg}")
        self.link.mav.set_attitude_target_send(
            self._boot_ms(),
            self.target_system,
            self.target_component,
            YAW_ONLY_TYPE_MASK,
            yaw_quaternion(heading_deg),
            0.0,
            0.0,
            0.0,
            0.0,
        )

    def clamp_tilt(self, pitch_deg: float) -> float:
        """The mount pitch within its range, degrees (negative: down)."""
        lo, hi = self.tilt_range_deg
        return max(lo, min(hi, pitch_deg))

    def send_tilt(self, depression_deg: float) -> float:
        """Point the camera ``depression_deg`` below the horizontal (90 = down); returns the
        mount pitch sent, degrees (clamped to its range)."""
        pitch = self.clamp_tilt(-depression_deg)
        if self.tilt_message == "gimbal-manager":
            self.link.mav.gimbal_manager_set_pitchyaw_send(
                self.target_system,
                self.target_component,
                0,
                0,
                math.radians(pitch),
                math.nan,
                math.nan,
                math.nan,
            )
        else:
            self.link.mav.command_long_send(
                self.target_system,
                self.target_component,
                mavlink.MAV_CMD_DO_MOUNT_CONTROL,
                0,
                pitch,
                0.0,
                0.0,
                0.0,
                0.0,
                0.0,
                mavlink.MAV_MOUNT_MODE_MAVLINK_TARGETING,
            )
        return pitch

    def send_distance_sensor(
        self,
        range_m: float,
        min_cm: int,
        max_cm: int,
        sensor_type: int = mavlink.MAV_DISTANCE_SENSOR_UNKNOWN,
        covariance_cm2: int = 255,
    ) -> int:
        """DISTANCE_SENSOR facing down (PITCH_270), ``range_m`` in cm within [min_cm, max_cm];
        covariance in cm^2 (255: unknown). Returns the distance sent, cm."""
        if not math.isfinite(range_m):
            raise ValueError(f"range must be finite, got {range_m}")
        cm = max(min_cm, min(max_cm, round(range_m * 100.0)))
        self.link.mav.distance_sensor_send(
            self._boot_ms(),
            min_cm,
            max_cm,
            cm,
            sensor_type,
            0,
            mavlink.MAV_SENSOR_ROTATION_PITCH_270,
            max(0, min(255, covariance_cm2)),
        )
        return cm

    def send_depth_target(self, up_m: float) -> None:
        """SET_POSITION_TARGET_GLOBAL_INT with only ``alt`` = ``up_m`` (m up from the EKF
        origin: ArduSub's ALT_HOLD sets its desired depth from it)."""
        if not math.isfinite(up_m):
            raise ValueError(f"depth target must be finite, got {up_m}")
        self.link.mav.set_position_target_global_int_send(
            self._boot_ms(),
            self.target_system,
            self.target_component,
            mavlink.MAV_FRAME_GLOBAL_INT,
            DEPTH_ONLY_TYPE_MASK,
            0,
            0,
            float(up_m),
            0.0,
            0.0,
            0.0,
            0.0,
            0.0,
            0.0,
            0.0,
            0.0,
        )

    def named_float(self, name: str, value: float) -> None:
        """NAMED_VALUE_FLOAT for the pilot's GCS (``name`` at most 10 characters)."""
        if not 0 < len(name) <= 10:
            raise ValueError(f"NAMED_VALUE_FLOAT names have 1-10 characters, got {name!r}")
        self.link.mav.named_value_float_send(self._boot_ms(), name.encode(), float(value))

    def status(self, text: str, severity: int = mavlink.MAV_SEVERITY_INFO) -> None:
        """STATUSTEXT (at most 50 characters are sent)."""
        self.link.mav.statustext_send(severity, text[:50].encode())

    def close(self) -> None:
        """Close the connection (and the tlog)."""
        self.link.close()
        if self._tlog is not None:
            self.sync_tlog(fsync=True)
            self._tlog.close()
            self._tlog = None
