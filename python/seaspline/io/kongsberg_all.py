"""Kongsberg EM ``.all`` multibeam logs via themachinethatgoesping (the maintained reader of
Ghent University's ping-processing toolkit; ``themachinethatgoesping.echosounders``), as a
:class:`~seaspline.io.multibeam.MultibeamLog`.

Soundings. An XYZ 88 datagram stores each beam's sounding as the sonar's own processing
ray-traced it (sound-speed profile, heave, roll and pitch applied): ``depth`` (m, down) from
the transmit transducer, ``acrosstrack`` (starboard +) and ``alongtrack`` (forward +)
distances (m) from the active positioning system's reference point, in the level frame of
the ping's heading (Kongsberg, *EM Series Datagram Formats*, XYZ 88). With the datagram's
transmit transducer depth below the water line, each sounding is placed in the level vessel
frame from the navigated point (the positioning system's antenna, at the sea surface); the
transducer sits at the installation parameters' TX offset less the active position system's
offset (Kongsberg's installation frame is forward, starboard, down, as seaspline's body frame),
turned by the ping's pitch and roll, at the datagram's transducer depth. The rays are the
straight chords from it to the soundings (docs/formats.md "Sensor store"). A beam whose
detection the datagram marks invalid has no sounding.

Heads. A dual-head or dual-RX system stores one ping per head at the same time; the heads'
pings at one time become one ping (their beams side by side, the origin the transmit
transducer of the first head's datagram).

Independent check. The raw range and angle 78 datagram of the same ping holds each beam's
two-way travel time and the sound speed at the transducer: half the travel time times that
speed is the ray's length along its bent path, against which the chord's length is compared
(``source.travel_time_check``: median and p95 of (chord - c t / 2) / (c t / 2)); a check that
the soundings, the lever arms and the transducer depth read agree with the sonar's own ranges,
not the rays.

Damage. The C++ reader is not handed damaged bytes: the datagrams are walked in Python first
(little-endian u32 length of the bytes that follow, STX 0x02, the type byte, ETX 0x03 three
bytes before the datagram's end, and the u16 checksum after it: the sum of the bytes between
STX and ETX, which every datagram of the seven test files passes), the walk stops at the first
datagram that breaks that framing, fails its checksum or runs past the end of the file, and the
reader reads a copy of the datagrams before it. A
file that does not start with a datagram, or with no XYZ 88 ping before the damage, is refused
in one line (:class:`~seaspline.errors.MultibeamError`).

Installation. themachinethatgoesping's wheel declares its viewers' dependencies (Qt, Jupyter,
numba, pandas) though the reader needs none of them: ``pip install --no-deps
themachinethatgoesping==0.35.1 tqdm`` installs what it uses (16 MB against 1.8 GB), as
``.ci/run`` does. Without it the import says so in one line.
"""

from __future__ import annotations

import math
import shutil
import struct
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from seaspline.errors import MultibeamError
from seaspline.io.multibeam import MultibeamLog, Progress, lever_arm_level
from seaspline.io.sensors import SensorNoise

F64 = NDArray[np.float64]
#: The reader's version this module was written against (``pip install --no-deps``).
READER_VERSION = "0.35.1"
INSTALL_HINT = f"pip install --no-deps themachinethatgoesping=={READER_VERSION} tqdm"
STX, ETX = 0x02, 0x03
#: Datagram type bytes (*EM Series Datagram Formats*): XYZ 88, raw range and angle 78,
#: position, attitude, installation parameters (start).
XYZ88, RAW_RANGE_ANGLE78, POSITION, ATTITUDE, INSTALLATION = 0x58, 0x4E, 0x50, 0x41, 0x49
#: The largest datagram seaspline reads (a water-column datagram can be a few MB).
MAX_DATAGRAM_BYTES = 64 << 20
#: An EM2040's class: 2 cm plus 0.2 % of the range, 0.1 deg pointing (nominal, not from the file).
NOISE = SensorNoise(range_m=0.02, range_frac=0.002, angle_deg=0.1)


