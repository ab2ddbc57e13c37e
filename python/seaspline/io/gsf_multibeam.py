"""GSF (Generic Sensor Format) multibeam logs via gsfpy 2.0.0 (the UKHO's ctypes binding of
Leidos' libgsf), as a :class:`~seaspline.io.multibeam.MultibeamLog`.

Soundings. A GSF swath ping stores each beam's processed sounding: ``depth`` (m, down, from
the waterline), ``across_track`` (m, starboard +) and ``along_track`` (m, forward +) from the
ping's navigated position in the heading-aligned level frame, besides its ``travel_time``
and ``beam_angle``. These soundings are what the sonar's processing ray-traced (with its
calibration, transmit-sector steering and yaw stabilisation, which the GSF does not carry),
so seaspline's rays are the straight chords from the transducer to them. The transducer is at
the processing parameters' ``APPLIED_TRANSDUCER_OFFSET`` forward and starboard and at the
``APPLIED_DRAFT`` depth (their offsets turned by the ping's pitch and roll). A beam whose
``beam_flags`` has bit 0 set (ignored by the processing) has no sounding; a ping with the
``GSF_IGNORE_PING`` flag is skipped.

Independent check. Each beam is also ray-traced from its travel time and angle through the
file's sound-velocity profile: the launch angle from the vertical is ``beam_angle`` plus the
roll at the beam's receive time (ping time + travel time, interpolated in the file's attitude
records; GSF's processing parameters say ``ROLL_COMPENSATED=NO``). On
``em302_ex1811_0059.gsf`` this reproduces the stored depths to 2.2 m median and 17 m p95
(1.1 % of the 1.9-2.3 km depth) and the across-track distances to 22 m p95 (under each beam's
own ``horizontal_error`` for 99.5 % of them): a check that the file's soundings and the
geometry read agree, recorded as ``source.raytrace_check``; it is not the rays.

Latitude and longitude. gsfpy 2.0.0's ``c_gsfSwathBathyPing`` declares ``longitude`` before
``latitude``, while libgsf's ``gsfSwathBathyPing`` (gsf.h, dwcaress/MB-System
``src/gsf/gsf.h`` at 222c617de45409e47007bd8edd141624caf0f47b) has ``latitude`` first, so
gsfpy's ``.longitude`` holds the latitude and ``.latitude`` the longitude. The reader does not
assume which: it decodes the first ping record's own bytes (``gsfDecodeSwathBathymetryPing``
in ``src/gsf/gsf_dec.c`` at 5024685579597a312094dd871c01f21d8cc4594f: after the record's
8-byte size and id, big-endian u32 seconds and nanoseconds, then i32 longitude and i32
latitude in 1e-7 degrees) and compares them with gsfpy's two fields: equal crosswise is
swapped (gsfpy 2.0.0 on the shared file: ``.latitude`` -64.5970738, ``.longitude``
17.8471517; the bytes: longitude -64.5970738, latitude 17.8471517), equal as named is not,
and anything else is refused. ``source.latlon_check`` records the decision, and the track's
bearing against the heading as a second look (a swapped track runs at 90 deg - the bearing).

Damage. Before libgsf sees the file, its records are walked in Python (big-endian u32 size,
u32 id with the checksum flag in bit 31, 4 more bytes of checksum when set; a header record
``GSF-v`` first); the walk stops at the first record whose size or id cannot be a GSF
record's, or that runs past the end of the file, and libgsf reads only the records before
it. A file whose first record is not a GSF header, or with no ping before the damage, is
refused in one line (:class:`~seaspline.errors.MultibeamError`)."""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from seaspline.errors import MultibeamError
from seaspline.io.multibeam import MultibeamLog, Progress, lever_arm_level
from seaspline.io.sensors import SensorNoise

