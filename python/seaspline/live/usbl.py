"""A USBL (or any GNSS-like) position stream for ``seaspline live --nav usbl:...``: NMEA 0183
GGA sentences of any talker (``$GPGGA``, ``$GNGGA``, ``$INGGA``, ...) over UDP or TCP, parsed
with pynmea2, each fix stamped with its monotonic receive time. Sentences that are not GGA
are ignored; a GGA without a fix (quality 0) or that does not parse is counted and skipped.
The loop fuses the fixes with the DVL's velocity (:class:`seaspline.sim.navigation.ComplementaryFilter`).
"""

from __future__ import annotations

import collections
import socket
import threading
import time
from typing import NamedTuple

import pynmea2

from seaspline.errors import LiveConfigError, UsblFormatError
from seaspline.live.lines import TcpLineReader


class UsblFix(NamedTuple):
    """One position fix: WGS 84 degrees, the GGA fix quality, monotonic receive time (s)."""

    t_receive_s: float
    latitude_deg: float
    longitude_deg: float
    quality: int


def parse_gga(line: bytes | str, t_receive_s: float) -> UsblFix | None:
    """The fix in ``line``, None for another sentence; :class:`UsblFormatError` for a GGA
    that does not parse or has no fix."""
    text = line.decode("ascii", "replace") if isinstance(line, bytes) else line
    text = text.strip()
    if not text.startswith("$") or text[3:6] != "GGA":
        return None
    try:
        msg = pynmea2.parse(text)
        lat, lon, quality = float(msg.latitude), float(msg.longitude), int(msg.gps_qual or 0)
    except (pynmea2.ParseError, ValueError, TypeError, AttributeError) as exc:
        raise UsblFormatError(f"GGA sentence {text[:60]!r}: {exc}") from None
    if quality == 0:
        raise UsblFormatError(f"GGA sentence {text[:60]!r}: no fix (quality 0)")
    return UsblFix(t_receive_s, lat, lon, quality)


class UsblReader:
    """Fixes from ``udp`` (listening on host:port) or ``tcp`` (connecting), read in a thread;
    :meth:`take` returns those received since the last call (at most ``max_pending``)."""

    def __init__(self, kind: str, host: str, port: int, max_pending: int = 100) -> None:
        self.kind, self.host, self.port = kind, host, port
        self.bad_lines = 0
        self.last_error = ""
        self._fixes: collections.deque[UsblFix] = collections.deque(maxlen=max_pending)
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._udp: socket.socket | None = None
        self._tcp: TcpLineReader | None = None
        if kind == "udp":
            self._udp = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            self._udp.bind((host, port))
            self._udp.settimeout(0.2)
        elif kind == "tcp":
            self._tcp = TcpLineReader(host, port)
        else:
            raise LiveConfigError(f"USBL transport {kind!r}: expected udp or tcp")
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _line(self, t_s: float, line: bytes) -> None:
        try:
            fix = parse_gga(line, t_s)
        except UsblFormatError as exc:
            self.bad_lines += 1
            self.last_error = str(exc)
            return
        if fix is not None:
            with self._lock:
                self._fixes.append(fix)

    def _run(self) -> None:
        if self._tcp is not None:
            for t, line in self._tcp.lines(self._stop.is_set):
                self._line(t, line)
            return
        assert self._udp is not None
        while not self._stop.is_set():
            try:
                data = self._udp.recv(65536)
            except TimeoutError:
                continue
            except OSError:
                return
            t = time.monotonic()
            for line in data.splitlines():
                if line.strip():
                    self._line(t, line)

    def take(self) -> list[UsblFix]:
        """The fixes received since the last call, oldest first."""
        with self._lock:
            out = list(self._fixes)
            self._fixes.clear()
        return out

    def close(self) -> None:
        """Stop reading and close the socket."""
        self._stop.set()
        self._thread.join(timeout=1.0)
        if self._udp is not None:
            self._udp.close()
        if self._tcp is not None:
            self._tcp.close()
