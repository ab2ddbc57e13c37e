"""Teledyne RDI PD0: the reader on real logs, corrupted copies, and the import.

Reference values come from ../shared/data/README.md, which describes the files as read by
dolfyn's RDI reader (lkilcher/dolfyn, the same example data): ensemble counts, time spans,
attitude and bottom-track ranges, GGA block count and position. Our reader finds one
ensemble more in the WinRiver file (831: numbers 2663-3493, consecutive, every checksum
valid) than the README's 830, and correspondingly 782 rather than 781 with four beams."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from seaspline.errors import Pd0Error
from seaspline.io.dive import read_dive
from seaspline.io.pd0 import import_pd0, read_pd0_file

DATA = Path(os.environ.get("SEASPLINE_DATA", Path(__file__).resolve().parents[2].parent / "shared" / "data"))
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
    assert np.median(np.diff(d["rtc"][:, 5] + 60 * d["rtc"][:, 4]) % 60) == pytest.approx(1.0, abs=1.0)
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
    assert [b.azimuth_deg for b in dive.meta.beams] == [90.0, 270.0, 0.0, 180.0]


@needs_data
def test_dead_reckoning_import_and_replay(tmp_path: Path) -> None:
    from seaspline.io.results import write_result
    from seaspline.replay.pipeline import RunConfig, run_dive

    summary = import_pd0(PD0 / "RDI_withBT.000", tmp_path / "wh")
    assert summary.position_source.startswith("dead reckoning")
    dive = read_dive(tmp_path / "wh")
    m = write_result(tmp_path / "res", dive, run_dive(dive, RunConfig(init="online", cp_per_km=50.0)))
    for peer in ("spline", "dvl_local", "flat"):
        assert m["prediction"][peer]["n"] > 1000
    assert m["smoothness"]["spline"]["p95_change_5s_deg"] < m["smoothness"]["dvl"]["p95_change_5s_deg"]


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
    sa, ca = np.sin(np.radians(angle)), np.cos(np.radians(angle))
    i2b = np.array([[sa, 0, ca], [-sa, 0, ca], [0, -sa, ca], [0, sa, ca]])
    beam = bottom_inst @ i2b.T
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
