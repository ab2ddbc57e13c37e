"""Teledyne RDI PD0: the reader on real logs, corrupted copies, and the import.

Reference values come from ../shared/data/README.md, which describes the files as read by
dolfyn's RDI reader (lkilcher/dolfyn, the same example data): ensemble counts, time spans,
attitude and bottom-track ranges, GGA block count and position. Our reader finds one
ensemble more in the WinRiver file (831: numbers 2663-3493, consecutive, every checksum
valid) than the README's 830, and correspondingly 782 rather than 781 with four beams."""

from __future__ import annotations

import dataclasses
import datetime as dt
import struct
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from numpy.typing import NDArray
from tests.shared_data import DATA

from seaspline.errors import Pd0Error
from seaspline.io.dive import Dive, read_dive
from seaspline.io.pd0 import import_pd0, read_pd0_file

PD0 = DATA / "pd0"
needs_data = pytest.mark.skipif(
    not (PD0 / "RDI_withBT.000").exists(), reason=f"real PD0 logs not found in {PD0} (set SEASPLINE_DATA)"
)


@needs_data
def test_winriver_file_matches_reference() -> None:
    d = read_pd0_file(PD0 / "winriver02_transect.PD0")
    n = len(d["number"])
    assert n == 831 and np.all(np.diff(d["number"]) == 1)
    assert d["bad_checksum"] == 0 and d["truncated"] == 0
    f = d["fixed"]
    assert f["beam_angle_deg"] == 20.0 and f["frequency_khz"] == 1200.0 and not f["upward"]
    r = d["bt_range_m"]
    assert np.nanmin(r) == pytest.approx(1.8, abs=0.05) and np.nanmax(r) == pytest.approx(9.8, abs=0.05)
    assert np.isfinite(r).all(axis=1).sum() == 782
    assert d["pitch_deg"].min() >= 2.0 and d["pitch_deg"].max() <= 4.0
    assert d["heading_deg"].min() >= 75.0 and d["heading_deg"].max() <= 153.0
    assert int(d["gga_blocks"].sum()) == 2321
    assert np.nanmean(d["latitude_deg"]) == pytest.approx(64.557, abs=0.002)
    assert np.nanmean(d["longitude_deg"]) == pytest.approx(-149.062, abs=0.002)
    rtc = d["rtc"]
    assert list(rtc[0, :3]) == [2010, 9, 23]
    span = (rtc[-1, 4] - rtc[0, 4]) * 60 + (rtc[-1, 5] - rtc[0, 5])
    assert span / 60 == pytest.approx(7.7, abs=0.1)


@needs_data
def test_workhorse_file_matches_reference() -> None:
    d = read_pd0_file(PD0 / "RDI_withBT.000")
    assert len(d["number"]) == 1721
    assert d["fixed"]["firmware"] == "51.41" and d["fixed"]["frequency_khz"] == 600.0
    r = d["bt_range_m"]
    assert np.isfinite(r).all(axis=1).sum() == 899
    assert np.nanmin(r) == pytest.approx(1.0, abs=0.1) and np.nanmax(r) == pytest.approx(21.0, abs=0.5)
    assert -27.5 < d["pitch_deg"].min() < -26.5 and 11.5 < d["pitch_deg"].max() < 12.5
    assert -26.5 < d["roll_deg"].min() < -25.5 and 26.5 < d["roll_deg"].max() < 27.5
    assert d["heading_deg"].min() < 5 and d["heading_deg"].max() > 355  # heading wraps
    assert list(d["rtc"][0, :3]) == [2017, 5, 24]
    # Ensembles every 1.5 s (the RTC's hundredths included; a seconds-only check would accept
    # 0-2 s): the rate dive.json states for this log.
    rtc_s = d["rtc"][:, 4] * 60.0 + d["rtc"][:, 5] + d["rtc"][:, 6] / 100.0
    step_s = np.diff(rtc_s) % 3600.0
    assert np.median(step_s) == pytest.approx(1.5, abs=0.005)
    assert np.mean(np.abs(step_s - 1.5) < 0.02) > 0.95
    assert not d["gga_valid"].any()


