"""XTF multibeam logs with R2Sonic BTH0 bathymetry (XTF packet type 65, ``QINSy R2Sonic
bathy``), as a :class:`~seaspline.io.multibeam.MultibeamLog`.

Container. The XTF file header (1024 bytes, ``FileFormat`` 123, at most 6 channels) and the
packets after it are walked here (each: little-endian u16 magic 0xFACE, u8 type, u8
subchannel, u16 channels, 2 x u16 reserved, u32 ``NumBytesThisRecord``), and pyxtf's ctypes
structures (pyxtf 1.5: ``XTFFileHeader``, ``XTFPosRawNavigation``, ``XTFAttitudeData``,
``XTFPingHeader``) decode the packets' fields. Not pyxtf's own reader: ``xtf_read_gen`` seeks
to ``packet start + NumBytesThisRecord`` without a check, so a packet whose size reads 0 loops
forever, and it unpickles a ``.pyxtf_idx`` file beside the input when there is one. The walk
stops at the first packet without the magic number, shorter than its header or running past
the end of the file, and the packets before it are used.

Navigation (type 107, ``XTFPosRawNavigation``): ``RawYcoordinate`` latitude and
``RawXcoordinate`` longitude (degrees); its time field ``Microsecond`` counts tenths of
milliseconds (on the shared QINSy file 9080 at second 15 is 15.908 s, the attitude's 908 ms
and the ping header's ``NavFixMilliseconds``). Attitude (type 3): pitch, roll, heave, heading
(deg) at Year..Millisecond. Both are interpolated linearly to each ping (the heading
unwrapped); times are UTC.

BTH0 (type 65: a 256-byte ``XTFPingHeader``, then R2Sonic's big-endian packet). The layout
is R2Sonic's "BATHY DATA FORMAT 0" as declared in CIDCO-dev/MBES-lib
``src/datagrams/xtf/vendors/QuinsyR2Sonic.hpp`` (commit
e5bb2bfd2249a6979f1ece7fb8efd2aca05e5910) and decoded in its ``XtfParser.cpp``
``processQuinsyR2SonicBathy`` (commit 041e6221ae435fd1aded0e4bf655345703aefebb), the same as
pktrigg/pysbd ``r2sonicdecode.py`` (commit 92f75e8c04283f8dbced5832d2ae79dd5079fe79): u32
``BTH0``, u32 packet size, u32 data stream id, then sections, each u16 name and u16 size
(whole section, a multiple of 4):

- ``H0`` (116 bytes): model[12], serial[12], u32 seconds + u32 nanoseconds (Unix), u32 ping
  number, f32 ping period, f32 sound speed (m/s, at the transducer), ..., f32 RxMountTilt
  (rad), u32, u16, u16 points (beams);
- ``R0``: f32 scale, u16 range[points]: two-way travel time = range x scale (s);
- ``A0`` (equi-angle): f32 first, f32 last (rad), equally spaced; or ``A2``: f32 first, f32
  scale, 6 x f32, u16 step[points]: angle[n] = first + scale x (step[0] + ... + step[n])
  (inclusive, as MBES-lib and R2Sonic's comment have it; step[0] is 0 on the shared file),
  radians from the array's centreline, port (first) negative;
- ``I1`` intensity, ``G0``/``G1`` gates, ``Q0`` quality: skipped (not needed for rays).

Rays. Range r = c t / 2 with c the ping's H0 sound speed (``--sound-speed`` replaces it; the
file has no sound-velocity profile, so the ray is straight). A beam at across-track angle a
points (0, sin a, cos a) in the sonar frame (forward, starboard, down), which is mounted
RxMountTilt about the forward axis (roll) and turned by the vessel's pitch and roll at the
ping time. The file states no lever arms (its header offsets are 0): the transducer is at
the navigated point. Zero travel times are beams without a sounding."""

from __future__ import annotations

import datetime as dt
import math
import struct
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from seaspline.errors import MultibeamError
from seaspline.frames import body_to_world
from seaspline.io.multibeam import MultibeamLog, Progress
from seaspline.io.sensors import SensorNoise

