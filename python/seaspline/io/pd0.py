"""Teledyne RDI PD0 logs: read (the parser is in the Rust core, fuzzed) and import as a
dive folder.

Beam geometry (RDI "ADCP Coordinate Transformation", P/N 951-6079, instrument coordinates X
starboard, Y forward, Z up for a down-looking head): RDI's instrument-to-beam matrix gives each
beam's velocity, positive toward the transducer, as b1 = a X + b Z, b2 = -a X + b Z,
b3 = -a Y + b Z, b4 = a Y + b Z (a, b the sine and cosine of the beam angle). Each row is the
unit vector from the bottom back to the transducer, so the beams point the other way: beam 3
forward (+Y, which RDI's heading refers to), beam 4 aft, beam 1 to port (-X) and beam 2 to
starboard (+X). Both real logs in ``shared/data/pd0`` agree (docs/decisions/22-pd0-import.md).
Each beam is tilted by the beam angle from the instrument axis.

Heading alignment (the fixed leader's EA, Workhorse manual: "corrects for physical misalignment
between Beam 3 and the heading reference ... used as a new zero reference for heading output";
its example mounts beam 3 45 deg clockwise from the ship's centreline as EA +45): beam 3 is EA
clockwise from the vehicle's forward, so every beam's azimuth gains EA and the reported heading
is the vehicle's. The internal tilt sensors measure the instrument's pitch and roll; the
instrument's yaw is heading + EA when level (under tilt
:func:`seaspline.frames.mounted_attitude` solves for it), and :func:`vehicle_attitude` turns
the tilts into the vehicle's. With EA 0 (both real logs here)
nothing changes.
RDI bottom-track range is reported along the instrument axis, so the slant range along the
beam is range / cos(beam angle).

Recording gaps and navigation segments are those of :mod:`seaspline.io.dead_reckoning` (the
``segment`` column of ``samples.csv``, 0-based), which also integrates the velocity. GPS
positions are absolute, so with GGA the segments share one frame and the column only records
where the recording stopped."""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from seaspline._core import Pd0Stream, read_pd0
from seaspline.errors import Pd0Error
from seaspline.frames import body_to_world, mounted_attitude
from seaspline.io.atomic import atomic_dir
from seaspline.io.beam_check import GeometryCheck, check_beam_geometry
from seaspline.io.dead_reckoning import gap_threshold_s, integrate_velocity, navigation_segments
from seaspline.io.dive import Beam, DiveMeta, Navigation, Noise, Samples, write_dive
from seaspline.io.output_folder import check_output_folder

F64 = NDArray[np.float64]


#: A PD0 file whose first 4 MiB hold no whole ensemble is rejected unread (an ensemble is under 64 KiB).
HEAD_BYTES = 4 << 20


def read_pd0_file(path: str | os.PathLike[str]) -> dict[str, Any]:
    """Parse a PD0 file (see ``seaspline._core.read_pd0`` for the fields)."""
    p = Path(path)
    try:
        with open(p, "rb") as f:
            head = f.read(HEAD_BYTES)
            if len(head) == HEAD_BYTES and len(Pd0Stream().feed(head)["number"]) == 0:
                # Garbage (or not PD0): rejected without reading the whole file.
                size = os.fstat(f.fileno()).st_size
                raise Pd0Error(f"{p}: no valid PD0 ensemble in the first {HEAD_BYTES} bytes ({size} bytes)")
            data = head + f.read()
    except OSError as exc:
        raise Pd0Error(f"{p}: cannot read ({exc.strerror})") from None
    d = read_pd0(data)
    if len(d["number"]) == 0:
        raise Pd0Error(f"{p}: no valid PD0 ensemble found ({len(data)} bytes)")
    return d


def heading_alignment_deg(fixed: dict[str, Any]) -> float:
    """The fixed leader's EA, deg (0 where the parser gave none)."""
    ea = float(fixed.get("heading_alignment_deg", 0.0))
    if not math.isfinite(ea):
        raise Pd0Error(f"the fixed leader's heading alignment is not a number ({ea})")
    return ea