@needs_data
@pytest.mark.parametrize("damage", ["flip", "truncate", "garbage"])
def test_corrupted_copies_keep_the_intact_ensembles(damage: str, tmp_path: Path) -> None:
    raw = bytearray((PD0 / "winriver02_transect.PD0").read_bytes())
    rng = np.random.default_rng(0)
    if damage == "flip":
        for pos in rng.integers(0, len(raw), 20):
            raw[pos] ^= 0x5A
        expect_min = 831 - 20
    elif damage == "truncate":
        raw = raw[: len(raw) // 2 + 777]
        expect_min = 831 // 2 - 2
    else:
        for pos in sorted(rng.integers(0, len(raw), 15), reverse=True):
            raw[pos:pos] = bytes(rng.integers(0, 256, 50, dtype=np.uint8)) + b"\x7f\x7f"
        expect_min = 831 - 15
    p = tmp_path / "bad.PD0"
    p.write_bytes(bytes(raw))
    d = read_pd0_file(p)
    assert len(d["number"]) >= expect_min
    assert np.all(np.diff(d["number"]) >= 1)


def test_empty_and_missing_files(tmp_path: Path) -> None:
    (tmp_path / "x.pd0").write_bytes(b"\x00" * 1000)
    with pytest.raises(Pd0Error, match="no valid PD0 ensemble"):
        read_pd0_file(tmp_path / "x.pd0")
    with pytest.raises(Pd0Error, match="cannot read"):
        read_pd0_file(tmp_path / "missing.pd0")


@needs_data
def test_gps_import_track_matches_the_fixes(tmp_path: Path) -> None:
    from pyproj import Geod

    summary = import_pd0(PD0 / "winriver02_transect.PD0", tmp_path / "river")
    assert summary.position_source.startswith("GPS") and summary.crs == "EPSG:32606"
    dive = read_dive(tmp_path / "river")
    s = dive.samples
    d = read_pd0_file(PD0 / "winriver02_transect.PD0")
    lat, lon = d["latitude_deg"], d["longitude_deg"]
    ok = np.isfinite(lat)
    geod = Geod(ellps="WGS84")
    _, _, seg = geod.inv(lon[ok][:-1], lat[ok][:-1], lon[ok][1:], lat[ok][1:])
    track = np.hypot(np.diff(s.east_m), np.diff(s.north_m))
    assert track.sum() == pytest.approx(seg.sum(), rel=0.01)
    speed = track.sum() / (s.t_s[-1] - s.t_s[0])
    assert speed == pytest.approx(0.5, abs=0.2)
    _, _, extent = geod.inv(lon[ok][0], lat[ok][0], lon[ok][-1], lat[ok][-1])
    assert np.hypot(s.east_m[-1] - s.east_m[0], s.north_m[-1] - s.north_m[0]) == pytest.approx(
        extent, rel=0.01
    )
    assert np.all(s.up_m <= 0)  # transducer below the surface


@needs_data
def test_dead_reckoning_import_and_replay(tmp_path: Path) -> None:
    from seaspline.replay.pipeline import RunConfig, run_dive
    from seaspline.replay.results import write_result

    summary = import_pd0(PD0 / "RDI_withBT.000", tmp_path / "wh")
    assert summary.position_source.startswith("dead reckoning")
    dive = read_dive(tmp_path / "wh")
    m = write_result(tmp_path / "res", dive, run_dive(dive, RunConfig(init="online", cp_per_km=50.0)))
    for peer in ("spline", "dvl_local", "flat"):
        assert m["prediction"][peer]["n"] > 1000
    turn = {k: m["smoothness"][k]["p95_change_5s_deg"] for k in ("spline", "dvl")}
    # Measured 2026-12-24: 1.30 vs 6.34 deg; the map turns at most half as fast as the DVL plane.
    assert turn["spline"] < 0.5 * turn["dvl"], turn


def test_attitude_convention_is_rdi_instrument_to_earth() -> None:
    # Teledyne's instrument-to-earth rotation M = H(heading) P(pitch) R(roll), written out as
    # in "ADCP Coordinate Transformation" (instrument X starboard, Y forward (beam 3), Z up
    # for a down-looking head), must equal the pipeline's body-to-world rotation with the body
    # axes [forward, starboard, down].
    from seaspline.frames import body_to_world

    rng = np.random.default_rng(3)
    for h, p, r in zip(
        rng.uniform(0, 360, 20), rng.uniform(-30, 30, 20), rng.uniform(-30, 30, 20), strict=True
    ):
        ch, sh = np.cos(np.radians(h)), np.sin(np.radians(h))
        cp, sp = np.cos(np.radians(p)), np.sin(np.radians(p))
        cr, sr = np.cos(np.radians(r)), np.sin(np.radians(r))
        m = np.array(
            [
                [ch * cr + sh * sp * sr, sh * cp, ch * sr - sh * sp * cr],
                [-sh * cr + ch * sp * sr, ch * cp, -sh * sr - ch * sp * cr],
                [-cp * sr, sp, cp * cr],
            ]
        )
        inst_to_body = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
        ours = np.asarray(body_to_world(h, p, r)).reshape(3, 3) @ inst_to_body
        np.testing.assert_allclose(ours, m, atol=1e-12)


def rdi_instrument_to_beam(angle_deg: float) -> NDArray[np.float64]:
    """Teledyne's instrument-to-beam matrix (4, 3) ("ADCP Coordinate Transformation",
    P/N 951-6079, instrument X starboard, Y forward, Z up for a down-looking head): each beam's
    velocity, positive toward the transducer, is its row times the instrument-frame velocity."""
    sa, ca = np.sin(np.radians(angle_deg)), np.cos(np.radians(angle_deg))
    return np.array([[sa, 0, ca], [-sa, 0, ca], [0, -sa, ca], [0, sa, ca]])


def rdi_beam_vectors_body(angle_deg: float) -> NDArray[np.float64]:
    """Each beam's direction from the transducer (4, 3) in the body frame [forward, starboard,
    down], from RDI's matrix alone: a row is the unit vector back toward the transducer (a
    velocity toward the transducer is positive), so the beam points the other way."""
    from seaspline.io.pd0 import INSTRUMENT_TO_BODY

    return np.asarray(-rdi_instrument_to_beam(angle_deg) @ INSTRUMENT_TO_BODY.T)


@pytest.mark.parametrize("angle_deg", [20.0, 30.0])
def test_import_beams_are_those_of_rdis_matrix(angle_deg: float) -> None:
    # Beam 3 forward, 4 aft, 1 port, 2 starboard, all pointing down: what RDI's own matrix says.
    from seaspline.frames import beam_vectors_body
    from seaspline.io.pd0 import janus_beams

    beams = janus_beams({"beam_angle_deg": angle_deg, "upward": False})
    ours = beam_vectors_body([b.azimuth_deg for b in beams], [b.tilt_deg for b in beams])
    np.testing.assert_allclose(ours, rdi_beam_vectors_body(angle_deg), atol=1e-12)
    assert np.all(ours[:, 2] > 0)  # down


@needs_data
@pytest.mark.parametrize("log", ["winriver02_transect.PD0", "RDI_withBT.000"])
def test_real_logs_see_one_seafloor_with_rdis_beams(log: str, tmp_path: Path) -> None:
    # Two instruments by others (a river transect on GPS, a Workhorse dead-reckoned): with the
    # import's beams the seafloor is more self-consistent than with either pair mirrored
    # (measured 2026-12-18: river 0.054 vs 0.086 m (1/2) and 0.110 m (3/4); Workhorse 0.082
    # vs 0.133 and 0.141 m), and the import's check says so.
    summary = import_pd0(PD0 / log, tmp_path / "dive")
    check = summary.beam_check
    assert check is not None and check.windows >= 10
    assert check.better() is None
    for name, scatter in check.alternatives:
        assert check.scatter_m < 0.9 * scatter, name
    assert read_dive(tmp_path / "dive").meta.extra["source"]["beam_check"]["flagged"] is None


@needs_data
@pytest.mark.parametrize("log", ["winriver02_transect.PD0", "RDI_withBT.000"])
def test_imported_ranges_are_the_slant_of_the_files_vertical_ranges(log: str, tmp_path: Path) -> None:
    # RDI's bottom-track range is vertical (along the instrument's z axis); the dive holds the
    # slant range along each beam, so slant x (the beam direction's z component, from the
    # dive's own beam table) is the file's range, and every slant is the longer of the two.
    from seaspline.frames import beam_vectors_body

    raw = read_pd0_file(PD0 / log)
    import_pd0(PD0 / log, tmp_path / "dive")
    dive = read_dive(tmp_path / "dive")
    vertical_m = np.asarray(raw["bt_range_m"], dtype=float)
    assert dive.samples.ranges_m.shape == vertical_m.shape  # every ensemble kept in both logs
    beams = dive.meta.beams
    z = beam_vectors_body([b.azimuth_deg for b in beams], [b.tilt_deg for b in beams])[:, 2]
    assert np.allclose(z, np.cos(np.radians(float(raw["fixed"]["beam_angle_deg"]))))
    slant_m = dive.samples.ranges_m
    seen = np.isfinite(vertical_m) & (vertical_m > 0)
    assert seen.sum() > 1000
    np.testing.assert_allclose((slant_m * z)[seen], vertical_m[seen], rtol=1e-9)
    assert np.all(slant_m[seen] > vertical_m[seen])


def test_the_beam_check_flags_mirrored_beams(tmp_path: Path) -> None:
    # A synthetic log over a tilted plane, turning and rolling: with the beams as written the
    # hits lie on the plane; told that beams 1/2 are the other way round, the check prefers
    # the truth.
    from seaspline.io.beam_check import check_beam_geometry

    log = synthetic_log("earth", lengths=(150, 150, 150))
    (tmp_path / "s.pd0").write_bytes(log.data)
    summary = import_pd0(tmp_path / "s.pd0", tmp_path / "dive")
    assert summary.beam_check is not None and summary.beam_check.better() is None
    dive = read_dive(tmp_path / "dive")
    az = [b.azimuth_deg for b in dive.meta.beams]
    tilt = [b.tilt_deg for b in dive.meta.beams]
    wrong = check_beam_geometry(dive.samples, [az[1], az[0], az[2], az[3]], tilt, {"as written": az})
    assert wrong is not None and wrong.better() == ("as written", wrong.alternatives[0][1])
    assert "WARNING: as written fits the seafloor better" in wrong.line()


def test_beam_and_instrument_coordinates_dead_reckon_like_earth_coordinates() -> None:
    # Bottom-track velocities of one motion, expressed in each RDI frame with Teledyne's own
    # matrices (instrument-to-beam: b1 = a x + b z, b2 = -a x + b z, b3 = -a y + b z,
    # b4 = a y + b z with a = sin, b = cos of the beam angle), must integrate to one track.
    from seaspline.frames import body_to_world
    from seaspline.io.pd0 import INSTRUMENT_TO_BODY, _dead_reckoning, rdi_beam_to_instrument

    rng = np.random.default_rng(8)
    n, angle = 200, 20.0
    t = np.arange(n, dtype=np.float64) * 0.5
    heading, pitch, roll = rng.uniform(0, 360, n), rng.uniform(-15, 15, n), rng.uniform(-15, 15, n)
    vehicle_en = np.column_stack(
        [0.5 + 0.1 * np.sin(t / 9), 0.2 * np.cos(t / 5), 0.02 * rng.standard_normal(n)]
    )
    bottom_earth = -vehicle_en  # bottom track reports the bottom's velocity relative to the DVL
    rot = np.einsum("nij,jk->nik", body_to_world(heading, pitch, roll), INSTRUMENT_TO_BODY)
    bottom_inst = np.einsum("nji,nj->ni", rot, bottom_earth)  # M^T: earth -> instrument
    beam = bottom_inst @ rdi_instrument_to_beam(angle).T
    beam[::7, 2] = np.nan  # one beam lost: RDI's 3-beam solution
    np.testing.assert_allclose(rdi_beam_to_instrument(beam, angle), bottom_inst, atol=1e-12)
    keep = np.ones(n, dtype=bool)
    tracks = {}
    for coords, v in (("earth", bottom_earth), ("instrument", bottom_inst), ("beam", beam)):
        d = {
            "bt_velocity_m_s": np.column_stack([v, np.zeros(n)]) if v.shape[1] == 3 else v,
            "heading_deg": heading,
            "pitch_deg": pitch,
            "roll_deg": roll,
        }
        fixed = {"coordinate_system": coords, "beam_angle_deg": angle, "convex": True}
        tracks[coords] = _dead_reckoning(d, keep, t, fixed)
    np.testing.assert_allclose(tracks["instrument"], tracks["earth"], atol=1e-9)
    np.testing.assert_allclose(tracks["beam"], tracks["earth"], atol=1e-9)
    assert np.abs(tracks["earth"][-1]).max() > 10.0  # it went somewhere


# --- Recording gaps and navigation segments -------------------------------------------------

COORDS = ("beam", "instrument", "ship", "earth")
BEAM_ANGLE_DEG = 20.0
START = dt.datetime(2021, 3, 4, 23, 58, 30)  # the clock rolls over midnight during the log


def _clock_bytes(c: dt.datetime) -> bytes:
    """The variable leader's real-time clock: year % 100, month, day, hour, minute, second,
    hundredths."""
    return bytes([c.year % 100, c.month, c.day, c.hour, c.minute, c.second, c.microsecond // 10_000])


def _ensemble(
    number: int,
    clock: dt.datetime,
    heading_deg: float,
    pitch_deg: float,
    roll_deg: float,
    depth_m: float,
    range_cm: NDArray[np.int64],
    velocity_mm_s: NDArray[np.int64],
    coords: str,
    fix: tuple[float, float] | None = None,
    alignment_deg: float = 0.0,
) -> bytes:
    """One PD0 ensemble (RDI PD0 layout, as crates/seaspline-core/src/io/pd0.rs reads it):
    fixed leader, variable leader, bottom track and, with ``fix`` (lat, lon), a WinRiver II
    binary GGA block."""
    fl = bytearray(60)
    fl[2], fl[3] = 51, 41
    fl[4:6] = (0x0100 | 0x08 | 0x03).to_bytes(2, "little")  # 20 deg beams, convex, 600 kHz, down
    fl[8], fl[9] = 4, 1
    fl[25] = COORDS.index(coords) << 3
    fl[26:28] = round(alignment_deg * 100).to_bytes(2, "little", signed=True)  # EA
    fl[58] = int(BEAM_ANGLE_DEG)
    vl = bytearray(65)
    vl[0] = 0x80
    vl[2:4] = (number & 0xFFFF).to_bytes(2, "little")
    vl[11] = number >> 16
    vl[4:11] = _clock_bytes(clock)
    vl[14:16] = (1500).to_bytes(2, "little")
    vl[16:18] = round(depth_m * 10).to_bytes(2, "little")
    vl[18:20] = round(heading_deg * 100).to_bytes(2, "little")
    vl[20:22] = round(pitch_deg * 100).to_bytes(2, "little", signed=True)
    vl[22:24] = round(roll_deg * 100).to_bytes(2, "little", signed=True)
    bt = bytearray(85)
    bt[0:2] = b"\x00\x06"
    for k in range(4):
        bt[16 + 2 * k : 18 + 2 * k] = int(range_cm[k]).to_bytes(2, "little")
        bt[24 + 2 * k : 26 + 2 * k] = int(velocity_mm_s[k]).to_bytes(2, "little", signed=True)
    blocks = [bytes(fl), bytes(vl), bytes(bt)]
    if fix is not None:
        g = bytearray(59)
        g[0:2] = b"\x22\x20"
        g[2:4] = (104).to_bytes(2, "little")
        g[4:6] = (59).to_bytes(2, "little")
        g[14:20] = b"$GPGGA"
        g[21:30] = clock.strftime("%H%M%S.00").encode()
        g[31:39] = struct.pack("<d", abs(fix[0]))
        g[39] = ord("N" if fix[0] >= 0 else "S")
        g[40:48] = struct.pack("<d", abs(fix[1]))
        g[48] = ord("E" if fix[1] >= 0 else "W")
        g[49], g[50] = 4, 12
        g[51:55] = struct.pack("<f", 0.8)
        blocks.append(bytes(g))
    header_len = 6 + 2 * len(blocks)
    offsets, pos = [], header_len
    for b in blocks:
        offsets.append(pos)
        pos += len(b)
    e = bytearray([0x7F, 0x7F, 0, 0, 0, len(blocks)])
    for o in offsets:
        e += o.to_bytes(2, "little")
    for b in blocks:
        e += b
    e[2:4] = len(e).to_bytes(2, "little")
    return bytes(e) + (sum(e) & 0xFFFF).to_bytes(2, "little")


@dataclass
class SyntheticLog:
    """A synthetic PD0 log and what it was made from."""

    data: bytes
    t_s: NDArray[np.float64]
    #: Segment of each ensemble by construction.
    segment: NDArray[np.int64]
    #: True vehicle velocity east/north (n, 2), m/s, and where bottom track lost it (n,).
    vehicle_en_m_s: NDArray[np.float64]
    no_lock: NDArray[np.bool_]
    #: The vehicle's heading, pitch and roll (n, 3), deg (the log holds the instrument's tilts).
    attitude_deg: NDArray[np.float64]


def synthetic_log(
    coords: str = "earth",
    lengths: tuple[int, ...] = (60, 50, 70),
    gaps_s: tuple[float, ...] = (120.0, 45.0),
    gps: bool = False,
    alignment_deg: float = 0.0,
) -> SyntheticLog:
    """Pings 1 s apart (with one 25 s pause inside the first segment, not a gap) over a
    tilted plane, split by recording gaps of ``gaps_s``; bottom-track velocity of a known
    motion expressed in ``coords`` with Teledyne's matrices, lost on a few pings (two of them
    right after the first gap). With ``alignment_deg`` the DVL is mounted with beam 3 that far
    clockwise from the bow (EA): the log then carries the vehicle's heading and the
    instrument's tilts."""
    from seaspline.frames import attitude_from_matrix, azimuth_turn, beam_directions_world, body_to_world
    from seaspline.io.pd0 import INSTRUMENT_TO_BODY

    steps: list[float] = []
    segment: list[int] = []
    for k, length in enumerate(lengths):
        for j in range(length):
            first = j == 0
            steps.append(0.0 if k == 0 and first else gaps_s[k - 1] if first else 1.0)
            segment.append(k)
    steps[20] = 25.0  # a pause shorter than the 30 s gap threshold: the same segment
    t = np.cumsum(steps)
    n = len(t)
    rng = np.random.default_rng(12)
    heading = (40.0 + 25.0 * np.sin(t / 40.0)) % 360.0
    pitch, roll = rng.uniform(-4, 4, n), rng.uniform(-4, 4, n)
    # The instrument's own attitude: the vehicle's body turned by EA.
    inst = attitude_from_matrix(
        np.einsum("nij,jk->nik", body_to_world(heading, pitch, roll), azimuth_turn(alignment_deg))
    )
    inst_h, inst_p, inst_r = (heading, pitch, roll) if alignment_deg == 0.0 else inst
    vehicle = np.column_stack([0.5 + 0.1 * np.sin(t / 20), 0.25 * np.cos(t / 15), 0.01 * np.sin(t / 7)])
    # True track (for the ranges): the motion continues through the gaps.
    true_en = np.cumsum(vehicle[:, :2] * np.diff(t, prepend=t[0])[:, None], axis=0)
    depth = 20.0 + 0.5 * np.sin(t / 50)
    dirs = beam_directions_world(inst_h, inst_p, inst_r, rdi_beam_vectors_body(BEAM_ANGLE_DEG))
    # Seafloor up = -35 + 0.02 east + 0.12 north (a 7 deg slope across the mostly eastward track).
    grad = np.array([0.02, 0.12])
    origin_up = -depth
    floor_at = -35.0 + true_en @ grad
    # Along each beam: up(s) = origin_up + s d_up equals the floor at east/north + s d_en.
    slant = (floor_at[:, None] - origin_up[:, None]) / (dirs[..., 2] - dirs[..., :2] @ grad)
    range_cm = np.round(slant * np.cos(np.radians(BEAM_ANGLE_DEG)) * 100).astype(np.int64)
    bottom_earth = -vehicle
    if coords == "earth":
        v = np.column_stack([bottom_earth, np.zeros(n)])
    elif coords == "ship":
        h = np.radians(heading)
        be, bn = bottom_earth[:, 0], bottom_earth[:, 1]
        v = np.column_stack(
            [
                be * np.cos(h) - bn * np.sin(h),
                be * np.sin(h) + bn * np.cos(h),
                bottom_earth[:, 2],
                np.zeros(n),
            ]
        )
    else:
        rot = np.einsum("nij,jk->nik", body_to_world(inst_h, inst_p, inst_r), INSTRUMENT_TO_BODY)
        v_inst = np.einsum("nji,nj->ni", rot, bottom_earth)
        if coords == "instrument":
            v = np.column_stack([v_inst, np.zeros(n)])
        else:
            v = v_inst @ rdi_instrument_to_beam(BEAM_ANGLE_DEG).T
    vel_mm = np.round(v * 1000).astype(np.int64)
    no_lock = np.zeros(n, dtype=bool)
    first_after_gap = int(np.flatnonzero(np.diff(segment))[0]) + 1
    no_lock[[5, 6, 33, first_after_gap, first_after_gap + 1]] = True
    vel_mm[no_lock] = -32768
    lat0, lon0 = 36.95, -122.0
    data = b"".join(
        _ensemble(
            i + 1,
            START + dt.timedelta(seconds=float(t[i])),
            float(heading[i]),  # with EA the heading output is the vehicle's
            float(inst_p[i]),
            float(inst_r[i]),
            float(depth[i]),
            range_cm[i],
            vel_mm[i],
            coords,
            (lat0 + true_en[i, 1] / 111_000.0, lon0 + true_en[i, 0] / 89_000.0) if gps else None,
            alignment_deg,
        )
        for i in range(n)
    )
    return SyntheticLog(
        data,
        t,
        np.asarray(segment, dtype=np.int64),
        vehicle[:, :2],
        no_lock,
        np.column_stack([heading, pitch, roll]),
    )


def independent_dead_reckoning(
    t: NDArray[np.float64], v_en: NDArray[np.float64], seg: NDArray[np.int64]
) -> NDArray[np.float64]:
    """Integrate each segment on its own (velocity of sample i over (t[i-1], t[i]], no lock =
    the segment's last good velocity, zero before the first), each starting where the previous
    one ended."""
    out = np.zeros((len(t), 2))
    end = np.zeros(2)
    for k in np.unique(seg):
        idx = np.flatnonzero(seg == k)
        v = v_en[idx].copy()
        held = np.zeros(2)
        for j in range(len(v)):
            if np.isfinite(v[j]).all():
                held = v[j]
            v[j] = held
        steps = np.vstack([np.zeros((1, 2)), v[1:] * np.diff(t[idx])[:, None]])
        out[idx] = end + np.cumsum(steps, axis=0)
        end = out[idx[-1]]
    return out


def gaps_by_rule(t: NDArray[np.float64]) -> NDArray[np.intp]:
    """Indices i with t[i+1] - t[i] > max(10 median step, 30 s), written out from the rule."""
    steps = t[1:] - t[:-1]
    limit = max(10.0 * float(np.median(steps)), 30.0)
    return np.array([i for i, s in enumerate(steps) if s > limit], dtype=np.intp)


@pytest.mark.parametrize("ea_deg", [45.0, -90.0, 12.5])
def test_vehicle_attitude_inverts_a_mounting_at_ea(ea_deg: float) -> None:
    # Forward: a vehicle attitude and an instrument turned EA clockwise on it give the
    # instrument's own yaw and tilts. The import's inverse (the vehicle's heading as logged,
    # the instrument's tilts) must give back the vehicle's attitude and the instrument's yaw.
    from seaspline.frames import attitude_from_matrix, azimuth_turn, body_to_world, mounted_attitude, wrap_deg
    from seaspline.io.pd0 import vehicle_attitude

    rng = np.random.default_rng(5)
    h, p, r = rng.uniform(0, 360, 500), rng.uniform(-30, 30, 500), rng.uniform(-30, 30, 500)
    c, sn = np.cos(np.radians(ea_deg)), np.sin(np.radians(ea_deg))
    turn = np.array([[c, -sn, 0.0], [sn, c, 0.0], [0.0, 0.0, 1.0]])  # azimuth + EA, seen from above
    np.testing.assert_allclose(azimuth_turn(ea_deg), turn, atol=1e-15)
    inst_h, inst_p, inst_r = attitude_from_matrix(np.einsum("nij,jk->nik", body_to_world(h, p, r), turn))
    vh, vp, vr = vehicle_attitude({"heading_alignment_deg": ea_deg}, h, inst_p, inst_r)
    np.testing.assert_allclose(wrap_deg(vh - h), 0.0, atol=1e-9)
    np.testing.assert_allclose(vp, p, atol=1e-9)
    np.testing.assert_allclose(vr, r, atol=1e-9)
    yaw = mounted_attitude(ea_deg, h, inst_p, inst_r)[0]
    np.testing.assert_allclose(wrap_deg(yaw - inst_h), 0.0, atol=1e-9)


@pytest.mark.parametrize("coords", ["beam", "ship"])
def test_a_dvl_mounted_at_45_deg_sees_the_true_seafloor(coords: str, tmp_path: Path) -> None:
    # Beam 3 45 deg clockwise from the bow (EA +45): the log holds the vehicle's heading and
    # the instrument's tilts. The import must recover the vehicle's attitude, turn the beams by
    # EA and dead-reckon in the instrument's frame, so every hit of the first segment lies on
    # the synthetic plane (ranges are whole centimetres, attitudes hundredths of a degree).
    from seaspline.frames import beam_directions_world, beam_vectors_body, wrap_deg

    log = synthetic_log(coords, lengths=(150, 150, 150), alignment_deg=45.0)
    (tmp_path / "ea.pd0").write_bytes(log.data)
    import_pd0(tmp_path / "ea.pd0", tmp_path / "dive")
    dive = read_dive(tmp_path / "dive")
    s = dive.samples
    assert [b.azimuth_deg for b in dive.meta.beams] == [315.0, 135.0, 45.0, 225.0]
    got = np.column_stack([s.heading_deg, s.pitch_deg, s.roll_deg])
    np.testing.assert_allclose(wrap_deg(got - log.attitude_deg), 0.0, atol=0.03)
    body = beam_vectors_body([b.azimuth_deg for b in dive.meta.beams], [b.tilt_deg for b in dive.meta.beams])
    dirs = beam_directions_world(s.heading_deg, s.pitch_deg, s.roll_deg, body)
    pos = np.column_stack([s.east_m, s.north_m, s.up_m])
    hits = (pos[:, None, :] + s.ranges_m[:, :, None] * dirs)[s.segment_ids == 0].reshape(-1, 3)
    hits = hits[np.all(np.isfinite(hits), axis=1)]
    miss = hits[:, 2] - (-35.0 + hits[:, :2] @ np.array([0.02, 0.12]))
    # With EA 0 the same log misses by 2.2 cm median and 5.7 cm at most (dead reckoning held
    # through the pings without lock); ignoring EA, by 0.32 m (ship) and 4.1 m (beam).
    assert len(hits) > 200 and np.median(np.abs(miss)) < 0.03 and np.max(np.abs(miss)) < 0.08
    check = import_pd0(tmp_path / "ea.pd0", tmp_path / "again").beam_check
    assert check is not None and check.better() is None
    assert {name for name, _ in check.alternatives} >= {"EA negated", "EA ignored"}


@pytest.mark.parametrize("coords", COORDS)
def test_two_recording_gaps_make_three_dead_reckoned_segments(coords: str, tmp_path: Path) -> None:
    log = synthetic_log(coords)
    (tmp_path / "gaps.pd0").write_bytes(log.data)
    summary = import_pd0(tmp_path / "gaps.pd0", tmp_path / "dive")
    dive = read_dive(tmp_path / "dive")
    s = dive.samples
    assert dive.meta.navigation == "dead_reckoned" and summary.navigation == "dead_reckoned"
    np.testing.assert_allclose(s.t_s, log.t_s, atol=1e-9)
    np.testing.assert_array_equal(s.segment_ids, log.segment)  # the 25 s pause is no gap
    assert summary.segments == 3 and summary.gap_threshold_s == 30.0
    assert [(round(a, 6), round(b, 6)) for a, b in summary.gaps] == [(83.0, 120.0), (252.0, 45.0)]
    assert summary.gap_clock == ("2021-03-04 23:59:53.00", "2021-03-05 00:02:42.00")
    lines = "\n".join(summary.lines())
    assert "navigation segments: 3; recording gaps (time step > 30 s): 2" in lines
    assert "gap at t = 83.00 s (2021-03-04 23:59:53.00) lasting 120.00 s" in lines
    en = np.column_stack([s.east_m, s.north_m])
    # No step spans a gap: the first sample of a segment repeats the last one before it,
    # although the vehicle moved about 60 m and 20 m during the gaps.
    after = np.flatnonzero(np.diff(s.segment_ids)) + 1
    for i in after:
        np.testing.assert_array_equal(en[i], en[i - 1])
    # Each segment against an independent integration of the true motion (the file holds it
    # to 1 mm/s; lost pings hold the segment's last good velocity).
    v = np.where(log.no_lock[:, None], np.nan, log.vehicle_en_m_s)
    np.testing.assert_allclose(en, independent_dead_reckoning(log.t_s, v, log.segment), atol=0.05)
    assert np.hypot(*(en[-1] - en[0])) > 50.0  # it went somewhere


def test_dead_reckoning_of_the_parsed_velocities_is_exact_per_segment(tmp_path: Path) -> None:
    log = synthetic_log("earth")
    (tmp_path / "gaps.pd0").write_bytes(log.data)
    import_pd0(tmp_path / "gaps.pd0", tmp_path / "dive")
    s = read_dive(tmp_path / "dive").samples
    d = read_pd0_file(tmp_path / "gaps.pd0")
    v = -np.asarray(d["bt_velocity_m_s"])[:, :2]
    want = independent_dead_reckoning(s.t_s, v, gaps_by_rule(s.t_s).searchsorted(np.arange(len(s)), "left"))
    np.testing.assert_allclose(np.column_stack([s.east_m, s.north_m]), want, rtol=0, atol=1e-9)


def test_gps_positions_tie_the_segments_but_the_column_records_them(tmp_path: Path) -> None:
    from pyproj import Transformer

    log = synthetic_log("earth", gps=True)
    (tmp_path / "gaps.pd0").write_bytes(log.data)
    summary = import_pd0(tmp_path / "gaps.pd0", tmp_path / "dive")
    dive = read_dive(tmp_path / "dive")
    assert dive.meta.navigation == "absolute" and summary.position_source.startswith("GPS")
    np.testing.assert_array_equal(dive.samples.segment_ids, log.segment)
    assert summary.segments == 3 and "absolute positions tie them into one frame" in "\n".join(
        summary.lines()
    )
    d = read_pd0_file(tmp_path / "gaps.pd0")
    assert dive.meta.crs is not None
    tr = Transformer.from_crs("EPSG:4326", dive.meta.crs, always_xy=True)
    e, n = tr.transform(d["longitude_deg"], d["latitude_deg"])
    np.testing.assert_allclose(dive.samples.east_m, e, atol=1e-6)  # one fix per ensemble
    np.testing.assert_allclose(dive.samples.north_m, n, atol=1e-6)
    after = np.flatnonzero(np.diff(log.segment)) + 1
    assert np.all(np.hypot(np.diff(e)[after - 1], np.diff(n)[after - 1]) > 20.0)  # the gaps moved it


def _with_clock_shifted(raw: bytes, shifts: dict[int, float]) -> bytes:
    """The log with every valid ensemble's clock from ensemble index k on moved by
    ``shifts[k]`` seconds (cumulative), checksums rewritten; damage is left as it was."""
    out = bytearray(raw)
    i, index, total = 0, 0, 0.0
    while i + 6 <= len(out):
        nbytes = int.from_bytes(out[i + 2 : i + 4], "little")
        ndt = out[i + 5]
        if out[i : i + 2] != b"\x7f\x7f" or ndt == 0 or nbytes < 6 + 2 * ndt or i + nbytes + 2 > len(out):
            i += 1
            continue
        if sum(out[i : i + nbytes]) & 0xFFFF != int.from_bytes(out[i + nbytes : i + nbytes + 2], "little"):
            i += 1
            continue
        total += shifts.get(index, 0.0)
        for k in range(ndt):
            off = i + int.from_bytes(out[i + 6 + 2 * k : i + 8 + 2 * k], "little")
            if out[off : off + 2] == b"\x80\x00" and total:
                y, mo, d, h, mi, s, cs = out[off + 4 : off + 11]
                c = dt.datetime(2000 + y, mo, d, h, mi, s, cs * 10_000) + dt.timedelta(seconds=total)
                out[off + 4 : off + 11] = _clock_bytes(c)
        out[i + nbytes : i + nbytes + 2] = (sum(out[i : i + nbytes]) & 0xFFFF).to_bytes(2, "little")
        i += nbytes + 2
        index += 1
    return bytes(out)


def _times_by_clock(rtc: NDArray[np.int64]) -> NDArray[np.float64]:
    """Seconds since the first ensemble, kept where strictly increasing (the importer's rule)."""
    stamps = [
        dt.datetime(int(r[0]), int(r[1]), int(r[2]), int(r[3]), int(r[4]), int(r[5]))
        + dt.timedelta(seconds=int(r[6]) / 100)
        for r in rtc
    ]
    t = np.array([(s - stamps[0]).total_seconds() for s in stamps])
    keep = t > np.maximum.accumulate(np.concatenate([[-np.inf], t[:-1]]))
    return t[keep]


@needs_data
@pytest.mark.parametrize("name", ["RDI_withBT.000", "winriver02_transect.PD0"])
def test_real_logs_segment_by_the_gap_rule(name: str, tmp_path: Path) -> None:
    d = read_pd0_file(PD0 / name)
    t = _times_by_clock(np.asarray(d["rtc"]))
    gaps = gaps_by_rule(t)
    summary = import_pd0(PD0 / name, tmp_path / "dive")
    s = read_dive(tmp_path / "dive").samples
    np.testing.assert_allclose(s.t_s - s.t_s[0], t, atol=1e-9)
    assert summary.segments == len(gaps) + 1 == s.segment_ids[-1] + 1
    np.testing.assert_array_equal(np.flatnonzero(np.diff(s.segment_ids)), gaps)


@needs_data
def test_real_dead_reckoned_log_with_two_gaps_cut_into_it(tmp_path: Path) -> None:
    # The Workhorse log (earth coordinates, dead reckoned) with its clock moved on by 300 s
    # from ensemble 500 and by 100 s more from ensemble 1200: two gaps, three segments.
    raw = (PD0 / "RDI_withBT.000").read_bytes()
    (tmp_path / "gaps.000").write_bytes(_with_clock_shifted(raw, {500: 300.0, 1200: 100.0}))
    summary = import_pd0(tmp_path / "gaps.000", tmp_path / "dive")
    import_pd0(PD0 / "RDI_withBT.000", tmp_path / "plain")
    s = read_dive(tmp_path / "dive").samples
    plain = read_dive(tmp_path / "plain").samples
    assert len(s) == len(plain)
    t = _times_by_clock(np.asarray(read_pd0_file(tmp_path / "gaps.000")["rtc"]))
    gaps = gaps_by_rule(t)
    assert len(gaps) == 2 and summary.segments == 3
    np.testing.assert_array_equal(np.flatnonzero(np.diff(s.segment_ids)), gaps)
    assert [round(b, 2) for _, b in summary.gaps] == [301.5, 101.5]
    en = np.column_stack([s.east_m, s.north_m])
    for i in gaps + 1:
        np.testing.assert_array_equal(en[i], en[i - 1])
    d = read_pd0_file(tmp_path / "gaps.000")
    v = -np.asarray(d["bt_velocity_m_s"])[:, :2]
    seg = np.searchsorted(gaps, np.arange(len(t)), side="left")
    np.testing.assert_allclose(en, independent_dead_reckoning(t, v, seg), rtol=0, atol=1e-9)
    # Without the gaps the same log integrates 1.5 s steps throughout: the tracks agree up to
    # the first gap and differ after it.
    plain_en = np.column_stack([plain.east_m, plain.north_m])
    np.testing.assert_array_equal(en[: gaps[0] + 1], plain_en[: gaps[0] + 1])
    assert np.abs(en[gaps[0] + 1 :] - plain_en[gaps[0] + 1 :]).max() > 0.0


def _two_segment_dive(tmp_path: Path, init: str) -> Dive:
    """A dead-reckoned two-segment dive imported from a synthetic log (150 pings, a 120 s
    gap, 150 pings); with ``init`` "dem" a DEM of the log's seafloor in the first segment's
    frame."""
    from seaspline.io.dem import Dem, write_dem

    log = synthetic_log("earth", lengths=(150, 150), gaps_s=(120.0,))
    (tmp_path / "two.pd0").write_bytes(log.data)
    import_pd0(tmp_path / "two.pd0", tmp_path / "dive")
    if init == "dem":
        east, north = np.arange(-100.0, 301.0, 5.0), np.arange(-150.0, 151.0, 5.0)
        up = -35.0 + 0.02 * east[None, :] + 0.12 * north[:, None]
        write_dem(Dem(east, north, up), tmp_path / "dive" / "dem.tif")
    return read_dive(tmp_path / "dive")


@pytest.mark.parametrize("init", ["online", "dem"])
def test_replay_restarts_the_map_in_each_dead_reckoned_segment(init: str, tmp_path: Path) -> None:
    from seaspline.replay.pipeline import RunConfig, run_dive
    from seaspline.replay.results import command_columns

    dive = _two_segment_dive(tmp_path, init)
    assert dive.meta.navigation == "dead_reckoned"
    seg = dive.samples.segment_ids
    i0 = int(np.flatnonzero(seg == 1)[0])
    # The replay's range sigma comes from the dive's first ping; fixing it makes a replay of
    # the second segment alone start from exactly the settings the full replay restarts with.
    cfg = RunConfig(init=init, cp_per_km=20.0, filter_overrides={"range_sigma_m": 0.05})  # type: ignore[arg-type]
    full = run_dive(dive, cfg)
    assert full.stats["segments"] == 2 and full.stats["reinitialisations"] == 1
    first, second = run_dive(dive.rows(slice(0, i0)), cfg), run_dive(dive.rows(slice(i0, None)), cfg)
    assert second.stats["segments"] == 1 and second.stats["reinitialisations"] == 0
    # The second segment's outputs do not depend on the first segment's samples: bit for bit
    # those of a replay of the second segment alone.
    a = command_columns(full.t_s[i0:], full.records.spline[i0:])
    b = command_columns(second.t_s, second.records.spline)
    for name in a:
        np.testing.assert_array_equal(a[name], b[name], err_msg=name)
    assert (a["valid"] > 0).mean() > 0.5
    for rec in ("predicted_range_m", "dvl_predicted_range_m", "beam_status"):
        np.testing.assert_array_equal(
            np.array(getattr(full.records, rec)[i0:]), np.array(getattr(second.records, rec)), err_msg=rec
        )
    np.testing.assert_array_equal(full.state, second.state)  # the result is the last frame's map
    # Counters are summed over the frames.
    for key in ("used", "skipped", "rejected"):
        assert full.stats[key] == first.stats[key] + second.stats[key]
    assert full.init_time_s == first.init_time_s
    # Tied by absolute positions, the same samples make one map frame: no restart, and the
    # second segment's map (its range predictions) now depends on the first's samples.
    tied = run_dive(
        Dive(dive.path, dataclasses.replace(dive.meta, navigation="absolute"), dive.samples, dive.dem_path),
        cfg,
    )
    assert tied.stats["segments"] == 2 and tied.stats["reinitialisations"] == 0
    assert not np.array_equal(
        np.array(tied.records.surface_predicted_range_m[i0:]),
        np.array(second.records.surface_predicted_range_m),
        equal_nan=True,
    )


def test_replay_keeps_the_last_map_when_the_last_segment_is_too_short_to_initialise(tmp_path: Path) -> None:
    from seaspline.replay.pipeline import RunConfig, run_dive

    dive = _two_segment_dive(tmp_path, "online")
    i0 = int(np.flatnonzero(dive.samples.segment_ids == 1)[0])
    short = dive.rows(slice(0, i0 + 10))  # 10 s of the second segment: no swath of 30 s
    cfg = RunConfig(init="online", cp_per_km=20.0)
    r = run_dive(short, cfg)
    first = run_dive(dive.rows(slice(0, i0)), cfg)
    assert r.stats["reinitialisations"] == 1
    np.testing.assert_array_equal(r.state, first.state)
    assert all(not c.valid for c in r.records.spline[i0:])
