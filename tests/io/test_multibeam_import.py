"""``seaspline import multibeam`` on the real shared logs: the rays seaspline builds
(origin + range x direction) against the file's own soundings (GSF) and against an
independent, naively written computation from the file's ranges and angles (XTF, which
stores no XYZ); gsfpy 2.0.0's latitude/longitude swap detected from the record's bytes;
damaged files refused in one line, never a traceback or a hang."""

from __future__ import annotations

import math
import random
import shutil
import struct
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from pyproj import Transformer
from tests.shared_data import recording_or_skip

from seaspline.errors import MultibeamError
from seaspline.io.dive import read_dive
from seaspline.io.gsf_multibeam import latlon_swapped
from seaspline.io.multibeam import import_multibeam
from seaspline.reliability.cli_check import check_cli
from seaspline.reliability.mutate import flip_bits, insert_garbage, truncate
from seaspline.reliability.outcome import check_call

GSF = "multibeam/em302_ex1811_0059.gsf"
XTF = "multibeam/r2sonic2026_sfbay_0009.xtf"


def _grid(crs: str, lat: float, lon: float) -> tuple[float, float, float]:
    """East, north and the grid bearing of true north (deg), computed here."""
    tr = Transformer.from_crs("EPSG:4326", crs, always_xy=True)
    e, n = tr.transform(lon, lat)
    e2, n2 = tr.transform(lon, lat + 1e-4)
    return e, n, math.degrees(math.atan2(e2 - e, n2 - n))


def _gsf_pings_from_bytes(path: Path, count: int) -> list[tuple[float, float, float]]:
    """(time, latitude, longitude) of the first ``count`` ping records, from their bytes
    (GSF: big-endian size, id; ping: u32 s, u32 ns, i32 lon, i32 lat in 1e-7 deg)."""
    data, off = path.read_bytes(), 0
    out: list[tuple[float, float, float]] = []
    while off + 8 <= len(data) and len(out) < count:
        size, rid = struct.unpack_from(">II", data, off)
        head = 12 if rid & 0x80000000 else 8
        if rid & 0x3FFFFF == 2:
            s, ns, lon, lat = struct.unpack_from(">IIii", data, off + head)
            out.append((s + ns * 1e-9, lat * 1e-7, lon * 1e-7))
        off += head + size
    return out


