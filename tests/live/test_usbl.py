"""USBL navigation (``--nav usbl:...``): NMEA GGA sentences written by pynmea2 parse back to
their fixes; the fusion steps as the paper's complementary filter written out naively; and
through the whole loop (``sim-vehicle`` serving a dive, a loopback UDP talker sending GGA of
the dive's track in UTM zone 10 with one gross outlier) the recorded positions are the track,
absolute in that zone, and the outlier is rejected."""

from __future__ import annotations

import math
import socket
import threading
import time
from pathlib import Path

import numpy as np
import pynmea2
import pytest
from pyproj import Transformer

from seaspline.errors import LiveConfigError, UsblFormatError
from seaspline.io.dive import read_dive
from seaspline.live.loop import LiveConfig, LiveLoop
from seaspline.live.sim_vehicle import EPOCH_S, SimVehicle, free_udp_port, simulate_for_vehicle
from seaspline.live.sources import DvlSource, NavInput, parse_nav_source
from seaspline.live.usbl import parse_gga
from seaspline.replay.config import RunConfig
from seaspline.sim.navigation import ComplementaryFilter, NavConfig

#: The dive's local frame is placed at this UTM zone 10 N easting/northing (Monterey Bay).
UTM = "EPSG:32610"
ORIGIN_EN = (590_000.0, 4_090_000.0)


def _gga(lat: float, lon: float, quality: int = 1, talker: str = "GP") -> str:
    def dm(value: float, pos: str, neg: str, width: int) -> tuple[str, str]:
        a = abs(value)
        deg = int(a)
        return f"{deg:0{width}d}{(a - deg) * 60.0:010.7f}", pos if value >= 0 else neg

    la, ns = dm(lat, "N", "S", 2)
    lo, ew = dm(lon, "E", "W", 3)
    msg = pynmea2.GGA(
        talker, "GGA", ("120000.00", la, ns, lo, ew, str(quality), "08", "0.9", "-50.0", "M", "", "M", "", "")
    )
    return str(msg)


def test_gga_of_any_talker_parses_to_its_fix_and_bad_ones_say_why() -> None:
    for talker in ("GP", "GN", "IN"):
        fix = parse_gga(_gga(36.8, -121.9, talker=talker), 3.0)
        assert fix is not None and fix.t_receive_s == 3.0 and fix.quality == 1
        assert fix.latitude_deg == pytest.approx(36.8, abs=1e-9)
        assert fix.longitude_deg == pytest.approx(-121.9, abs=1e-9)
    assert parse_gga("$GPRMC,120000.00,A,3648.0,N,12154.0,W,0.0,0.0,151226,,*00", 0.0) is None
    good = _gga(36.8, -121.9)
    with pytest.raises(UsblFormatError, match=r"(?i)checksum"):
        parse_gga(good[:-2] + ("00" if good[-2:] != "00" else "11"), 0.0)
    with pytest.raises(UsblFormatError, match="no fix"):
        parse_gga(_gga(36.8, -121.9, quality=0), 0.0)


def test_nav_sources_parse_and_bad_ones_say_what_was_expected() -> None:
    assert parse_nav_source("mavlink") == NavInput("mavlink")
    assert parse_nav_source("usbl:udp:5005") == NavInput("usbl", "udp", "0.0.0.0", 5005)
    assert parse_nav_source("usbl:udp:127.0.0.1:5005") == NavInput("usbl", "udp", "127.0.0.1", 5005)
    assert parse_nav_source("usbl:tcp:10.0.0.5:4001") == NavInput("usbl", "tcp", "10.0.0.5", 4001)
    for bad in ("usbl", "usbl:serial:/dev/ttyS0", "usbl:tcp:5005", "usbl:udp:99999", "gps"):
        with pytest.raises(LiveConfigError, match=r"nav|port"):
            parse_nav_source(bad)


