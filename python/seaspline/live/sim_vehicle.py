"""``seaspline sim-vehicle``: a simulated dive served through the real protocols, the peer of
every test and demo of ``seaspline live`` (docs/live.md "sim-vehicle").

- Water Linked DVL: a TCP server (default port 16171) sending one ``json_v3`` velocity
  report per sample of the dive, the transducers' ``distance`` the simulated slant ranges
  (-1 and ``beam_valid`` false without a range), ``time_of_validity`` the simulated time in
  Unix microseconds, and answering ``get_config``;
- ArduSub over MAVLink: HEARTBEAT (MAV_TYPE_SUBMARINE, armed, ALT_HOLD) at 1 Hz of simulated
  time, ATTITUDE and LOCAL_POSITION_NED before each DVL report; every SET_ATTITUDE_TARGET,
  GIMBAL_MANAGER_SET_PITCHYAW and STATUSTEXT it receives is kept (``received``), and a
  SET_ATTITUDE_TARGET counts as applied only with the throttle-ignore bit set, as ArduSub's.

Closed loop (``obey=True``, the default when the dive has ``truth/``): the vehicle flies the
dive's track, and its heading is the pilot's (the dive's) unless a SET_ATTITUDE_TARGET with the
throttle-ignore bit arrived within the last 5 s, as in ArduSub's ALT_HOLD; it turns toward the
target heading at most ``yaw_rate_deg_s``, and back toward the pilot's the same way when the
target goes stale. The DVL's ranges are then ray-cast on the truth terrain at the vehicle's
actual attitude (the dive's DVL noise model). With ``obey=False`` the dive is served as
recorded (open loop). ``speed`` runs it that many times faster than real time.
"""

from __future__ import annotations

import json
import math
import os
import socket
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from seaspline._core import HeightGrid
from seaspline.frames import beam_directions_world, beam_vectors_body, wrap_deg
from seaspline.io.dive import read_dive
from seaspline.live.mavlink_out import mavutil  # MAVLink 2 (set up there)
from seaspline.live.waterlinked import DEFAULT_PORT
from seaspline.sim.dvl import DvlModel

mav = mavutil.mavlink
#: 2026-01-01T00:00:00Z, the simulated clock's epoch.
EPOCH_S = 1767225600.0


@dataclass
class Received:
    """Messages the simulated vehicle got, with the simulated time they arrived."""

    attitude_targets: list[tuple[float, float, int]] = field(default_factory=list)
    #: The monotonic wall time each attitude target arrived, s.
    attitude_target_wall_s: list[float] = field(default_factory=list)
    gimbal_pitch_deg: list[tuple[float, float]] = field(default_factory=list)
    status: list[str] = field(default_factory=list)


def velocity_line(t_s: float, ranges_m: list[float], altitude_m: float) -> bytes:
    """A ``json_v3`` velocity report with these slant ranges (NaN: no echo)."""
    transducers = [
        {
            "id": i,
            "velocity": 0.0,
            "distance": r if math.isfinite(r) else -1.0,
            "rssi": -30.0,
            "nsd": -90.0,
            "beam_valid": math.isfinite(r),
        }
        for i, r in enumerate(ranges_m)
    ]
    us = round((EPOCH_S + t_s) * 1e6)
    obj: dict[str, Any] = {
        "time": 200.0,
        "vx": 0.0,
        "vy": 0.0,
        "vz": 0.0,
        "fom": 0.002,
        "covariance": [[1e-6, 0.0, 0.0], [0.0, 1e-6, 0.0], [0.0, 0.0, 1e-6]],
        "altitude": altitude_m if math.isfinite(altitude_m) else -1.0,
        "transducers": transducers,
        "velocity_valid": any(t["beam_valid"] for t in transducers),
        "status": 0,
        "time_of_validity": us,
        "time_of_transmission": us + 5000,
        "format": "json_v3",
        "type": "velocity",
    }
    return (json.dumps(obj) + "\n").encode()


