"""The simulated vehicle's Water Linked DVL: its TCP server and its ``json_v3`` reports.

A TCP server (default port 16171) sending one ``json_v3`` velocity report per sample of the
dive, the transducers' ``distance`` the simulated slant ranges (-1 and ``beam_valid`` false
without a range), ``time_of_validity`` the simulated time in Unix microseconds, sent
``dvl_latency_s`` (0.3 s, as users measure an A50) after it with that
``time_of_transmission``, and answering ``get_config``. :func:`velocity_line` makes a report's
bytes, :class:`WaterLinkedServer` serves them (at once, or queued until their wall time), and
:func:`garbage_lines` makes what a ``dvl_garbage`` event sends instead.
"""

from __future__ import annotations

import heapq
import itertools
import json
import math
import socket
import threading
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from seaspline.live.sim_clock import EPOCH_S
from seaspline.live.sim_sockets import accept_client

#: A Water Linked A50's delay from a ping's time of validity to its report, s (what users
#: measure; docs/live.md "Time alignment").
DVL_LATENCY_S = 0.3


def velocity_line(
    t_s: float,
    ranges_m: list[float],
    altitude_m: float,
    velocity_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0),
    latency_s: float = 0.005,
) -> bytes:
    """A ``json_v3`` velocity report of the ping at ``t_s`` (``time_of_validity``, simulated s
    from :data:`EPOCH_S`) with these slant ranges (NaN: no echo) and velocity over the bottom
    in the DVL frame (X forward, Y right, Z down; valid with bottom lock), sent ``latency_s``
    later (``time_of_transmission``)."""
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
        "vx": velocity_m_s[0],
        "vy": velocity_m_s[1],
        "vz": velocity_m_s[2],
        "fom": 0.002,
        "covariance": [[1e-6, 0.0, 0.0], [0.0, 1e-6, 0.0], [0.0, 0.0, 1e-6]],
        "altitude": altitude_m if math.isfinite(altitude_m) else -1.0,
        "transducers": transducers,
        "velocity_valid": any(t["beam_valid"] for t in transducers),
        "status": 0,
        "time_of_validity": us,
        "time_of_transmission": us + round(latency_s * 1e6),
        "format": "json_v3",
        "type": "velocity",
    }
    return (json.dumps(obj) + "\n").encode()


def garbage_lines(rng: np.random.Generator) -> bytes:
    """What the DVL sends during a ``dvl_garbage`` event, instead of a report: random bytes
    (1 to 199 drawn from ``rng``, newlines removed) and a report with broken JSON values."""
    garbage = rng.bytes(int(rng.integers(1, 200))).replace(b"\n", b"")
    return garbage + b'\n{"type": "velocity", "vx": "not a number"}\n'


class WaterLinkedServer:
    """The DVL's TCP side: one client at a time (a new one replaces it), its ``get_config``
    answered, the reports sent at once (:meth:`send`) or at their wall time
    (:meth:`send_later`, the DVL's latency).

    Parameters
    ----------
    port : int
        The TCP port on 127.0.0.1 (0: any free one, see ``port`` after).
    stop : threading.Event
        Ends :meth:`serve_clients`, :meth:`send_due` and the clients' command readers.
    mounting_rotation_deg : callable
        The DVL's rotation clockwise from the bow, deg, as ``get_config`` reports it
        (``mounting_rotation_offset``), read at each request.
    """

    def __init__(self, port: int, stop: threading.Event, mounting_rotation_deg: Callable[[], float]) -> None:
        self.server = socket.create_server(("127.0.0.1", port))
        self.port = int(self.server.getsockname()[1])
        self._stop = stop
        self._mounting_rotation_deg = mounting_rotation_deg
        #: DVL reports waiting for their time: (wall time due, order, bytes).
        self._outbox: list[tuple[float, int, bytes]] = []
        self._outbox_cv = threading.Condition()
        self._outbox_order = itertools.count()  # equal times go out in the order queued
        self._client: socket.socket | None = None

    @property
    def connected(self) -> bool:
        """A client is connected (as far as the last send knows)."""
        return self._client is not None

    def serve_clients(self) -> None:
        """Accept clients until stopped, each one's commands answered in a thread of its own."""
        while (conn := accept_client(self.server, self._stop)) is not None:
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
                            "mounting_rotation_offset": self._mounting_rotation_deg(),
                            "range_mode": "auto",
                        },
                        "format": "json_v3",
                    }
                    self.send((json.dumps(reply) + "\n").encode())

    def send_later(self, wall_due_s: float, data: bytes) -> None:
        """Send ``data`` to the DVL client at monotonic ``wall_due_s`` (the DVL's latency)."""
        with self._outbox_cv:
            heapq.heappush(self._outbox, (wall_due_s, next(self._outbox_order), data))
            self._outbox_cv.notify()

    def send_due(self) -> None:
        """Sends the DVL reports of :meth:`send_later` when they are due, in order."""
        while not self._stop.is_set():
            with self._outbox_cv:
                if not self._outbox:
                    self._outbox_cv.wait(0.1)
                    continue
                due, _, data = self._outbox[0]
                wait = due - time.monotonic()
                if wait > 0:
                    self._outbox_cv.wait(min(wait, 0.1))
                    continue
                heapq.heappop(self._outbox)
            self.send(data)

    def send(self, data: bytes) -> None:
        """Send ``data`` to the DVL client now (none connected: dropped)."""
        if self._client is not None:
            try:
                self._client.sendall(data)
            except OSError:
                self._client = None

    def drop_client(self) -> None:
        """Close the client's connection (a ``dvl_drop`` event; the client may connect again)."""
        if self._client is not None:
            self._client.close()
            self._client = None

    def close(self) -> None:
        """Close the client's connection and the server (the threads end with ``stop``)."""
        if self._client is not None:
            self._client.close()
        self.server.close()
