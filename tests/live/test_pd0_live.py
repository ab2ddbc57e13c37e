"""An RDI DVL live: the real PD0 logs through every byte source (TCP in random chunks with a
dropped connection, a pseudo-terminal read by pyserial, a file at its own pace) give the
ensembles of the file reader; and ``seaspline live --dvl pd0:... --nav dvl`` records the dive
that ``seaspline import pd0`` makes of the same log (ranges, attitude and the dead reckoning),
with the bytes as received in ``raw/dvl.pd0``."""

from __future__ import annotations

import contextlib
import os
import socket
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from tests.shared_data import DATA

from seaspline.io.dive import read_dive
from seaspline.io.pd0 import import_pd0, read_pd0_file, rtc_unix_s
from seaspline.live.dvl_input import DvlPing, DvlPose, Pd0Input
from seaspline.live.lines import TcpStream
from seaspline.live.loop import LiveConfig, LiveLoop
from seaspline.live.pd0_reader import FileSource, Pd0Reader, SerialSource
from seaspline.live.sim_vehicle import free_udp_port
from seaspline.live.sources import DvlSource

WORKHORSE = DATA / "pd0" / "RDI_withBT.000"
needs_pd0 = pytest.mark.skipif(
    not WORKHORSE.exists(), reason=f"real PD0 log not found at {WORKHORSE} (set SEASPLINE_DATA)"
)


class _Pd0Server:
    """Serves ``data`` in random chunks; after ``cut_at`` bytes it drops the connection, then
    accepts again and sends the rest."""

    def __init__(self, data: bytes, cut_at: int) -> None:
        self.data, self.cut_at = data, cut_at
        self.sock = socket.create_server(("127.0.0.1", 0))
        self.port = int(self.sock.getsockname()[1])
        threading.Thread(target=self._run, daemon=True).start()

    def _send(self, conn: socket.socket, payload: bytes, rng: np.random.Generator) -> None:
        i = 0
        while i < len(payload):
            k = int(rng.integers(1, 3000))
            conn.sendall(payload[i : i + k])
            i += k
        conn.close()

    def _run(self) -> None:
        rng = np.random.default_rng(11)
        for part in (self.data[: self.cut_at], self.data[self.cut_at :]):
            conn, _ = self.sock.accept()
            self._send(conn, part, rng)
        time.sleep(0.3)
        self.sock.close()


def _numbers(reader: Pd0Reader, want: int, timeout_s: float = 30.0) -> list[int]:
    got: list[int] = []
    deadline = time.monotonic() + timeout_s
    for e in reader.ensembles(stop=lambda: len(got) >= want or time.monotonic() > deadline):
        got.append(e.number)
    reader.close()
    return got


@needs_pd0
def test_tcp_stream_with_a_dropped_connection_loses_only_the_cut_ensemble() -> None:
    data = WORKHORSE.read_bytes()
    ref = read_pd0_file(WORKHORSE)
    numbers = [int(n) for n in ref["number"]]
    cut_at = len(data) // 2
    server = _Pd0Server(data, cut_at)
    reader = Pd0Reader(TcpStream("127.0.0.1", server.port, backoff_s=(0.05, 0.2)))
    got = _numbers(reader, len(numbers) - 1)
    # Exactly one ensemble (the one in flight at the drop) is lost, and counted as truncated.
    missing = [n for n in numbers if n not in set(got)]
    assert len(got) == len(numbers) - 1 and len(missing) == 1
    assert got == [n for n in numbers if n != missing[0]]
    assert reader.counts.truncated >= 1


@needs_pd0
def test_serial_port_through_pyserial_gives_the_file_readers_ensembles() -> None:
    data = WORKHORSE.read_bytes()[:200_000]
    want = [int(n) for n in read_pd0_file_bytes(data)]
    master, slave = os.openpty()
    source = SerialSource(os.ttyname(slave), 115200)

    def write() -> None:
        rng = np.random.default_rng(3)
        i = 0
        while i < len(data):
            k = int(rng.integers(1, 2000))
            os.write(master, data[i : i + k])
            i += k

    threading.Thread(target=write, daemon=True).start()
    got = _numbers(Pd0Reader(source), len(want))
    with contextlib.suppress(OSError):
        os.close(master)
    os.close(slave)
    assert got == want


def read_pd0_file_bytes(data: bytes) -> list[int]:
    from seaspline._core import read_pd0

    return [int(n) for n in read_pd0(data)["number"]]


class _SimulatedClock:
    """A monotonic clock that only ``sleep`` moves (and a little per reading, as reading takes
    time), so pacing is judged without the machine's load in it."""

    def __init__(self) -> None:
        self.now_s = 1000.0
        self.slept_s: list[float] = []

    def clock(self) -> float:
        self.now_s += 1e-4
        return self.now_s

    def sleep(self, s: float) -> None:
        self.slept_s.append(s)
        self.now_s += s


@needs_pd0
def test_file_source_paces_ensembles_at_their_own_clock() -> None:
    ref = read_pd0_file(WORKHORSE)
    t_ref = rtc_unix_s(ref["rtc"])[:40]
    sim = _SimulatedClock()
    reader = Pd0Reader(FileSource(str(WORKHORSE)), pace=True, speed=20.0, clock=sim.clock, sleep=sim.sleep)
    received: list[float] = []
    for e in reader.ensembles(stop=lambda: len(received) >= 40):
        received.append(e.t_receive_s)
    assert len(received) == 40 and sim.slept_s and min(sim.slept_s) > 0.0
    # Each ensemble arrives at its own clock's offset from the first, divided by the speed.
    offsets = np.asarray(received) - received[0]
    np.testing.assert_allclose(offsets, (t_ref - t_ref[0]) / 20.0, atol=1e-3)