F64 = NDArray[np.float64]
#: GSF record ids (gsf.h).
HEADER, PING, SVP, PROCESSING, SENSOR_PARAMETERS, COMMENT, HISTORY = 1, 2, 3, 4, 5, 6, 7
NAV_ERROR, SUMMARY, SINGLE_BEAM, HV_NAV_ERROR, ATTITUDE = 8, 9, 10, 11, 12
KNOWN_RECORDS = frozenset(range(1, 13))
#: The largest record seaspline reads (a 432-beam EM302 ping is 28 kB).
MAX_RECORD_BYTES = 16 << 20
#: gsfSwathBathyPing.ping_flags: the processing marked the ping to be ignored.
GSF_IGNORE_PING = 0x0001
#: The EM302's class: 0.2 % of range plus 0.5 m, 0.1 deg pointing (nominal, not from the file).
NOISE = SensorNoise(range_m=0.5, range_frac=0.002, angle_deg=0.1)


@dataclass(frozen=True)
class GsfRecord:
    offset: int
    size: int
    record_id: int
    header_bytes: int


@dataclass(frozen=True)
class GsfScan:
    """The records of a GSF file walked in Python (no libgsf)."""

    version: str
    records: tuple[GsfRecord, ...]
    file_bytes: int
    #: Where the walk stopped and why (None: at the end of the file).
    damage: str | None

    def count(self, record_id: int) -> int:
        return sum(r.record_id == record_id for r in self.records)


def scan_records(path: Path) -> GsfScan:
    """Walk the record framing of ``path`` (see the module docstring)."""
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise MultibeamError(f"{path}: cannot read ({exc.strerror})") from None
    records: list[GsfRecord] = []
    off, damage = 0, None
    while off < len(data):
        if off + 8 > len(data):
            damage = f"{len(data) - off} bytes at byte {off} are not a whole record header (truncated?)"
            break
        size, raw_id = struct.unpack_from(">II", data, off)
        rid = raw_id & 0x003FFFFF
        head = 12 if raw_id & 0x80000000 else 8
        if rid not in KNOWN_RECORDS or raw_id & 0x7FC00000 or size > MAX_RECORD_BYTES or size % 4:
            damage = f"the record at byte {off} is not a GSF record (id {raw_id:#x}, {size} bytes)"
            break
        if off + head + size > len(data):
            damage = (
                f"record {len(records) + 1} (id {rid}) at byte {off} claims {size} bytes but the file ends "
                f"{len(data) - off - head} bytes on (truncated?)"
            )
            break
        records.append(GsfRecord(off, size, rid, head))
        off += head + size
    if not records or records[0].record_id != HEADER:
        raise MultibeamError(
            f"{path}: not a GSF file (no header record first{'; ' + damage if damage else ''})"
        )
    first = records[0]
    version = data[first.offset + first.header_bytes : first.offset + first.header_bytes + 12]
    if not version.startswith(b"GSF-v"):
        raise MultibeamError(f"{path}: not a GSF file (header record holds {version!r})")
    return GsfScan(version.rstrip(b"\0").decode("ascii", "replace"), tuple(records), len(data), damage)


def raw_ping_position(path: Path, record: GsfRecord) -> tuple[float, float, float]:
    """(time Unix s, longitude, latitude) of a ping record decoded from its own bytes."""
    with open(path, "rb") as f:
        f.seek(record.offset + record.header_bytes)
        sec, nsec, lon, lat = struct.unpack(">IIii", f.read(16))
    return sec + nsec * 1e-9, lon * 1e-7, lat * 1e-7


