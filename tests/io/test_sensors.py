"""The sensor store (dive.json ``sensors`` + ``sensors/<id>.npz``): exact round trip, lazy
reading, every bad array and entry refused naming the file and the value, and a dive folder
of the format before sensors reading as it did."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from seaspline.errors import SensorFormatError
from seaspline.io.dive import DiveMeta, Samples, read_dive, write_dive
from seaspline.io.sensors import (
    RaySet,
    SensorData,
    SensorMeta,
    SensorNoise,
    add_sensor_entries,
    pad_pings,
    read_sensors,
    write_sensor,
)


def _pings(n: int = 6, seed: int = 0) -> list[RaySet]:
    """Ray sets of varying beam counts (3 .. 3 + n - 1) with a missing sounding."""
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        k = 3 + i
        d = rng.normal(size=(k, 3))
        d[:, 2] = -np.abs(d[:, 2]) - 1.0
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        r = rng.uniform(5, 50, k)
        r[0] = np.nan if i == 2 else r[0]
        out.append(RaySet(0.1 * i, rng.normal(size=3) * 100, d, r, SensorNoise().sigma_m(r), "mb0"))
    return out


def _dive_with_sensor(tmp_path: Path, data: SensorData | None = None) -> tuple[Path, SensorMeta, SensorData]:
    n = 6
    t = np.arange(n, dtype=float) * 0.1
    samples = Samples(t, t, t, t, t, t, t, np.full((n, 4), np.nan))
    meta = DiveMeta(site="unit", crs="EPSG:32610")
    sm = SensorMeta(
        "mb0",
        "multibeam",
        "sensors/mb0.npz",
        (0.5, 0.1, 1.2),
        (0.1, -0.2, 0.3),
        SensorNoise(0.02, 0.001, 0.2),
        {"file": "x.xtf", "sha256": "00", "sound_speed_m_s": 1500.0},
    )
    add_sensor_entries(meta.extra, [sm])
    folder = write_dive(tmp_path / "d", meta, samples)
    data = data if data is not None else pad_pings(_pings(n))
    write_sensor(folder, sm, data)
    return folder, sm, data


def test_round_trip_is_exact_and_lazy(tmp_path: Path) -> None:
    folder, sm, data = _dive_with_sensor(tmp_path)
    dive = read_dive(folder)
    (sensor,) = dive.sensors
    assert sensor.meta == sm and sensor.meta.source["sound_speed_m_s"] == 1500.0
    assert sensor._data is None  # not read until asked for
    got = sensor.data
    for name in ("t_s", "origin_m", "directions", "ranges_m", "sigma_m"):
        np.testing.assert_array_equal(getattr(got, name), getattr(data, name))
    # Per ping: the rays with a sounding, in order; points are origin + range x direction.
    pings = _pings()
    p2 = got.ping(2)
    assert len(p2.ranges_m) == len(pings[2].ranges_m) - 1 and p2.sensor_id == "mb0"
    np.testing.assert_array_equal(
        p2.points_m(), (pings[2].origin_m + pings[2].ranges_m[:, None] * pings[2].directions)[1:]
    )
    assert [len(p.ranges_m) for p in got] == [3, 4, 4, 6, 7, 8]
    assert read_sensors(folder)[0].meta == sm


def test_sigma_is_the_three_terms_in_quadrature() -> None:
    noise = SensorNoise(range_m=0.03, range_frac=0.002, angle_deg=0.5)
    r = np.array([10.0, 100.0, np.nan])
    want = np.sqrt(0.03**2 + (0.002 * r) ** 2 + (r * np.radians(0.5)) ** 2)
    np.testing.assert_allclose(noise.sigma_m(r), want, rtol=0, atol=1e-15)
    assert np.isnan(noise.sigma_m(r)[2])


def _broken(data: SensorData, **change: np.ndarray) -> SensorData:
    fields = {k: getattr(data, k).copy() for k in ("t_s", "origin_m", "directions", "ranges_m", "sigma_m")}
    fields.update(change)
    return SensorData(data.sensor_id, **fields)


@pytest.mark.parametrize(
    ("what", "message"),
    [
        ("nan_origin", r"mb0\.npz: origin_m\[3, 1\] is nan; an origin must be finite"),
        ("non_unit", r"mb0\.npz: directions\[1, 2\] has length 1\.01.*must be a unit vector"),
        ("shape", r"mb0\.npz: sigma_m has shape \(6, 7\), expected \(6, 8\) for 6 pings of 8 rays"),
        ("negative_range", r"mb0\.npz: ranges_m\[0, 1\] is -2\.0; a range must be > 0"),
        ("zero_sigma", r"mb0\.npz: sigma_m\[4, 0\] is 0\.0; a ray's sigma must be > 0"),
        ("time_back", r"mb0\.npz: t_s\[3\] = 0\.1 is before t_s\[2\]"),
    ],
)
def test_bad_arrays_are_refused_naming_the_file_and_value(tmp_path: Path, what: str, message: str) -> None:
    good = pad_pings(_pings())
    if what == "nan_origin":
        o = good.origin_m.copy()
        o[3, 1] = np.nan
        bad = _broken(good, origin_m=o)
    elif what == "non_unit":
        d = good.directions.copy()
        d[1, 2] *= 1.01
        bad = _broken(good, directions=d)
    elif what == "shape":
        bad = _broken(good, sigma_m=good.sigma_m[:, :7])
    elif what == "negative_range":
        r = good.ranges_m.copy()
        r[0, 1] = -2.0
        bad = _broken(good, ranges_m=r)
    elif what == "zero_sigma":
        s = good.sigma_m.copy()
        s[4, 0] = 0.0
        bad = _broken(good, sigma_m=s)
    else:
        t = good.t_s.copy()
        t[3] = 0.1
        bad = _broken(good, t_s=t)
    # The writer refuses it ...
    with pytest.raises(SensorFormatError, match=message):
        _dive_with_sensor(tmp_path, bad)
    # ... and so does the reader of a file written around the writer.
    folder, _, _ = _dive_with_sensor(tmp_path / "ok")
    arrays = {k: getattr(bad, k) for k in ("t_s", "origin_m", "directions", "ranges_m", "sigma_m")}
    np.savez(folder / "sensors" / "mb0.npz", format=np.array("seaspline-sensor/1"), **arrays)
    with pytest.raises(SensorFormatError, match=message):
        _ = read_dive(folder).sensors[0].data


def test_damaged_or_missing_sensor_files_and_bad_entries(tmp_path: Path) -> None:
    folder, _, _ = _dive_with_sensor(tmp_path)
    npz = folder / "sensors" / "mb0.npz"
    blob = npz.read_bytes()
    npz.write_bytes(blob[: len(blob) // 2])
    with pytest.raises(SensorFormatError, match=r"mb0\.npz: not a readable \.npz"):
        _ = read_dive(folder).sensors[0].data
    npz.unlink()
    with pytest.raises(SensorFormatError, match=r"mb0\.npz: missing \(dive\.json sensors lists it\)"):
        _ = read_dive(folder).sensors[0].data
    raw = json.loads((folder / "dive.json").read_text())
    for entry, message in [
        ({"id": "a/b", "kind": "multibeam"}, r"sensors\[0\]\.id must match"),
        ({"id": "mb1", "kind": "sidescan"}, r"sensors\[0\]\.kind must be one of multibeam, got 'sidescan'"),
        ({"id": "mb1", "kind": "multibeam", "file": "../x.npz"}, r"sensors\[0\]\.file must be a path inside"),
        (
            {"id": "mb1", "kind": "multibeam", "lever_arm_body_m": [0, 1]},
            r"sensors\[0\]\.lever_arm_body_m must be a list of 3",
        ),
        (
            {"id": "mb1", "kind": "multibeam", "noise": {"range_m": -1}},
            r"sensors\[0\]\.noise\.range_m must be >= 0, got -1",
        ),
        (
            {"id": "mb1", "kind": "multibeam", "noise": {"rnage_m": 1}},
            r"sensors\[0\]\.noise has unknown keys \['rnage_m'\]",
        ),
    ]:
        raw["sensors"] = [entry]
        (folder / "dive.json").write_text(json.dumps(raw))
        with pytest.raises(SensorFormatError, match=r"dive\.json: " + message):
            _ = read_dive(folder).sensors
    raw["sensors"] = [{"id": "mb1", "kind": "multibeam"}, {"id": "mb1", "kind": "multibeam", "file": "b.npz"}]
    (folder / "dive.json").write_text(json.dumps(raw))
    with pytest.raises(SensorFormatError, match="id 'mb1' appears twice"):
        _ = read_dive(folder).sensors


#: A dive folder of the format before sensors (docs/formats.md's example, 2026-12-25).
OLD_DIVE_JSON = """{
  "format": "seaspline-dive/1",
  "site": "soquel-4",
  "crs": "EPSG:32610",
  "rate_hz": 5.0,
  "dvl": {
    "beams": [
      {"azimuth_deg": 45.0, "tilt_deg": 30.0},
      {"azimuth_deg": 135.0, "tilt_deg": 30.0},
      {"azimuth_deg": 225.0, "tilt_deg": 30.0},
      {"azimuth_deg": 315.0, "tilt_deg": 30.0}
    ],
    "offset_body_m": [0.0, 0.0, 0.3]
  },
  "noise": {"dvl_range_frac": 0.005, "dvl_range_m": 0.02, "position_m": 0.5, "attitude_deg": 0.1},
  "site_box_m": [0.0, 0.0, 250.0, 250.0],
  "operator": "kept"
}
"""
OLD_SAMPLES = (
    "t_s,east_m,north_m,up_m,heading_deg,pitch_deg,roll_deg,range1_m,range2_m,range3_m,range4_m,"
    "altitude_m,pilot_heading_deg,pilot_tilt_deg\n"
    """0.0,70.21,80.33,-67.92,296.6,0.41,-1.02,3.48,3.36,3.47,3.61,2.98,296.5,81.2
