"""Loopback sockets for the simulated sensors and their tests.

:func:`accept_client` waits for the next client of a TCP server while watching a stop event
(the simulated DVLs serve one client at a time); :func:`free_udp_port` finds a UDP port for a
loopback MAVLink link.
"""

from __future__ import annotations

import socket
import threading


def accept_client(server: socket.socket, stop: threading.Event) -> socket.socket | None:
    """The next client of ``server``, polling ``stop`` every 0.2 s (None once stopped or closed)."""
    server.settimeout(0.2)
    while not stop.is_set():
        try:
            conn, _ = server.accept()
        except TimeoutError:
            continue
        except OSError:
            return None
        return conn
    return None


def free_udp_port() -> int:
    """A UDP port on 127.0.0.1 free at the time of asking (for a loopback MAVLink link)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])
