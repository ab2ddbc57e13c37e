"""When the live loop may command the vehicle, and how fast the commanded heading may move
(docs/live.md "Safety"). Pure logic on time stamps, so every rule is tested on its own.

A command is sent only while every rule holds; the first that fails is the reason given
(STATUSTEXT and the log) and sending stops at once, which on ArduSub is the release: it
returns yaw to the pilot 5 s after the last SET_ATTITUDE_TARGET (``mode_althold.cpp``).

1. the vehicle's HEARTBEAT is fresh (< ``heartbeat_timeout_s``);
2. it is armed;
3. it is in ALT_HOLD (custom mode 2) or SURFTRAK (21), the modes that take the target;
4. the DVL is fresh (< ``dvl_timeout_s``) and a ping within ``beam_window_s`` had at least
   ``min_beams`` valid beams (that age measured on the pings' own clock by the live loop);
5. the navigation is fresh (< ``nav_timeout_s``);
6. the command is valid: not held (slope above the threshold), its heading sigma below
   ``max_heading_sigma_deg``;
7. the pilot has not moved the yaw stick: pilot yaw input latches the gate released until
   :meth:`CommandGate.enable` (ArduSub ignores the sticks while a target is fresh, so the
   pilot could not take the heading back otherwise).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

from seaspline.frames import wrap_deg

#: ArduSub custom modes that apply SET_ATTITUDE_TARGET (``ArduSub/mode.h``).
ALT_HOLD = 2
SURFTRAK = 21
COMMANDED_MODES = (ALT_HOLD, SURFTRAK)


@dataclass(frozen=True)
class SafetySettings:
    """Limits of :class:`CommandGate` and :class:`HeadingSlew` (seconds, degrees)."""

    heartbeat_timeout_s: float = 2.0
    dvl_timeout_s: float = 1.0
    beam_window_s: float = 2.0
    min_beams: int = 3
    nav_timeout_s: float = 1.0
    max_heading_sigma_deg: float = 30.0
    slew_deg_s: float = 10.0
    max_offset_deg: float = 90.0


class LinkState(NamedTuple):
    """What the loop knows at ``now_s`` (monotonic seconds; NaN = never seen)."""

    now_s: float
    heartbeat_t_s: float
    armed: bool
    custom_mode: int
    dvl_t_s: float
    #: Time of the last ping with at least ``min_beams`` valid beams.
    dvl_good_t_s: float
    nav_t_s: float
    command_valid: bool
    heading_held: bool
    heading_sigma_deg: float
    pilot_yaw_input: bool


class Decision(NamedTuple):
    """Whether to send, and why not (empty when sending): one fixed phrase per rule, so the
    reasons can be counted and STATUSTEXT is sent only when the rule that fails changes."""

    send: bool
    reason: str


def _fresh(now_s: float, t_s: float, limit_s: float) -> bool:
    return math.isfinite(t_s) and 0.0 <= now_s - t_s < limit_s


class CommandGate:
    """The rules above, with the pilot-override latch."""

    def __init__(self, settings: SafetySettings | None = None) -> None:
        self.settings = settings or SafetySettings()
        self.released_by_pilot = False

    def enable(self) -> None:
        """The operator re-enables commanding after a pilot override."""
        self.released_by_pilot = False

    def decide(self, s: LinkState) -> Decision:
        """The decision for one control step."""
        c = self.settings
        if s.pilot_yaw_input:
            self.released_by_pilot = True
        if self.released_by_pilot:
            return Decision(False, "released: pilot yaw input (re-enable to command again)")
        if not _fresh(s.now_s, s.heartbeat_t_s, c.heartbeat_timeout_s):
            return Decision(False, "vehicle heartbeat stale")
        if not s.armed:
            return Decision(False, "vehicle disarmed")
        if s.custom_mode not in COMMANDED_MODES:
            return Decision(False, "mode is not ALT_HOLD or SURFTRAK")
        if not _fresh(s.now_s, s.dvl_t_s, c.dvl_timeout_s):
            return Decision(False, "DVL stale")
        if not _fresh(s.now_s, s.dvl_good_t_s, c.beam_window_s):
            return Decision(False, f"fewer than {c.min_beams} valid beams in the last {c.beam_window_s:g} s")
        if not _fresh(s.now_s, s.nav_t_s, c.nav_timeout_s):
            return Decision(False, "navigation stale")
        if not s.command_valid:
            return Decision(False, "no valid command")
        if s.heading_held:
            # The command holds on a near-flat slope, or where its own heading sigma is over
            # the filter's max_heading_sigma_deg.
            return Decision(False, "heading held (slope below the hold threshold or heading sigma too large)")
        if not (s.heading_sigma_deg < c.max_heading_sigma_deg):
            return Decision(False, f"heading sigma above {c.max_heading_sigma_deg:g} deg")
        return Decision(True, "")


class HeadingSlew:
    """The heading actually commanded: moves toward the target at most ``slew_deg_s`` and
    stays within ``max_offset_deg`` of the vehicle's own heading."""

    def __init__(self, settings: SafetySettings | None = None) -> None:
        self.settings = settings or SafetySettings()
        self._last: tuple[float, float] | None = None  # (t_s, heading_deg)

    def reset(self) -> None:
        """Forget the last output (after a release the slew starts from the vehicle)."""
        self._last = None

    def step(self, now_s: float, target_deg: float, vehicle_heading_deg: float) -> float:
        """The heading to send now, degrees in [0, 360)."""
        c = self.settings
        if self._last is None:
            # Start from where the vehicle points: the first step moves nothing.
            start, dt = vehicle_heading_deg, 0.0
        else:
            start, dt = self._last[1], max(0.0, now_s - self._last[0])
        move = float(wrap_deg(target_deg - start))
        limit = c.slew_deg_s * dt
        move = max(-limit, min(limit, move))
        out = start + move
        off = float(wrap_deg(out - vehicle_heading_deg))
        if abs(off) > c.max_offset_deg:
            out = vehicle_heading_deg + math.copysign(c.max_offset_deg, off)
        out %= 360.0
        self._last = (now_s, out)
        return out
