"""The simulated vehicle's vertical state (``seaspline sim-vehicle --vertical``): ArduSub's
SURFTRAK or ALT_HOLD (:mod:`seaspline.live.ardusub_vertical`) flying the height that
:func:`seaspline.closedloop.loop.run_survey` otherwise holds at 2 m-smoothed terrain + altitude.

SURFTRAK's rangefinder is fed either by the DVL's own altitude at each report, as the BlueOS
Water Linked extension forwards it (``rangefinder="dvl"``), or by the DISTANCE_SENSOR messages
the vehicle receives over MAVLink (``rangefinder="mavlink"``); ALT_HOLD takes
SET_POSITION_TARGET_GLOBAL_INT depth targets. Inputs from another thread (the MAVLink
receiver) are queued and applied, in order, at the next step.
"""

from __future__ import annotations

import math
import threading
from typing import Any

import numpy as np
from numpy.typing import NDArray

from seaspline.choices import RangefinderFeed, VerticalMode
from seaspline.errors import SettingsError
from seaspline.live.ardusub_vertical import PITCH_270, ArduSubVertical, VerticalParams
from seaspline.live.safety import ALT_HOLD

F64 = NDArray[np.float64]
#: The BlueOS extension's DISTANCE_SENSOR limits, cm (``mavlink2resthelper.py``).
BLUEOS_MIN_CM, BLUEOS_MAX_CM = 0, 5000


class SimVertical:
    """See the module docstring.

    Parameters
    ----------
    mode : "surftrak" or "althold"
    rangefinder : "dvl" or "mavlink"
        SURFTRAK's range: the DVL's altitude (:meth:`dvl_altitude`) or DISTANCE_SENSOR
        (:meth:`distance_sensor`); the other input is ignored.
    target_m : float, optional
        SURFTRAK's range target once it has one (``set_rangefinder_target_cm``); None: the
        first reading's.
    params : VerticalParams, optional
    """

    def __init__(
        self,
        mode: VerticalMode,
        rangefinder: RangefinderFeed = "dvl",
        target_m: float | None = None,
        params: VerticalParams | None = None,
    ) -> None:
        if mode not in ("surftrak", "althold"):
            raise SettingsError(f"--vertical {mode!r}: expected surftrak or althold")
        if rangefinder not in ("dvl", "mavlink"):
            raise SettingsError(f"--rangefinder {rangefinder!r}: expected dvl or mavlink")
        self.mode: VerticalMode = mode
        self.rangefinder: RangefinderFeed = rangefinder
        self.target_m = target_m
        self.params = params or VerticalParams()
        self.model: ArduSubVertical | None = None
        self._lock = threading.Lock()
        self._pending: list[tuple[str, tuple[float, ...]]] = []
        #: DISTANCE_SENSORs and depth targets received.
        self.distance_sensors = 0
        self.depth_targets = 0
        #: Depth targets received outside ALT_HOLD or disarmed (ArduSub ignores them).
        self.depth_targets_ignored = 0

    @property
    def rangefinder_target_m(self) -> float:
        """``RFTarget`` (-0.01 without a target or before the start)."""
        return self.model.rangefinder_target_m if self.model is not None else -0.01

    def up_at(self, t_s: float, east_north_m: F64, held_up_m: float) -> float:
        """The vehicle's height at ``t_s`` (the first call starts the mode at ``held_up_m``)."""
        if self.model is None:
            self.model = ArduSubVertical(self.mode, held_up_m, t_s, self.params, self.target_m)
        with self._lock:
            pending, self._pending = self._pending, []
        for kind, args in pending:
            self._apply(kind, args)
        self.model.advance(t_s)
        return self.model.up_m

    def _apply(self, kind: str, args: tuple[float, ...]) -> None:
        assert self.model is not None
        if kind == "range":
            self.model.distance_sensor(self.model.t_s, int(args[0]), int(args[1]), int(args[2]), int(args[3]))
        else:
            self.model.set_depth_target(args[0], int(args[1]))

    def _queue(self, kind: str, args: tuple[float, ...]) -> None:
        with self._lock:
            self._pending.append((kind, args))

    def dvl_altitude(self, altitude_m: float) -> None:
        """The DVL's altitude as the BlueOS extension forwards it (none when invalid)."""
        if self.rangefinder == "dvl" and math.isfinite(altitude_m) and altitude_m > 0:
            self._queue("range", (int(altitude_m * 100), BLUEOS_MIN_CM, BLUEOS_MAX_CM, PITCH_270))

    def distance_sensor(self, current_cm: int, min_cm: int, max_cm: int, orientation: int) -> None:
        """A DISTANCE_SENSOR received over MAVLink."""
        self.distance_sensors += 1
        if self.rangefinder == "mavlink":
            self._queue("range", (current_cm, min_cm, max_cm, orientation))

    def depth_target(self, alt_m: float, type_mask: int) -> None:
        """A SET_POSITION_TARGET_GLOBAL_INT received over MAVLink."""
        self.depth_targets += 1
        self._queue("depth", (alt_m, type_mask))

    def handle_message(self, m: Any, armed: bool, custom_mode: int) -> None:
        """A MAVLink message the simulated ArduSub received (others are ignored): a
        DISTANCE_SENSOR, or a SET_POSITION_TARGET_GLOBAL_INT taken, as ArduSub does, only armed
        in ALT_HOLD (custom mode 2)."""
        kind = m.get_type()
        if kind == "DISTANCE_SENSOR":
            self.distance_sensor(
                int(m.current_distance), int(m.min_distance), int(m.max_distance), int(m.orientation)
            )
        elif kind == "SET_POSITION_TARGET_GLOBAL_INT":
            if armed and custom_mode == ALT_HOLD:
                self.depth_target(float(m.alt), int(m.type_mask))
            else:
                self.depth_targets_ignored += 1
