"""``seaspline live``: the pipeline's step on a vehicle (docs/live.md).

Time: the map runs on the DVL's ``time_of_validity`` when the first ping carries one (the
A50's clock may be unset, so it can be in a wrong year, but it increases), else on the
receive time; a ping whose time does not increase is skipped and counted. Both times are
recorded.

Per DVL velocity report: the latest attitude and position from MAVLink make the ping (beams
in the world frame by :func:`seaspline.live.waterlinked.beam_directions_world`), which is
recorded first and then stepped by the same :class:`~seaspline.replay.step.ReplayStep` a
replay uses, so ``seaspline run`` on the recording reproduces the live commands. The
command is sent only when :class:`~seaspline.live.safety.CommandGate` allows, slew-limited,
at most ``command_rate_hz``; HEARTBEAT and the NAMED_VALUE_FLOAT status at 1 Hz, STATUSTEXT
whenever the reason for not sending changes. Nothing here changes the DVL's settings.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np

from seaspline.io.dive import Noise
from seaspline.live.dvl_reader import WaterLinkedReader
from seaspline.live.mavlink_out import MavlinkCommander
from seaspline.live.recorder import DiveRecorder
from seaspline.live.safety import CommandGate, HeadingSlew, LinkState, SafetySettings
from seaspline.live.sources import DvlSource, LiveConfigError
from seaspline.live.vehicle import VehicleState
from seaspline.live.waterlinked import A50_BEAMS, VelocityReport, beam_directions_world
from seaspline.replay.config import RunConfig, filter_settings_for
from seaspline.replay.maps import Box, square_box
from seaspline.replay.step import PingInput, ReplayStep

log = logging.getLogger(__name__)
CommandMode = Literal["off", "heading", "heading+tilt"]


@dataclass
class LiveConfig:
    """Settings of a live run."""

    dvl: DvlSource
    mavlink: str = "udpin:0.0.0.0:14550"
    command: CommandMode = "off"
    record: Path | None = None
    run: RunConfig = field(default_factory=lambda: RunConfig(init="online"))
    safety: SafetySettings = field(default_factory=SafetySettings)
    command_rate_hz: float = 4.0
    #: Stop after this many seconds (None: until stopped).
    duration_s: float | None = None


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
    #: Per stepped ping: from the DVL line's arrival to the end of the step, gate and send, s.
    latency_s: list[float] = field(default_factory=list)
    step: ReplayStep | None = None


class LiveLoop:
    """Runs until ``stop()`` or the duration; see the module docstring."""

    def __init__(self, cfg: LiveConfig) -> None:
        if cfg.dvl.kind != "waterlinked":
            raise LiveConfigError(
                f"--dvl {cfg.dvl.kind}: only waterlinked:HOST[:PORT] is wired to the loop yet"
            )
        if cfg.run.init != "online":
            raise LiveConfigError(
                "live runs start from the online plane (--init online); a DEM prior is not wired yet"
            )
        self.cfg = cfg
        self.vehicle = VehicleState()
        self.lock = threading.Lock()
        self.link = MavlinkCommander(cfg.mavlink)
        self.gate = CommandGate(cfg.safety)
        self.slew = HeadingSlew(cfg.safety)
        self.summary = LiveSummary()
        self._stop = threading.Event()

    def _receive(self) -> None:
        while not self._stop.is_set():
            msg = self.link.link.recv_match(blocking=True, timeout=0.2)
            if msg is not None and msg.get_type() != "BAD_DATA":
                with self.lock:
                    self.vehicle.update(msg, time.monotonic())

    def run(self, stop: threading.Event | None = None) -> LiveSummary:
        """Run the loop; returns what it did."""
        cfg = self.cfg
        stop = stop or threading.Event()
        receiver = threading.Thread(target=self._receive, daemon=True)
        receiver.start()
        reader = WaterLinkedReader(cfg.dvl.host, cfg.dvl.port)
        recorder = DiveRecorder(cfg.record, A50_BEAMS) if cfg.record is not None else None
        mono0, unix0 = time.monotonic(), time.time()
        t_end = mono0 + cfg.duration_s if cfg.duration_s is not None else math.inf
        step: ReplayStep | None = None
        last_send = last_beat = last_status = -math.inf
        last_reason = ""
        good_beams_t = math.nan
        pilot_checked = mono0
        prev_altitude = math.nan
        use_sensor_time: bool | None = None
        last_t_s = -math.inf

        def stopped() -> bool:
            return stop.is_set() or time.monotonic() > t_end

        try:
            for rec in reader.reports(stop=stopped):
                now = rec.t_receive_s
                if now - last_beat >= 1.0:
                    self.link.heartbeat()
                    last_beat = now
                report = rec.report
                if not isinstance(report, VelocityReport):
                    continue
                self.summary.pings += 1
                if report.valid_beams >= cfg.safety.min_beams:
                    good_beams_t = now
                with self.lock:
                    v = self.vehicle
                    pose = (v.east_m, v.north_m, v.up_m, v.heading_deg, v.pitch_deg, v.roll_deg)
                    nav_t = min(v.attitude_t_s, v.position_t_s)
                    state = (v.heartbeat_t_s, v.armed, v.custom_mode)
                    pilot = v.pilot_yawed_since(pilot_checked)
                pilot_checked = now
                if not all(map(math.isfinite, pose)):
                    self.summary.skipped_no_navigation += 1
                    continue
                ranges = np.asarray(report.ranges_m, dtype=float)
                if step is None and not np.isfinite(ranges).any():
                    continue
                # The map runs on the DVL's own time when it has one (the first ping decides, for
                # the whole run: time bases are never mixed), else on the receive time.
                tov = report.time_of_validity_us
                t_sensor = tov * 1e-6 if tov is not None else math.nan
                if use_sensor_time is None:
                    use_sensor_time = math.isfinite(t_sensor)
                t_s = t_sensor if use_sensor_time else unix0 + (now - mono0)
                if not math.isfinite(t_s) or t_s <= last_t_s:
                    self.summary.skipped_time += 1
                    continue
                last_t_s = t_s
                east, north, up, heading, pitch, roll = pose
                if recorder is not None:
                    if not recorder.ping(
                        t_s,
                        (east, north, up),
                        (heading, pitch, roll),
                        list(ranges),
                        report.altitude_m,
                        now,
                        t_sensor,
                    ):
                        continue
                    self.summary.recorded += 1
                if step is None:
                    step = self._new_step(ranges, (east, north), heading, t_s)
                position = np.array([east, north, up])
                ping = PingInput(
                    t_s=t_s,
                    position_m=position,
                    dvl_position_m=position.copy(),
                    directions=beam_directions_world(heading, pitch, roll),
                    ranges_m=ranges,
                    heading_deg=heading,
                    previous_altitude_m=prev_altitude,
                )
                prev_altitude = report.altitude_m
                cmd = step.step(ping)
                fp = step.rec.footprint[-1]
                tilt = fp.tilt_deg if fp is not None else (cmd.tilt_deg if cmd is not None else math.nan)
                decision = self.gate.decide(
                    LinkState(
                        now_s=now,
                        heartbeat_t_s=state[0],
                        armed=state[1],
                        custom_mode=state[2],
                        dvl_t_s=now,
                        dvl_good_t_s=good_beams_t,
                        nav_t_s=nav_t,
                        command_valid=cmd is not None and cmd.valid,
                        heading_held=cmd is not None and cmd.heading_held,
                        heading_sigma_deg=cmd.heading_sigma_deg if cmd is not None else math.nan,
                        pilot_yaw_input=pilot,
                    )
                )
                send = decision.send and cfg.command != "off"
                reason = (
                    "advisory (--command off)" if decision.send and cfg.command == "off" else decision.reason
                )
                heading_out = math.nan
                # The command's rate and slew run on the ping's own time (the vehicle's clock, so
                # a sped-up simulation commands as often per simulated second as a real dive).
                if send and cmd is not None and t_s - last_send >= 1.0 / cfg.command_rate_hz:
                    heading_out = self.slew.step(t_s, cmd.heading_deg, heading)
                    self.link.send_heading(heading_out)
                    if cfg.command == "heading+tilt" and math.isfinite(tilt):
                        self.link.send_tilt(tilt)
                    last_send = t_s
                    self.summary.commands_sent += 1
                elif not send:
                    self.slew.reset()
                    self.summary.not_sent[reason] = self.summary.not_sent.get(reason, 0) + 1
                if reason != last_reason:
                    self.link.status(f"seaspline: {reason or 'commanding'}")
                    last_reason = reason
                if now - last_status >= 1.0 and cmd is not None and cmd.valid:
                    self.link.named_float("SSHdg", cmd.heading_deg)
                    self.link.named_float("SSTilt", tilt)
                    self.link.named_float("SSSlope", cmd.slope_deg)
                    last_status = now
                self.summary.latency_s.append(time.monotonic() - now)
                if recorder is not None:
                    recorder.command(t_s, heading_out, tilt, not math.isnan(heading_out), reason)
        finally:
            self._stop.set()
            receiver.join(timeout=1.0)
            reader.close()
            self.link.close()
            if recorder is not None:
                recorder.close()
        self.summary.step = step
        return self.summary

    def _new_step(
        self, ranges: np.ndarray, start_en: tuple[float, float], heading_deg: float, t_s: float
    ) -> ReplayStep:
        """The step, with the settings a replay of the recording derives (first ping's ranges)."""
        run = self.cfg.run
        settings = filter_settings_for("online", Noise(), ranges, run.cp_per_km).replace(
            **run.filter_overrides
        )

        def online_box(en: tuple[float, float]) -> Box:
            # As the replay's default_site_box for a recording (it has no site box of its own).
            if run.site_box_m is not None:
                return run.site_box_m
            return square_box(en[0], en[1], run.site_half_width_m)

        step = ReplayStep(
            run,
            settings,
            len(A50_BEAMS),
            dem_estimator=None,
            new_registration=lambda: None,
            online_box=online_box,
            seed=None,
            first_heading_deg=heading_deg,
            t0_s=t_s,
        )
        step.box = online_box(start_en)
        return step
