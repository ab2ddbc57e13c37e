"""``seaspline sim-vehicle``: a simulated dive served through the real protocols, the peer of
every test and demo of ``seaspline live`` (docs/live.md "sim-vehicle").

:class:`SimVehicle` flies and paces the simulated clock; its parts speak the protocols:

- Water Linked DVL (:mod:`seaspline.live.sim_waterlinked`): a TCP server (default port
  16171) sending one ``json_v3`` velocity report per sample of the dive, ``dvl_latency_s``
  after its ``time_of_validity``, and answering ``get_config``; its bottom lock
  (:mod:`seaspline.live.sim_bottom_lock`) lost at steep beams, in ``lock_loss`` events and in
  bubbles;
- ArduSub over MAVLink (:mod:`seaspline.live.sim_ardusub`): HEARTBEAT and SYSTEM_TIME at 1 Hz
  of simulated time, ATTITUDE and LOCAL_POSITION_NED at each sample's time; the attitude
  targets, gimbal pitches and status texts it receives are kept (``received``) and taken by
  ArduSub's rules;
- The pilot's GCS (system 255): MANUAL_CONTROL every step, the yaw stick ``r`` and the
  buttons as the scheduled :class:`SimEvent` s say (how a test moves the stick; the events
  and the faults they script: :mod:`seaspline.live.sim_events`).

Two ways to fly:

- :meth:`SimVehicle.run_survey`: the closed-loop survey of ``seaspline survey`` (its vehicle,
  heading loop, camera and metrics; :func:`seaspline.closedloop.loop.run_survey`) with the
  heading command taken from MAVLink by ArduSub's rule and the pilot's (a lagging uphill
  pilot, ``survey --controller pilot``) otherwise; the camera tilt is the last gimbal pitch
  received. At the end it writes the survey's outputs (images, metrics.json, figures).
- :meth:`SimVehicle.run`: a simulated dive folder. Closed loop (``obey=True``, the default
  when the dive has ``truth/``): the vehicle flies the dive's track, its heading is the
  pilot's (the dive's) unless a target holds, turning at most ``yaw_rate_deg_s``, and the
  ranges are ray-cast on the truth at the actual attitude; ``obey=False`` serves the dive as
  recorded (open loop).

``speed`` runs either that many times faster than real time (the simulated clock is in the
messages: ``time_of_validity``, ``time_boot_ms``).

Beside it: the DEMs it flies over and the dives it serves (:mod:`seaspline.live.sim_site`),
``--serve-pd0`` (:mod:`seaspline.live.sim_pd0_server`) and loopback sockets
(:mod:`seaspline.live.sim_sockets`). The names the tests import from here are re-exported from
those modules.
"""

from __future__ import annotations

import logging
import math
import os
import socket
import threading
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any, Generic, TypeVar, cast, overload

import numpy as np
from numpy.typing import NDArray

from seaspline._core import HeightGrid
from seaspline.frames import (
    beam_directions_world,
    beam_vectors_body,
    body_to_world,
    lever_arm_world,
    wrap_deg,
)
from seaspline.io.dive import read_dive
from seaspline.io.waterlinked import A50_BEAMS, DEFAULT_PORT
from seaspline.live.safety import ALT_HOLD, SURFTRAK
from seaspline.live.sim_ardusub import Received, SimArduSub
from seaspline.live.sim_bottom_lock import MAX_BEAM_ANGLE_DEG as MAX_BEAM_ANGLE_DEG
from seaspline.live.sim_bottom_lock import BottomLock
from seaspline.live.sim_clock import EPOCH_S as EPOCH_S
from seaspline.live.sim_events import PITCH_EVENT_DEG, EventSchedule
from seaspline.live.sim_events import SimEvent as SimEvent
from seaspline.live.sim_pd0_server import Pd0Server as Pd0Server
from seaspline.live.sim_site import simulate_for_vehicle as simulate_for_vehicle
from seaspline.live.sim_site import write_a_priori_dem
from seaspline.live.sim_site import write_site_dem as write_site_dem
from seaspline.live.sim_sockets import free_udp_port as free_udp_port
from seaspline.live.sim_waterlinked import DVL_LATENCY_S, WaterLinkedServer, garbage_lines
from seaspline.live.sim_waterlinked import velocity_line as velocity_line
from seaspline.sim.dvl import DvlModel