def janus_beams(fixed: dict[str, Any] | None) -> tuple[Beam, ...]:
    """The four RDI beams in the vehicle's body frame of docs/formats.md: with EA 0, beam 1
    port, 2 starboard, 3 forward, 4 aft (the module docstring derives it from RDI's matrix);
    each turned clockwise by the heading alignment EA."""
    if fixed is None:
        raise Pd0Error("no fixed leader: the beam angle is unknown")
    angle = float(fixed["beam_angle_deg"])
    if not math.isfinite(angle):
        raise Pd0Error("the fixed leader does not give the beam angle")
    if fixed["upward"]:
        raise Pd0Error("up-looking ADCP: seaspline needs a down-looking (bottom-tracking) DVL")
    ea = heading_alignment_deg(fixed)
    return tuple(Beam(float((az + ea) % 360.0), angle) for az in (270.0, 90.0, 0.0, 180.0))


def vehicle_attitude(
    fixed: dict[str, Any], heading_deg: F64, pitch_deg: F64, roll_deg: F64
) -> tuple[F64, F64, F64]:
    """The vehicle's heading, pitch and roll (n,), deg, from an RDI ensemble's (the vehicle's
    heading, kept as logged; the instrument's own pitch and roll), by
    :func:`seaspline.frames.mounted_attitude` with EA. Returned as given when EA is 0."""
    h = np.asarray(heading_deg, dtype=float)
    _, pitch, roll = mounted_attitude(heading_alignment_deg(fixed), h, pitch_deg, roll_deg)
    return h, pitch, roll


@dataclass
class ImportSummary:
    """What an import found and skipped."""

    ensembles: int
    samples: int
    dropped_time: int
    bad_checksum: int
    truncated: int
    garbage_bytes: int
    with_bottom_lock: int
    gps_fixes: int
    position_source: str
    crs: str | None
    #: Navigation segments (continuous stretches between recording gaps).
    segments: int
    #: Recording gaps above this time step, s.
    gap_threshold_s: float
    #: Each gap as (start, duration): ``t_s`` of its last sample before the gap and the time
    #: step, s.
    gaps: tuple[tuple[float, float], ...]
    #: Wall-clock start of each gap (the ensemble clock, ``YYYY-MM-DD hh:mm:ss.ss``).
    gap_clock: tuple[str, ...]
    #: ``absolute`` (GPS) or ``dead_reckoned``, as written to dive.json ``navigation``.
    navigation: Navigation
    #: The fixed leader's EA (beam 3 clockwise from the bow) and EB (heading bias), deg.
    heading_alignment_deg: float = 0.0
    heading_bias_deg: float = 0.0
    #: The beam geometry checked against the log's own bottom hits (None: too little lock).
    beam_check: GeometryCheck | None = None

    def lines(self) -> list[str]:
        out = [
            f"ensembles read: {self.ensembles} (bad checksum {self.bad_checksum}, "
            f"truncated {self.truncated}, garbage bytes {self.garbage_bytes})",
            f"samples written: {self.samples} (dropped {self.dropped_time} with non-increasing time)",
            f"with bottom lock on >= 3 beams: {self.with_bottom_lock}",
            f"GPS fixes: {self.gps_fixes}; position from {self.position_source}"
            + (f" ({self.crs})" if self.crs else ""),
        ]
        tie = (
            "absolute positions tie them into one frame"
            if self.navigation == "absolute"
            else "dead reckoning restarts in each at the previous segment's last position"
        )
        out.append(
            f"navigation segments: {self.segments}; recording gaps (time step > "
            f"{self.gap_threshold_s:g} s): {len(self.gaps)}" + (f"; {tie}" if self.gaps else "")
        )
        for (start, duration), clock in zip(self.gaps, self.gap_clock, strict=True):
            out.append(f"  gap at t = {start:.2f} s ({clock}) lasting {duration:.2f} s")
        mount = (
            "beams and attitude turned to the vehicle's axes"
            if self.heading_alignment_deg
            else "beam 3 along the bow"
        )
        out.append(
            f"heading alignment (EA): {self.heading_alignment_deg:+.2f} deg ({mount}); "
            f"heading bias (EB): {self.heading_bias_deg:+.2f} deg "
            "(not applied: the logged heading is used as it is)"
        )
        out.append(
            self.beam_check.line()
            if self.beam_check is not None
            else "beam geometry check: too few stretches with bottom lock to check"
        )
        return out


