"""The live loop's navigation (docs/live.md): the pose each DVL ping is placed with.

``nav="mavlink"``: the vehicle's LOCAL_POSITION_NED and ATTITUDE, at the ping's time of
validity (:mod:`seaspline.live.time_alignment`) or the latest. ``nav="dvl"``: the DVL's own
navigation (:class:`~seaspline.live.dvl_input.DvlPose`), or, from a DVL that sends none, its
velocity over the bottom integrated here with the vehicle's MAVLink attitude. ``nav="usbl"``:
USBL fixes fused with the DVL's velocity (:class:`~seaspline.sim.navigation.ComplementaryFilter`),
east/north in the fixes' projected CRS.

The vehicle state is the loop's, updated by its MAVLink receive thread: the loop holds its
lock around :meth:`LiveNavigation.pose` and :meth:`LiveNavigation.usbl_step`.
"""

from __future__ import annotations

import logging
import math
import time
from typing import Any, Literal

import numpy as np

from seaspline.frames import body_to_world
from seaspline.io.dead_reckoning import GAP_MIN_S
from seaspline.live.dvl_input import DvlPing, DvlPose
from seaspline.live.time_alignment import PingClock
from seaspline.live.usbl import UsblReader
from seaspline.live.vehicle import VehicleState
from seaspline.sim.navigation import ComplementaryFilter, NavConfig

# The live loop's logger, as before these were split out of it (tests and log filters name it).
log = logging.getLogger("seaspline.live.loop")
NavSource = Literal["mavlink", "dvl", "usbl"]
#: With ``--nav usbl``: the navigation is stale this long after the last fix, s.
USBL_HOLD_S = 10.0
#: A pose: (east, north, up) m, (heading, pitch, roll) deg; NaN where there is none.
Pose = tuple[float, ...]
NO_POSE: Pose = (math.nan,) * 6


def ping_velocity_en(ping: DvlPing, vehicle: VehicleState, held: np.ndarray) -> np.ndarray:
    """The ping's velocity over the bottom east/north, m/s: the DVL's own, or its body-frame
    one turned by the vehicle's MAVLink attitude; ``held`` without either (or an attitude)."""
    v = vehicle
    if ping.velocity_en_m_s is not None:
        return np.asarray(ping.velocity_en_m_s, dtype=float)
    if ping.velocity_body_m_s is not None and math.isfinite(v.heading_deg):
        rot = body_to_world(np.array([v.heading_deg]), np.array([v.pitch_deg]), np.array([v.roll_deg]))[0]
        return np.asarray((rot @ np.asarray(ping.velocity_body_m_s, dtype=float))[:2])
    return held