F64 = NDArray[np.float64]
MAGIC = 0xFACE
HEADER_BYTES = 1024
PACKET_START = struct.Struct("<HBBHHHI")
NAVIGATION, ATTITUDE, R2SONIC_BATHY = 107, 3, 65
PING_HEADER_BYTES = 256
#: A ping time further than this outside the navigation records' span is a damaged one, s.
MAX_OUTSIDE_NAV_S = 60.0
#: ENU -> NED (its own inverse): NED is the body's axes (forward, starboard, down) at rest.
ENU_TO_NED = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
#: R2Sonic 2026 class: 1.25 cm range resolution, 0.1 % of range, 0.1 deg pointing (nominal).
NOISE = SensorNoise(range_m=0.02, range_frac=0.001, angle_deg=0.1)


@dataclass(frozen=True)
class Bth0:
    """One decoded BTH0 packet."""

    t_unix_s: float
    ping_number: int
    sound_speed_m_s: float
    mount_tilt_rad: float
    two_way_s: F64
    angle_rad: F64


def _sections(b: bytes) -> dict[bytes, tuple[int, int]]:
    """``{name: (offset, size)}`` of the sections after the 12-byte BTH0 header."""
    out: dict[bytes, tuple[int, int]] = {}
    j = 12
    while j + 4 <= len(b):
        name, size = struct.unpack_from(">2sH", b, j)
        if size == 0:
            break
        if size < 4 or j + size > len(b):
            raise ValueError(f"section {name!r} at byte {j} claims {size} bytes of {len(b) - j}")
        out.setdefault(name, (j, size))
        j += size
    return out


def decode_bth0(b: bytes) -> Bth0:
    """An R2Sonic BTH0 packet (the module docstring's layout); ValueError when it is not one."""
    if len(b) < 12 or b[:4] != b"BTH0":
        raise ValueError(f"no BTH0 packet (starts {b[:4]!r})")
    (size,) = struct.unpack_from(">I", b, 4)
    if size > len(b):
        raise ValueError(f"BTH0 claims {size} bytes, the packet holds {len(b)}")
    sec = _sections(b[:size])
    if b"H0" not in sec or sec[b"H0"][1] < 116:
        raise ValueError("no H0 header section")
    h = sec[b"H0"][0]
    t_s, t_ns, ping_number = struct.unpack_from(">3I", b, h + 28)
    sound_speed = struct.unpack_from(">f", b, h + 44)[0]
    mount_tilt = struct.unpack_from(">f", b, h + 104)[0]
    (points,) = struct.unpack_from(">H", b, h + 114)
    if points == 0:
        raise ValueError("H0 says 0 points")
    if b"R0" not in sec:
        raise ValueError("no R0 range section")
    r, r_size = sec[b"R0"]
    if r_size < 8 + 2 * points:
        raise ValueError(f"R0 holds {r_size} bytes for {points} points")
    r_scale = struct.unpack_from(">f", b, r + 4)[0]
    two_way = np.frombuffer(b, ">u2", points, r + 8).astype(float) * r_scale
    if b"A2" in sec:
        a, a_size = sec[b"A2"]
        if a_size < 36 + 2 * points:
            raise ValueError(f"A2 holds {a_size} bytes for {points} points")
        first, a_scale = struct.unpack_from(">2f", b, a + 4)
        steps = np.frombuffer(b, ">u2", points, a + 36).astype(np.int64)
        angle = first + a_scale * np.cumsum(steps).astype(float)
    elif b"A0" in sec:
        a, _ = sec[b"A0"]
        first, last = struct.unpack_from(">2f", b, a + 4)
        angle = np.linspace(first, last, points) if points > 1 else np.array([first])
    else:
        raise ValueError("no A0 or A2 angle section")
    values = (sound_speed, mount_tilt, r_scale, angle[0], angle[-1])
    if not all(math.isfinite(v) for v in values) or not 1300.0 <= sound_speed <= 1700.0:
        raise ValueError(f"H0 sound speed {sound_speed} m/s or a scale is not a number it can be")
    if np.any(np.abs(angle) > math.pi / 2):
        raise ValueError(f"beam angles {math.degrees(angle.min()):.1f}..{math.degrees(angle.max()):.1f} deg")
    return Bth0(t_s + t_ns * 1e-9, ping_number, float(sound_speed), float(mount_tilt), two_way, angle)


def _unix(year: int, month: int, day: int, hour: int, minute: int, second: int, frac_s: float) -> float:
    try:
        return dt.datetime(year, month, day, hour, minute, second, tzinfo=dt.UTC).timestamp() + frac_s
    except ValueError:
        return math.nan