def _times(rtc: NDArray[np.int64]) -> F64:
    import datetime as dt

    def stamp(r: NDArray[np.int64]) -> dt.datetime:
        y, mo, d, h, mi, s = (int(v) for v in r[:6])
        return dt.datetime(y, mo, d, h, mi, s)

    base = stamp(rtc[0])
    out = np.empty(len(rtc))
    for i, r in enumerate(rtc):
        try:
            t = stamp(r)
        except ValueError:
            out[i] = np.nan
            continue
        out[i] = (t - base).total_seconds() + r[6] / 100.0
    return out


#: Instrument axes (X starboard, Y forward = beam 3, Z up, down-looking head) in the body frame
#: [forward, starboard, down]; with it ``body_to_world`` equals RDI's instrument-to-earth
#: rotation H P R (tests/test_pd0.py).
INSTRUMENT_TO_BODY = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])


def rdi_beam_to_instrument(v_beam: F64, beam_angle_deg: float, convex: bool = True) -> F64:
    """Instrument-frame velocities (n, 3) from 4-beam velocities (n, 4) with RDI's matrix
    (X = c a (b1 - b2), Y = c a (b4 - b3), Z = b (b1 + b2 + b3 + b4), a = 1 / (2 sin theta),
    b = 1 / (4 cos theta)). With one beam missing, RDI's 3-beam solution: the missing beam is
    the value that makes the error velocity d (b1 + b2 - b3 - b4) zero. Two or more missing: NaN."""
    t = math.radians(beam_angle_deg)
    a, b, c = 1.0 / (2.0 * math.sin(t)), 1.0 / (4.0 * math.cos(t)), 1.0 if convex else -1.0
    v = np.array(v_beam, dtype=float)
    missing = ~np.isfinite(v)
    one = missing.sum(axis=1) == 1
    # Error velocity zero: b1 + b2 = b3 + b4.
    sign = np.array([1.0, 1.0, -1.0, -1.0])
    for i in np.where(one)[0]:
        k = int(np.where(missing[i])[0][0])
        others = np.nansum(sign * np.nan_to_num(v[i]))
        v[i, k] = -others / sign[k]
    m = np.array([[c * a, -c * a, 0.0, 0.0], [0.0, 0.0, -c * a, c * a], [b, b, b, b]])
    return np.asarray(v @ m.T)


def bottom_track_velocity_en(
    d: dict[str, Any], keep: NDArray[np.bool_] | slice, fixed: dict[str, Any]
) -> F64:
    """The vehicle's velocity over the ground, east/north (n, 2), m/s, from the bottom-track
    velocity (the bottom's velocity relative to the DVL, hence the sign) of the ensembles
    ``keep`` selects, in whichever coordinate system the DVL reports it; NaN without lock."""
    coords = fixed["coordinate_system"]
    v = np.asarray(d["bt_velocity_m_s"])[keep]
    heading = np.asarray(d["heading_deg"])[keep]
    if coords == "earth":
        return np.asarray(-v[:, :2])
    if coords == "ship":
        # Ship frame: X starboard, Y forward, levelled; rotate by heading.
        h = np.radians(heading)
        x, y = -v[:, 0], -v[:, 1]
        return np.column_stack([x * np.cos(h) + y * np.sin(h), -x * np.sin(h) + y * np.cos(h)])
    if coords in ("instrument", "beam"):
        inst = (
            v[:, :3]
            if coords == "instrument"
            else rdi_beam_to_instrument(v, float(fixed["beam_angle_deg"]), bool(fixed["convex"]))
        )
        # The instrument's own attitude (its yaw: the vehicle's heading + EA when level).
        pitch, roll = np.asarray(d["pitch_deg"])[keep], np.asarray(d["roll_deg"])[keep]
        yaw = mounted_attitude(heading_alignment_deg(fixed), heading, pitch, roll)[0]
        rot = body_to_world(yaw, pitch, roll)
        return np.asarray(-np.einsum("nij,jk,nk->ni", rot, INSTRUMENT_TO_BODY, inst)[:, :2])
    raise Pd0Error(f"dead reckoning: unknown bottom-track coordinate system {coords!r}")