@dataclass(frozen=True)
class AllScan:
    """The datagrams of a ``.all`` file walked in Python (no reader)."""

    #: Datagrams per type byte.
    counts: dict[int, int]
    #: Bytes of whole datagrams from the start (what the reader is given).
    good_bytes: int
    file_bytes: int
    #: Where the walk stopped and why (None: at the end of the file).
    damage: str | None

    def count(self, kind: int) -> int:
        return self.counts.get(kind, 0)


def scan_datagrams(path: Path) -> AllScan:
    """Walk the datagram framing of ``path`` (see the module docstring)."""
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise MultibeamError(f"{path}: cannot read ({exc.strerror})") from None
    counts: dict[int, int] = {}
    off, damage = 0, None
    while off < len(data):
        if off + 4 > len(data):
            damage = f"{len(data) - off} bytes at byte {off} are not a whole datagram length (truncated?)"
            break
        (size,) = struct.unpack_from("<I", data, off)
        if size < 16 or size > MAX_DATAGRAM_BYTES:
            damage = f"the datagram at byte {off} claims {size} bytes, which no .all datagram has"
            break
        if off + 4 + size > len(data):
            damage = (
                f"the datagram at byte {off} claims {size} bytes but the file ends "
                f"{len(data) - off - 4} bytes on (truncated?)"
            )
            break
        if data[off + 4] != STX or data[off + 4 + size - 3] != ETX:
            damage = f"the datagram at byte {off} ({size} bytes) lacks its STX/ETX framing"
            break
        body = memoryview(data)[off + 5 : off + 4 + size - 3]
        (stated,) = struct.unpack_from("<H", data, off + 4 + size - 2)
        if sum(body) & 0xFFFF != stated:
            damage = f"the datagram at byte {off} ({size} bytes) fails its checksum"
            break
        kind = data[off + 5]
        counts[kind] = counts.get(kind, 0) + 1
        off += 4 + size
    if off == 0:
        raise MultibeamError(
            f"{path}: not a Kongsberg .all file (no datagram at its start{'; ' + damage if damage else ''})"
        )
    return AllScan(counts, off, len(data), damage)


def looks_like_all(head: bytes) -> bool:
    """Whether the first bytes of a file are a ``.all`` datagram's (a plausible length, STX,
    an upper-case ASCII type byte)."""
    if len(head) < 6:
        return False
    (size,) = struct.unpack_from("<I", head, 0)
    return 16 <= size <= MAX_DATAGRAM_BYTES and head[4] == STX and 0x30 <= head[5] <= 0x6E


def _reader() -> Any:
    try:
        from themachinethatgoesping.echosounders import kongsbergall
    except Exception as exc:  # a compiled extension: any import failure is "cannot be loaded"
        raise MultibeamError(
            f"reading Kongsberg .all needs themachinethatgoesping ({exc}); install it with: {INSTALL_HINT}"
        ) from None
    return kongsbergall


def _offsets(installation: Any) -> tuple[tuple[float, float, float], dict[str, Any]]:
    """The transmit transducer's offset from the active positioning system's reference point
    (forward, starboard, down; m) and the installation values it came from."""
    tx = installation.get_transducer_offsets(1)
    try:
        active = int(installation.get_active_position_system_number())
    except Exception:
        active = 1
    pos = installation.get_position_system_offsets(max(active, 1))
    lever = (float(tx.x - pos.x), float(tx.y - pos.y), float(tx.z - pos.z))
    info = {
        "transmit_transducer_m": [float(tx.x), float(tx.y), float(tx.z)],
        "transmit_transducer_ypr_deg": [float(tx.yaw), float(tx.pitch), float(tx.roll)],
        "position_system": active,
        "position_system_m": [float(pos.x), float(pos.y), float(pos.z)],
        "model": str(installation.get_model_number_as_string()),
    }
    return lever, info


