"""``seaspline import multibeam``: a multibeam log (XTF with R2Sonic BTH0, GSF, Kongsberg .all)
written as a dive folder whose ``samples.csv`` holds the vessel's pose at each ping (its DVL
columns all NaN) and whose sensor store (:mod:`seaspline.io.sensors`) holds the pings as ray
sets.

The readers (:mod:`seaspline.io.xtf_multibeam`, :mod:`seaspline.io.gsf_multibeam`,
:mod:`seaspline.io.kongsberg_all`) give a :class:`MultibeamLog`: per ping the navigated
point's latitude and longitude, the vessel's attitude, and the transducer and its soundings in
the *level vessel frame* (forward along the heading, starboard, down; levelled; metres from the
navigated point, which sits at the sea surface, ``up_m`` 0). This module places them in the world:

- the CRS is a local transverse Mercator centred on the log's median position
  (``+proj=tmerc``, scale 1 on its meridian; dive.json ``crs``), so that distances and
  bearings over a swath kilometres wide are those on the ground (UTM's scale error, up to
  4e-4, is a metre over a 2.7 km swath, and its grid convergence, half a degree 1.6 deg of
  longitude off its central meridian at 18 N, turns a swath's edge by 20 m);
- headings become grid headings: the true heading plus the grid bearing of true north at the
  ping (computed numerically from the projection; below 1e-3 deg near the centre);
- each sounding s and the transducer o become world ENU by that heading; the ray is the
  straight chord: direction = unit(s - o), range = |s - o| (docs/formats.md "Sensor store").
"""

from __future__ import annotations

import hashlib
import math
import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from seaspline.errors import DiveFormatError, MultibeamError, SensorFormatError
from seaspline.frames import body_to_world
from seaspline.io.atomic import atomic_dir
from seaspline.io.dive import DiveMeta, Noise, Samples, write_dive
from seaspline.io.output_folder import check_output_folder
from seaspline.io.sensors import SensorData, SensorMeta, SensorNoise, add_sensor_entries, write_sensor

F64 = NDArray[np.float64]
#: The sensor id an import writes.
SENSOR_ID = "mb0"
Progress = Callable[[str, float], None]


@dataclass
class MultibeamLog:
    """What a reader gives: n pings of up to k beams (see the module docstring for the frame)."""

    #: Ping times, Unix seconds (UTC).
    t_unix_s: F64
    #: The navigated point per ping, degrees (WGS 84).
    lat_deg: F64
    lon_deg: F64
    #: The vessel's true heading, pitch (bow up +), roll (starboard down +) at the ping, deg.
    heading_deg: F64
    pitch_deg: F64
    roll_deg: F64
    #: The transducer (n, 3) in the level vessel frame, m.
    origin_level_m: F64
    #: The soundings (n, k, 3) in the level vessel frame, m; NaN where a beam has none.
    soundings_level_m: F64
    lever_arm_body_m: tuple[float, float, float]
    mount_rpy_deg: tuple[float, float, float]
    noise: SensorNoise
    #: Provenance for dive.json ``sensors[0].source`` (format, reader, sound speed, checks).
    source: dict[str, Any]
    #: Summary lines the import prints (what was read and skipped).
    lines: list[str] = field(default_factory=list)

    def __len__(self) -> int:
        return len(self.t_unix_s)


@dataclass
class MultibeamSummary:
    """What an import wrote."""

    pings: int
    beams_max: int
    soundings: int
    crs: str
    seconds: float
    reader_lines: list[str]

    def lines(self) -> list[str]:
        rate = self.pings / self.seconds if self.seconds > 0 else math.inf
        return [
            *self.reader_lines,
            f"pings written: {self.pings} (up to {self.beams_max} beams; {self.soundings} soundings)",
            f"CRS: {self.crs}",
            f"import time: {self.seconds:.1f} s ({rate:.0f} pings/s)",
        ]


def sha256_of(path: str | os.PathLike[str]) -> str:
    """The SHA-256 (hex) of a file, read in 1 MiB blocks."""
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        while block := f.read(1 << 20):
            digest.update(block)
    return digest.hexdigest()


def local_crs(lat_deg: F64, lon_deg: F64) -> str:
    """A transverse Mercator centred on the median position (rounded to 1e-4 deg)."""
    lat0 = round(float(np.median(lat_deg)), 4)
    lon0 = round(float(np.median(lon_deg)), 4)
    return f"+proj=tmerc +lat_0={lat0} +lon_0={lon0} +k=1 +x_0=0 +y_0=0 +datum=WGS84 +units=m +no_defs"