class LiveNavigation:
    """Where the vehicle is at each ping, by the ``nav`` source; see the module docstring."""

    def __init__(
        self,
        nav: NavSource,
        vehicle: VehicleState,
        ping_clock: PingClock,
        *,
        time_align: bool,
        usbl: UsblReader | None,
        usbl_fusion: NavConfig,
        usbl_crs: str | None,
    ) -> None:
        self.nav = nav
        self.vehicle = vehicle
        self.ping_clock = ping_clock
        self.time_align = time_align
        #: ``nav="dvl"``: the DVL's latest own navigation (None: none yet).
        self.dvl_pose: DvlPose | None = None
        #: ``nav="dvl"``: pings placed by integrating the DVL's velocity here.
        self.dead_reckoned = 0
        # --nav dvl's own dead reckoning for a DVL without any (json_v1).
        self._dr_started = False
        self._dr_en = np.zeros(2)
        self._dr_velocity_en = np.zeros(2)
        self._dr_t_s = math.nan
        # --nav usbl: the fusion (from the first fix) and the fixes' projection.
        self.usbl = usbl
        self.usbl_fusion = usbl_fusion
        #: ``nav="usbl"``: the fixes' projected CRS (the DEM's, else the first fix's UTM zone).
        self.usbl_crs = usbl_crs
        self.fusion: ComplementaryFilter | None = None
        self._to_crs: Any = None
        self._last_fix_t = math.nan
        self._usbl_t = math.nan
        self._usbl_velocity_en = np.zeros(2)

    def pose(self, ping: DvlPing) -> tuple[Pose, float]:
        """(east, north, up, heading, pitch, roll) for ``ping`` and when the navigation arrived
        (monotonic s). With MAVLink navigation, the pose at the ping's time of validity
        (``time_align``), else the latest."""
        if self.nav == "dvl":
            p = self.dvl_pose
            if p is None:
                return self._dvl_dead_reckoning(ping)
            return (p.east_m, p.north_m, p.up_m, p.heading_deg, p.pitch_deg, p.roll_deg), p.t_receive_s
        v = self.vehicle
        if self.nav == "usbl":
            if self.fusion is None:
                return NO_POSE, math.nan
            east, north = (float(x) for x in self.fusion.x)
            up = v.up_m if math.isfinite(v.position_t_s) else -v.depth_m
            fresh = time.monotonic() - self._last_fix_t < USBL_HOLD_S
            nav_t = v.attitude_t_s if fresh else self._last_fix_t
            return (east, north, up, v.heading_deg, v.pitch_deg, v.roll_deg), nav_t
        pose = (v.east_m, v.north_m, v.up_m, v.heading_deg, v.pitch_deg, v.roll_deg)
        nav_t = min(v.attitude_t_s, v.position_t_s)
        if self.time_align and all(map(math.isfinite, pose)):
            t_boot, mode = self.ping_clock.validity_boot_s(
                v.history, v.unix_minus_boot_s, ping.t_receive_s, ping.t_sensor_s, ping.t_transmission_s
            )
            if mode != "unaligned":
                at = v.history.at(t_boot)
                if all(map(math.isfinite, at.pose)):
                    pose = at.pose
        return pose, nav_t

    def _dvl_dead_reckoning(self, ping: DvlPing) -> tuple[Pose, float]:
        """``--nav dvl`` from a DVL that sends no navigation of its own (a Water Linked A50 on
        json_v1 firmware: no ``position_local``): its velocity over the bottom rotated by the
        vehicle's MAVLink attitude and integrated, as the PD0 input integrates an RDI's (the
        last velocity held without lock; a gap over GAP_MIN_S does not move); the height from
        MAVLink (LOCAL_POSITION_NED, else VFR_HUD's depth, else 0). NaN until an ATTITUDE."""
        v = self.vehicle
        if ping.velocity_body_m_s is None and ping.velocity_en_m_s is None and not self._dr_started:
            return NO_POSE, math.nan
        if not math.isfinite(v.heading_deg):
            return NO_POSE, math.nan
        if not self._dr_started:
            self._dr_started = True
            log.warning(
                "--nav dvl: the DVL sends no navigation of its own (json_v1 firmware has no "
                "position_local): integrating its velocity with the vehicle's MAVLink attitude"
            )
        self._dr_velocity_en = ping_velocity_en(ping, v, self._dr_velocity_en)
        t = ping.t_sensor_s if math.isfinite(ping.t_sensor_s) else ping.t_receive_s
        if math.isfinite(self._dr_t_s) and 0.0 < t - self._dr_t_s < GAP_MIN_S:
            self._dr_en = self._dr_en + self._dr_velocity_en * (t - self._dr_t_s)
        if not (math.isfinite(self._dr_t_s) and t <= self._dr_t_s):
            self._dr_t_s = t
        depth_up = -v.depth_m if math.isfinite(v.depth_m) else 0.0
        up = v.up_m if math.isfinite(v.position_t_s) else depth_up
        e, n = (float(x) for x in self._dr_en)
        self.dead_reckoned += 1
        return (e, n, up, v.heading_deg, v.pitch_deg, v.roll_deg), v.attitude_t_s

    def usbl_step(self, ping: DvlPing) -> None:
        """Dead-reckon to this ping with the DVL's velocity, then take the fixes that arrived."""
        assert self.usbl is not None
        # (without a velocity the last one is held, as the importers' dead reckoning does)
        self._usbl_velocity_en = ping_velocity_en(ping, self.vehicle, self._usbl_velocity_en)
        # On the DVL's own clock when it has one (a sped-up simulation, a late packet).
        t = ping.t_sensor_s if math.isfinite(ping.t_sensor_s) else ping.t_receive_s
        if self.fusion is not None and math.isfinite(self._usbl_t):
            self.fusion.advance(self._usbl_velocity_en, max(0.0, t - self._usbl_t))
        self._usbl_t = t
        for fix in self.usbl.take():
            if self._to_crs is None:
                from pyproj import Transformer

                from seaspline.io.dem import utm_crs_for

                self.usbl_crs = self.usbl_crs or utm_crs_for(fix.longitude_deg, fix.latitude_deg)
                self._to_crs = Transformer.from_crs("EPSG:4326", self.usbl_crs, always_xy=True)
            en = np.array(self._to_crs.transform(fix.longitude_deg, fix.latitude_deg), dtype=float)
            if self.fusion is None:
                self.fusion = ComplementaryFilter(self.usbl_fusion, en)
            else:
                self.fusion.fix(en)
            self._last_fix_t = fix.t_receive_s
