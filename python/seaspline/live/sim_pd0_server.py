"""A PD0 log served over TCP as an RDI DVL sends it (``seaspline sim-vehicle --serve-pd0``).

:class:`Pd0Server` splits the log at its ensembles and sends each at its own clock's time, the
peer of ``seaspline live --dvl pd0:tcp:HOST:PORT``.
"""

from __future__ import annotations

import math
import os
import socket
import threading
import time
from pathlib import Path

from seaspline.errors import Pd0Error
from seaspline.live.sim_sockets import accept_client


class Pd0Server:
    """A PD0 log served over TCP as an RDI DVL (or a serial-to-TCP server) sends it: each
    ensemble's bytes at its own clock's time from the first (divided by ``speed``), to one
    client at a time, from the start for each new client; the peer of
    ``seaspline live --dvl pd0:tcp:HOST:PORT``."""

    def __init__(self, path: str | os.PathLike[str], port: int = 0, speed: float = 1.0) -> None:
        from seaspline._core import read_pd0
        from seaspline.io.pd0 import rtc_unix_s

        data = Path(path).read_bytes()
        # Split at ensemble boundaries (header id 0x7F7F, length field, 2-byte checksum);
        # whatever lies between ensembles is sent with the next one.
        self.parts: list[tuple[float, bytes]] = []
        start = i = 0
        while i + 4 <= len(data):
            if data[i] == 0x7F and data[i + 1] == 0x7F:
                end = i + int.from_bytes(data[i + 2 : i + 4], "little") + 2
                d = read_pd0(data[i:end]) if end <= len(data) else None
                if d is not None and len(d["number"]) == 1:
                    t = float(rtc_unix_s(d["rtc"])[0])
                    self.parts.append((t, data[start:end]))
                    start = i = end
                    continue
            i += 1
        if start < len(data):
            self.parts.append((self.parts[-1][0] if self.parts else 0.0, data[start:]))
        if not self.parts:
            raise Pd0Error(f"{path}: no PD0 ensemble to serve")
        self.speed = speed
        self.server = socket.create_server(("127.0.0.1", port))
        self.port = int(self.server.getsockname()[1])
        self._stop = threading.Event()
        self.sent_ensembles = 0

    def serve(self, clients: int = 1) -> None:
        """Serve the log to ``clients`` clients, one after the other."""
        served = 0
        while served < clients and (conn := accept_client(self.server, self._stop)) is not None:
            with conn:
                wall0, t0 = time.monotonic(), next((t for t, _ in self.parts if math.isfinite(t)), 0.0)
                for t, chunk in self.parts:
                    if self._stop.is_set():
                        return
                    delay = wall0 + (t - t0) / self.speed - time.monotonic() if math.isfinite(t) else 0.0
                    if delay > 0:
                        time.sleep(delay)
                    try:
                        conn.sendall(chunk)
                    except OSError:
                        break
                    self.sent_ensembles += 1
            served += 1

    def close(self) -> None:
        """Stop serving."""
        self._stop.set()
        self.server.close()