def read_all_multibeam(
    path: str | Path, max_pings: int | None = None, progress: Progress | None = None
) -> MultibeamLog:
    """Read a Kongsberg ``.all`` file's XYZ 88 pings (the first ``max_pings`` ping times) as a
    multibeam log (module docstring)."""
    p = Path(path)
    scan = scan_datagrams(p)
    if scan.count(XYZ88) == 0:
        raise MultibeamError(
            f"{p}: no XYZ 88 bathymetry datagram"
            + (f" before the damage ({scan.damage})" if scan.damage else "")
        )
    ka = _reader()
    ident = ka.t_KongsbergAllDatagramIdentifier
    with tempfile.TemporaryDirectory(prefix="seaspline-all-") as tmp:
        source = p
        if scan.damage is not None:
            # The reader sees the whole datagrams only.
            source = Path(tmp) / p.name
            with open(p, "rb") as fin, open(source, "wb") as fout:
                shutil.copyfileobj(fin, fout, 1 << 20)
                fout.truncate(scan.good_bytes)
        try:
            handler = ka.KongsbergAllFileHandler([str(source)], show_progress=False)
            installs = handler.datagram_interface.datagrams(ident.InstallationParametersStart)
            pings = handler.get_pings()
        except Exception as exc:
            raise MultibeamError(f"{p}: the .all reader refused the file ({exc})") from None
        if len(installs) == 0:
            raise MultibeamError(f"{p}: no installation parameters datagram (the lever arms are unknown)")
        lever, install_info = _offsets(installs[0])
        groups: dict[float, list[Any]] = {}
        for ping in pings:
            try:
                if not ping.file_data.datagrams(ident.XYZDatagram):
                    continue
            except Exception:
                continue
            t = float(ping.get_timestamp())
            if t not in groups and max_pings is not None and len(groups) >= max_pings:
                break
            groups.setdefault(t, []).append(ping)
        if not groups:
            raise MultibeamError(f"{p}: no ping with an XYZ 88 datagram the reader could place")
        try:
            return _log(p, scan, groups, ident, lever, install_info, progress)
        except (RuntimeError, ValueError, IndexError) as exc:
            # The reader's own refusals (e.g. no position datagram to interpolate between).
            hint = f" before the damage ({scan.damage})" if scan.damage else ""
            raise MultibeamError(f"{p}: the pings{hint} cannot be placed ({str(exc).strip()})") from None