def latlon_swapped(field_lat: float, field_lon: float, raw_lat: float, raw_lon: float) -> bool:
    """Whether a binding's ``latitude``/``longitude`` fields hold each other's value, judged
    against the record's own bytes (equal within 1e-7 deg, the GSF resolution); ValueError
    when they match neither way."""
    tol = 1.5e-7
    straight = abs(field_lat - raw_lat) <= tol and abs(field_lon - raw_lon) <= tol
    crossed = abs(field_lat - raw_lon) <= tol and abs(field_lon - raw_lat) <= tol
    if straight and not crossed:
        return False
    if crossed and not straight:
        return True
    if straight and crossed:  # lat == lon: either reading is the same position
        return False
    raise ValueError(
        f"the binding's latitude {field_lat}, longitude {field_lon} match the record's bytes "
        f"(latitude {raw_lat}, longitude {raw_lon}) neither way"
    )


def _parameters(records: Any) -> dict[str, str]:
    pp = records.process_parameters
    out: dict[str, str] = {}
    for i in range(pp.number_parameters):
        text = pp.param[i][: pp.param_size[i]] if pp.param[i] else b""
        key, _, value = text.rstrip(b"\0").decode("ascii", "replace").partition("=")
        out[key.strip()] = value.strip()
    return out


def _numbers(text: str | None, n: int) -> tuple[float, ...] | None:
    """``+06.19,+01.80,+06.86`` as n floats; None where unknown (``UNKNWN``)."""
    if text is None:
        return None
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        return None
    return values if len(values) == n and all(math.isfinite(v) for v in values) else None


def trace_svp(z_svp: F64, c_svp: F64, z0: float, launch_deg: F64, one_way_s: F64) -> tuple[F64, F64]:
    """Depth (m, down) and horizontal distance (m, toward the launch angle's sign) reached by
    rays launched at ``launch_deg`` from the vertical at depth ``z0`` after ``one_way_s``,
    through the profile in layers of constant speed (the mean of each layer's two ends) with
    Snell's law; NaN beyond the profile."""
    zz = np.concatenate([[z0], z_svp[z_svp > z0]])
    cc = np.interp(zz, z_svp, c_svp)
    layer_c = 0.5 * (cc[:-1] + cc[1:])
    dz = np.diff(zz)
    p = np.sin(np.radians(launch_deg)) / cc[0]
    s = np.clip(p[:, None] * layer_c[None, :], -0.999999, 0.999999)
    cos = np.sqrt(1.0 - s * s)
    dt = dz[None, :] / (layer_c[None, :] * cos)
    dx = dz[None, :] * s / cos
    t_end = np.cumsum(dt, axis=1)
    x_end = np.cumsum(dx, axis=1)
    z_end = np.cumsum(dz)
    depth = np.full(len(p), np.nan)
    across = np.full(len(p), np.nan)
    for i in range(len(p)):
        if not np.isfinite(one_way_s[i]):
            continue
        j = int(np.searchsorted(t_end[i], one_way_s[i]))
        if j >= len(dz):
            continue
        t_prev = t_end[i, j - 1] if j else 0.0
        f = (one_way_s[i] - t_prev) / dt[i, j]
        depth[i] = z0 + (z_end[j - 1] if j else 0.0) + f * dz[j]
        across[i] = (x_end[i, j - 1] if j else 0.0) + f * dx[i, j]
    return depth, across


