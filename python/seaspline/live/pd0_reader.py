"""An RDI DVL's PD0 output as a live stream (``--dvl pd0:tcp:HOST:PORT``,
``pd0:serial:DEVICE:BAUD``, ``pd0:file:PATH``): bytes in chunks of any size from a TCP
server (reconnecting), a serial port (pyserial) or a file replayed at its own pace, through
the core's incremental parser (:class:`seaspline._core.Pd0Stream`, the fuzzed file parser
made incremental), as one :class:`Pd0Ensemble` per complete ensemble.

A connection that ends cuts the ensemble in flight: the parser is finished (the cut one is
counted as truncated) and a new one started, so bytes of two connections are never joined.
Damaged ensembles are counted (``bad_checksum``, ``truncated``, ``garbage_bytes``) and skipped.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple, Protocol

import numpy as np

from seaspline._core import Pd0Stream
from seaspline.errors import LiveConfigError, Pd0Error
from seaspline.io.pd0 import bottom_track_velocity_en, rtc_unix_s
from seaspline.live.lines import TcpStream

NAN = math.nan


class Pd0Ensemble(NamedTuple):
    """One ensemble as the live loop uses it (degrees, metres, Unix seconds)."""

    t_receive_s: float
    #: The ensemble's real-time clock as Unix seconds (UTC assumed); NaN if not a date.
    t_sensor_s: float
    number: int
    heading_deg: float
    pitch_deg: float
    roll_deg: float
    #: Transducer depth, m (positive down).
    depth_m: float
    #: Bottom-track ranges along the instrument axis (4,), m; NaN without lock.
    bt_range_m: tuple[float, ...]
    #: Velocity over the ground, east / north, m/s (NaN without lock).
    velocity_en_m_s: tuple[float, float]
    #: The latest fixed leader (beam angle, coordinate system, ...).
    fixed: dict[str, Any]


class ByteSource(Protocol):
    """Where the bytes come from: (monotonic receive time, chunk); b"" ends a connection."""

    def chunks(self, stop: Callable[[], bool]) -> Iterator[tuple[float, bytes]]: ...

    def close(self) -> None: ...


class SerialSource:
    """A serial port through pyserial (any port or URL ``serial_for_url`` takes)."""

    def __init__(self, device: str, baud: int, read_timeout_s: float = 0.2) -> None:
        import serial

        try:
            self.port = serial.serial_for_url(device, baudrate=baud, timeout=read_timeout_s)
        except (serial.SerialException, ValueError) as exc:
            raise Pd0Error(f"serial port {device} at {baud} baud: {exc}") from None

    def chunks(self, stop: Callable[[], bool]) -> Iterator[tuple[float, bytes]]:
        """Bytes as they arrive, until ``stop()``."""
        import serial

        while not stop():
            try:
                chunk = self.port.read(max(1, self.port.in_waiting))
            except serial.SerialException as exc:
                raise Pd0Error(f"serial port {self.port.port}: {exc}") from None
            if chunk:
                yield time.monotonic(), bytes(chunk)

    def close(self) -> None:
        """Close the port."""
        self.port.close()


class FileSource:
    """A PD0 file in chunks (``Pd0Reader(pace=True)`` replays it at the ensembles' own pace)."""

    def __init__(self, path: str, chunk_bytes: int = 4096) -> None:
        self.path = Path(path)
        if not self.path.is_file():
            raise Pd0Error(f"{self.path}: no such PD0 file")
        self.chunk_bytes = chunk_bytes

    def chunks(self, stop: Callable[[], bool]) -> Iterator[tuple[float, bytes]]:
        """The file's bytes, then the end."""
        with open(self.path, "rb") as f:
            while not stop():
                chunk = f.read(self.chunk_bytes)
                if not chunk:
                    return
                yield time.monotonic(), chunk

    def close(self) -> None:
        """Nothing held open between reads."""


@dataclass
class Pd0Counts:
    """Damage seen so far, over every connection."""

    ensembles: int = 0
    bad_checksum: int = 0
    truncated: int = 0
    garbage_bytes: int = 0


class Pd0Reader:
    """Ensembles from ``source``.

    Parameters
    ----------
    source : ByteSource
        TCP (:class:`seaspline.live.lines.TcpStream`), :class:`SerialSource` or :class:`FileSource`.
    pace : bool
        Yield each ensemble at its clock's spacing from the first (divided by ``speed``): a
        file replayed as the DVL sent it.
    raw : callable, optional
        Called with every chunk as received (the recording's raw stream).
    clock, sleep : callable, optional
        The monotonic clock (s) and the sleep (s) that pacing uses; the defaults are the
        system's (tests inject a simulated clock).
    """

    def __init__(
        self,
        source: ByteSource,
        *,
        pace: bool = False,
        speed: float = 1.0,
        raw: Callable[[float, bytes], None] | None = None,
        clock: Callable[[], float] = time.monotonic,
        sleep: Callable[[float], None] = time.sleep,
    ) -> None:
        self.source = source
        self.pace, self.speed = pace, speed
        self._clock, self._sleep = clock, sleep
        self.raw = raw
        self.counts = Pd0Counts()
        self.fixed: dict[str, Any] | None = None
        self._stream = Pd0Stream()
        self._pace0: tuple[float, float] | None = None  # (wall, sensor) of the first ensemble
        # The stream's counters are cumulative: what the current stream had already reported.
        self._seen = (0, 0, 0)

    def _take(
        self, d: dict[str, Any], t_receive_s: float, stop: Callable[[], bool] = lambda: False
    ) -> Iterator[Pd0Ensemble]:
        c = self.counts
        n = len(d["number"])
        now = (int(d["bad_checksum"]), int(d["truncated"]), int(d["garbage_bytes"]))
        c.bad_checksum += now[0] - self._seen[0]
        c.truncated += now[1] - self._seen[1]
        c.garbage_bytes += now[2] - self._seen[2]
        self._seen = now
        if d["fixed"] is not None:
            self.fixed = d["fixed"]
        if n == 0 or self.fixed is None:
            return
        t_sensor = rtc_unix_s(np.asarray(d["rtc"]))
        vel = bottom_track_velocity_en(d, slice(None), self.fixed)
        for i in range(n):
            if stop():
                return
            c.ensembles += 1
            if self.pace and math.isfinite(t_sensor[i]):
                if self._pace0 is None:
                    self._pace0 = (self._clock(), float(t_sensor[i]))
                delay = self._pace0[0] + (t_sensor[i] - self._pace0[1]) / self.speed - self._clock()
                if delay > 0:
                    self._sleep(delay)
                t_receive_s = self._clock()
            yield Pd0Ensemble(
                t_receive_s=t_receive_s,
                t_sensor_s=float(t_sensor[i]),
                number=int(d["number"][i]),
                heading_deg=float(d["heading_deg"][i]),
                pitch_deg=float(d["pitch_deg"][i]),
                roll_deg=float(d["roll_deg"][i]),
                depth_m=float(d["depth_m"][i]),
                bt_range_m=tuple(float(r) for r in d["bt_range_m"][i]),
                velocity_en_m_s=(float(vel[i, 0]), float(vel[i, 1])),
                fixed=self.fixed,
            )

    def _restart(self, t_s: float) -> Iterator[Pd0Ensemble]:
        yield from self._take(self._stream.finish(), t_s)
        self._stream = Pd0Stream()
        self._seen = (0, 0, 0)

    def ensembles(self, stop: Callable[[], bool] = lambda: False) -> Iterator[Pd0Ensemble]:
        """Complete ensembles until ``stop()`` or the end of a file."""
        t = time.monotonic()
        for t, chunk in self.source.chunks(stop):
            if not chunk:
                yield from self._restart(t)
                continue
            if self.raw is not None:
                self.raw(t, chunk)
            yield from self._take(self._stream.feed(chunk), t, stop)
        yield from self._restart(t)

    def close(self) -> None:
        """Close the source."""
        self.source.close()


def open_pd0_source(
    kind: str, *, host: str = "", port: int = 0, device: str = "", baud: int = 0, path: str = ""
) -> ByteSource:
    """The byte source of a ``--dvl pd0:...`` input (see :mod:`seaspline.live.sources`)."""
    if kind == "pd0-tcp":
        return TcpStream(host, port)
    if kind == "pd0-serial":
        return SerialSource(device, baud)
    if kind == "pd0-file":
        return FileSource(path)
    raise LiveConfigError(f"not a PD0 source: {kind!r}")
