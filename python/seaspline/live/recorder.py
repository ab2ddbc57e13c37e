"""A live recording as a dive folder that ``seaspline run`` reads (docs/formats.md), written
as it goes: ``dive.json`` first (atomically), then ``samples.csv`` one row per ping, appended,
flushed every row and fsynced at least every second, so a killed process leaves a valid dive
missing at most its last second (a cut last row is the only damage, and the reader is told
where). Beside it: ``raw/dvl.jsonl`` (a Water Linked DVL's lines as received, with receive
times) or ``raw/dvl.pd0`` (an RDI DVL's bytes as received), ``raw/mavlink.tlog`` (written by
:meth:`seaspline.live.mavlink_out.MavlinkCommander.record_tlog`), ``live_commands.csv`` (what
was commanded after the slew, and why not) and ``step_commands.csv`` (the step's own command
for each recorded ping, in the replay's ``commands.csv`` format, so the recording can be
audited against its replay: ``seaspline run`` with the settings dive.json's
``recorded_with.run`` names, over the DEM ``recorded_with.dem`` names, gives the same rows to
1e-9: ``seaspline run REC --as-recorded``).

Restarting with the same folder continues it: the new rows carry the next ``segment``
number (a new navigation frame, docs/formats.md), the old ones are kept.
"""

from __future__ import annotations

import csv
import json
import math
import os
import time
from pathlib import Path
from typing import IO, Any, TextIO

import numpy as np

from seaspline._core import Command
from seaspline.io.dive import POSE_COLUMNS, SEGMENT_COLUMN, Beam, DiveMeta, Navigation, Noise, write_meta
from seaspline.replay.footprint import FootprintTilt
from seaspline.replay.results import command_columns

EXTRA_COLUMNS = ("altitude_m", "t_receive_s", "t_sensor_s")
#: ``step_commands.csv``: the replay's ``commands.csv`` columns, footprint weight included.
STEP_COMMAND_COLUMNS = (
    "t_s",
    "heading_deg",
    "tilt_deg",
    "slope_deg",
    "normal_east",
    "normal_north",
    "normal_up",
    "valid",
    "heading_held",
    "heading_sigma_deg",
    "tilt_sigma_deg",
    "off_map",
    "folded",
    "heading_limited",
    "footprint_weight",
)


def _f(v: float) -> str:
    return "" if math.isnan(v) else repr(float(v))