def _dead_reckoning(
    d: dict[str, Any],
    keep: NDArray[np.bool_],
    t: F64,
    fixed: dict[str, Any],
    segment: NDArray[np.int64] | None = None,
) -> F64:
    """East/north (n, 2), m, by integrating the vehicle velocity
    (:func:`bottom_track_velocity_en`) over the sample times ``t`` (s) within each navigation
    segment (``segment`` (n,), default :func:`navigation_segments` of ``t``). Sample i moves
    by its velocity times t[i] - t[i-1]; the first sample of a segment does not move (the
    previous segment's last position), and ensembles without bottom lock hold the segment's
    last good velocity (zero before the first)."""
    seg = navigation_segments(t) if segment is None else np.asarray(segment)
    return integrate_velocity(bottom_track_velocity_en(d, keep, fixed), t, seg)


def vertical_altitude_m(bt_range_m: F64, heading_deg: F64, pitch_deg: F64, roll_deg: F64) -> F64:
    """Altitude (n,), m: the mean bottom-track range (along the instrument axis) times the
    vertical component of that axis (for the flat-plane peer); NaN without a range."""
    dirs = np.einsum("nij,j->ni", body_to_world(heading_deg, pitch_deg, roll_deg), [0.0, 0.0, 1.0])
    bt = np.asarray(bt_range_m, dtype=float)
    count = np.isfinite(bt).sum(axis=1)
    mean_bt = np.where(count > 0, np.nansum(bt, axis=1) / np.maximum(count, 1), np.nan)
    return np.asarray(mean_bt * np.abs(dirs[:, 2]))


def rtc_unix_s(rtc: NDArray[np.int64]) -> F64:
    """The ensembles' real-time clocks (n, 7: year .. hundredths) as Unix seconds (n,),
    taken as UTC (PD0 carries no zone); NaN for a clock that is not a date."""
    import datetime as dt

    out = np.full(len(rtc), np.nan)
    for i, r in enumerate(np.asarray(rtc)):
        try:
            y, mo, d, h, mi, sec = (int(v) for v in r[:6])
            stamp = dt.datetime(y, mo, d, h, mi, sec, tzinfo=dt.UTC)
        except ValueError:
            continue
        out[i] = stamp.timestamp() + float(r[6]) / 100.0
    return out


def _clock(rtc: NDArray[np.int64]) -> str:
    y, mo, d, h, mi, s, cs = (int(v) for v in rtc[:7])
    return f"{y:04d}-{mo:02d}-{d:02d} {h:02d}:{mi:02d}:{s:02d}.{cs:02d}"


