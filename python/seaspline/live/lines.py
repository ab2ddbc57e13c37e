"""A sensor's TCP stream: :class:`TcpStream` yields the bytes as they arrive, each chunk
stamped with its monotonic receive time, and re-makes a dropped connection with exponential
backoff; :class:`TcpLineReader` joins the chunks into newline-delimited messages, nothing
unbounded (a line longer than ``max_line_bytes`` is dropped).

A line cut by a disconnect (bytes after the last newline when the connection ends) can be
neither trusted nor completed, so it is dropped and counted in ``stats.broken_lines``.
"""

from __future__ import annotations

import contextlib
import socket
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any


@dataclass
class LineStats:
    """Counters of a :class:`TcpLineReader`."""

    lines: int = 0
    bytes: int = 0
    broken_lines: int = 0
    oversized_lines: int = 0
    connects: int = 0
    failed_connects: int = 0


class TcpStream:
    """Bytes from a TCP server, reconnecting as needed.

    Parameters
    ----------
    host, port : str, int
        The server (a Water Linked DVL: port 16171).
    connect_timeout_s, read_timeout_s : float
        Socket timeouts, s; ``read_timeout_s`` is also how often ``stop`` is polled.
    backoff_s : tuple of float
        First and largest wait between failed connection attempts, s (doubling).
    on_connect : callable, optional
        Called with the new socket after each connection (e.g. to send ``get_config``).
    """

    def __init__(
        self,
        host: str,
        port: int,
        *,
        connect_timeout_s: float = 2.0,
        read_timeout_s: float = 0.2,
        backoff_s: tuple[float, float] = (0.1, 5.0),
        on_connect: Callable[[socket.socket], None] | None = None,
    ) -> None:
        self.host, self.port = host, port
        self.connect_timeout_s = connect_timeout_s
        self.read_timeout_s = read_timeout_s
        self.backoff_s = backoff_s
        self.on_connect = on_connect
        self.stats = LineStats()
        self._sock: socket.socket | None = None

    def _connect(self, stop: Callable[[], bool]) -> socket.socket | None:
        wait = self.backoff_s[0]
        while not stop():
            try:
                sock = socket.create_connection((self.host, self.port), timeout=self.connect_timeout_s)
            except OSError:
                self.stats.failed_connects += 1
                time.sleep(wait)
                wait = min(2.0 * wait, self.backoff_s[1])
                continue
            sock.settimeout(self.read_timeout_s)
            self.stats.connects += 1
            if self.on_connect is not None:
                self.on_connect(sock)
            return sock
        return None

    def send(self, data: bytes) -> None:
        """Send ``data`` on the current connection (dropped when there is none)."""
        if self._sock is not None:
            with contextlib.suppress(OSError):
                self._sock.sendall(data)

    def chunks(self, stop: Callable[[], bool] = lambda: False) -> Iterator[tuple[float, bytes]]:
        """(monotonic receive time s, bytes) until ``stop()`` is true; an empty chunk marks
        the end of a connection (the next chunk comes from a new one)."""
        while not stop():
            if self._sock is None:
                self._sock = self._connect(stop)
                if self._sock is None:
                    return
            try:
                chunk = self._sock.recv(65536)
            except TimeoutError:
                continue
            except OSError:
                chunk = b""
            t = time.monotonic()
            if not chunk:
                self._sock.close()
                self._sock = None
            else:
                self.stats.bytes += len(chunk)
            yield t, chunk

    def close(self) -> None:
        """Close the connection."""
        if self._sock is not None:
            self._sock.close()
            self._sock = None


class TcpLineReader(TcpStream):
    """Lines from a TCP server, reconnecting as needed (:class:`TcpStream`'s parameters, and
    ``max_line_bytes``: longer lines are dropped whole and counted in ``stats.oversized_lines``,
    so the buffer never holds more than ``max_line_bytes`` plus one 64 KiB chunk whatever the
    server sends; 1 MiB by default, a Water Linked report is under 2 kB)."""

    def __init__(self, host: str, port: int, *, max_line_bytes: int = 1 << 20, **tcp: Any) -> None:
        super().__init__(host, port, **tcp)
        self.max_line_bytes = max_line_bytes

    def lines(self, stop: Callable[[], bool] = lambda: False) -> Iterator[tuple[float, bytes]]:
        """(monotonic receive time s, line without its newline) until ``stop()`` is true."""
        buf = bytearray()
        skipping = False  # inside an oversized line, dropping bytes up to its newline
        for t, chunk in self.chunks(stop):
            if not chunk:
                # Connection ended: the bytes after the last newline are a cut line.
                if buf or skipping:
                    self.stats.broken_lines += 1
                buf.clear()
                skipping = False
                continue
            start = 0
            while True:
                nl = chunk.find(b"\n", start)
                if nl < 0:
                    if not skipping:
                        buf += chunk[start:]
                        if len(buf) > self.max_line_bytes:
                            self.stats.oversized_lines += 1
                            buf.clear()
                            skipping = True
                    break
                if skipping:
                    skipping = False
                elif len(buf) + nl - start > self.max_line_bytes:  # ends here, too long all the same
                    self.stats.oversized_lines += 1
                    buf.clear()
                else:
                    buf += chunk[start:nl]
                    line = bytes(buf).rstrip(b"\r")
                    buf.clear()
                    if line:
                        self.stats.lines += 1
                        yield t, line
                start = nl + 1