@dataclass
class XtfPackets:
    """What the container walk found."""

    nav: F64  # (m, 3) t, lat, lon
    att: F64  # (m, 5) t, pitch, roll, heave, heading
    pings: list[Bth0]
    bad_pings: int
    packets: dict[int, int]
    damage: str | None
    header: dict[str, Any]


def walk(path: Path, max_pings: int | None = None, progress: Progress | None = None) -> XtfPackets:
    """Walk an XTF file's packets (module docstring), decoding navigation, attitude and BTH0."""
    from pyxtf import xtf_ctypes as xc

    try:
        data = path.read_bytes()
    except OSError as exc:
        raise MultibeamError(f"{path}: cannot read ({exc.strerror})") from None
    if len(data) < HEADER_BYTES:
        raise MultibeamError(f"{path}: {len(data)} bytes, shorter than an XTF file header ({HEADER_BYTES})")
    fh = xc.XTFFileHeader.from_buffer_copy(data[:HEADER_BYTES])
    if fh.FileFormat != 123:
        raise MultibeamError(f"{path}: not an XTF file (FileFormat {fh.FileFormat}, expected 123)")
    channels = int(fh.channel_count())
    if channels > 6:
        raise MultibeamError(f"{path}: {channels} channels; seaspline reads XTF files of at most 6")
    header = {
        "recording_program": bytes(fh.RecordingProgramName).rstrip(b"\0").decode("ascii", "replace"),
        "sonar_type": int(fh.SonarType),
        "bathymetry_channels": int(fh.NumberOfBathymetryChannels),
        "nav_offset_m": [float(fh.NavOffsetX), float(fh.NavOffsetY), float(fh.NavOffsetZ)],
        "mru_offset_m": [float(fh.MRUOffsetX), float(fh.MRUOffsetY), float(fh.MRUOffsetZ)],
    }
    nav: list[tuple[float, float, float]] = []
    att: list[tuple[float, float, float, float, float]] = []
    pings: list[Bth0] = []
    packets: dict[int, int] = {}
    bad, damage, off, done = 0, None, HEADER_BYTES, False
    while off < len(data):
        if off + PACKET_START.size > len(data):
            damage = f"{len(data) - off} bytes at byte {off} are not a whole packet header (truncated?)"
            break
        magic, kind, _, _, _, _, size = PACKET_START.unpack_from(data, off)
        if magic != MAGIC or size < PACKET_START.size:
            damage = f"no XTF packet at byte {off} (magic {magic:#06x}, {size} bytes)"
            break
        if off + size > len(data):
            damage = (
                f"the packet at byte {off} claims {size} bytes, the file ends {len(data) - off} bytes on "
                "(truncated?)"
            )
            break
        packets[kind] = packets.get(kind, 0) + 1
        body = data[off : off + size]
        if kind == NAVIGATION and size >= 64:
            n = xc.XTFPosRawNavigation.from_buffer_copy(body[:64])
            t = _unix(n.Year, n.Month, n.Day, n.Hour, n.Minute, n.Second, n.Microsecond * 1e-4)
            nav.append((t, float(n.RawYcoordinate), float(n.RawXcoordinate)))
        elif kind == ATTITUDE and size >= 64:
            a = xc.XTFAttitudeData.from_buffer_copy(body[:64])
            t = _unix(a.Year, a.Month, a.Day, a.Hour, a.Minute, a.Second, a.Millisecond * 1e-3)
            att.append((t, float(a.Pitch), float(a.Roll), float(a.Heave), float(a.Heading)))
        elif kind == R2SONIC_BATHY and not done:
            try:
                pings.append(decode_bth0(body[PING_HEADER_BYTES:]))
            except (ValueError, struct.error):
                bad += 1
            if progress is not None:
                progress("reading pings", 0.8 * off / len(data))
            done = max_pings is not None and len(pings) >= max_pings
        off += size
        # After the last ping wanted, navigation and attitude are read until both are 1 s past
        # it, so that the last pings are interpolated, not held at the records' end.
        if done and nav and att and min(nav[-1][0], att[-1][0]) > pings[-1].t_unix_s + 1.0:
            break
    return XtfPackets(
        np.array(nav).reshape(-1, 3), np.array(att).reshape(-1, 5), pings, bad, packets, damage, header
    )