def _log(
    p: Path,
    scan: AllScan,
    groups: dict[float, list[Any]],
    ident: Any,
    lever: tuple[float, float, float],
    install_info: dict[str, Any],
    progress: Progress | None,
) -> MultibeamLog:
    times = sorted(groups)
    n = len(times)
    heads = [[_head(ping, ident) for ping in groups[t]] for t in times]
    k = max(sum(len(h["depth"]) for h in hs) for hs in heads)
    sound = np.full((n, k, 3), np.nan)
    # The 78 datagram's c t / 2 per beam, beside its sounding (NaN without one).
    half_range = np.full((n, k), np.nan)
    lat, lon = np.empty(n), np.empty(n)
    heading, pitch, roll, tx_depth = np.empty(n), np.empty(n), np.empty(n), np.empty(n)
    beams_total = 0
    for i, hs in enumerate(heads):
        first = hs[0]
        lat[i], lon[i] = first["lat"], first["lon"]
        heading[i], pitch[i], roll[i] = first["heading"], first["pitch"], first["roll"]
        tx_depth[i] = first["tx_depth"]
        col = 0
        for h in hs:
            m = len(h["depth"])
            beams_total += m
            pts = np.column_stack([h["along"], h["across"], h["tx_depth"] + h["depth"]])
            sound[i, col : col + m][h["valid"]] = pts[h["valid"]]
            if h["half_range_m"] is not None:
                half_range[i, col : col + m] = h["half_range_m"]
            col += m
        if progress is not None and i % 50 == 0:
            progress("reading", 0.9 * i / n)
    # Forward and starboard from the lever arm; the depth is the datagram's own.
    origin_level = lever_arm_level(pitch, roll, lever)
    origin_level[:, 2] = tx_depth
    chord = np.linalg.norm(sound - origin_level[:, None, :], axis=-1)
    ok = np.isfinite(chord) & (half_range > 0)
    check: dict[str, Any] = {"beams": 0, "why": "no raw range and angle 78 datagram"}
    if ok.any():
        e = (chord[ok] - half_range[ok]) / half_range[ok]
        check = {
            "beams": len(e),
            "what": "(chord - c t / 2) / (c t / 2): c the sound speed at the transducer, t the 78 datagram's "
            "two-way travel time",
            "rel_median": float(np.median(e)),
            "rel_abs_p95": float(np.percentile(np.abs(e), 95)),
        }
    source: dict[str, Any] = {
        "format": "Kongsberg .all",
        "reader": f"seaspline.io.kongsberg_all (themachinethatgoesping {READER_VERSION})",
        "soundings": "the XYZ 88 datagrams' depth, acrosstrack, alongtrack (the sonar's ray trace); "
        "rays are chords",
        "transducer_offset_m": list(lever),
        "transducer_offset_from": "installation parameters: TX transducer less the active position system",
        "installation": install_info,
        "heads_per_ping": max(len(hs) for hs in heads),
        "travel_time_check": check,
        "damage": scan.damage,
    }
    lines = [
        f"Kongsberg .all ({install_info['model']}): {scan.count(XYZ88)} XYZ 88, "
        f"{scan.count(RAW_RANGE_ANGLE78)} raw range and angle 78, {scan.count(POSITION)} position, "
        f"{scan.count(ATTITUDE)} attitude datagrams in {scan.file_bytes} bytes",
        f"pings read: {n} ping times ({source['heads_per_ping']} head(s) each); soundings: "
        f"{int(np.isfinite(sound[..., 2]).sum())} of {beams_total} beams (invalid detections have none)",
    ]
    if check["beams"]:
        lines.append(
            "travel-time check (chord against c t / 2 of the 78 datagram): median "
            f"{check['rel_median'] * 100:+.2f} %, |p95| {check['rel_abs_p95'] * 100:.2f} % "
            f"over {check['beams']} beams"
        )
    if scan.damage:
        lines.append(f"damaged: {scan.damage}; the datagrams before it were read")
    return MultibeamLog(
        t_unix_s=np.asarray(times, dtype=float),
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


def _head(ping: Any, ident: Any) -> dict[str, Any]:
    """One head's ping: its XYZ 88 soundings, the navigation and attitude at its time, and the
    78 datagram's half travel-time ranges (None without one)."""
    xyz = ping.file_data.datagrams(ident.XYZDatagram)[0]
    beams = xyz.beams
    nav = ping.get_sensor_data_latlon()
    half = None
    raw = ping.file_data.datagrams(ident.RawRangeAndAngle)
    if raw:
        tt = np.asarray(raw[0].beams.get_two_way_travel_time_tensor(), dtype=float)
        c = float(raw[0].get_sound_speed_at_transducer_in_m_per_s())
        depth_n = len(np.asarray(beams.get_depth_tensor()))
        half = c * tt / 2.0 if len(tt) == depth_n and math.isfinite(c) else None
    return {
        "depth": np.asarray(beams.get_depth_tensor(), dtype=float),
        "across": np.asarray(beams.get_acrosstrack_distance_tensor(), dtype=float),
        "along": np.asarray(beams.get_alongtrack_distance_tensor(), dtype=float),
        "valid": np.asarray(beams.get_detection_is_valid_tensor(), dtype=bool),
        "tx_depth": float(xyz.get_transmit_transducer_depth()),
        "heading": float(xyz.get_heading_in_degrees()),
        "lat": float(nav.latitude),
        "lon": float(nav.longitude),
        "pitch": float(nav.pitch),
        "roll": float(nav.roll),
        "half_range_m": half,
    }
