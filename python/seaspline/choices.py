"""The named choices of the command line and the API, each defined once: the modules that take
them import them from here, and ``seaspline.cli.parser`` reads its ``choices`` from them
(``typing.get_args``), so a new choice cannot be accepted by one and refused by the other.

A module of types only: the parser imports it without importing numpy or pymavlink.
"""

from __future__ import annotations

from typing import Literal

#: How the map starts (``run --init``; ``auto`` picks one of these).
Init = Literal["dem", "online"]
#: The closed loop's heading command source (``survey --controller``; ``all``: each in turn).
Controller = Literal["spline", "paper", "dvl", "dvl-world", "pilot"]
#: What ``live`` commands (``live --command``).
CommandMode = Literal["off", "heading", "heading+tilt"]
#: The MAVLink message that points the camera (``live --tilt-message``).
TiltMessage = Literal["gimbal-manager", "mount-control"]
#: What ``live`` sends ArduSub as DISTANCE_SENSOR (``live --altitude-source``).
AltitudeSource = Literal["off", "dvl", "map"]
#: ArduSub's vertical mode as ``sim-vehicle`` flies it (``sim-vehicle --vertical``; ``off``:
#: the survey's own altitude).
VerticalMode = Literal["surftrak", "althold"]
#: What feeds the simulated SURFTRAK's rangefinder (``sim-vehicle --rangefinder``).
RangefinderFeed = Literal["dvl", "mavlink"]
#: A simulated dive's navigation (``simulate --nav``): USBL-aided, or DVL dead reckoning.
SimNavigation = Literal["usbl", "dvl"]
#: A simulated dive's route (``simulate --route``).
SimRoute = Literal["site", "lawnmower"]

__all__ = [
    "AltitudeSource",
    "CommandMode",
    "Controller",
    "Init",
    "RangefinderFeed",
    "SimNavigation",
    "SimRoute",
    "TiltMessage",
    "VerticalMode",
]