def longest_increasing(values: F64) -> NDArray[np.int64]:
    """Indices (ascending) of a longest strictly increasing subsequence of ``values`` (the
    earliest such at ties), O(n log n) (patience sorting)."""
    import bisect

    tails: list[float] = []  # the smallest last value of an increasing run of each length
    tail_at: list[int] = []
    before = np.full(len(values), -1, dtype=np.int64)
    for i, v in enumerate(values.tolist()):
        j = bisect.bisect_left(tails, v)
        if j == len(tails):
            tails.append(v)
            tail_at.append(i)
        else:
            tails[j], tail_at[j] = v, i
        before[i] = tail_at[j - 1] if j else -1
    out: list[int] = []
    i = tail_at[-1] if tail_at else -1
    while i >= 0:
        out.append(i)
        i = int(before[i])
    return np.array(out[::-1], dtype=np.int64)


def _interp_series(t: F64, series_t: F64, values: F64, what: str, path: Path) -> F64:
    ok = np.isfinite(series_t) & np.isfinite(values)
    st, sv = series_t[ok], values[ok]
    order = np.argsort(st, kind="stable")
    st, sv = st[order], sv[order]
    if len(st) < 2:
        raise MultibeamError(f"{path}: fewer than 2 usable {what} records; the pings cannot be placed")
    return np.asarray(np.interp(t, st, sv))


