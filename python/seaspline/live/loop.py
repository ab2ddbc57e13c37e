"""``seaspline live``: the pipeline's step on a vehicle (docs/live.md).

Inputs: a DVL (:mod:`seaspline.live.dvl_input`: Water Linked TCP JSON, or RDI PD0 over TCP,
serial or a file), the vehicle's navigation and attitude from MAVLink (``nav="mavlink"``) or
the DVL's own (``nav="dvl"``: the Water Linked dead reckoning, or the RDI's attitude and
integrated bottom-track velocity).

Time: the map runs on the DVL's own time stamp when the first ping carries one (the A50's
clock may be unset, so it can be in a wrong year, but it increases), else on the receive
time; a ping whose time does not increase is skipped and counted. Both times are recorded.

Per DVL ping: the pose at the ping's time of validity (:mod:`seaspline.live.time_alignment`;
the latest one without MAVLink navigation; :mod:`seaspline.live.navigation`), the DVL's lever
arm and its mounting rotation make the ping (beams in the world frame, in the DEM's frame when
there is one; :mod:`seaspline.live.georeference`), which is recorded first and then stepped by the
same :class:`~seaspline.replay.step.ReplayStep` a replay uses, so ``seaspline run`` on the
recording reproduces the live commands. The command is sent only
when :class:`~seaspline.live.safety.CommandGate` allows, slew-limited, at most
``command_rate_hz``; HEARTBEAT and the NAMED_VALUE_FLOAT status at 1 Hz, STATUSTEXT whenever
the reason for not sending changes. After a pilot override, commanding resumes only when the
operator re-enables it: joystick button ``enable_button`` (MANUAL_CONTROL), or
:meth:`LiveLoop.enable` (``seaspline live`` maps SIGUSR1 to it). Nothing here changes the
DVL's settings.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import threading
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import NamedTuple

import numpy as np

from seaspline._core import Command
from seaspline.choices import CommandMode, TiltMessage
from seaspline.errors import LiveConfigError
from seaspline.io.dem import Dem, read_dem
from seaspline.io.dive import Noise
from seaspline.live.dvl_input import DvlInput, DvlPing, DvlPose, Pd0Input, WaterLinkedInput
from seaspline.live.foxglove_live import FoxgloveLive
from seaspline.live.georeference import Georeference, check_mounting
from seaspline.live.map_altitude import MapAltitude, send_altitude
from seaspline.live.mavlink_out import MavlinkCommander
from seaspline.live.navigation import LiveNavigation, NavSource, Pose
from seaspline.live.pd0_reader import open_pd0_source
from seaspline.live.recorder import DiveRecorder, RawRecorder
from seaspline.live.safety import CommandGate, HeadingSlew, LinkState, SafetySettings
from seaspline.live.sources import DvlSource, NavInput
from seaspline.live.time_alignment import AlignMode, PingClock
from seaspline.live.usbl import UsblReader
from seaspline.live.vehicle import VehicleState
from seaspline.replay.config import RunConfig
from seaspline.replay.step import PingInput, ReplayStep
from seaspline.replay.step_factory import build_live_step
from seaspline.sim.navigation import ComplementaryFilter, NavConfig

log = logging.getLogger(__name__)


@dataclass
class LiveConfig:
    """Settings of a live run."""

    dvl: DvlSource
    mavlink: str = "udpin:0.0.0.0:14550"
    command: CommandMode = "off"
    nav: NavSource = "mavlink"
    #: ``nav="usbl"``: where the NMEA GGA fixes come from.
    usbl: NavInput | None = None
    #: ``nav="usbl"``: the fusion's settings (fix rate, sigma, time constant, gate).
    usbl_fusion: NavConfig = field(default_factory=NavConfig)
    record: Path | None = None
    #: The pipeline's settings. The relief memory is off: it only predicts the next ping's
    #: ranges (a replay's metric), which the live loop does not report, and it would cost each
    #: ping about a millisecond before its command is sent.
    #: The step's settings. The live loop keeps the footprint blend on with a DEM too (the
    #: camera's images are the footprint's; docs/live.md), where ``seaspline run`` turns it off.
    run: RunConfig = field(
        default_factory=lambda: RunConfig(init="online", relief_memory=False, footprint_blend=True)
    )
    safety: SafetySettings = field(default_factory=SafetySettings)
    command_rate_hz: float = 4.0
    #: Stop after this many seconds (None: until stopped).
    duration_s: float | None = None
    #: Joystick button (MANUAL_CONTROL ``buttons`` bit) that re-enables after a pilot override.
    enable_button: int | None = None
    #: A ``pd0:file`` input replays at its own pace times this.
    file_speed: float = 1.0
    #: This endpoint's MAVLink system id (component: MAV_COMP_ID_ONBOARD_COMPUTER).
    source_system: int = 1
    #: The camera mount's pitch range (deg, negative down): the tilt is clamped to it.
    tilt_range_deg: tuple[float, float] = (-90.0, 30.0)
    #: GIMBAL_MANAGER_SET_PITCHYAW ("gimbal-manager") or MAV_CMD_DO_MOUNT_CONTROL.
    tilt_message: TiltMessage = "gimbal-manager"
    #: Serve the Foxglove WebSocket channels on 127.0.0.1 at this port (None: off).
    foxglove_port: int | None = None
    #: An a-priori DEM to start the map from (``run.init`` must be "dem").
    dem: Path | None = None
    #: Where the vehicle's local frame lies in the DEM: "auto" (the EKF origin from
    #: GPS_GLOBAL_ORIGIN projected into the DEM's CRS; the local frame itself when the DEM has
    #: no CRS), "local" (the DEM is in the local frame), or "E,N" (the local origin's easting
    #: and northing in the DEM's CRS, m).
    dem_origin: str = "auto"
    #: The DVL's lever arm [forward, starboard, down] from the navigated point, m.
    dvl_offset_body_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    #: The DVL's rotation about the vertical, degrees clockwise from the bow (its beams'
    #: azimuths turn by it); None takes the DVL's own ``mounting_rotation_offset``
    #: (``get_config``), 0 when it reports none.
    dvl_rotation_deg: float | None = None
    #: ``nav="mavlink"``: place each ping with the pose at its time of validity
    #: (:mod:`seaspline.live.time_alignment`); False takes the latest pose at its arrival.
    time_align: bool = True
    #: The DVL's latency when it gives neither a usable clock nor its transmission time
    #: (json_v1 firmware, PD0), s: a measured offset (``live --dvl-latency-s``).
    dvl_latency_s: float = 0.0
    #: The pipeline step keeps this many pings' records (its memory stays flat over a long
    #: dive; the recording keeps everything); None keeps all (tests comparing with a replay).
    step_records: int | None = 1000
    #: Terrain-following altitude sent per ping (DISTANCE_SENSOR, ALT_HOLD depth targets;
    #: seaspline.live.map_altitude); None sends nothing.
    altitude: MapAltitude | None = None


#: ``--nav dvl``: pings without any DVL navigation before the loop says why it commands nothing.
NO_DVL_POSE_PINGS = 10

#: The live summary keeps at least this many pings' latencies (memory flat over long dives).
LATENCY_KEPT = 100_000


@dataclass
class LiveSummary:
    """What a live run did."""

    pings: int = 0
    recorded: int = 0
    skipped_no_navigation: int = 0
    #: Pings whose time did not increase (or that lacked the time base in use).
    skipped_time: int = 0
    commands_sent: int = 0
    not_sent: dict[str, int] = field(default_factory=dict)
    #: Per stepped ping: from the DVL message's arrival to the end of the step, gate and send, s
    #: (the last :data:`LATENCY_KEPT` to :data:`LATENCY_KEPT` x 2 pings).
    latency_s: list[float] = field(default_factory=list)
    #: MAVLink messages that could not be decoded, and receive errors survived.
    mavlink_bad: int = 0
    #: ``--nav dvl``: pings placed by integrating the DVL's velocity here (no DVL navigation).
    dead_reckoned: int = 0
    #: Pings placed in time by each rule (:class:`~seaspline.live.time_alignment.PingClock`'s).
    time_alignment: Mapping[AlignMode, int] = field(default_factory=dict)
    #: The pipeline step, set when the first ping is stepped (the status view reads its ping
    #: count while the loop runs).
    step: ReplayStep | None = None


@dataclass
class LiveStatus:
    """The loop's latest state, for the operator's status view (read from another thread;
    each field is replaced whole, never mutated in place)."""

    started_s: float = math.nan
    last_ping_s: float = math.nan
    valid_beams: int = 0
    nav_t_s: float = math.nan
    heartbeat_t_s: float = math.nan
    armed: bool = False
    custom_mode: int = -1
    heading_deg: float = math.nan
    tilt_deg: float = math.nan
    heading_sigma_deg: float = math.nan
    sending: bool = False
    reason: str = "waiting for the DVL"
    map_states: int = 0
    bad_input: int = 0


class _Seen(NamedTuple):
    """The vehicle as one ping found it (read under the loop's lock)."""

    pose: Pose
    #: When the navigation arrived (monotonic s).
    nav_t_s: float
    heartbeat_t_s: float
    armed: bool
    custom_mode: int
    pilot_yaw: bool


class _Stepped(NamedTuple):
    """A stepped ping: its time on the map's clock, the step's input and command, the tilt."""

    t_s: float
    ping_in: PingInput
    cmd: Command | None
    tilt_deg: float


class _Commanded(NamedTuple):
    """What the gate decided for a stepped ping and what was sent."""

    send: bool
    reason: str
    #: The heading sent, NaN when none was.
    heading_out: float


@dataclass
class _Run:
    """One :meth:`LiveLoop.run`'s state from ping to ping."""

    stop: threading.Event
    receiver: threading.Thread
    watchdog: threading.Thread
    mono0: float
    unix0: float
    t_end: float
    step: ReplayStep | None = None
    #: When the pilot's yaw input and the enable button were last looked at (monotonic s).
    controls_checked_s: float = math.nan
    #: The last command sent, on the ping's clock; the last status and tlog sync, monotonic.
    last_send: float = -math.inf
    last_status: float = -math.inf
    last_tlog_sync: float = -math.inf
    #: The last ping with min_beams valid beams, on the ping's clock.
    good_beams_t_s: float = math.nan
    prev_altitude: float = math.nan
    #: The map's time base (the first placed ping decides) and its last ping's time.
    use_sensor_time: bool | None = None
    last_t_s: float = -math.inf

    def stopped(self) -> bool:
        return self.stop.is_set() or time.monotonic() > self.t_end


class LiveLoop:
    """Runs until ``stop()`` or the duration; see the module docstring."""

    def __init__(self, cfg: LiveConfig) -> None:
        self.cfg = cfg
        if (cfg.run.init == "dem") != (cfg.dem is not None):
            raise LiveConfigError(
                f"init {cfg.run.init!r} with DEM {cfg.dem}: a live run starts from a DEM (--dem FILE, "
                "init dem) or from the online plane (no DEM, init online)"
            )
        if cfg.run.bias_estimator == "registration":
            raise LiveConfigError(
                "--bias registration: live runs hold the bias (navigation) or estimate it in the filter"
            )
        self.dem: Dem | None = read_dem(cfg.dem) if cfg.dem is not None else None
        if cfg.nav not in ("mavlink", "dvl", "usbl"):
            raise LiveConfigError(f"--nav {cfg.nav!r}: expected mavlink, dvl or usbl:...")
        if (cfg.nav == "usbl") != (cfg.usbl is not None):
            raise LiveConfigError("--nav usbl needs its source (usbl:udp:[HOST:]PORT or usbl:tcp:HOST:PORT)")
        self.geo = Georeference(
            self.dem,
            dem_origin=cfg.dem_origin,
            nav=cfg.nav,
            dvl_offset_body_m=cfg.dvl_offset_body_m,
            dvl_rotation_deg=cfg.dvl_rotation_deg,
        )
        self.usbl, usbl_crs = self._open_usbl()
        self.vehicle = VehicleState(enable_button=cfg.enable_button)
        try:
            self.ping_clock = PingClock(cfg.dvl_latency_s)
        except ValueError as exc:
            raise LiveConfigError(f"--dvl-latency-s: {exc}") from None
        self.nav = LiveNavigation(
            cfg.nav,
            self.vehicle,
            self.ping_clock,
            time_align=cfg.time_align,
            usbl=self.usbl,
            usbl_fusion=cfg.usbl_fusion,
            usbl_crs=usbl_crs,
        )
        self.lock = threading.Lock()
        self.link = MavlinkCommander(
            cfg.mavlink,
            source_system=cfg.source_system,
            tilt_range_deg=cfg.tilt_range_deg,
            tilt_message=cfg.tilt_message,
        )
        self.gate = CommandGate(cfg.safety)
        self.slew = HeadingSlew(cfg.safety)
        self.summary = LiveSummary()
        # The clock counts the pings it placed by rule; the summary shows that same dict.
        self.summary.time_alignment = self.ping_clock.counts
        self.status = LiveStatus()
        self._stop = threading.Event()
        self._enable = threading.Event()
        self._say_lock = threading.Lock()
        self._last_reason = ""
        self.recorder: DiveRecorder | None = None
        self.raw: RawRecorder | None = None
        self.foxglove: FoxgloveLive | None = None
        self.dvl = self._open_dvl()
        check_mounting(cfg.dvl_offset_body_m, cfg.dvl_rotation_deg)

    @property
    def mounting_rotation_deg(self) -> float:
        """The DVL's rotation applied to its beams, degrees (set at the first ping)."""
        return self.geo.mounting_rotation_deg

    @property
    def mounting_source(self) -> str:
        """Where :attr:`mounting_rotation_deg` came from ("none" before the first ping)."""
        return self.geo.mounting_source

    @property
    def _fusion(self) -> ComplementaryFilter | None:
        """``--nav usbl``'s fusion of the fixes and the DVL's velocity (None before a fix)."""
        return self.nav.fusion

    def enable(self) -> None:
        """Re-enable commanding after a pilot override (thread- and signal-safe)."""
        self._enable.set()

    def _open_usbl(self) -> tuple[UsblReader | None, str | None]:
        """``--nav usbl``'s fix reader and the CRS the fixes are projected into (the DEM's; None:
        the first fix's UTM zone)."""
        cfg = self.cfg
        if cfg.usbl is None:
            return None, None
        if self.dem is not None and self.dem.crs is None:
            raise LiveConfigError(
                f"--nav usbl places the vehicle on the earth: the DEM {cfg.dem} needs a CRS"
            )
        usbl_crs = self.dem.crs if self.dem is not None else None
        return UsblReader(cfg.usbl.transport, cfg.usbl.host, cfg.usbl.port), usbl_crs

    def _open_dvl(self) -> DvlInput:
        d = self.cfg.dvl
        if d.kind == "waterlinked":
            return WaterLinkedInput(d.host, d.port, raw=self._raw)
        source = open_pd0_source(d.kind, host=d.host, port=d.port, device=d.device, baud=d.baud, path=d.path)
        return Pd0Input(source, pace=d.kind == "pd0-file", speed=self.cfg.file_speed, raw=self._raw)

    def _raw(self, t_s: float, data: bytes) -> None:
        if self.raw is not None:
            self.raw.write(t_s, data)

    def _say(self, reason: str) -> None:
        """STATUSTEXT when the reason for (not) commanding changes (from either thread)."""
        with self._say_lock:
            if reason == self._last_reason:
                return
            self._last_reason = reason
        self.link.status(f"seaspline: {reason or 'commanding'}")

    def _watchdog(self) -> None:
        """HEARTBEAT at 1 Hz whatever the DVL does, and "DVL stale" said as soon as pings stop
        (the ping loop, which decides everything else, runs only on pings)."""
        last_beat = -math.inf
        started = time.monotonic()
        while not self._stop.wait(0.05):
            now = time.monotonic()
            if now - last_beat >= 1.0:
                self.link.heartbeat()
                last_beat = now
            last_ping = self.status.last_ping_s
            since = now - (last_ping if math.isfinite(last_ping) else started)
            if since > self.cfg.safety.dvl_timeout_s:
                self.status.sending, self.status.reason = False, "DVL stale"
                self._say("DVL stale")

    def _receive(self) -> None:
        while not self._stop.is_set():
            try:
                msg = self.link.link.recv_match(blocking=True, timeout=0.2)
            except Exception as exc:  # the receive thread must outlive any garbage on the link
                self.summary.mavlink_bad += 1
                log.debug("MAVLink receive error: %s", exc)
                continue
            if msg is None:
                continue
            if msg.get_type() == "BAD_DATA":
                self.summary.mavlink_bad += 1
                continue
            self.link.log_message(msg)
            with self.lock:
                self.vehicle.update(msg, time.monotonic())

    def run(self, stop: threading.Event | None = None) -> LiveSummary:
        """Run the loop; returns what it did."""
        r = self._start(stop or threading.Event())
        try:
            for event in self.dvl.events(r.stopped):
                self._sync_tlog(r, event.t_receive_s)
                if isinstance(event, DvlPose):
                    self.nav.dvl_pose = event
                else:
                    self._ping(r, event)
        finally:
            self._shutdown(r)
        return self.summary

    def _start(self, stop: threading.Event) -> _Run:
        """The recording's raw streams, the MAVLink receive and watchdog threads, Foxglove."""
        cfg = self.cfg
        if cfg.record is not None:
            (cfg.record / "raw").mkdir(parents=True, exist_ok=True)
            self.link.record_tlog(cfg.record / "raw" / "mavlink.tlog")
            self.raw = RawRecorder(cfg.record / "raw" / self.dvl.raw_name)
        receiver = threading.Thread(target=self._receive, daemon=True)
        receiver.start()
        watchdog = threading.Thread(target=self._watchdog, daemon=True)
        watchdog.start()
        if cfg.foxglove_port is not None:
            self.foxglove = FoxgloveLive(cfg.foxglove_port)
        mono0, unix0 = time.monotonic(), time.time()
        self.status.started_s = mono0
        t_end = mono0 + cfg.duration_s if cfg.duration_s is not None else math.inf
        return _Run(stop, receiver, watchdog, mono0, unix0, t_end, controls_checked_s=mono0)

    def _sync_tlog(self, r: _Run, now: float) -> None:
        """The tlog to disk once a second (of DVL events)."""
        if now - r.last_tlog_sync >= 1.0:
            self.link.sync_tlog(fsync=True)
            r.last_tlog_sync = now

    def _shutdown(self, r: _Run) -> None:
        """Stop the threads, close the inputs, the link and the recording."""
        self._stop.set()
        r.receiver.join(timeout=1.0)
        r.watchdog.join(timeout=1.0)
        self.dvl.close()
        if self.foxglove is not None:
            self.foxglove.close()
        if self.usbl is not None:
            self.usbl.close()
        self.link.close()
        if self.recorder is not None:
            self.recorder.close()
        if self.raw is not None:
            self.raw.close()

    def _ping(self, r: _Run, ping: DvlPing) -> None:
        """One DVL ping: placed, recorded, stepped, commanded and reported, or skipped (counted)."""
        now = ping.t_receive_s
        if not self._receive_ping(ping, now):
            return
        seen = self._read_vehicle(r, ping, now)
        pose = self._pose_in_map(seen.pose)
        if pose is None:
            return
        ranges = np.asarray(ping.ranges_m, dtype=float)
        if r.step is None and not np.isfinite(ranges).any():
            return  # the step starts on a ping with a range
        t_s = self._ping_time(r, ping, now)
        if t_s is None or not self._record(t_s, pose, ranges, ping, now):
            return
        stepped = self._step(r, t_s, pose, ranges, ping)
        commanded = self._command(r, now, seen, stepped, heading_deg=pose[3])
        self._report(r, now, stepped, commanded)
        self._publish(r, ping, pose, stepped, commanded)

    def _receive_ping(self, ping: DvlPing, now: float) -> bool:
        """Count the ping, advance the USBL fusion to it; whether the DVL's beams are known (the
        beams mounted at the first)."""
        self.summary.pings += 1
        self.status.last_ping_s, self.status.valid_beams = now, ping.valid_beams
        if self.usbl is not None:
            with self.lock:
                self.nav.usbl_step(ping)
        if self.dvl.beams is None:
            return False
        if self.geo.body is None:
            body = self.geo.mount(self.dvl, self.dvl.beams)
            if self.foxglove is not None:
                self.foxglove.beams_body = body
        return True

    def _read_vehicle(self, r: _Run, ping: DvlPing, now: float) -> _Seen:
        """The ping's pose and the vehicle's state; an operator's re-enable taken."""
        with self.lock:
            pose, nav_t = self.nav.pose(ping)
            self.summary.dead_reckoned = self.nav.dead_reckoned
            v = self.vehicle
            seen = _Seen(
                pose,
                nav_t,
                v.heartbeat_t_s,
                v.armed,
                v.custom_mode,
                v.pilot_yawed_since(r.controls_checked_s),
            )
            enable = v.enable_pressed_since(r.controls_checked_s)
        r.controls_checked_s = now
        if enable or self._enable.is_set():
            self._enable.clear()
            if self.gate.released_by_pilot:
                self.gate.enable()
                self.link.status("seaspline: re-enabled by the operator")
        self.status.nav_t_s, self.status.heartbeat_t_s = nav_t, seen.heartbeat_t_s
        self.status.armed, self.status.custom_mode = seen.armed, seen.custom_mode
        return seen

    def _pose_in_map(self, pose: Pose) -> Pose | None:
        """``pose`` in the map's frame (the DEM's); None, counted, without navigation or before
        the DEM can be placed."""
        if not all(map(math.isfinite, pose)):
            self.summary.skipped_no_navigation += 1
            if (
                self.cfg.nav == "dvl"
                and self.nav.dvl_pose is None
                and self.summary.pings == NO_DVL_POSE_PINGS
            ):
                # A Water Linked DVL on json_v1 firmware sends velocity reports only: no
                # dead reckoning, and no attitude over MAVLink to integrate them with.
                log.warning(
                    "--nav dvl: %d pings and no navigation from the DVL (a Water Linked DVL on "
                    "json_v1 firmware sends no position_local) nor an ATTITUDE over MAVLink to "
                    "integrate its velocity with; navigate with --nav mavlink or --nav usbl:...",
                    NO_DVL_POSE_PINGS,
                )
            return None
        if self.geo.offset_en is None:
            with self.lock:
                located = self.geo.locate_origin(self.vehicle)
            if not located:
                self.summary.skipped_no_navigation += 1
                self.status.reason = "waiting for GPS_GLOBAL_ORIGIN to place the DEM"
                return None
        return self.geo.in_dem(pose)

    def _ping_time(self, r: _Run, ping: DvlPing, now: float) -> float | None:
        """The ping's time on the map's clock: the DVL's own when it has one (the first ping
        decides, for the whole run: time bases are never mixed), else the receive time. None,
        counted, when it does not increase."""
        t_sensor = ping.t_sensor_s
        if r.use_sensor_time is None:
            r.use_sensor_time = math.isfinite(t_sensor)
        t_s = t_sensor if r.use_sensor_time else r.unix0 + (now - r.mono0)
        if not math.isfinite(t_s) or t_s <= r.last_t_s:
            self.summary.skipped_time += 1
            return None
        r.last_t_s = t_s
        if ping.valid_beams >= self.cfg.safety.min_beams:
            r.good_beams_t_s = t_s
        return t_s

    def _record(self, t_s: float, pose: Pose, ranges: np.ndarray, ping: DvlPing, now: float) -> bool:
        """The ping to the recording (opened at the first), before it is stepped; False when the
        recorder refuses it."""
        if self.recorder is None and self.cfg.record is not None:
            self.recorder = self._open_recorder(self.cfg.record)
        if self.recorder is None:
            return True
        east, north, up, heading, pitch, roll = pose
        if not self.recorder.ping(
            t_s,
            (east, north, up),
            (heading, pitch, roll),
            list(ranges),
            ping.altitude_m,
            now,
            ping.t_sensor_s,
        ):
            return False
        self.summary.recorded += 1
        return True

    def _open_recorder(self, folder: Path) -> DiveRecorder:
        cfg = self.cfg
        settings = {
            "run": dataclasses.asdict(cfg.run),
            "dem": None if cfg.dem is None else str(Path(cfg.dem).resolve()),
        }
        beams = self.geo.beams
        if self.usbl is not None:
            return DiveRecorder(
                folder,
                beams,
                crs=self.nav.usbl_crs,
                navigation="absolute",
                recorded_with=settings,
                offset_body_m=cfg.dvl_offset_body_m,
            )
        return DiveRecorder(
            folder,
            beams,
            crs=self.geo.recorded_crs(),
            recorded_with=settings,
            offset_body_m=cfg.dvl_offset_body_m,
        )

    def _step(self, r: _Run, t_s: float, pose: Pose, ranges: np.ndarray, ping: DvlPing) -> _Stepped:
        """The pipeline's step on the ping (made at the first), the map's altitude sent, the
        step's command recorded."""
        if r.step is None:
            r.step = self._new_step(ranges, (pose[0], pose[1]), pose[3], t_s, len(self.geo.beams))
            # Published at once: the status view counts its pings while the loop runs.
            self.summary.step = r.step
        step = r.step
        ping_in = self.geo.ping_input(t_s, pose, ranges, r.prev_altitude)
        cmd = step.step(ping_in)
        if self.cfg.altitude is not None:  # terrain-following altitude (seaspline.live.map_altitude)
            send_altitude(self.link, self.cfg.altitude, ping_in, ping.altitude_m, step.f)
        r.prev_altitude = ping.altitude_m
        fp = step.rec.footprint[-1]
        if self.recorder is not None:
            self.recorder.step_command(t_s, step.rec.spline[-1], fp)
        tilt = fp.tilt_deg if fp is not None else (cmd.tilt_deg if cmd is not None else math.nan)
        return _Stepped(t_s, ping_in, cmd, tilt)

    def _command(self, r: _Run, now: float, seen: _Seen, stepped: _Stepped, heading_deg: float) -> _Commanded:
        """The gate's decision; the heading (and tilt) sent when allowed, at most at the command
        rate and slew-limited; STATUSTEXT when the reason changes, the status at 1 Hz."""
        cfg, t_s, cmd = self.cfg, stepped.t_s, stepped.cmd
        decision = self.gate.decide(
            LinkState(
                now_s=now,
                heartbeat_t_s=seen.heartbeat_t_s,
                armed=seen.armed,
                custom_mode=seen.custom_mode,
                dvl_t_s=now,
                # Its age on the ping's clock (a sped-up simulation's 2 s are simulated).
                dvl_good_t_s=now - (t_s - r.good_beams_t_s),
                nav_t_s=seen.nav_t_s,
                command_valid=cmd is not None and cmd.valid,
                heading_held=cmd is not None and cmd.heading_held,
                heading_sigma_deg=cmd.heading_sigma_deg if cmd is not None else math.nan,
                pilot_yaw_input=seen.pilot_yaw,
            )
        )
        send = decision.send and cfg.command != "off"
        reason = "advisory (--command off)" if decision.send and cfg.command == "off" else decision.reason
        heading_out = math.nan
        # The command's rate and slew run on the ping's own time (the vehicle's clock, so
        # a sped-up simulation commands as often per simulated second as a real dive).
        if send and cmd is not None and t_s - r.last_send >= 1.0 / cfg.command_rate_hz:
            heading_out = self.slew.step(t_s, cmd.heading_deg, heading_deg)
            self.link.send_heading(heading_out)
            if cfg.command == "heading+tilt" and math.isfinite(stepped.tilt_deg):
                self.link.send_tilt(stepped.tilt_deg)
            r.last_send = t_s
            self.summary.commands_sent += 1
        elif not send:
            self.slew.reset()
            self.summary.not_sent[reason] = self.summary.not_sent.get(reason, 0) + 1
        self._say(reason)
        self._send_status(r, now, stepped)
        return _Commanded(send, reason, heading_out)

    def _send_status(self, r: _Run, now: float, stepped: _Stepped) -> None:
        """The valid command as NAMED_VALUE_FLOAT, at most once a second."""
        cmd = stepped.cmd
        if now - r.last_status >= 1.0 and cmd is not None and cmd.valid:
            self.link.named_float("SSHdg", cmd.heading_deg)
            self.link.named_float("SSTilt", stepped.tilt_deg)
            self.link.named_float("SSSlope", cmd.slope_deg)
            self.link.named_float("SSSigHdg", cmd.heading_sigma_deg)
            r.last_status = now

    def _report(self, r: _Run, now: float, stepped: _Stepped, commanded: _Commanded) -> None:
        """The ping's latency, the status view's state, the command to the recording."""
        cmd, tilt = stepped.cmd, stepped.tilt_deg
        send, reason, heading_out = commanded
        self.summary.latency_s.append(time.monotonic() - now)
        if len(self.summary.latency_s) >= 2 * LATENCY_KEPT:
            del self.summary.latency_s[:LATENCY_KEPT]
        st = self.status
        st.heading_deg = cmd.heading_deg if cmd is not None and cmd.valid else math.nan
        st.tilt_deg = tilt
        st.heading_sigma_deg = cmd.heading_sigma_deg if cmd is not None else math.nan
        st.sending, st.reason = send, reason or "commanding"
        if self.recorder is not None:
            sent = not math.isnan(heading_out)
            # Allowed but not sent: between two commands at the command rate.
            why = f"between commands ({self.cfg.command_rate_hz:g} Hz)" if send and not sent else reason
            self.recorder.command(stepped.t_s, heading_out, tilt, sent, why)

    def _publish(self, r: _Run, ping: DvlPing, pose: Pose, stepped: _Stepped, commanded: _Commanded) -> None:
        """The ping, the command and the map to Foxglove, after the command is out (and its
        latency taken): a client never delays it."""
        fox = self.foxglove
        if fox is None:
            return
        assert r.step is not None
        t_s, ping_in, cmd, tilt = stepped
        fox.ping(
            t_s,
            ping_in.position_m,
            (pose[3], pose[4], pose[5]),
            ping_in.directions,
            ping_in.ranges_m,
            altitude_m=ping.altitude_m,
        )
        ok = cmd is not None and cmd.valid
        fox.command(
            t_s,
            cmd.heading_deg if cmd is not None and ok else math.nan,
            tilt if ok else math.nan,
            cmd.heading_sigma_deg if cmd is not None else math.nan,
            cmd.normal if cmd is not None and ok else None,
            not math.isnan(commanded.heading_out),
            commanded.reason,
            tilt_sigma_deg=cmd.tilt_sigma_deg if cmd is not None else math.nan,
        )
        fox.map_surface(t_s, r.step.f)

    def _new_step(
        self, ranges: np.ndarray, start_en: tuple[float, float], heading_deg: float, t_s: float, n_beams: int
    ) -> ReplayStep:
        """The step, with the settings a replay of the recording derives (first ping's ranges;
        with a DEM, as ``seaspline run REC --init dem --dem FILE``): the closed-loop survey's
        ``spline`` controller builds the same (:func:`~seaspline.replay.step_factory.build_live_step`)."""
        if len(ranges) != n_beams:
            raise LiveConfigError(f"the DVL reports {len(ranges)} ranges for {n_beams} beams")
        dem_file = self.cfg.dem
        return build_live_step(
            self.cfg.run,
            Noise(),
            ranges,
            dem=self.dem,
            dem_file=None if dem_file is None else Path(dem_file),
            start_en=start_en,
            first_heading_deg=heading_deg,
            t0_s=t_s,
            max_records=self.cfg.step_records,
        )