def test_fusion_steps_as_the_naive_complementary_filter(rng: np.random.Generator) -> None:
    cfg = NavConfig()
    f = ComplementaryFilter(cfg, np.array([1.0, 2.0]))
    x = np.array([1.0, 2.0])
    gain, gate = (
        (1.0 / cfg.usbl_rate_hz) / cfg.time_constant_s,
        cfg.gate_sigmas * cfg.usbl_sigma_m * math.sqrt(2),
    )
    for k in range(500):
        v, dt = rng.normal(0, 0.3, 2), 0.2
        f.advance(v, dt)
        x = x + v * dt
        if k % 5 == 0:
            fix = x + rng.normal(0, 3.0, 2) + (40.0 if k == 250 else 0.0)
            f.fix(fix)
            if math.hypot(*(fix - x)) <= gate:
                x = x + gain * (fix - x)
        np.testing.assert_allclose(f.x, x, atol=1e-12)
    assert f.rejected >= 1 and f.accepted > 90


@pytest.mark.slow
def test_live_loop_navigates_by_usbl_fixes_and_the_dvl_velocity(tmp_path: Path) -> None:
    dive = simulate_for_vehicle(tmp_path / "sim", "soquel-4", seed=2, duration_s=150.0)
    s = read_dive(dive).samples
    udp_mav, udp_usbl = free_udp_port(), free_udp_port()
    speed = 8.0
    sim = SimVehicle(dive, speed=speed, dvl_port=0, mavlink=f"udpout:127.0.0.1:{udp_mav}", obey=False)
    to_ll = Transformer.from_crs(UTM, "EPSG:4326", always_xy=True)
    stop = threading.Event()
    outlier_at_s = 90.0

    def talker() -> None:
        # 1 Hz fixes of the dive's track on the simulated clock, once the DVL is flowing.
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
            while not stop.is_set() and sim._t_sim == 0.0:
                time.sleep(0.01)
            next_s = 0.0
            while not stop.is_set():
                t = sim._t_sim
                if t >= next_s:
                    e = float(np.interp(t + s.t_s[0], s.t_s, s.east_m)) + ORIGIN_EN[0]
                    n = float(np.interp(t + s.t_s[0], s.t_s, s.north_m)) + ORIGIN_EN[1]
                    if abs(t - outlier_at_s) < 0.5:
                        e += 30.0  # a gross outlier, beyond the 4-sigma gate
                    lon, lat = to_ll.transform(e, n)
                    sock.sendto((_gga(lat, lon) + "\r\n").encode(), ("127.0.0.1", udp_usbl))
                    next_s += 1.0
                time.sleep(0.005)

    live = LiveLoop(
        LiveConfig(
            dvl=DvlSource("waterlinked", host="127.0.0.1", port=sim.dvl_port),
            mavlink=f"udpin:127.0.0.1:{udp_mav}",
            nav="usbl",
            usbl=NavInput("usbl", "udp", "127.0.0.1", udp_usbl),
            record=tmp_path / "rec",
            run=RunConfig(init="online", cp_per_km=100.0),
        )
    )
    th = sim.start(stop)
    threading.Thread(target=talker, daemon=True).start()
    summary = live.run(stop)
    th.join(timeout=30.0)
    rec = read_dive(tmp_path / "rec")
    assert rec.meta.navigation == "absolute" and rec.meta.crs == UTM
    assert summary.recorded > 0.8 * len(s)
    # The recorded track is the dive's, placed at the UTM origin, once the first fix arrived.
    k = np.searchsorted(s.t_s, rec.samples.t_s - EPOCH_S + s.t_s[0] - 1e-6)
    err = np.hypot(
        rec.samples.east_m - ORIGIN_EN[0] - s.east_m[k], rec.samples.north_m - ORIGIN_EN[1] - s.north_m[k]
    )
    assert np.median(err) < 0.3 and err.max() < 2.0, (np.median(err), err.max())
    assert live._fusion is not None and live._fusion.rejected == 1 and live._fusion.accepted > 100