def project(crs: str, lat_deg: F64, lon_deg: F64) -> tuple[F64, F64, F64]:
    """East, north (m) and the grid bearing of true north (deg, clockwise from grid north) of
    each position in ``crs``: the bearing from a point 1e-5 deg north of it."""
    from pyproj import Transformer

    tr = Transformer.from_crs("EPSG:4326", crs, always_xy=True)
    e, n = tr.transform(lon_deg, lat_deg)
    e1, n1 = tr.transform(lon_deg, np.asarray(lat_deg) + 1e-5)
    conv = np.degrees(np.arctan2(np.asarray(e1) - e, np.asarray(n1) - n))
    return np.asarray(e, dtype=float), np.asarray(n, dtype=float), np.asarray(conv, dtype=float)


def lever_arm_level(pitch_deg: F64, roll_deg: F64, lever_arm_body_m: tuple[float, float, float]) -> F64:
    """A body-frame lever arm (forward, starboard, down; m) in the level vessel frame of each
    ping (n, 3): turned by the ping's pitch and roll (n,), deg."""
    n = len(pitch_deg)
    rot = body_to_world(np.zeros(n), pitch_deg, roll_deg)  # heading 0: ENU = starboard, forward, up
    arm = np.einsum("nij,j->ni", rot, np.asarray(lever_arm_body_m, dtype=float))
    return np.column_stack([arm[:, 1], arm[:, 0], -arm[:, 2]])


def level_to_world(heading_grid_deg: F64, v_level: F64) -> F64:
    """Level-vessel-frame vectors (n, ..., 3) turned to ENU by the grid heading (n,)."""
    rot = body_to_world(heading_grid_deg, np.zeros_like(heading_grid_deg), np.zeros_like(heading_grid_deg))
    if v_level.ndim == 2:
        return np.asarray(np.einsum("nij,nj->ni", rot, v_level))
    return np.asarray(np.einsum("nij,nkj->nki", rot, v_level))


def rays(log: MultibeamLog, crs: str) -> tuple[SensorData, F64, F64, F64]:
    """The log's pings as ray sets in ``crs`` (with the ping times as given, Unix s), and the
    navigated east, north (m) and grid heading (deg) per ping."""
    east, north, conv = project(crs, log.lat_deg, log.lon_deg)
    heading = np.mod(log.heading_deg + conv, 360.0)
    nav = np.column_stack([east, north, np.zeros_like(east)])
    origin = nav + level_to_world(heading, log.origin_level_m)
    points = nav[:, None, :] + level_to_world(heading, log.soundings_level_m)
    chord = points - origin[:, None, :]
    ranges = np.linalg.norm(chord, axis=-1)
    ok = np.isfinite(ranges) & (ranges > 0)
    ranges = np.where(ok, ranges, np.nan)
    with np.errstate(invalid="ignore", divide="ignore"):
        directions = np.where(ok[..., None], chord / ranges[..., None], np.nan)
    # Unit to rounding (|d| - 1 ~ 1e-16, well inside the store's 1e-6).
    data = SensorData(SENSOR_ID, log.t_unix_s, origin, directions, ranges, log.noise.sigma_m(ranges))
    return data, east, north, heading


def write_multibeam_dive(
    log: MultibeamLog,
    source_path: Path,
    out: str | os.PathLike[str],
    progress: Progress | None = None,
) -> tuple[str, SensorData]:
    """Write the dive folder ``out`` (atomically, replaced whole) from a read log; returns the
    CRS and the rays as written (times relative to the first ping)."""
    if len(log) == 0:
        raise MultibeamError(f"{source_path}: no bathymetry ping with a sounding")
    crs = local_crs(log.lat_deg, log.lon_deg)
    data, east, north, heading = rays(log, crs)
    # A reader hands over what it could not rule out; anything the store would refuse is the
    # input's fault and named as such (not the temporary file being written).
    bad = ~(np.isfinite(east) & np.isfinite(north) & np.isfinite(heading) & np.isfinite(log.t_unix_s))
    bad |= ~np.isfinite(data.origin_m).all(axis=1)
    if bad.any():
        i = int(np.argmax(bad))
        raise MultibeamError(
            f"{source_path}: ping {i} cannot be placed (latitude {log.lat_deg[i]}, longitude "
            f"{log.lon_deg[i]}, heading {log.heading_deg[i]} deg give east {east[i]}, north {north[i]})"
        )
    t0 = float(log.t_unix_s[0])
    t = log.t_unix_s - t0
    data = SensorData(SENSOR_ID, t, data.origin_m, data.directions, data.ranges_m, data.sigma_m)
    n = len(t)
    samples = Samples(
        t_s=t,
        east_m=east,
        north_m=north,
        up_m=np.zeros(n),
        heading_deg=heading,
        pitch_deg=np.asarray(log.pitch_deg, dtype=float),
        roll_deg=np.asarray(log.roll_deg, dtype=float),
        ranges_m=np.full((n, 4), np.nan),
    )
    sensor = SensorMeta(
        SENSOR_ID,
        "multibeam",
        f"sensors/{SENSOR_ID}.npz",
        log.lever_arm_body_m,
        log.mount_rpy_deg,
        log.noise,
        {**log.source, "file": source_path.name, "sha256": sha256_of(source_path), "t0_unix_s": t0},
    )
    dt = np.diff(t)
    meta = DiveMeta(
        site=source_path.stem,
        rate_hz=float(1.0 / np.median(dt)) if len(dt) and np.median(dt) > 0 else None,
        crs=crs,
        noise=Noise(position_m=1.0, attitude_deg=0.05),
        navigation="absolute",
        extra={
            "source": {
                "format": log.source.get("format"),
                "file": source_path.name,
                "t0_unix_s": t0,
                "note": "samples.csv is the vessel's pose at each ping (the navigated point at the sea "
                "surface, grid heading); its DVL range columns are empty; the pings are in sensors",
            }
        },
    )
    add_sensor_entries(meta.extra, [sensor])
    if progress is not None:
        progress("writing", 0.95)
    try:
        with atomic_dir(out) as tmp:
            write_dive(tmp, meta, samples)
            write_sensor(tmp, sensor, data)
    except (SensorFormatError, DiveFormatError) as exc:
        raise MultibeamError(f"{source_path}: its pings do not make a valid dive ({exc})") from None
    return crs, data