class SimVehicle:
    """Serves the dive in ``dive_dir`` (simulated with the A50's beams)."""

    def __init__(
        self,
        dive_dir: str | os.PathLike[str],
        *,
        speed: float = 1.0,
        dvl_port: int = DEFAULT_PORT,
        mavlink: str = "udpout:127.0.0.1:14550",
        obey: bool = True,
        yaw_rate_deg_s: float = 30.0,
        seed: int = 0,
    ) -> None:
        self.dive = read_dive(dive_dir)
        truth = Path(dive_dir) / "truth" / "truth_terrain.npz"
        self.obey = obey and truth.exists()
        self.yaw_rate_deg_s = yaw_rate_deg_s
        self._rng = np.random.default_rng(seed)
        self._grid: HeightGrid | None = None
        if self.obey:
            z = np.load(truth)
            self._grid = HeightGrid(z["east_m"], z["north_m"], z["up_m"])
        #: (sim time, heading the vehicle had) per sample, and when the DVL output is paused.
        self.heading_log: list[tuple[float, float, float]] = []
        self.dvl_paused = threading.Event()
        #: Stop sending DVL reports from this simulated time on (a DVL fault), s; the
        #: monotonic wall time it happened.
        self.pause_dvl_at_s = math.inf
        self.paused_wall_s = math.nan
        self._target: tuple[float, float] | None = None  # (sim time received, heading)
        if len(self.dive.meta.beams) != 4:
            raise ValueError(
                f"{dive_dir}: a Water Linked DVL has 4 beams, the dive has {len(self.dive.meta.beams)}"
            )
        self.speed = speed
        self.server = socket.create_server(("127.0.0.1", dvl_port))
        self.dvl_port = int(self.server.getsockname()[1])
        self.link: Any = mavutil.mavlink_connection(
            mavlink, source_system=1, source_component=1, dialect="ardupilotmega"
        )
        self.received = Received()
        self._client: socket.socket | None = None
        self._stop = threading.Event()
        self._t_sim = 0.0

    def _accept(self) -> None:
        self.server.settimeout(0.2)
        while not self._stop.is_set():
            try:
                conn, _ = self.server.accept()
            except TimeoutError:
                continue
            except OSError:
                return
            conn.settimeout(0.2)
            self._client = conn
            threading.Thread(target=self._commands, args=(conn,), daemon=True).start()

    def _commands(self, conn: socket.socket) -> None:
        """Answer the DVL commands a client sends (get_config)."""
        buf = b""
        while not self._stop.is_set():
            try:
                chunk = conn.recv(4096)
            except TimeoutError:
                continue
            except OSError:
                return
            if not chunk:
                return
            buf += chunk
            while b"\n" in buf:
                line, buf = buf.split(b"\n", 1)
                if b"get_config" in line:
                    reply = {
                        "type": "response",
                        "response_to": "get_config",
                        "success": True,
                        "error_message": "",
                        "result": {
                            "speed_of_sound": 1500,
                            "mounting_rotation_offset": 0,
                            "range_mode": "auto",
                        },
                        "format": "json_v3",
                    }
                    self._send((json.dumps(reply) + "\n").encode())

    def _send(self, data: bytes) -> None:
        if self._client is not None:
            try:
                self._client.sendall(data)
            except OSError:
                self._client = None

    def _mavlink_in(self) -> None:
        while not self._stop.is_set():
            m = self.link.recv_match(blocking=True, timeout=0.2)
            if m is None:
                continue
            kind = m.get_type()
            if kind == "SET_ATTITUDE_TARGET" and m.type_mask & mav.ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE:
                w, _, _, z = m.q
                yaw = math.degrees(2.0 * math.atan2(z, w)) % 360.0
                self.received.attitude_targets.append((self._t_sim, yaw, int(m.type_mask)))
                self.received.attitude_target_wall_s.append(time.monotonic())
                self._target = (self._t_sim, yaw)
            elif kind == "GIMBAL_MANAGER_SET_PITCHYAW":
                self.received.gimbal_pitch_deg.append((self._t_sim, math.degrees(m.pitch)))
            elif kind == "STATUSTEXT":
                self.received.status.append(str(m.text))

    def run(self, wait_for_client_s: float = 10.0) -> Received:
        """Serve the dive (after a DVL client connects, or ``wait_for_client_s``)."""
        threads = [threading.Thread(target=f, daemon=True) for f in (self._accept, self._mavlink_in)]
        for th in threads:
            th.start()
        s = self.dive.samples
        wait_end = time.monotonic() + wait_for_client_s
        while self._client is None and time.monotonic() < wait_end:
            self._heartbeat()
            time.sleep(0.05)
        time.sleep(0.2)  # let the get_config exchange happen
        wall0, t0 = time.monotonic(), float(s.t_s[0])
        last_beat = -math.inf
        heading = float(s.heading_deg[0])
        body = beam_vectors_body(
            [b.azimuth_deg for b in self.dive.meta.beams], [b.tilt_deg for b in self.dive.meta.beams]
        )
        noise = self.dive.meta.noise
        dvl = DvlModel(noise.dvl_range_m, noise.dvl_range_frac, 0.02, 0.005)
        prev_t = 0.0
        for i in range(len(s)):
            t = float(s.t_s[i]) - t0
            self._t_sim = t
            pilot = float(s.heading_deg[i])
            if self.obey:
                # ArduSub: a target with the throttle-ignore bit holds for 5 s, else the pilot's.
                fresh = self._target is not None and t - self._target[0] < 5.0
                goal = self._target[1] if fresh and self._target is not None else pilot
                turn = float(wrap_deg(goal - heading))
                step = self.yaw_rate_deg_s * (t - prev_t)
                heading = (heading + max(-step, min(step, turn))) % 360.0
            else:
                heading = pilot
            prev_t = t
            self.heading_log.append((t, heading, pilot))
            delay = wall0 + t / self.speed - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            if t - last_beat >= 1.0:
                self._heartbeat()
                last_beat = t
            boot_ms = int(t * 1000.0)
            self.link.mav.attitude_send(
                boot_ms,
                math.radians(float(s.roll_deg[i])),
                math.radians(float(s.pitch_deg[i])),
                math.radians(heading),
                0.0,
                0.0,
                0.0,
            )
            self.link.mav.local_position_ned_send(
                boot_ms, float(s.north_m[i]), float(s.east_m[i]), -float(s.up_m[i]), 0.0, 0.0, 0.0
            )
            alt = float(s.altitude_m[i]) if s.altitude_m is not None else math.nan
            ranges = [float(r) for r in s.ranges_m[i]]
            if self._grid is not None:
                dirs = beam_directions_world(
                    np.array([heading]), s.pitch_deg[i : i + 1], s.roll_deg[i : i + 1], body
                )
                ranges = [
                    float(r) for r in dvl.measure(self._grid, s.position_m[i : i + 1], dirs, self._rng)[0]
                ]
            time.sleep(0.002 / self.speed)  # the navigation arrives before the ping, as on a vehicle
            if t >= self.pause_dvl_at_s and not self.dvl_paused.is_set():
                self.paused_wall_s = time.monotonic()
                self.dvl_paused.set()
            if not self.dvl_paused.is_set():
                self._send(velocity_line(t, ranges, alt))
        time.sleep(0.5)
        self.close()
        return self.received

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

    def _heartbeat(self) -> None:
        base = mav.MAV_MODE_FLAG_SAFETY_ARMED | mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        self.link.mav.heartbeat_send(
            mav.MAV_TYPE_SUBMARINE, mav.MAV_AUTOPILOT_ARDUPILOTMEGA, base, 2, mav.MAV_STATE_ACTIVE
        )

    def close(self) -> None:
        """Stop serving."""
        self._stop.set()
        if self._client is not None:
            self._client.close()
        self.server.close()


def free_udp_port() -> int:
    """A UDP port on 127.0.0.1 free at the time of asking (for a loopback MAVLink link)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def simulate_for_vehicle(out: Path, site: str, seed: int, duration_s: float) -> Path:
    """A simulated dive with the A50's beams (what ``sim-vehicle`` serves)."""
    from seaspline.live.waterlinked import A50_BEAMS
    from seaspline.sim.dive import SimConfig, simulate_dive

    return simulate_dive(
        SimConfig(
            site=site, seed=seed, duration_s=duration_s, beams=A50_BEAMS, offset_body_m=(0.0, 0.0, 0.0)
        ),
        out,
    )