class DiveRecorder:
    """Appends pings to a dive folder.

    Parameters
    ----------
    folder : path
        The dive folder (created; continued when it holds a recording).
    beams : tuple of Beam
        The DVL's beams as mounted on the vehicle (its mounting rotation in the azimuths), in
        range-column order.
    offset_body_m : (3,) float
        The DVL's lever arm [forward, starboard, down] from the navigated point, m.
    rate_hz : float, optional
        Nominal ping rate for dive.json.
    crs : str, optional
        The positions' CRS (when the live loop places them in a DEM's CRS).
    navigation : str
        dive.json's ``navigation``: "absolute" for positions tied to the earth (USBL).
    recorded_with : dict, optional
        dive.json's ``recorded_with``: the step's settings (``run``, ``RunConfig`` as a dict)
        and the DEM it started from (``dem``, an absolute path or None). Written with a new
        recording only: a continued one keeps the first session's.
    """

    def __init__(
        self,
        folder: str | os.PathLike[str],
        beams: tuple[Beam, ...],
        rate_hz: float | None = None,
        crs: str | None = None,
        navigation: Navigation = "dead_reckoned",
        recorded_with: dict[str, Any] | None = None,
        offset_body_m: tuple[float, float, float] = (0.0, 0.0, 0.0),
    ) -> None:
        self.folder = Path(folder)
        self.folder.mkdir(parents=True, exist_ok=True)
        (self.folder / "raw").mkdir(exist_ok=True)
        self.n_beams = len(beams)
        samples = self.folder / "samples.csv"
        self.columns = [
            *POSE_COLUMNS,
            *(f"range{i + 1}_m" for i in range(self.n_beams)),
            *EXTRA_COLUMNS,
            SEGMENT_COLUMN,
        ]
        self.segment = 0
        self.last_t_s = -math.inf
        if samples.exists() and samples.stat().st_size > 0:
            self.segment, self.last_t_s = self._continue(samples)
        else:
            meta = DiveMeta(
                site="live",
                beams=beams,
                offset_body_m=offset_body_m,
                rate_hz=rate_hz,
                crs=crs,
                noise=Noise(),
                navigation=navigation,
                # The step's settings, so its commands can be replayed without a flag to remember.
                extra={} if recorded_with is None else {"recorded_with": recorded_with},
            )
            write_meta(self.folder / "dive.json", meta)
        self._samples: TextIO = open(samples, "a", newline="", encoding="utf-8")  # noqa: SIM115
        if self._samples.tell() == 0:
            self._write_row(self.columns)
        commands = self.folder / "live_commands.csv"
        new_commands = not commands.exists()
        self._commands: TextIO = open(commands, "a", newline="", encoding="utf-8")  # noqa: SIM115
        if new_commands:
            self._commands.write("t_s,heading_deg,tilt_deg,sent,reason\n")
        step_commands = self.folder / "step_commands.csv"
        new_step = not step_commands.exists()
        self._step: TextIO = open(step_commands, "a", newline="", encoding="utf-8")  # noqa: SIM115
        if new_step:
            self._step.write(",".join(STEP_COMMAND_COLUMNS) + "\n")
        self._last_sync = time.monotonic()
        self.rows = 0

    def _continue(self, samples: Path) -> tuple[int, float]:
        """The next segment number and the last time of an existing recording (a cut last
        row, from a killed process, is completed by a newline and left for the reader)."""
        with open(samples, "rb") as f:  # the last byte: is the last row cut?
            f.seek(-1, os.SEEK_END)
            cut = f.read(1) != b"\n"
        if cut:
            with open(samples, "a", encoding="utf-8") as f:
                f.write("\n")
        last_seg, last_t = -1, -math.inf
        # Row by row: a day's recording is hundreds of megabytes as a list of rows.
        with open(samples, newline="", encoding="utf-8") as f:
            rows = csv.reader(f)
            header = next(rows)
            seg_i, t_i = header.index(SEGMENT_COLUMN), header.index("t_s")
            for row in rows:
                if len(row) != len(header):
                    continue
                try:
                    last_seg, last_t = int(row[seg_i]), float(row[t_i])
                except ValueError:
                    continue
        return last_seg + 1, last_t

    def _write_row(self, fields: list[str]) -> None:
        self._samples.write(",".join(fields) + "\n")

    def _files(self) -> tuple[TextIO, ...]:
        return (self._samples, self._commands, self._step)

    def _sync(self) -> None:
        for f in self._files():
            f.flush()
        now = time.monotonic()
        if now - self._last_sync >= 1.0:
            for f in self._files():
                os.fsync(f.fileno())
            self._last_sync = now

    def ping(
        self,
        t_s: float,
        position_enu_m: tuple[float, float, float],
        attitude_deg: tuple[float, float, float],
        ranges_m: list[float],
        altitude_m: float,
        t_receive_s: float,
        t_sensor_s: float,
    ) -> bool:
        """One ping (heading, pitch, roll in ``attitude_deg``); False (not written) when its
        time does not increase (the dive format requires it)."""
        if not t_s > self.last_t_s or len(ranges_m) != self.n_beams:
            return False
        fields = [_f(t_s), *map(_f, position_enu_m), *map(_f, attitude_deg), *map(_f, ranges_m)]
        fields += [_f(altitude_m), _f(t_receive_s), _f(t_sensor_s), str(self.segment)]
        self._write_row(fields)
        self.last_t_s = t_s
        self.rows += 1
        self._sync()
        return True

    def command(self, t_s: float, heading_deg: float, tilt_deg: float, sent: bool, reason: str) -> None:
        """What the loop commanded at ``t_s`` (or why it did not)."""
        reason = reason.replace(",", ";")
        self._commands.write(f"{_f(t_s)},{_f(heading_deg)},{_f(tilt_deg)},{int(sent)},{reason}\n")

    def step_command(self, t_s: float, command: Command, footprint: FootprintTilt | None) -> None:
        """The step's own command for the ping just recorded at ``t_s`` (a ``commands.csv`` row)."""
        cols = command_columns(np.array([t_s]), [command], [footprint])
        self._step.write(",".join(_f(float(cols[c][0])) for c in STEP_COMMAND_COLUMNS) + "\n")

    def close(self) -> None:
        """Flush, fsync and close."""
        for f in self._files():
            f.flush()
            os.fsync(f.fileno())
            f.close()


class RawRecorder:
    """A DVL's stream as received, in ``raw/``: lines as JSON with their receive times
    (``.jsonl``), any other stream (PD0) as the bytes, appended; flushed on every write and
    fsynced at least every second, from the first byte (before a ping makes the dive)."""

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._lines = self.path.suffix == ".jsonl"
        self._file: IO[Any] = (
            open(self.path, "a", encoding="utf-8")  # noqa: SIM115 (closed in close())
            if self._lines
            else open(self.path, "ab")  # noqa: SIM115
        )
        self._last_sync = time.monotonic()

    def write(self, t_receive_s: float, data: bytes) -> None:
        """One line or chunk, received at ``t_receive_s`` (monotonic s)."""
        if self._lines:
            text = json.dumps({"t_receive_s": t_receive_s, "line": data.decode("utf-8", "replace")})
            self._file.write(text + "\n")
        else:
            self._file.write(data)
        self._file.flush()
        now = time.monotonic()
        if now - self._last_sync >= 1.0:
            os.fsync(self._file.fileno())
            self._last_sync = now

    def close(self) -> None:
        """Flush, fsync and close."""
        self._file.flush()
        os.fsync(self._file.fileno())
        self._file.close()