if TYPE_CHECKING:
    from seaspline.closedloop.camera import CameraConfig
    from seaspline.closedloop.controllers import Observation
    from seaspline.closedloop.loop import SurveyConfig
    from seaspline.live.sim_vertical import SimVertical

log = logging.getLogger(__name__)
F64 = NDArray[np.float64]


T = TypeVar("T")


class _Part(Generic[T]):
    """An attribute of one of :class:`SimVehicle`'s parts (``part``, an attribute of the
    vehicle), read (and, unless ``read_only``, written) as the vehicle's own."""

    def __init__(self, part: str, doc: str, *, attr: str | None = None, read_only: bool = False) -> None:
        self.part, self.attr, self.read_only, self.__doc__ = part, attr, read_only, doc

    def __set_name__(self, owner: type, name: str) -> None:
        self.attr = self.attr or name

    @overload
    def __get__(self, obj: None, owner: type | None = None) -> _Part[T]: ...
    @overload
    def __get__(self, obj: object, owner: type | None = None) -> T: ...
    def __get__(self, obj: object | None, owner: type | None = None) -> T | _Part[T]:
        if obj is None:
            return self
        assert self.attr is not None
        return cast(T, getattr(getattr(obj, self.part), self.attr))

    def __set__(self, obj: object, value: T) -> None:
        if self.read_only:
            raise AttributeError(f"{self.attr} is read-only")
        assert self.attr is not None
        setattr(getattr(obj, self.part), self.attr, value)


