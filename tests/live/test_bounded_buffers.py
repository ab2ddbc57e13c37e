"""The live readers hold a bounded amount whatever the DVL sends: a Water Linked stream without
a newline, PD0 garbage without a header, a day of PD0 ensembles. (The live loop's latencies and
step records are capped too: LATENCY_KEPT, LiveConfig.step_records.)"""

from __future__ import annotations

import socket
import threading
import tracemalloc

import numpy as np

from seaspline._core import Pd0Stream
from seaspline.live.lines import TcpLineReader

MB = 1024 * 1024


def _serve(payload_mb: int, tail: bytes) -> int:
    """A loopback server that sends ``payload_mb`` MB of ``x`` without a newline, then ``tail``."""
    srv = socket.create_server(("127.0.0.1", 0))
    port: int = srv.getsockname()[1]

    def serve() -> None:
        conn, _ = srv.accept()
        block = b"x" * MB
        for _ in range(payload_mb):
            conn.sendall(block)
        conn.sendall(tail)
        conn.shutdown(socket.SHUT_WR)
        conn.recv(1)  # until the reader closes
        conn.close()
        srv.close()

    threading.Thread(target=serve, daemon=True).start()
    return port


def test_50_mb_without_a_newline_is_dropped_and_the_buffer_stays_small() -> None:
    port = _serve(50, b'\n{"type": "ok"}\n')
    reader = TcpLineReader("127.0.0.1", port)  # the default limit: 1 MiB
    got: list[bytes] = []
    tracemalloc.start()
    try:
        for _, line in reader.lines(stop=lambda: bool(got)):
            got.append(line)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
        reader.close()
    assert got == [b'{"type": "ok"}']
    assert reader.stats.bytes > 50 * MB and reader.stats.oversized_lines == 1
    # The 1 MiB buffer, a 64 KiB chunk and its copies: not the 50 MB.
    assert peak < 3 * MB, peak


def test_a_line_just_over_the_limit_is_dropped_even_when_its_newline_comes_with_it() -> None:
    port = _serve(0, b"a" * 1500 + b"\nshort\n")
    reader = TcpLineReader("127.0.0.1", port, max_line_bytes=1000)
    got: list[bytes] = []
    for _, line in reader.lines(stop=lambda: bool(got)):
        got.append(line)
    reader.close()
    assert got == [b"short"] and reader.stats.oversized_lines == 1


def test_pd0_garbage_without_a_header_is_not_buffered() -> None:
    stream = Pd0Stream()
    rng = np.random.default_rng(36)
    garbage = rng.integers(0, 256, 1 * MB, dtype=np.uint8)
    garbage[garbage == 0x7F] = 0x7E  # no header at all
    chunk = garbage.tobytes()
    most = 0
    for _ in range(50):  # 50 MB
        for i in range(0, len(chunk), 65536):
            d = stream.feed(chunk[i : i + 65536])
            assert len(d["number"]) == 0
            most = max(most, stream.buffered)
    assert most <= 65_537, most
    assert stream.finish()["garbage_bytes"] == 50 * MB


def test_pd0_dead_reckoning_keeps_a_bounded_window_of_intervals() -> None:
    from seaspline.live.dvl_input import INTERVALS_KEPT, Pd0Input

    live = Pd0Input(None)  # type: ignore[arg-type]  # only the gap rule's state
    for k in range(3 * INTERVALS_KEPT):
        live._intervals.append(0.2 + 1e-6 * k)
    assert len(live._intervals) == INTERVALS_KEPT
    assert not live._gap(1.0) and live._gap(31.0)
