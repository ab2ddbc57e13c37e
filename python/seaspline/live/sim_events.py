"""The scripted events of a simulated run: what the pilot and the faults do, and when.

A :class:`SimEvent` is one thing happening at a simulated time (a mode change, the pilot's
stick, a DVL or MAVLink outage, lost bottom lock, ...); :class:`EventSchedule` applies them in
time order as the simulated time passes and keeps what each leaves in force, until when.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Literal, NamedTuple

if TYPE_CHECKING:
    from seaspline.live.sim_ardusub import SimArduSub
    from seaspline.live.sim_waterlinked import WaterLinkedServer

#: The nose-up pitch of a ``pitch`` event, deg.
PITCH_EVENT_DEG = 35.0


EventKind = Literal[
    "mode",
    "armed",
    "pilot_yaw",
    "button",
    "nav_pause",
    "dvl_pause",
    "dvl_drop",
    "dvl_garbage",
    "lock_loss",
    "pitch",
    "mavlink_pause",
    "foreign_heartbeat",
]


class SimEvent(NamedTuple):
    """Something that happens at simulated time ``t_s``: ``mode`` (ArduSub custom mode number,
    e.g. 19 MANUAL), ``armed`` (1 or 0), ``pilot_yaw`` (the yaw stick at ``r`` = 600 for
    ``value`` s), ``button`` (joystick button ``value`` held for 1 s), ``nav_pause``
    and ``dvl_pause`` (no navigation / no DVL messages for ``value`` s), ``dvl_drop`` (the
    DVL closes its client's connection; the client may connect again), ``dvl_garbage``
    (random bytes and broken JSON instead of reports for ``value`` s), ``lock_loss`` (no beam
    has bottom lock for ``value`` s: the tether across the beams, a cloud of bubbles), ``pitch``
    (the vehicle pitches nose up by 35 deg for ``value`` s, a tether pull:
    :meth:`seaspline.live.sim_vehicle.SimVehicle.run` only; the beams past
    :data:`seaspline.live.sim_bottom_lock.MAX_BEAM_ANGLE_DEG` lose lock), ``mavlink_pause``
    (nothing at all on MAVLink for ``value`` s) and ``foreign_heartbeat`` (a second vehicle,
    system 2, disarmed in MANUAL, heartbeats for ``value`` s)."""

    t_s: float
    kind: EventKind
    value: float


class EventSchedule:
    """The events in time order (``events``), applied as the simulated time passes them
    (:meth:`apply`). What they leave in force is the simulated time it ends, s: the pilot's
    yaw stick (``yaw_until_s``) and ``buttons`` (``buttons_until_s``), and the navigation,
    DVL, garbage, lock-loss, pitch, MAVLink and foreign-heartbeat events' ``*_until_s``."""

    def __init__(self, events: tuple[SimEvent, ...]) -> None:
        self.events = sorted(events)
        self._next_event = 0
        self.yaw_until_s = -math.inf
        self.buttons = 0
        self.buttons_until_s = -math.inf
        self.nav_until_s = -math.inf
        self.dvl_until_s = -math.inf
        self.garbage_until_s = -math.inf
        self.lock_until_s = -math.inf
        self.pitch_until_s = -math.inf
        self.mavlink_until_s = -math.inf
        self.foreign_until_s = -math.inf

    def apply(self, t_s: float, autopilot: SimArduSub, dvl: WaterLinkedServer) -> None:
        """Apply the events due by simulated ``t_s``, in order, to the schedule, the autopilot
        (mode, arming) and the DVL server (a dropped client)."""
        while self._next_event < len(self.events) and self.events[self._next_event].t_s <= t_s:
            e = self.events[self._next_event]
            self._next_event += 1
            if e.kind == "mode":
                autopilot.custom_mode = int(e.value)
            elif e.kind == "armed":
                autopilot.armed = bool(e.value)
            elif e.kind == "pilot_yaw":
                self.yaw_until_s = e.t_s + e.value
            elif e.kind == "button":
                # Held for a second, as a pilot presses a button (several MANUAL_CONTROLs).
                self.buttons = 1 << int(e.value)
                self.buttons_until_s = e.t_s + 1.0
            elif e.kind == "nav_pause":
                self.nav_until_s = e.t_s + e.value
            elif e.kind == "dvl_pause":
                self.dvl_until_s = e.t_s + e.value
            elif e.kind == "dvl_drop":
                dvl.drop_client()
            elif e.kind == "dvl_garbage":
                self.garbage_until_s = e.t_s + e.value
            elif e.kind == "lock_loss":
                self.lock_until_s = e.t_s + e.value
            elif e.kind == "pitch":
                self.pitch_until_s = e.t_s + e.value
            elif e.kind == "mavlink_pause":
                self.mavlink_until_s = e.t_s + e.value
            elif e.kind == "foreign_heartbeat":
                self.foreign_until_s = e.t_s + e.value

    def pilot_stick(self, t_s: float) -> tuple[int, int]:
        """The pilot's yaw stick ``r`` and buttons at simulated ``t_s`` (its MANUAL_CONTROL)."""
        r = 600 if t_s < self.yaw_until_s else 0
        buttons = self.buttons if t_s < self.buttons_until_s else 0
        return r, buttons