@pytest.fixture(scope="module")
def gsf_dive(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    src = recording_or_skip(GSF)
    out = tmp_path_factory.mktemp("gsf") / "dive"
    import_multibeam(src, out, max_pings=6)
    return src, out


def test_gsf_rays_are_the_files_soundings_within_its_precision(gsf_dive: tuple[Path, Path]) -> None:
    """Each ray's end, origin + range x direction, is where the file puts the sounding: its
    ping's position (from the record's bytes, projected here) plus along/across track turned
    by the heading, at -depth; the file's precision is 0.01 m across/along and 0.001 m depth."""
    from gsfpy import open_gsf

    src, out = gsf_dive
    dive = read_dive(out)
    data = dive.sensors[0].data
    assert dive.meta.crs is not None and len(data) == 6
    truth = _gsf_pings_from_bytes(src, 6)
    worst = 0.0
    with open_gsf(src) as g:
        i = 0
        while i < 6:
            did, rec = g.read()
            if did.recordID != 2:
                continue
            p = rec.mb_ping
            n = p.number_beams
            along, across, depth = (
                np.array(getattr(p, a)[:n]) for a in ("along_track", "across_track", "depth")
            )
            flagged = np.array(p.beam_flags[:n]) & 1 == 1
            _, lat, lon = truth[i]
            e0, n0, conv = _grid(dive.meta.crs, lat, lon)
            h = math.radians(p.heading + conv)
            want = np.column_stack(
                [
                    e0 + along * math.sin(h) + across * math.cos(h),
                    n0 + along * math.cos(h) - across * math.sin(h),
                    -depth,
                ]
            )
            got = data.points_m()[i, :n]
            assert np.all(np.isnan(got[flagged])) and np.all(np.isfinite(got[~flagged]))
            err = np.abs(got[~flagged] - want[~flagged])
            worst = max(worst, float(err.max()))
            assert err[:, :2].max() < 0.005 and err[:, 2].max() < 0.0005, (i, err.max(axis=0))
            # The navigated point in samples.csv is the ping's.
            assert abs(dive.samples.east_m[i] - e0) < 1e-6 and abs(dive.samples.north_m[i] - n0) < 1e-6
            i += 1
    assert worst < 1e-6  # measured: ~1e-9 m (float64 round trip)
    # The ranges are chords from the transducer, a few km long at 2.2 km depth.
    assert np.nanmin(data.ranges_m) > 1500 and np.nanmax(data.ranges_m) < 4000
    lengths = np.linalg.norm(data.directions, axis=-1)[np.isfinite(data.ranges_m)]
    np.testing.assert_allclose(lengths, 1.0, atol=1e-12)


def test_gsf_latitude_longitude_swap_is_detected_from_the_records_bytes(gsf_dive: tuple[Path, Path]) -> None:
    from gsfpy import open_gsf

    src, out = gsf_dive
    dive = read_dive(out)
    check = dive.sensors[0].meta.source["latlon_check"]
    (_, lat, lon) = _gsf_pings_from_bytes(src, 1)[0]
    assert (lat, lon) == pytest.approx((17.8471517, -64.5970738), abs=1e-7)  # off Puerto Rico
    with open_gsf(src) as g:
        while True:
            did, rec = g.read()
            if did.recordID == 2:
                field_lat = rec.mb_ping.latitude
                break
    # gsfpy 2.0.0 returns them swapped; whatever it does, the detection follows the bytes.
    assert check["gsfpy_fields_swapped"] == (abs(field_lat - lon) < 1e-6)
    assert check["first_ping_bytes"]["latitude_deg"] == pytest.approx(lat, abs=1e-9)
    # The dive is placed at the bytes' position: its CRS is centred there, not at 64.6 S.
    assert "+lat_0=17.84" in str(dive.meta.crs) and "+lon_0=-64.59" in str(dive.meta.crs)
    # A second look: the ship makes way along its heading (146 vs 138 deg over 6 pings).
    diff = (check["track_bearing_deg"] - check["mean_heading_deg"] + 180) % 360 - 180
    assert abs(diff) < 15
    # The decision rule itself.
    assert latlon_swapped(17.8, -64.6, 17.8, -64.6) is False
    assert latlon_swapped(-64.6, 17.8, 17.8, -64.6) is True
    assert latlon_swapped(10.0, 10.0, 10.0, 10.0) is False
    with pytest.raises(ValueError, match="neither way"):
        latlon_swapped(1.0, 2.0, 3.0, 4.0)


def test_gsf_raytrace_check_agrees_with_the_files_soundings(gsf_dive: tuple[Path, Path]) -> None:
    """The independent ray trace (travel time, beam angle + roll at receive, the file's SVP)
    lands within 1.5 % of depth at p95 (measured 0.7-1.0 %); a roll of the wrong sign or the
    roll at transmit instead would miss by tens of metres."""
    check = read_dive(gsf_dive[1]).sensors[0].meta.source["raytrace_check"]
    assert check["beams"] > 2000
    assert check["depth_rel_p95_percent"] < 1.5 and check["depth_abs_median_m"] < 3.0
    assert check["across_within_horizontal_error_fraction"] > 0.95


NaivePing = tuple[float, float, float, float, float, float, list[float], list[float]]


def _xtf_naive(path: Path, pings: int) -> list[NaivePing]:
    """Per BTH0 ping, decoded here from pyxtf's own reader (xtf_read): (t, lat, lon, heading,
    pitch, roll, ranges, angles), navigation and attitude interpolated to the H0 time."""
    import pyxtf

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        _, packets = pyxtf.xtf_read(str(path))
    import datetime as dt

    def stamp(p: Any, frac: float) -> float:
        when = dt.datetime(p.Year, p.Month, p.Day, p.Hour, p.Minute, p.Second, tzinfo=dt.UTC)
        return when.timestamp() + frac

    nav = sorted((stamp(p, p.Microsecond / 1e4), p.RawYcoordinate, p.RawXcoordinate) for p in packets[107])
    att = sorted((stamp(p, p.Millisecond / 1e3), p.Heading, p.Pitch, p.Roll) for p in packets[3])
    out = []
    for pkt in packets[65][:pings]:
        b = bytes(pkt.data)[242:]  # after the 256-byte ping header (14 of it pyxtf's packet start)
        h0 = 12
        t = struct.unpack_from(">I", b, h0 + 28)[0] + struct.unpack_from(">I", b, h0 + 32)[0] * 1e-9
        c = struct.unpack_from(">f", b, h0 + 44)[0]
        npts = struct.unpack_from(">H", b, h0 + 114)[0]
        j = h0 + struct.unpack_from(">H", b, h0 + 2)[0]
        ranges: list[float] = []
        angles: list[float] = []
        while j < len(b):
            name, size = struct.unpack_from(">2sH", b, j)
            if size == 0:
                break
            if name == b"R0":
                scale = struct.unpack_from(">f", b, j + 4)[0]
                ranges = [c * scale * struct.unpack_from(">H", b, j + 8 + 2 * i)[0] / 2 for i in range(npts)]
            if name == b"A2":
                first, scale = struct.unpack_from(">2f", b, j + 4)
                total = 0
                for i in range(npts):
                    total += struct.unpack_from(">H", b, j + 36 + 2 * i)[0]
                    angles.append(first + scale * total)
            j += size
        col = list(zip(*nav, strict=True))
        lat, lon = float(np.interp(t, col[0], col[1])), float(np.interp(t, col[0], col[2]))
        a = list(zip(*att, strict=True))
        heading = float(np.interp(t, a[0], np.degrees(np.unwrap(np.radians(a[1]))))) % 360
        pitch, roll = float(np.interp(t, a[0], a[2])), float(np.interp(t, a[0], a[3]))
        out.append((t, lat, lon, heading, pitch, roll, ranges, angles))
    return out


def test_xtf_rays_equal_a_naive_computation_from_ranges_and_angles(tmp_path: Path) -> None:
    """MB-System's straight-ray geometry written out beam by beam: range c t / 2 along
    (0, sin a, cos a) in the sonar frame, rolled, pitched and headed (Rz(h) Ry(p) Rx(r),
    forward-starboard-down to north-east-down), from the navigated point. Within 1 mm: under
    the file's range quantum (R0 scale x c / 2 = 2.9 mm)."""
    src = recording_or_skip(XTF)
    out = tmp_path / "x"
    import_multibeam(src, out, max_pings=12)
    dive = read_dive(out)
    data = dive.sensors[0].data
    assert dive.meta.crs is not None and len(data) == 12
    worst = 0.0
    for i, (t, lat, lon, h, p, r, ranges, angles) in enumerate(_xtf_naive(src, 12)):
        assert data.t_s[i] == pytest.approx(t - dive.meta.extra["source"]["t0_unix_s"], abs=1e-6)
        e0, n0, conv = _grid(dive.meta.crs, lat, lon)
        ch, sh = math.cos(math.radians(h + conv)), math.sin(math.radians(h + conv))
        cp, sp = math.cos(math.radians(p)), math.sin(math.radians(p))
        cr, sr = math.cos(math.radians(r)), math.sin(math.radians(r))
        for k, (rng, a) in enumerate(zip(ranges, angles, strict=True)):
            x, y, z = 0.0, math.sin(a), math.cos(a)  # forward, starboard, down
            y, z = cr * y - sr * z, sr * y + cr * z  # roll about forward
            x, z = cp * x + sp * z, -sp * x + cp * z  # pitch about starboard
            x, y = ch * x - sh * y, sh * x + ch * y  # heading about down: north, east
            want = (e0 + rng * y, n0 + rng * x, -rng * z)
            got = data.points_m()[i, k]
            worst = max(worst, max(abs(g - w) for g, w in zip(got, want, strict=True)))
    assert worst < 1e-3, worst
    # San Francisco Bay about 10.5 m deep under the transducer (docs: shared/data README).
    assert -11.5 < np.nanmedian(data.points_m()[..., 2]) < -9.5


def test_xtf_sound_speed_option_scales_the_ranges(tmp_path: Path) -> None:
    src = recording_or_skip(XTF)
    import_multibeam(src, tmp_path / "a", max_pings=3)
    import_multibeam(src, tmp_path / "b", max_pings=3, sound_speed_m_s=1450.0)
    a, b = (read_dive(tmp_path / n).sensors[0] for n in "ab")
    c = a.meta.source["sound_speed_m_s"]
    np.testing.assert_allclose(b.data.ranges_m, a.data.ranges_m * 1450.0 / c, rtol=1e-4)
    assert "--sound-speed 1450.0" in b.meta.source["sound_speed"]
    with pytest.raises(MultibeamError, match="--sound-speed applies to XTF"):
        import_multibeam(recording_or_skip(GSF), tmp_path / "c", max_pings=1, sound_speed_m_s=1450.0)


def test_damaged_xtf_files_give_one_clear_error_or_import_the_pings_before(tmp_path: Path) -> None:
    """Seeded damage (truncation, bit flips, inserted garbage) to a 200 kB prefix, in process
    under the outcome rule (a clear SeasplineError naming the file, or an import), then the
    command line's one line for a file cut inside its header and one whose first packet lost
    its magic number."""
    src = recording_or_skip(XTF)
    data = src.read_bytes()[:200_000]
    rng = random.Random(38)
    kinds: dict[str, int] = {}
    for i in range(24):
        damage = (truncate, flip_bits, insert_garbage)[i % 3]
        case = tmp_path / f"case{i}.xtf"
        case.write_bytes(damage(data, rng))
        out = tmp_path / f"out{i}"

        def one(c: Path = case, o: Path = out) -> object:
            return import_multibeam(c, o, max_pings=20)

        got = check_call(one, (str(case),), timeout_s=20)
        assert got.kind in ("ok", "error"), (damage.__name__, got)
        kinds[got.kind] = kinds.get(got.kind, 0) + 1
        shutil.rmtree(out, ignore_errors=True)
    assert sum(kinds.values()) == 24  # measured: all 24 import the pings before the damage
    cut = tmp_path / "cut.xtf"
    cut.write_bytes(data[:700])
    o1, o2 = tmp_path / "o1", tmp_path / "o2"
    got = check_cli(["import", "multibeam", str(cut), "--out", str(o1)], o1, (str(cut),))
    assert got.kind == "error" and "shorter than an XTF file header" in got.detail, got
    bad = bytearray(data)
    bad[1024] ^= 0xFF  # the first packet's magic number
    flipped = tmp_path / "flipped.xtf"
    flipped.write_bytes(bytes(bad))
    got = check_cli(["import", "multibeam", str(flipped), "--out", str(o2)], o2, (str(flipped),))
    assert got.kind == "error" and "no R2Sonic BTH0 bathymetry ping" in got.detail, got
    assert "no XTF packet at byte 1024" in got.detail


def test_damaged_gsf_files_give_one_clear_error_line(tmp_path: Path) -> None:
    """A GSF cut before its first ping, one cut inside a ping and one with a record's size
    bit-flipped: one line from the command line (libgsf never sees a record past the damage)."""
    src = recording_or_skip(GSF)
    data = src.read_bytes()
    first_ping = 2_073_568  # byte offset of the first ping record (the file's record walk)
    cases = {
        "cut_before_ping.gsf": (data[:100_000], "no swath bathymetry ping before the damage"),
        "cut_in_ping.gsf": (data[: first_ping + 5_000], "no swath bathymetry ping before the damage"),
    }
    flipped = bytearray(data[: first_ping + 40_000])
    flipped[20] ^= 0x40  # the first processing-parameters record's size
    cases["flipped_size.gsf"] = (bytes(flipped), "is not a GSF record")
    for name, (blob, message) in cases.items():
        f = tmp_path / name
        f.write_bytes(blob)
        out = tmp_path / f"o-{name}"
        got = check_cli(["import", "multibeam", str(f), "--out", str(out)], out, (str(f),), timeout_s=60)
        assert got.kind == "error" and message in got.detail, (name, got)
    # A cut after some pings imports them and says where it stopped.
    f = tmp_path / "cut_late.gsf"
    f.write_bytes(data[: first_ping + 3 * 28_000])
    summary = import_multibeam(f, tmp_path / "late")
    assert summary.pings >= 2 and any("damaged:" in line for line in summary.lines())