def import_multibeam(
    path: str | os.PathLike[str],
    out: str | os.PathLike[str],
    max_pings: int | None = None,
    sound_speed_m_s: float | None = None,
    overwrite: bool = False,
    progress: Progress | None = None,
) -> MultibeamSummary:
    """Import an XTF (R2Sonic BTH0), GSF or Kongsberg .all multibeam log as the dive folder ``out`` (the
    format from the file's first bytes; an existing dive only with ``overwrite``)."""
    p = Path(path)
    if max_pings is not None and max_pings < 1:
        raise MultibeamError(f"--max-pings must be >= 1, got {max_pings}")
    if sound_speed_m_s is not None and not (1300.0 <= sound_speed_m_s <= 1700.0):
        raise MultibeamError(
            f"--sound-speed must be a sound speed in water, 1300-1700 m/s, got {sound_speed_m_s}"
        )
    check_output_folder(out, "dive", (p,), overwrite)
    kind = sniff(p)
    started = time.perf_counter()
    if kind == "xtf":
        from seaspline.io.xtf_multibeam import read_xtf_multibeam

        log = read_xtf_multibeam(p, max_pings=max_pings, sound_speed_m_s=sound_speed_m_s, progress=progress)
    else:
        if sound_speed_m_s is not None:
            name = "GSF" if kind == "gsf" else ".all"
            raise MultibeamError(
                f"{p}: --sound-speed applies to XTF (two-way times); a {name}'s soundings are the "
                "file's own, ray-traced by its processing"
            )
        if kind == "gsf":
            from seaspline.io.gsf_multibeam import read_gsf_multibeam

            log = read_gsf_multibeam(p, max_pings=max_pings, progress=progress)
        else:
            from seaspline.io.kongsberg_all import read_all_multibeam

            log = read_all_multibeam(p, max_pings=max_pings, progress=progress)
    crs, data = write_multibeam_dive(log, p, out, progress)
    seconds = time.perf_counter() - started
    return MultibeamSummary(
        pings=len(data),
        beams_max=int(data.ranges_m.shape[1]),
        soundings=int(np.isfinite(data.ranges_m).sum()),
        crs=crs,
        seconds=seconds,
        reader_lines=log.lines,
    )


def sniff(path: Path) -> str:
    """``xtf``, ``gsf`` or ``all`` from the first bytes of ``path`` (XTF: byte 0 is 123; GSF: a
    header record, id 1, whose text starts ``GSF-v``; Kongsberg .all: a datagram, its u32 length
    then STX 0x02 and a type byte)."""
    try:
        with open(path, "rb") as f:
            head = f.read(32)
    except IsADirectoryError:
        raise MultibeamError(f"{path}: a folder, not a multibeam log") from None
    except OSError as exc:
        raise MultibeamError(f"{path}: cannot read ({exc.strerror})") from None
    if len(head) >= 1 and head[0] == 123:
        return "xtf"
    if len(head) >= 13 and head[4:8] == b"\x00\x00\x00\x01" and head[8:13] == b"GSF-v":
        return "gsf"
    from seaspline.io.kongsberg_all import looks_like_all

    if looks_like_all(head):
        return "all"
    raise MultibeamError(
        f"{path}: not a multibeam log seaspline reads ({len(head)} bytes start {head[:8]!r}); "
        "XTF (first byte 123), GSF (a 'GSF-v' header record) and Kongsberg .all (a datagram: length, "
        "STX 0x02, type) are"
    )