@needs_pd0
def test_pd0_input_dead_reckons_as_the_importer(tmp_path: Path) -> None:
    import_pd0(WORKHORSE, tmp_path / "imported")
    imp = read_dive(tmp_path / "imported").samples
    events = list(Pd0Input(FileSource(str(WORKHORSE))).events(lambda: False))
    poses = [e for e in events if isinstance(e, DvlPose)]
    pings = [e for e in events if isinstance(e, DvlPing)]
    assert len(poses) == len(pings) == len(read_pd0_file(WORKHORSE)["number"])
    # The importer keeps strictly increasing clocks; so does the live loop (it skips the rest).
    t = np.array([p.t_sensor_s for p in pings])
    keep = np.zeros(len(t), dtype=bool)
    last = -np.inf
    for i, ti in enumerate(t):
        if np.isfinite(ti) and ti > last:
            keep[i], last = True, ti
    en = np.array([[p.east_m, p.north_m] for p in poses])[keep]
    assert keep.sum() == len(imp)
    np.testing.assert_allclose(en[:, 0], imp.east_m, atol=1e-9)
    np.testing.assert_allclose(en[:, 1], imp.north_m, atol=1e-9)
    ranges = np.array([p.ranges_m for p in pings])[keep]
    np.testing.assert_allclose(ranges, imp.ranges_m, rtol=1e-12, equal_nan=True)
    alt = np.array([p.altitude_m for p in pings])[keep]
    assert imp.altitude_m is not None
    np.testing.assert_allclose(alt, imp.altitude_m, rtol=1e-12, equal_nan=True)


@needs_pd0
def test_live_pd0_with_dvl_navigation_records_the_imported_dive(tmp_path: Path) -> None:
    import_pd0(WORKHORSE, tmp_path / "imported")
    imp = read_dive(tmp_path / "imported").samples
    live = LiveLoop(
        LiveConfig(
            dvl=DvlSource("pd0-file", path=str(WORKHORSE)),
            mavlink=f"udpin:127.0.0.1:{free_udp_port()}",
            nav="dvl",
            record=tmp_path / "rec",
            file_speed=1e6,
        )
    )
    summary = live.run()
    rec = read_dive(tmp_path / "rec")
    assert summary.recorded == len(rec.samples) > 0.5 * len(imp)
    assert summary.commands_sent == 0  # advisory, and no vehicle on the link
    # Same samples as the import from the first ping with a range on (the loop starts there).
    rtc = read_pd0_file(WORKHORSE)["rtc"]
    # The importer's times count from the first ensemble's whole second.
    t0_unix = float(rtc_unix_s(rtc)[0]) - rtc[0, 6] / 100.0
    k = np.searchsorted(imp.t_s, rec.samples.t_s - t0_unix - 1e-6)
    np.testing.assert_allclose(imp.t_s[k], rec.samples.t_s - t0_unix, atol=1e-6)
    for col in ("east_m", "north_m", "up_m", "heading_deg", "pitch_deg", "roll_deg"):
        np.testing.assert_allclose(getattr(rec.samples, col), getattr(imp, col)[k], atol=1e-9, err_msg=col)
    np.testing.assert_allclose(rec.samples.ranges_m, imp.ranges_m[k], rtol=1e-12, equal_nan=True)
    assert (tmp_path / "rec" / "raw" / "dvl.pd0").read_bytes() == WORKHORSE.read_bytes()
    assert [b.tilt_deg for b in rec.meta.beams] == [20.0] * 4


@needs_pd0
def test_sim_vehicle_pd0_server_feeds_live_as_the_file_does(tmp_path: Path) -> None:
    from seaspline.live.sim_vehicle import Pd0Server

    server = Pd0Server(WORKHORSE, speed=1e4)
    threading.Thread(target=server.serve, daemon=True).start()
    runs = {}
    for name, source in (
        ("tcp", DvlSource("pd0-tcp", host="127.0.0.1", port=server.port)),
        ("file", DvlSource("pd0-file", path=str(WORKHORSE))),
    ):
        live = LiveLoop(
            LiveConfig(
                dvl=source,
                mavlink=f"udpin:127.0.0.1:{free_udp_port()}",
                nav="dvl",
                record=tmp_path / name,
                file_speed=1e6,
                duration_s=20.0 if name == "tcp" else None,
            )
        )
        stop = threading.Event()
        if name == "tcp":
            # The server closes after the log: stop once every ensemble was sent and read.
            def watch(loop: LiveLoop = live, ev: threading.Event = stop) -> None:
                while server.sent_ensembles < len(server.parts) or loop.summary.pings < 1700:
                    time.sleep(0.05)
                time.sleep(0.5)
                ev.set()

            threading.Thread(target=watch, daemon=True).start()
        live.run(stop)
        runs[name] = read_dive(tmp_path / name).samples
    server.close()
    a, b = runs["tcp"], runs["file"]
    assert len(a) == len(b) > 1000
    np.testing.assert_allclose(a.t_s, b.t_s, atol=1e-9)
    np.testing.assert_allclose(a.east_m, b.east_m, atol=1e-9)
    np.testing.assert_allclose(a.ranges_m, b.ranges_m, rtol=1e-12, equal_nan=True)
    assert (tmp_path / "tcp" / "raw" / "dvl.pd0").read_bytes() == WORKHORSE.read_bytes()