def read_gsf_multibeam(
    path: str | Path, max_pings: int | None = None, progress: Progress | None = None
) -> MultibeamLog:
    """Read a GSF file's swath pings (the first ``max_pings``) as a multibeam log."""
    p = Path(path)
    scan = scan_records(p)
    n_pings_file = scan.count(PING)
    if n_pings_file == 0:
        raise MultibeamError(
            f"{p}: no swath bathymetry ping" + (f" before the damage ({scan.damage})" if scan.damage else "")
        )
    try:
        from gsfpy import open_gsf
    except Exception as exc:  # gsfpy loads libgsf with ctypes at import
        raise MultibeamError(f"{p}: gsfpy cannot be loaded ({exc})") from None

    want = n_pings_file if max_pings is None else min(max_pings, n_pings_file)
    pings: list[dict[str, Any]] = []
    attitude: list[tuple[float, float, float, float, float]] = []
    params: dict[str, str] = {}
    svp: tuple[F64, F64] | None = None
    ignored = 0
    try:
        with open_gsf(p) as g:
            # gsfOpen reads the header; the rest are read one by one, none past the damage.
            for _ in scan.records[1:]:
                did, rec = g.read()
                rid = int(did.recordID)
                if rid == PING:
                    ping = rec.mb_ping
                    if ping.ping_flags & GSF_IGNORE_PING:
                        ignored += 1
                    else:
                        pings.append(_ping(ping))
                    if progress is not None:
                        progress("reading pings", 0.9 * (len(pings) + ignored) / want)
                    if len(pings) + ignored >= want:
                        break
                elif rid == ATTITUDE:
                    a = rec.attitude
                    m = int(a.num_measurements)
                    # Rows as tuples (a record holds one measurement on the shared file: 73695 of
                    # them; a numpy stack per record was 40 % of the read).
                    times, pitch, roll = a.attitude_time, a.pitch, a.roll
                    heave, heading = a.heave, a.heading
                    attitude.extend(
                        (times[i].tv_sec + times[i].tv_nsec * 1e-9, pitch[i], roll[i], heave[i], heading[i])
                        for i in range(m)
                    )
                elif rid == PROCESSING and not params:
                    params = _parameters(rec)
                elif rid == SVP and svp is None:
                    v = rec.svp
                    k = int(v.number_points)
                    svp = (np.array(v.depth[:k], dtype=float), np.array(v.sound_speed[:k], dtype=float))
    except MultibeamError:
        raise
    except Exception as exc:  # gsfpy.GsfException: libgsf's error code and text
        raise MultibeamError(
            f"{p}: libgsf cannot read it after {len(pings)} pings ({type(exc).__name__}: {exc})"
        ) from None
    if not pings:
        raise MultibeamError(f"{p}: every swath ping is flagged to be ignored ({ignored})")
    return _log(p, scan, pings, attitude, params, svp, ignored)


def _ping(ping: Any) -> dict[str, Any]:
    n = int(ping.number_beams)

    def arr(name: str) -> F64:
        ptr = getattr(ping, name)
        return np.array(ptr[:n], dtype=float) if ptr and n > 0 else np.full(max(n, 0), np.nan)

    flags = (
        np.array(ping.beam_flags[:n], dtype=np.int64) if ping.beam_flags and n > 0 else np.zeros(n, np.int64)
    )
    return {
        "t": ping.ping_time.tv_sec + ping.ping_time.tv_nsec * 1e-9,
        # As gsfpy names them; which holds the latitude is decided against the bytes.
        "field_latitude": float(ping.latitude),
        "field_longitude": float(ping.longitude),
        "heading": float(ping.heading),
        "pitch": float(ping.pitch),
        "roll": float(ping.roll),
        "heave": float(ping.heave),
        "depth": arr("depth"),
        "across": arr("across_track"),
        "along": arr("along_track"),
        "travel_time": arr("travel_time"),
        "beam_angle": arr("beam_angle"),
        "vertical_error": arr("vertical_error"),
        "horizontal_error": arr("horizontal_error"),
        "flags": flags,
    }