def read_xtf_multibeam(
    path: str | Path,
    max_pings: int | None = None,
    sound_speed_m_s: float | None = None,
    progress: Progress | None = None,
) -> MultibeamLog:
    """Read an XTF file's R2Sonic BTH0 pings (the first ``max_pings``) as a multibeam log."""
    p = Path(path)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        w = walk(p, max_pings, progress)
    if not w.pings:
        what = f"; {w.bad_pings} BTH0 packets could not be decoded" if w.bad_pings else ""
        where = f" before the damage ({w.damage})" if w.damage else ""
        raise MultibeamError(f"{p}: no R2Sonic BTH0 bathymetry ping (XTF packet type 65){where}{what}")
    # A record whose values cannot be a position or an attitude (a damaged float: latitude
    # 1.3e40 was found by the fuzzer, and made the projection's origin NaN) is dropped.
    nav_ok = np.isfinite(w.nav).all(axis=1) & (np.abs(w.nav[:, 1]) <= 90.0) & (np.abs(w.nav[:, 2]) <= 180.0)
    att_ok = (
        np.isfinite(w.att[:, [0, 1, 2, 4]]).all(axis=1)
        & (np.abs(w.att[:, 1]) <= 90.0)
        & (np.abs(w.att[:, 2]) <= 180.0)
        & (w.att[:, 4] >= -360.0)
        & (w.att[:, 4] <= 360.0)
    )
    nav, att = w.nav[nav_ok], w.att[att_ok]
    if len(nav) < 2:
        raise MultibeamError(f"{p}: fewer than 2 usable navigation records; the pings cannot be placed")
    t = np.array([b.t_unix_s for b in w.pings])
    # A ping's time must be finite and within MAX_OUTSIDE_NAV_S of the navigation's span
    # (beyond, it is a damaged time, not a recording gap); then the fewest pings are dropped
    # that leave the times increasing (the longest increasing run of them). Comparing each
    # ping with its predecessor only, as before, kept t = [.., 1.02, 1.08, 2.20, 1.18, ..] (a
    # bit-flipped time, found by the fuzzer) out of order, and the sensor store refused it.
    keep = np.isfinite(t) & (t > 0)
    keep &= (t >= nav[:, 0].min() - MAX_OUTSIDE_NAV_S) & (t <= nav[:, 0].max() + MAX_OUTSIDE_NAV_S)
    candidates = np.flatnonzero(keep)
    keep[:] = False
    keep[candidates[longest_increasing(t[candidates])]] = True
    pings = [b for b, k in zip(w.pings, keep, strict=True) if k]
    t = t[keep]
    if not pings:
        raise MultibeamError(f"{p}: no BTH0 ping with a usable time")
    lat = _interp_series(t, nav[:, 0], nav[:, 1], "navigation", p)
    lon = _interp_series(t, nav[:, 0], nav[:, 2], "navigation", p)
    pitch = _interp_series(t, att[:, 0], att[:, 1], "attitude", p)
    roll = _interp_series(t, att[:, 0], att[:, 2], "attitude", p)
    order = np.argsort(att[:, 0], kind="stable")  # unwrapped in time order, as interpolated
    heading_unwrapped = np.degrees(np.unwrap(np.radians(att[order, 4])))
    heading = np.mod(_interp_series(t, att[order, 0], heading_unwrapped, "attitude", p), 360)
    outside = (t < np.min(nav[:, 0]) - 1.0) | (t > np.max(nav[:, 0]) + 1.0)
    n, k = len(pings), max(len(b.two_way_s) for b in pings)
    sound = np.full((n, k, 3), np.nan)
    speeds = np.array([b.sound_speed_m_s for b in pings])
    c = speeds if sound_speed_m_s is None else np.full(n, sound_speed_m_s)
    for i, b in enumerate(pings):
        m = len(b.two_way_s)
        r = c[i] * b.two_way_s / 2.0
        r = np.where(b.two_way_s > 0, r, np.nan)
        beam = np.column_stack([np.zeros(m), np.sin(b.angle_rad), np.cos(b.angle_rad)])
        # Sonar -> body: RxMountTilt about the forward axis; body -> level: pitch and roll.
        # body_to_world ends in ENU; ENU_TO_NED makes the mount's a body-to-body rotation.
        mount = ENU_TO_NED @ body_to_world([0.0], [0.0], [math.degrees(b.mount_tilt_rad)])[0]
        level = body_to_world([0.0], [pitch[i]], [roll[i]])[0]
        enu = (level @ mount @ beam.T).T  # heading 0: east = starboard, north = forward
        sound[i, :m] = r[:, None] * np.column_stack([enu[:, 1], enu[:, 0], -enu[:, 2]])
    source: dict[str, Any] = {
        "format": "XTF (R2Sonic BTH0, packet type 65)",
        "reader": "seaspline.io.xtf_multibeam (container walk + pyxtf 1.5 structures, BTH0 decoder)",
        "sonar": "R2Sonic",
        "recording_program": w.header["recording_program"],
        "sound_speed": (
            f"H0 per ping, {speeds.min():.2f}..{speeds.max():.2f} m/s (straight rays; no SVP in XTF)"
            if sound_speed_m_s is None
            else f"--sound-speed {sound_speed_m_s} m/s (straight rays)"
        ),
        "sound_speed_m_s": float(np.median(c)),
        "mount_tilt_deg": float(np.degrees(np.median([b.mount_tilt_rad for b in pings]))),
        "lever_arms": "none in the file (header offsets "
        f"nav {w.header['nav_offset_m']}, MRU {w.header['mru_offset_m']}): transducer at the navigated point",
        "navigation_records": len(nav),
        "attitude_records": len(att),
        "records_implausible": {"navigation": int((~nav_ok).sum()), "attitude": int((~att_ok).sum())},
        "pings_outside_navigation": int(outside.sum()),
        "bth0_undecodable": w.bad_pings,
        "damage": w.damage,
    }
    lines = [
        f"XTF ({w.header['recording_program']}): packets {dict(sorted(w.packets.items()))} "
        f"(107 navigation, 3 attitude, 65 R2Sonic BTH0)",
        f"pings read: {n} (undecodable BTH0: {w.bad_pings}, dropped for time: {int((~keep).sum())}); "
        f"soundings: {int(np.isfinite(sound[..., 2]).sum())} of {sum(len(b.two_way_s) for b in pings)} beams",
        f"sound speed: {source['sound_speed']}; navigation {len(nav)} and attitude {len(att)} records "
        "interpolated to each ping",
    ]
    if not (nav_ok.all() and att_ok.all()):
        lines.append(
            f"dropped as implausible (latitude beyond 90 deg, pitch beyond 90 deg, ...): "
            f"{int((~nav_ok).sum())} navigation and {int((~att_ok).sum())} attitude records"
        )
    if outside.any():
        lines.append(
            f"{int(outside.sum())} pings more than 1 s outside the navigation's times (held at its ends)"
        )
    if w.damage:
        lines.append(f"damaged: {w.damage}; the packets before it were read")
    return MultibeamLog(
        t_unix_s=t,
        lat_deg=lat,
        lon_deg=lon,
        heading_deg=heading,
        pitch_deg=pitch,
        roll_deg=roll,
        origin_level_m=np.zeros((n, 3)),
        soundings_level_m=sound,
        lever_arm_body_m=(0.0, 0.0, 0.0),
        mount_rpy_deg=(float(np.degrees(np.median([b.mount_tilt_rad for b in pings]))), 0.0, 0.0),
        noise=NOISE,
        source=source,
        lines=lines,
    )