0.2,70.25,80.33,-67.93,296.3,0.38,-1.00,3.51,,3.44,3.60,2.98,296.3,81.2
"""
)


def test_an_old_dive_folder_without_sensors_reads_unchanged(tmp_path: Path) -> None:
    old = tmp_path / "old"
    old.mkdir()
    (old / "dive.json").write_text(OLD_DIVE_JSON)
    (old / "samples.csv").write_text(OLD_SAMPLES)
    dive = read_dive(old)
    assert dive.sensors == [] and read_sensors(old) == []
    assert dive.meta.extra == {"operator": "kept"}  # no sensors key appears
    assert dive.meta.offset_body_m == (0.0, 0.0, 0.3) and dive.meta.site_box_m == (0.0, 0.0, 250.0, 250.0)
    np.testing.assert_array_equal(
        dive.samples.ranges_m, [[3.48, 3.36, 3.47, 3.61], [3.51, np.nan, 3.44, 3.60]]
    )
    # Written back and read again: the same settings and the same samples digest.
    again = read_dive(write_dive(tmp_path / "again", dive.meta, dive.samples))
    assert json.loads((tmp_path / "again" / "dive.json").read_text()) == json.loads(OLD_DIVE_JSON)
    assert again.samples.sha256() == dive.samples.sha256() and again.sensors == []
    # A dive with sensors keeps them through the same round trip.
    folder, sm, _ = _dive_with_sensor(tmp_path)
    d = read_dive(folder)
    kept = read_dive(write_dive(tmp_path / "kept", d.meta, d.samples))
    assert [s.meta for s in kept.sensors] == [sm]