def _log(
    p: Path,
    scan: GsfScan,
    pings: list[dict[str, Any]],
    attitude: list[tuple[float, float, float, float, float]],
    params: dict[str, str],
    svp: tuple[F64, F64] | None,
    ignored: int,
) -> MultibeamLog:
    first_ping = next(r for r in scan.records if r.record_id == PING)
    t_raw, raw_lon, raw_lat = raw_ping_position(p, first_ping)
    try:
        swapped = latlon_swapped(pings[0]["field_latitude"], pings[0]["field_longitude"], raw_lat, raw_lon)
    except ValueError as exc:
        raise MultibeamError(f"{p}: first ping's position: {exc}") from None
    lat_key, lon_key = (
        ("field_longitude", "field_latitude") if swapped else ("field_latitude", "field_longitude")
    )
    lat = np.array([q[lat_key] for q in pings])
    lon = np.array([q[lon_key] for q in pings])
    if not (np.all(np.abs(lat) <= 90.0) and np.all(np.abs(lon) <= 180.0)):
        raise MultibeamError(f"{p}: a ping's position is off the globe (latitude {lat.min()}..{lat.max()})")
    n, k = len(pings), max(len(q["depth"]) for q in pings)
    sound = np.full((n, k, 3), np.nan)
    for i, q in enumerate(pings):
        m = len(q["depth"])
        good = (q["flags"] & 1) == 0
        good &= np.isfinite(q["depth"]) & (q["depth"] != 0)
        sound[i, :m][good] = np.column_stack([q["along"], q["across"], q["depth"]])[good]
    heading = np.array([q["heading"] for q in pings])
    pitch = np.array([q["pitch"] for q in pings])
    roll = np.array([q["roll"] for q in pings])
    offset = _numbers(params.get("APPLIED_TRANSDUCER_OFFSET"), 3) or (0.0, 0.0, 0.0)
    draft = _numbers(params.get("APPLIED_DRAFT"), 1)
    lever = (offset[0], offset[1], draft[0] if draft else offset[2])
    origin_level = lever_arm_level(pitch, roll, lever)
    t = np.array([q["t"] for q in pings])
    att = np.array(attitude, dtype=float).reshape(-1, 5)
    check = _raytrace_check(pings, att, svp, lever[2])
    track = _track_check(lat, lon, heading)
    source: dict[str, Any] = {
        "format": "GSF",
        "gsf_version": scan.version,
        "reader": "seaspline.io.gsf_multibeam (gsfpy 2.0.0 / libgsf 3.08)",
        "soundings": "the file's depth, across_track, along_track (its processing's ray trace); "
        "rays are chords",
        "sound_speed": (
            f"the file's SVP ({len(svp[0])} points, {svp[1][0]:.1f} m/s at the surface)"
            if svp
            else "none in the file"
        ),
        "transducer_offset_m": list(lever),
        "transducer_offset_from": "APPLIED_TRANSDUCER_OFFSET forward, starboard; APPLIED_DRAFT down",
        "latlon_check": {
            "gsfpy_fields_swapped": swapped,
            "first_ping_bytes": {"latitude_deg": raw_lat, "longitude_deg": raw_lon, "t_unix_s": t_raw},
            **track,
        },
        "raytrace_check": check,
        "pings_ignored": ignored,
        "damage": scan.damage,
    }
    lines = [
        f"GSF {scan.version}: {scan.count(PING)} swath pings, {scan.count(ATTITUDE)} attitude records, "
        f"{scan.count(SVP)} sound-velocity profiles in {scan.file_bytes} bytes",
        f"pings read: {n} (ignored by the processing: {ignored}); "
        f"soundings: {int(np.isfinite(sound[..., 2]).sum())} of {sum(len(q['depth']) for q in pings)} "
        "beams (flagged beams have none)",
        "latitude/longitude: gsfpy's fields are "
        + ("swapped (its .longitude holds the latitude)" if swapped else "as named")
        + f", decided against the first ping's bytes (lat {raw_lat:.7f}, lon {raw_lon:.7f}); "
        f"track bearing {track['track_bearing_deg']:.1f} deg vs mean heading "
        f"{track['mean_heading_deg']:.1f} deg",
    ]
    if check.get("beams"):
        lines.append(
            f"ray-trace check (travel time and beam angle + roll at receive through the SVP): depth error "
            f"median {check['depth_abs_median_m']:.2f} m, p95 {check['depth_abs_p95_m']:.2f} m "
            f"({check['depth_rel_p95_percent']:.2f} % of depth) over {check['beams']} beams"
        )
    if scan.damage:
        lines.append(f"damaged: {scan.damage}; the records before it were read")
    return MultibeamLog(
        t_unix_s=t,
        lat_deg=lat,
        lon_deg=lon,
        heading_deg=heading,
        pitch_deg=pitch,
        roll_deg=roll,
        origin_level_m=origin_level,
        soundings_level_m=sound,
        lever_arm_body_m=lever,
        mount_rpy_deg=(0.0, 0.0, 0.0),
        noise=NOISE,
        source=source,
        lines=lines,
    )