def import_pd0(
    path: str | os.PathLike[str], out: str | os.PathLike[str], overwrite: bool = False
) -> ImportSummary:
    """Write the dive folder ``out`` (atomically: replaced whole, nothing left on an error;
    an existing dive only with ``overwrite``, a live recording never)
    from a PD0 log: position from GPS (lat/lon -> UTM with pyproj) when present (dive.json
    ``navigation`` ``absolute``), else dead reckoning from bottom-track velocity, restarted in
    each navigation segment (``dead_reckoned``; see the module docstring for the gap rule);
    elevation from the transducer depth (0 at the surface); one sample per ensemble, with its
    ``segment``."""
    check_output_folder(out, "dive", (path,), overwrite)
    d = read_pd0_file(path)
    beams = janus_beams(d["fixed"])
    t_all = _times(np.asarray(d["rtc"]))
    # Keep strictly increasing times (RDI clocks can repeat after a reset).
    keep = np.zeros(len(t_all), dtype=bool)
    last = -np.inf
    for i, t in enumerate(t_all):
        if np.isfinite(t) and t > last:
            keep[i] = True
            last = t
    t = t_all[keep]
    segment = navigation_segments(t)
    ranges = np.asarray(d["bt_range_m"])[keep] / math.cos(math.radians(beams[0].tilt_deg))
    gga = np.asarray(d["gga_valid"])[keep]
    crs: str | None = None
    if gga.sum() >= max(2, 0.5 * len(t)):
        from pyproj import Transformer

        from seaspline.io.dem import utm_crs_for

        lat, lon = np.asarray(d["latitude_deg"])[keep], np.asarray(d["longitude_deg"])[keep]
        crs = utm_crs_for(float(np.nanmean(lon)), float(np.nanmean(lat)))
        tr = Transformer.from_crs("EPSG:4326", crs, always_xy=True)
        e, n = tr.transform(lon[gga], lat[gga])
        east, north = np.interp(t, t[gga], e), np.interp(t, t[gga], n)
        source = "GPS (GGA), linearly interpolated between fixes"
        navigation: Navigation = "absolute"
    else:
        coords = d["fixed"]["coordinate_system"] if d["fixed"] else "unknown"
        en = _dead_reckoning(d, keep, t, d["fixed"], segment)
        east, north = en[:, 0], en[:, 1]
        source = f"dead reckoning of bottom-track velocity ({coords} coordinates)"
        navigation = "dead_reckoned"
    heading, pitch, roll = vehicle_attitude(
        d["fixed"],
        np.asarray(d["heading_deg"])[keep],
        np.asarray(d["pitch_deg"])[keep],
        np.asarray(d["roll_deg"])[keep],
    )
    samples = Samples(
        t_s=t,
        east_m=np.asarray(east, dtype=float),
        north_m=np.asarray(north, dtype=float),
        up_m=-np.asarray(d["depth_m"])[keep],
        heading_deg=heading,
        pitch_deg=pitch,
        roll_deg=roll,
        ranges_m=ranges,
        segment=segment,
    )
    samples.altitude_m = vertical_altitude_m(
        np.asarray(d["bt_range_m"])[keep], samples.heading_deg, samples.pitch_deg, samples.roll_deg
    )
    check = _check_beams(samples, beams, heading_alignment_deg(d["fixed"]))
    dt = np.diff(t)
    meta = DiveMeta(
        site=Path(path).stem,
        beams=beams,
        offset_body_m=(0.0, 0.0, 0.0),
        rate_hz=float(1.0 / np.median(dt)) if len(dt) else None,
        crs=crs,
        noise=Noise(dvl_range_frac=0.01, dvl_range_m=0.02, position_m=1.0, attitude_deg=0.5),
        navigation=navigation,
        extra={
            "source": {
                "format": "RDI PD0",
                "file": Path(path).name,
                "firmware": d["fixed"]["firmware"] if d["fixed"] else None,
                "frequency_khz": d["fixed"]["frequency_khz"] if d["fixed"] else None,
                "heading_alignment_deg": heading_alignment_deg(d["fixed"]),
                "beam_check": check.as_json() if check is not None else None,
            }
        },
    )
    with atomic_dir(out) as tmp:  # replaced whole: never a new dive.json beside old samples
        write_dive(tmp, meta, samples)
    gap_at = np.flatnonzero(np.diff(segment) > 0)  # last sample before each gap
    rtc_kept = np.asarray(d["rtc"])[keep]
    return ImportSummary(
        ensembles=len(t_all),
        samples=len(t),
        dropped_time=int((~keep).sum()),
        bad_checksum=int(d["bad_checksum"]),
        truncated=int(d["truncated"]),
        garbage_bytes=int(d["garbage_bytes"]),
        with_bottom_lock=int((np.isfinite(ranges).sum(axis=1) >= 3).sum()),
        gps_fixes=int(gga.sum()),
        position_source=source,
        crs=crs,
        segments=int(segment[-1]) + 1,
        gap_threshold_s=gap_threshold_s(t),
        gaps=tuple((float(t[i]), float(t[i + 1] - t[i])) for i in gap_at),
        gap_clock=tuple(_clock(rtc_kept[i]) for i in gap_at),
        navigation=navigation,
        heading_alignment_deg=heading_alignment_deg(d["fixed"]),
        heading_bias_deg=float(d["fixed"].get("heading_bias_deg", 0.0)),
        beam_check=check,
    )


def _check_beams(samples: Samples, beams: tuple[Beam, ...], ea_deg: float) -> GeometryCheck | None:
    """:func:`seaspline.io.beam_check.check_beam_geometry` of the imported beams against
    either Janus pair mirrored and, with a heading alignment, EA negated and EA ignored (those
    two turn the beams only, with the attitude as imported: a check, not a re-import)."""
    az = [b.azimuth_deg for b in beams]
    alternatives = {
        "beams 1/2 mirrored": [az[1], az[0], az[2], az[3]],
        "beams 3/4 mirrored": [az[0], az[1], az[3], az[2]],
    }
    if ea_deg != 0.0:
        alternatives["EA negated"] = [(a - 2.0 * ea_deg) % 360.0 for a in az]
        alternatives["EA ignored"] = [(a - ea_deg) % 360.0 for a in az]
    return check_beam_geometry(samples, az, [b.tilt_deg for b in beams], alternatives)
