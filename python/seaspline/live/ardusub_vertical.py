"""ArduSub's vertical control as coded, for ``seaspline sim-vehicle`` and the in-process
terrain-following simulation (docs/live.md "Terrain-following altitude").

Read in ``ArduPilot/ardupilot`` (the index's versions of each file, 2026-12-24):

- ``ArduSub/mode_surftrak.cpp`` @ 00f02a67266abf4a5ac287a22ea9a98fdb38561f: SURFTRAK starts
  reset (``rangefinder_target_cm`` = -1); the first good reading below ``SURFTRAK_DEPTH`` sets
  the target to the filtered range (``update_surface_offset``); ``set_rangefinder_target_cm``
  refuses a target outside the rangefinder's min/max or above ``SURFTRAK_DEPTH``; while the
  target is valid and ``rangefinder_alt_ok()``, the position controller's terrain offset target
  is ``rangefinder_terrain_offset_cm``, moved down so that target + offset stays below
  ``SURFTRAK_DEPTH``; disarmed, it forgets the target.
- ``ArduSub/sensors.cpp`` @ 058b1c50232a184b3b13fd7c9489a04fabc41fbe (``read_rangefinder``,
  20 Hz, the 0.05 s its filter is applied with): ``alt_healthy`` = status Good and
  ``range_valid_count`` >= ``RANGEFINDER_HEALTH_MAX`` (and the signal quality unknown or >=
  ``RNGFND_SQ_MIN``; the MAVLink backend reports it unknown); when healthy, the 0.25 Hz
  low-pass (``RANGEFINDER_WPNAV_FILT_HZ``) is reset to the reading if the last healthy one is
  older than ``RANGEFINDER_TIMEOUT_MS``, else applied; ``rangefinder_terrain_offset_cm`` =
  inertial altitude - filtered range; ``rangefinder_alt_ok()`` = enabled, healthy and the last
  healthy read within ``RANGEFINDER_TIMEOUT_MS``. No tilt correction
  (``RANGEFINDER_TILT_CORRECTION`` disabled).
- ``ArduSub/config.h`` @ 00bc48841c2292adefdc6b536344d3da0eb9018c: ``RANGEFINDER_HEALTH_MAX``
  3, ``RANGEFINDER_TIMEOUT_MS`` 1000, ``RANGEFINDER_WPNAV_FILT_HZ`` 0.25,
  ``SURFTRAK_DEPTH_DEFAULT`` -50 cm, ``PILOT_VELZ_MAX`` 500 cm/s, ``PILOT_ACCEL_Z_DEFAULT``
  100 cm/s/s.
- ``libraries/AP_RangeFinder/AP_RangeFinder_MAVLink.cpp`` and ``.h`` @
  0398f3a899feb1f9e8d6a179e6692ff05f54d239: a DISTANCE_SENSOR counts only at the configured
  orientation (PITCH_270 for SURFTRAK); it sets the distance and the message's min/max (the
  tighter of them and ``RNGFNDn_MIN_CM``/``MAX_CM``; both 0: the parameters); no message for
  500 ms (``AP_RANGEFINDER_MAVLINK_TIMEOUT_MS``) is NoData. ``AP_RangeFinder_Backend.cpp`` @
  03c45b752f482facc4a98340c938660fd8caf75a: above max OutOfRangeHigh, below min
  OutOfRangeLow, else Good; ``range_valid_count`` counts Good reads up to 10, any other
  status zeroes it. The backend re-reads its last message at every update, so a held reading
  keeps counting as Good until the timeout.
- ``ArduSub/mode_althold.cpp`` @ 291472e4639f85f8adcdf2b05c3ef6c75e9ad4d7 and
  ``ArduSub/GCS_MAVLink_Sub.cpp`` @ 000430d6c1da1df9e3647c0b1b564cd1e2547c25: ALT_HOLD's
  depth is the position controller's ``pos_desired_U`` held with zero climb rate; a
  SET_POSITION_TARGET_GLOBAL_INT in ALT_HOLD with the Z-ignore bit (type_mask bit 2) clear
  sets ``pos_desired_U_cm = alt * 100`` (the frame and the other bits are not read; m up from
  the EKF origin); ``RFTarget`` (NAMED_VALUE_FLOAT) is ``rangefinder_target_cm * 0.01``.
- ``libraries/AC_AttitudeControl/AC_PosControl.cpp`` (``update_terrain``): the terrain offset
  is shaped toward its target with the vertical speed and acceleration limits
  (``shape_pos_vel_accel``); the position target is the desired position plus that offset.

Modelled, not coded in ArduPilot: the position controller's response. The target is tracked
by a square-root controller (the position P gain ``pos_p_1_s``) whose velocity demand is kept
within the speed limits and changes no faster than the acceleration limit, and the vehicle's
vertical velocity follows the demand with a first-order lag ``velocity_tau_s`` (thrust and
drag). ArduSub's own speed limits are PILOT_SPEED_UP/DN (500
cm/s by default), more than a BlueROV2's vertical thrusters give; the speed and acceleration
defaults here, 0.5 m/s and 1 m/s^2, are assumed (a plausible BlueROV2 in survey trim): the one
real log at hand never came near them. The position gain and the velocity lag, 0.8 /s and
1.9 s, are fitted (2026-12-25) to that log, a BlueROV2 in SURFTRAK off Pier 59
(:mod:`seaspline.live.ardusub_log_replay`; docs/results.md "ArduSub's vertical model against a
real BlueROV2 log"): effective values, standing in too for AC_PosControl's jerk-limited shaping
of the terrain offset (``shape_pos_vel_accel`` with PSC_JERK_Z), which is not modelled. Not
modelled either: the pilot's throttle (``pilot_in_control``), the surface and bottom detectors
(``at_surface``, ``at_bottom``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum

from seaspline.choices import VerticalMode

#: MAV_SENSOR_ROTATION_PITCH_270: facing down, the orientation SURFTRAK's rangefinder has.
PITCH_270 = 25
#: ``RANGEFINDER_HEALTH_MAX``: good reads before the rangefinder is healthy.
RANGEFINDER_HEALTH_MAX = 3
#: ``RANGEFINDER_TIMEOUT_MS``.
RANGEFINDER_TIMEOUT_S = 1.0
#: ``RANGEFINDER_WPNAV_FILT_HZ``.
RANGEFINDER_FILT_HZ = 0.25
#: ``AP_RANGEFINDER_MAVLINK_TIMEOUT_MS``.
MAVLINK_RANGEFINDER_TIMEOUT_S = 0.5
#: ``SURFTRAK_DEPTH_DEFAULT``, m (up; negative is below the surface).
SURFTRAK_DEPTH_M = -0.5
#: ``read_rangefinder`` runs at 20 Hz (its filter is applied with dt 0.05 s).
RANGEFINDER_READ_S = 0.05


class RangeStatus(Enum):
    """``RangeFinder::Status``."""

    NO_DATA = 1
    OUT_OF_RANGE_LOW = 2
    OUT_OF_RANGE_HIGH = 3
    GOOD = 4


@dataclass(frozen=True)
class VerticalParams:
    """The vehicle's and ArduSub's settings (m, s).

    ``rangefinder_min_m`` / ``rangefinder_max_m`` are RNGFND1_MIN_CM / RNGFND1_MAX_CM (Blue
    Robotics' DVL setup uses 5000 cm for the A50); ``surftrak_depth_m`` SURFTRAK_DEPTH; the
    speed and acceleration limits PILOT_SPEED_UP / PILOT_SPEED_DN / PILOT_ACCEL_Z style (see
    the module docstring)."""

    rangefinder_min_m: float = 0.2
    rangefinder_max_m: float = 50.0
    surftrak_depth_m: float = SURFTRAK_DEPTH_M
    #: The speed and acceleration limits are assumed: the Pier 59 log below never came near
    #: them (at most 0.11 m/s and 0.14 m/s^2 vertically), so it cannot identify them.
    max_speed_up_m_s: float = 0.5
    max_speed_dn_m_s: float = 0.5
    max_accel_m_s2: float = 1.0
    #: The position gain, 1/s, and the vehicle's velocity lag, s: fitted on 2026-12-25 to a
    #: real BlueROV2 in SURFTRAK (shared/data/ardusub/bluerov2_pier59_surftrak_guided_00000029.BIN,
    #: 604.7-669.4 s; :mod:`seaspline.live.ardusub_log_replay`, docs/results.md "ArduSub's
    #: vertical model against a real BlueROV2 log"): Nelder-Mead on the replay's depth RMS gave
    #: 0.78-0.82 /s and 1.91-1.96 s (RMS 3.5-4.0 mm; these rounded values 4.1 mm; the halves
    #: fitted apart 0.80-0.84 /s, 1.99-2.14 s). They are effective values: the log's own
    #: PSC_POSZ_P is 1.0 (its target velocity less the terrain offset's is exactly 1.0 x the
    #: position error) and its velocity trails the target velocity by 0.9 s, but ArduSub's
    #: jerk-limited terrain shaping (PSC_JERK_Z 8, PILOT_ACCEL_Z 500 in that dive: gains 0.8
    #: and 1.6 /s) is not modelled, and these two stand in for both. Before: 1.0 /s and 0.3 s,
    #: assumed (replay RMS 28.7 mm; the log's depth itself has a 29.9 mm standard deviation).
    pos_p_1_s: float = 0.8
    velocity_tau_s: float = 1.9
    #: The controller's step, s (ArduSub runs at 400 Hz; 50 Hz resolves these dynamics).
    control_dt_s: float = 0.02


class MavlinkRangefinder:
    """``AP_RangeFinder_MAVLink`` with the backend's status and valid count."""

    def __init__(self, params: VerticalParams) -> None:
        self.params = params
        self.last_reading_s = -math.inf
        self.distance_m = 0.0
        self.msg_min_m = 0.0
        self.msg_max_m = 0.0
        self.status = RangeStatus.NO_DATA
        self.valid_count = 0
        #: DISTANCE_SENSORs taken and refused (wrong orientation).
        self.accepted = 0
        self.refused = 0

    def handle_distance_sensor(
        self, t_s: float, current_cm: int, min_cm: int, max_cm: int, orientation: int
    ) -> bool:
        """One DISTANCE_SENSOR at time ``t_s``; False (ignored) at another orientation."""
        if orientation != PITCH_270:
            self.refused += 1
            return False
        self.last_reading_s = t_s
        self.distance_m = current_cm * 0.01
        self.msg_min_m, self.msg_max_m = min_cm * 0.01, max_cm * 0.01
        self.accepted += 1
        return True

    def min_m(self) -> float:
        """``min_distance_cm()``: the tighter of the message's and the parameter."""
        p = self.params
        if self.msg_min_m == 0.0 and self.msg_max_m == 0.0:
            return p.rangefinder_min_m
        return max(p.rangefinder_min_m, self.msg_min_m)

    def max_m(self) -> float:
        """``max_distance_cm()``."""
        p = self.params
        if self.msg_min_m == 0.0 and self.msg_max_m == 0.0:
            return p.rangefinder_max_m
        return min(p.rangefinder_max_m, self.msg_max_m)

    def _set_status(self, status: RangeStatus) -> None:
        self.status = status
        self.valid_count = min(self.valid_count + 1, 10) if status is RangeStatus.GOOD else 0

    def update(self, t_s: float) -> float:
        """``update()``: the distance, m (0 without data), and the status."""
        if t_s - self.last_reading_s > MAVLINK_RANGEFINDER_TIMEOUT_S:
            self._set_status(RangeStatus.NO_DATA)
            return 0.0
        d = self.distance_m
        if d > self.max_m():
            self._set_status(RangeStatus.OUT_OF_RANGE_HIGH)
        elif d < self.min_m():
            self._set_status(RangeStatus.OUT_OF_RANGE_LOW)
        else:
            self._set_status(RangeStatus.GOOD)
        return d


class RangefinderState:
    """``Sub::rangefinder_state`` as ``read_rangefinder`` keeps it (m, s)."""

    def __init__(self) -> None:
        self.enabled = True
        self.alt_healthy = False
        self.alt_m = 0.0
        self.alt_filt_m = 0.0
        self.inertial_alt_m = 0.0
        self.last_healthy_s = -math.inf
        #: ``rangefinder_terrain_offset_cm`` / 100: the seabed's height (up), m.
        self.terrain_offset_m = 0.0

    def read(self, t_s: float, rangefinder: MavlinkRangefinder, inertial_alt_m: float) -> None:
        """One ``read_rangefinder`` at ``t_s``."""
        distance_m = rangefinder.update(t_s)
        self.alt_healthy = (
            rangefinder.status is RangeStatus.GOOD and rangefinder.valid_count >= RANGEFINDER_HEALTH_MAX
        )
        self.alt_m = distance_m
        self.inertial_alt_m = inertial_alt_m
        if self.alt_healthy:
            if t_s - self.last_healthy_s > RANGEFINDER_TIMEOUT_S:
                self.alt_filt_m = self.alt_m
            else:
                alpha = RANGEFINDER_READ_S / (
                    RANGEFINDER_READ_S + 1.0 / (2.0 * math.pi * RANGEFINDER_FILT_HZ)
                )
                self.alt_filt_m += (self.alt_m - self.alt_filt_m) * alpha
            self.last_healthy_s = t_s
            self.terrain_offset_m = self.inertial_alt_m - self.alt_filt_m

    def alt_ok(self, t_s: float) -> bool:
        """``rangefinder_alt_ok()``."""
        return self.enabled and self.alt_healthy and t_s - self.last_healthy_s < RANGEFINDER_TIMEOUT_S


class VerticalController:
    """The position controller's U axis (module docstring): ``pos_desired_m`` plus the shaped
    terrain offset is the target; the vehicle's height ``up_m`` and vertical velocity follow it."""

    def __init__(self, params: VerticalParams, up_m: float) -> None:
        self.p = params
        self.up_m = up_m
        self.vel_m_s = 0.0
        #: The velocity demanded of the vehicle (speed- and acceleration-limited); the
        #: vehicle's ``vel_m_s`` follows it with the lag ``velocity_tau_s``.
        self.vel_demand_m_s = 0.0
        self.pos_desired_m = up_m
        self.terrain_m = 0.0
        self.terrain_vel_m_s = 0.0
        self.terrain_target_m = 0.0

    def _shape(self, error_m: float, vel_m_s: float, dt_s: float, ff_m_s: float = 0.0) -> float:
        """A speed- and acceleration-limited velocity toward ``error_m`` (the square-root
        controller of AC_PosControl: linear near the target, sqrt(2 a |e|) far from it)."""
        p = self.p
        k, a = p.pos_p_1_s, p.max_accel_m_s2
        linear = a / (k * k)
        if abs(error_m) <= linear:
            want = k * error_m
        else:
            want = math.copysign(math.sqrt(2.0 * a * (abs(error_m) - 0.5 * linear)), error_m)
        want = max(-p.max_speed_dn_m_s, min(p.max_speed_up_m_s, want + ff_m_s))
        dv = max(-a * dt_s, min(a * dt_s, want - vel_m_s))
        return vel_m_s + dv

    def init_terrain(self, terrain_m: float) -> None:
        """``init_pos_terrain_U_cm``: the offset set at once, the desired position moved so the
        target does not jump."""
        self.pos_desired_m -= terrain_m - self.terrain_m
        self.terrain_m = self.terrain_target_m = terrain_m
        self.terrain_vel_m_s = 0.0

    def step(self, dt_s: float) -> None:
        """One controller step of ``dt_s``."""
        self.terrain_vel_m_s = self._shape(self.terrain_target_m - self.terrain_m, self.terrain_vel_m_s, dt_s)
        self.terrain_m += self.terrain_vel_m_s * dt_s
        target = self.pos_desired_m + self.terrain_m
        # The acceleration limit applies to the demand's own change (shaping it from the
        # vehicle's velocity, then lagging the vehicle behind it, bounded the vehicle's
        # acceleration by max_accel * dt / velocity_tau: 0.067 m/s^2 at 1 m/s^2, 0.02 s, 0.3 s).
        self.vel_demand_m_s = self._shape(target - self.up_m, self.vel_demand_m_s, dt_s, self.terrain_vel_m_s)
        self.vel_m_s += (self.vel_demand_m_s - self.vel_m_s) * min(1.0, dt_s / self.p.velocity_tau_s)
        self.up_m += self.vel_m_s * dt_s


class ArduSubVertical:
    """SURFTRAK or ALT_HOLD on a simulated vehicle: feed DISTANCE_SENSOR readings
    (:meth:`distance_sensor`) or depth targets (:meth:`set_depth_target`), then
    :meth:`advance` to a time; ``up_m`` is the vehicle's height (m, up from the EKF origin),
    ``rangefinder_target_m`` what ArduSub reports as ``RFTarget``.

    Parameters
    ----------
    mode : "surftrak" or "althold"
        The flight mode (entered at ``t0_s``, armed).
    up_m : float
        The vehicle's height at the start, m.
    params : VerticalParams, optional
    target_m : float, optional
        SURFTRAK: once it has a target, set it to this range, m (as a pilot or a script does
        with ``set_rangefinder_target_cm``); None keeps the first reading's.
    """

    def __init__(
        self,
        mode: VerticalMode,
        up_m: float,
        t0_s: float = 0.0,
        params: VerticalParams | None = None,
        target_m: float | None = None,
    ) -> None:
        self.p = params or VerticalParams()
        self.mode: VerticalMode = mode
        self.rangefinder = MavlinkRangefinder(self.p)
        self.state = RangefinderState()
        self.ctrl = VerticalController(self.p, up_m)
        self.target_cm = -1.0
        self.wanted_target_m = target_m
        self.t_s = t0_s
        self._next_read_s = t0_s
        #: Depth targets taken (ALT_HOLD) and refused (another mode, or Z ignored).
        self.depth_targets = 0
        self.depth_targets_refused = 0
        #: Messages ArduSub would send as STATUSTEXT (target set, refused).
        self.texts: list[str] = []

    @property
    def up_m(self) -> float:
        return self.ctrl.up_m

    @property
    def rangefinder_target_m(self) -> float:
        """``RFTarget``: the target range, m (-0.01 when there is none)."""
        return self.target_cm * 0.01

    # -- inputs -------------------------------------------------------------------------
    def distance_sensor(
        self,
        t_s: float,
        current_cm: int,
        min_cm: int = 0,
        max_cm: int = 0,
        orientation: int = PITCH_270,
    ) -> bool:
        """A DISTANCE_SENSOR arriving at ``t_s`` (advance to ``t_s`` first)."""
        return self.rangefinder.handle_distance_sensor(t_s, current_cm, min_cm, max_cm, orientation)

    def set_depth_target(self, alt_m: float, type_mask: int = 0) -> bool:
        """A SET_POSITION_TARGET_GLOBAL_INT: in ALT_HOLD with Z not ignored (type_mask bit 2),
        ``pos_desired_U`` = ``alt_m``; otherwise ignored (False)."""
        if self.mode != "althold" or type_mask & 4 or not math.isfinite(alt_m):
            self.depth_targets_refused += 1
            return False
        self.ctrl.pos_desired_m = alt_m
        self.depth_targets += 1
        return True

    # -- SURFTRAK (mode_surftrak.cpp) -------------------------------------------------------
    def _reset(self) -> None:
        self.target_cm = -1.0
        self.ctrl.init_terrain(0.0)

    def set_rangefinder_target_cm(self, target_cm: float) -> bool:
        """``ModeSurftrak::set_rangefinder_target_cm``."""
        p = self.p
        if self.mode != "surftrak":
            self.texts.append("wrong mode, rangefinder target not set")
            ok = False
        elif self.ctrl.up_m >= p.surftrak_depth_m:
            self.texts.append(f"descend below {p.surftrak_depth_m:f} meters to set rangefinder target")
            ok = False
        elif target_cm < self.rangefinder.min_m() * 100.0:
            self.texts.append("rangefinder target below minimum, ignored")
            ok = False
        elif target_cm > self.rangefinder.max_m() * 100.0:
            self.texts.append("rangefinder target above maximum, ignored")
            ok = False
        else:
            ok = True
        if ok:
            self.target_cm = target_cm
            self.texts.append(f"rangefinder target is {target_cm * 0.01:.2f} meters")
            self.ctrl.init_terrain(self.ctrl.up_m - target_cm * 0.01)
        else:
            self._reset()
        return ok

    def _update_surface_offset(self) -> None:
        s = self.state
        if not s.alt_ok(self.t_s):
            return
        offset_m = s.terrain_offset_m
        if self.target_cm <= 0 and s.inertial_alt_m < self.p.surftrak_depth_m:
            self.set_rangefinder_target_cm((s.inertial_alt_m - offset_m) * 100.0)
            if self.target_cm > 0 and self.wanted_target_m is not None:
                self.set_rangefinder_target_cm(self.wanted_target_m * 100.0)
        if self.target_cm > 0:
            desired_m = offset_m + self.target_cm * 0.01
            if desired_m >= self.p.surftrak_depth_m:
                offset_m += self.p.surftrak_depth_m - desired_m
            self.ctrl.terrain_target_m = offset_m

    # -- time -------------------------------------------------------------------------------
    def advance(self, t_s: float) -> None:
        """Run ArduSub up to ``t_s``: rangefinder reads at 20 Hz and the mode's update after
        each, the controller every ``control_dt_s``."""
        dt = self.p.control_dt_s
        while self.t_s + dt <= t_s + 1e-9:
            self.t_s += dt
            if self.t_s + 1e-9 >= self._next_read_s:
                self._next_read_s += RANGEFINDER_READ_S
                self.state.read(self.t_s, self.rangefinder, self.ctrl.up_m)
                if self.mode == "surftrak":
                    self._update_surface_offset()
            self.ctrl.step(dt)