def _track_check(lat: F64, lon: F64, heading: F64) -> dict[str, Any]:
    """The bearing of the track from its first to its last ping (deg, true, on a sphere) and
    the median heading: a second look at the latitude/longitude order (a ship makes way
    roughly along its heading)."""
    if len(lat) < 2:
        return {"track_bearing_deg": math.nan, "mean_heading_deg": float(np.median(heading))}
    p1, p2 = np.radians(lat[0]), np.radians(lat[-1])
    dl = np.radians(lon[-1] - lon[0])
    bearing = math.degrees(
        math.atan2(
            math.sin(dl) * math.cos(p2),
            math.cos(p1) * math.sin(p2) - math.sin(p1) * math.cos(p2) * math.cos(dl),
        )
    )
    h = np.radians(heading)
    mean_heading = math.degrees(math.atan2(float(np.mean(np.sin(h))), float(np.mean(np.cos(h)))))
    return {"track_bearing_deg": bearing % 360.0, "mean_heading_deg": mean_heading % 360.0}


def _raytrace_check(
    pings: list[dict[str, Any]], att: F64, svp: tuple[F64, F64] | None, z0: float
) -> dict[str, Any]:
    """The file's depths and across-track distances against a ray trace of travel time and
    beam angle (module docstring), at most 20 pings spread over the read ones."""
    if svp is None or len(att) < 2:
        return {"beams": 0, "why": "no sound-velocity profile or attitude records"}
    z_svp, c_svp = svp
    order = np.argsort(att[:, 0])
    t_att, roll_att = att[order, 0], att[order, 2]
    errs_z: list[F64] = []
    errs_x: list[F64] = []
    depths: list[F64] = []
    within: list[NDArray[np.bool_]] = []
    for q in pings[:: max(1, len(pings) // 20)]:
        good = ((q["flags"] & 1) == 0) & np.isfinite(q["travel_time"]) & np.isfinite(q["beam_angle"])
        if not good.any():
            continue
        tt, ba = q["travel_time"][good], q["beam_angle"][good]
        launch = ba + np.interp(q["t"] + tt, t_att, roll_att)
        z, x = trace_svp(z_svp, c_svp, z0, launch, tt / 2.0)
        errs_z.append(z - q["depth"][good])
        errs_x.append(-x - q["across"][good])  # beam_angle is positive to port
        depths.append(q["depth"][good])
        within.append(np.abs(-x - q["across"][good]) <= q["horizontal_error"][good])
    if not errs_z:
        return {"beams": 0, "why": "no beam with a travel time"}
    ez, ex, dep = np.concatenate(errs_z), np.concatenate(errs_x), np.concatenate(depths)
    ok = np.isfinite(ez) & np.isfinite(ex)
    ez, ex, dep = ez[ok], ex[ok], dep[ok]
    return {
        "beams": int(ok.sum()),
        "launch_angle": "beam_angle + roll at ping time + travel time (attitude records)",
        "transducer_depth_m": z0,
        "depth_abs_median_m": float(np.median(np.abs(ez))),
        "depth_abs_p95_m": float(np.percentile(np.abs(ez), 95)),
        "depth_rel_p95_percent": float(np.percentile(np.abs(ez) / dep, 95) * 100.0),
        "across_abs_p95_m": float(np.percentile(np.abs(ex), 95)),
        "across_within_horizontal_error_fraction": float(np.concatenate(within)[ok].mean()),
    }