class SimVehicle:
    """A simulated ArduSub with a Water Linked DVL (see the module docstring).

    Parameters
    ----------
    dive_dir : path, optional
        A dive simulated with the A50's beams (:func:`simulate_for_vehicle`), for :meth:`run`.
    speed : float
        Times faster than real time.
    dvl_port : int
        The DVL's TCP port on 127.0.0.1 (0: any free one, see ``dvl_port`` after).
    mavlink : str
        Where the vehicle's MAVLink goes (pymavlink connection string).
    obey : bool
        :meth:`run` only: fly the commands (closed loop) when the dive has its truth terrain.
    events : sequence of SimEvent
        Mode changes, disarming, pilot stick and button, navigation and DVL outages.
    """

    def __init__(
        self,
        dive_dir: str | os.PathLike[str] | None = None,
        *,
        speed: float = 1.0,
        dvl_port: int = DEFAULT_PORT,
        mavlink: str = "udpout:127.0.0.1:14550",
        obey: bool = True,
        yaw_rate_deg_s: float = 30.0,
        seed: int = 0,
        events: tuple[SimEvent, ...] = (),
        dvl_latency_s: float = DVL_LATENCY_S,
        dvl_offset_body_m: tuple[float, float, float] = (0.0, 0.0, 0.0),
        dvl_rotation_deg: float = 0.0,
        bubbles_per_min: float = 0.0,
    ) -> None:
        if not (math.isfinite(dvl_latency_s) and 0.0 <= dvl_latency_s < 10.0):
            raise ValueError(f"DVL latency {dvl_latency_s} s: expected 0 <= latency < 10 s")
        self.dvl_latency_s = dvl_latency_s
        #: The DVL's lever arm [forward, starboard, down] m and its rotation clockwise from the
        #: bow, deg (reported as ``mounting_rotation_offset``): the ranges are cast from there.
        self.dvl_offset_body_m = dvl_offset_body_m
        self.dvl_rotation_deg = dvl_rotation_deg
        self._rng = np.random.default_rng(seed)
        self._bottom_lock = BottomLock(self._rng, bubbles_per_min)
        self.dive = read_dive(dive_dir) if dive_dir is not None else None
        truth = Path(dive_dir) / "truth" / "truth_terrain.npz" if dive_dir is not None else None
        self.obey = obey and truth is not None and truth.exists()
        self.yaw_rate_deg_s = yaw_rate_deg_s
        self._grid: HeightGrid | None = None
        if self.obey and truth is not None:
            z = np.load(truth)
            self._grid = HeightGrid(z["east_m"], z["north_m"], z["up_m"])
        #: (sim time, heading the vehicle had, the pilot's) per step.
        self.heading_log: list[tuple[float, float, float]] = []
        self.dvl_paused = threading.Event()
        #: Stop sending DVL reports from this simulated time on (a DVL fault), s; the
        #: monotonic wall time it happened.
        self.pause_dvl_at_s = math.inf
        self.paused_wall_s = math.nan
        if dive_dir is not None and not self.obey and (any(dvl_offset_body_m) or dvl_rotation_deg):
            raise ValueError("a DVL offset or rotation needs the dive's truth terrain to cast from (obey)")
        if self.dive is not None and len(self.dive.meta.beams) != 4:
            raise ValueError(
                f"{dive_dir}: a Water Linked DVL has 4 beams, the dive has {len(self.dive.meta.beams)}"
            )
        self.speed = speed
        self._schedule = EventSchedule(events)
        #: The DVL's clock is this far off (its ``time_of_validity``), s.
        self.dvl_clock_offset_s = 0.0
        self._stop = threading.Event()
        self._dvl_server = WaterLinkedServer(dvl_port, self._stop, lambda: self.dvl_rotation_deg)
        self._ardusub = SimArduSub(mavlink, self._stop)
        self._wall0 = math.nan
        self._prev: tuple[float, np.ndarray] | None = None  # (t, position) of the last step

    def set_vertical(self, vertical: SimVertical) -> None:
        """Fly the height with ``vertical`` (seaspline.live.sim_vertical), in its mode."""
        self.vertical, self.custom_mode = vertical, SURFTRAK if vertical.mode == "surftrak" else ALT_HOLD

    def set_origin(self, crs: str, east_m: float, north_m: float) -> None:
        """Centre the local frame (LOCAL_POSITION_NED) on ``east_m, north_m`` of ``crs`` and
        report that point as GPS_GLOBAL_ORIGIN."""
        self._ardusub.set_origin(crs, east_m, north_m)

    def goal_heading(self, t_s: float, pilot_deg: float) -> float:
        """ArduSub's rule: a target with the throttle-ignore bit holds for 5 s (armed, in a
        commanded mode), else the pilot's heading."""
        return self._ardusub.goal_heading(t_s, pilot_deg)

    # -- one simulated step -----------------------------------------------------------------
    def _start(self) -> None:
        threads = [
            threading.Thread(target=f, daemon=True)
            for f in (self._dvl_server.serve_clients, self._ardusub.receive, self._dvl_server.send_due)
        ]
        for th in threads:
            th.start()

    def _wait_for_client(self, wait_for_client_s: float) -> None:
        wait_end = time.monotonic() + wait_for_client_s
        while not self._dvl_server.connected and time.monotonic() < wait_end:
            self._ardusub.heartbeat()
            time.sleep(0.05)
        if not self._dvl_server.connected:
            # A rehearsal whose live loop never connected must not look like one that worked.
            log.warning(
                "no DVL client connected within %.0f s: flying without one (the simulated pilot's "
                "heading; nothing commands the vehicle)",
                wait_for_client_s,
            )
        time.sleep(0.2)  # let the get_config exchange happen

    def publish(
        self,
        t_s: float,
        position_enu_m: tuple[float, float, float],
        attitude_deg: tuple[float, float, float],
        ranges_m: list[float],
        altitude_m: float,
    ) -> None:
        """At simulated ``t_s`` (paced to ``speed``): events, HEARTBEAT at 1 Hz, the pilot's
        MANUAL_CONTROL, ATTITUDE and LOCAL_POSITION_NED (unless paused), then the DVL report."""
        self._ardusub.t_s = t_s
        if not math.isfinite(self._wall0):
            self._wall0 = time.monotonic() - t_s / self.speed
        delay = self._wall0 + t_s / self.speed - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        schedule = self._schedule
        schedule.apply(t_s, self._ardusub, self._dvl_server)
        mavlink_up = t_s >= schedule.mavlink_until_s
        self._ardusub.send_1hz(t_s, mavlink_up, foreign=t_s < schedule.foreign_until_s)
        if mavlink_up:
            self._ardusub.manual_control(*schedule.pilot_stick(t_s))
        heading, pitch, roll = attitude_deg
        ranges_m, altitude_m = self._bottom_lock.apply(
            t_s,
            attitude_deg,
            ranges_m,
            altitude_m,
            rotation_deg=self.dvl_rotation_deg,
            prev_t_s=self._prev[0] if self._prev is not None else None,
            lock_loss=t_s < schedule.lock_until_s,
        )
        if t_s >= schedule.nav_until_s and mavlink_up:
            self._ardusub.send_navigation(t_s, position_enu_m, attitude_deg)
        time.sleep(0.002 / self.speed)  # the navigation arrives before the ping, as on a vehicle
        if t_s >= self.pause_dvl_at_s and not self.dvl_paused.is_set():
            self.paused_wall_s = time.monotonic()
            self.dvl_paused.set()
        # The DVL's velocity over the bottom: the step's displacement in the DVL (body) frame.
        pos = np.array(position_enu_m, dtype=float)
        velocity = (0.0, 0.0, 0.0)
        if self._prev is not None and t_s > self._prev[0]:
            v_world = (pos - self._prev[1]) / (t_s - self._prev[0])
            rot = body_to_world(np.array([heading]), np.array([pitch]), np.array([roll]))[0]
            vx, vy, vz = (float(x) for x in rot.T @ v_world)
            velocity = (vx, vy, vz)
        self._prev = (t_s, pos)
        if t_s < schedule.garbage_until_s:
            self._dvl_server.send(garbage_lines(self._rng))
        elif not self.dvl_paused.is_set() and t_s >= schedule.dvl_until_s:
            line = velocity_line(
                t_s + self.dvl_clock_offset_s, ranges_m, altitude_m, velocity, max(self.dvl_latency_s, 0.005)
            )
            if self.dvl_latency_s > 0.0:
                self._dvl_server.send_later(self._wall0 + (t_s + self.dvl_latency_s) / self.speed, line)
            else:
                self._dvl_server.send(line)

    # -- the two ways to fly --------------------------------------------------------------
    def run(self, wait_for_client_s: float = 10.0) -> Received:
        """Serve the dive (after a DVL client connects, or ``wait_for_client_s``)."""
        if self.dive is None:
            raise ValueError("SimVehicle.run serves a dive: give dive_dir (or use run_survey)")
        self._start()
        s = self.dive.samples
        self._wait_for_client(wait_for_client_s)
        t0 = float(s.t_s[0])
        heading = float(s.heading_deg[0])
        body = beam_vectors_body(
            [b.azimuth_deg + self.dvl_rotation_deg for b in self.dive.meta.beams],
            [b.tilt_deg for b in self.dive.meta.beams],
        )
        noise = self.dive.meta.noise
        dvl = DvlModel(noise.dvl_range_m, noise.dvl_range_frac, 0.02, 0.005)
        prev_t = 0.0
        for i in range(len(s)):
            t = float(s.t_s[i]) - t0
            pilot = float(s.heading_deg[i])
            if self.obey:
                turn = float(wrap_deg(self.goal_heading(t, pilot) - heading))
                step = self.yaw_rate_deg_s * (t - prev_t)
                heading = (heading + max(-step, min(step, turn))) % 360.0
            else:
                heading = pilot
            prev_t = t
            self.heading_log.append((t, heading, pilot))
            alt = float(s.altitude_m[i]) if s.altitude_m is not None else math.nan
            ranges = [float(r) for r in s.ranges_m[i]]
            pitch = float(s.pitch_deg[i]) + (PITCH_EVENT_DEG if t < self._schedule.pitch_until_s else 0.0)
            if self._grid is not None:
                h, p, r = np.array([heading]), np.array([pitch]), s.roll_deg[i : i + 1]
                dirs = beam_directions_world(h, p, r, body)
                origin = s.position_m[i : i + 1] + lever_arm_world(h, p, r, self.dvl_offset_body_m)
                ranges = [float(x) for x in dvl.measure(self._grid, origin, dirs, self._rng)[0]]
            self.publish(
                t,
                (float(s.east_m[i]), float(s.north_m[i]), float(s.up_m[i])),
                (heading, pitch, float(s.roll_deg[i])),
                ranges,
                alt,
            )
        time.sleep(0.5)
        self.close()
        return self.received

    def run_survey(
        self,
        site: str,
        cfg: SurveyConfig,
        camera: CameraConfig | None = None,
        out: str | os.PathLike[str] | None = None,
        wait_for_client_s: float = 10.0,
        terrain_file: str | os.PathLike[str] | None = None,
    ) -> dict[str, Any]:
        """Fly ``seaspline survey``'s closed loop over the built-in ``site`` (or the DEM
        ``terrain_file``) with the heading from MAVLink (see the module docstring); returns
        the survey's result (series, captures, metrics) and writes its outputs to ``out`` when
        given. Over a DEM with a CRS the local frame is centred on the DEM and the vehicle
        reports that origin (GPS_GLOBAL_ORIGIN), as a vehicle with a surface fix would."""
        import dataclasses

        from seaspline.closedloop.controllers import PilotSource
        from seaspline.closedloop.loop import run_survey, site_survey_setup, terrain_survey_setup

        cfg = dataclasses.replace(
            cfg,
            beams=tuple(((b.azimuth_deg + self.dvl_rotation_deg) % 360.0, b.tilt_deg) for b in A50_BEAMS),
            dvl_offset_body_m=self.dvl_offset_body_m,
        )
        if terrain_file is not None:
            terrain, dem, waypoints, _, crs = terrain_survey_setup(terrain_file, cfg.seed)
            if crs is not None:
                self.set_origin(
                    crs,
                    0.5 * (terrain.east_m[0] + terrain.east_m[-1]),
                    0.5 * (terrain.north_m[0] + terrain.north_m[-1]),
                )
        else:
            terrain, dem, waypoints = site_survey_setup(site, cfg.seed)
        if out is not None:
            # The DEM `live --dem` reads: the one the setup made for the survey.
            write_a_priori_dem(dem, Path(out) / "dem.tif")
        self._start()
        self._wait_for_client(wait_for_client_s)
        sim = self
        cos_tilt = math.cos(math.radians(A50_BEAMS[0].tilt_deg))

        class _FromMavlink:
            """The survey's command source: the vehicle's MAVLink input, else the pilot."""

            pilot: PilotSource | None = None

            def step(self, obs: Observation, dt_s: float) -> tuple[float, F64 | None]:
                if self.pilot is None:
                    self.pilot = PilotSource(obs.ping.heading_deg, cfg.pilot_lag_s, cfg.min_slope_deg)
                ranges = [float(r) for r in obs.ping.ranges_m]
                valid = [r for r in ranges if math.isfinite(r)]
                altitude = cos_tilt * sum(valid) / len(valid) if valid else math.nan
                if sim.vertical is not None:  # the BlueOS extension's DISTANCE_SENSOR (--rangefinder dvl)
                    sim.vertical.dvl_altitude(altitude)
                # The vehicle reports its own position; the DVL's is a lever arm away.
                e, n, u = (float(x) for x in obs.ping.position_m)
                sim.publish(obs.ping.t_s, (e, n, u), obs.believed_attitude_deg, ranges, altitude)
                pilot_deg, pilot_normal = self.pilot.step(obs, dt_s)
                goal = sim.goal_heading(obs.ping.t_s, pilot_deg)
                sim.heading_log.append((obs.ping.t_s, obs.ping.heading_deg, pilot_deg))
                return goal, pilot_normal

        try:
            result = run_survey(
                cfg,
                terrain,
                waypoints,
                dem,
                camera=camera,
                source=_FromMavlink(),
                tilt_command=lambda: sim.tilt_deg,
                vertical=self.vertical.up_at if self.vertical is not None else None,
            )
        finally:
            time.sleep(0.3)
            self.close()
        result["metrics"]["controller"] = "sim-vehicle (MAVLink)"
        if out is not None:
            from seaspline.closedloop.outputs import write_controller

            write_controller(Path(out), result)
            np.savez_compressed(
                Path(out) / "truth_terrain.npz",
                east_m=terrain.east_m,
                north_m=terrain.north_m,
                up_m=terrain.up_m,
            )
        return result

    def start(self, done: threading.Event, wait_for_client_s: float = 10.0) -> threading.Thread:
        """Serve the dive in a thread (see :meth:`run`); ``done`` is set when it is over."""

        def serve() -> None:
            try:
                self.run(wait_for_client_s)
            finally:
                done.set()

        thread = threading.Thread(target=serve, daemon=True)
        thread.start()
        return thread

    def close(self) -> None:
        """Stop serving."""
        self._stop.set()
        self._dvl_server.close()

    # -- the parts' state, as SimVehicle's own attributes (the tests and the CLI use them) --
    dvl_port = _Part[int]("_dvl_server", "The DVL's TCP port on 127.0.0.1.", attr="port", read_only=True)
    server = _Part[socket.socket]("_dvl_server", "The DVL's TCP server socket.", read_only=True)
    events = _Part[list[SimEvent]]("_schedule", "The scheduled events, in time order.", read_only=True)
    bubbles_per_min = _Part[float](
        "_bottom_lock", "Bubble clouds under the DVL, at random (Poisson) this many a minute."
    )
    lock_lost = _Part[dict[str, int]](
        "_bottom_lock",
        "Pings sent with beams lost: by the beam angle, the lock_loss events, the bubbles.",
        attr="lost",
        read_only=True,
    )
    link = _Part[Any]("_ardusub", "The vehicle's MAVLink connection (pymavlink).", read_only=True)
    received = _Part[Received](
        "_ardusub",
        "Messages the simulated vehicle got, with the simulated time they arrived.",
        read_only=True,
    )
    # The simulated time of the step being flown (tests/live/test_usbl.py waits on it).
    _t_sim = _Part[float](
        "_ardusub", "The simulated time of the step being flown, s.", attr="t_s", read_only=True
    )
    custom_mode = _Part[int]("_ardusub", "ArduSub's custom mode number (ALT_HOLD at the start).")
    armed = _Part[bool]("_ardusub", "The autopilot is armed (at the start too).")
    tilt_deg = _Part["float | None"]("_ardusub", "The last gimbal pitch received, as depression.")
    origin_en = _Part[tuple[float, float]](
        "_ardusub", "The local frame's origin in the terrain's CRS (east, north m)."
    )
    origin_ll = _Part["tuple[float, float] | None"](
        "_ardusub",
        "The local frame's origin as WGS 84 (latitude, longitude deg), when the terrain has a CRS.",
    )
    vertical = _Part["SimVertical | None"](
        "_ardusub", "The vertical mode flying the height (sim-vehicle --vertical; None: held)."
    )
