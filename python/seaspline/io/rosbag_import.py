"""ROS bags (ROS 1 ``.bag``, ROS 2 sqlite3 and MCAP) imported as a dive folder, through the
pure-Python ``rosbags`` reader (no ROS installation).

DVL topics, by message type (auto-detection prefers them in this order):

- ``marine_acoustic_msgs/msg/Dvl`` (also what Water Linked's ROS 2 driver publishes): header
  stamp = validity time; ``range[4]`` slant ranges along ``beam_unit_vec[4]`` (DVL frame: z
  along the DVL's axis, x forward); a range is used when ``beam_ranges_valid`` and it is
  positive and finite. The Water Linked ROS 2 driver's constant unit vectors (22.5 deg from
  the horizontal) are recognised and replaced by :data:`~seaspline.io.waterlinked.A50_BEAMS`.
- ``waterlinked_a50_ros_driver/msg/DVL`` (the Water Linked ROS 1 driver): header stamp;
  ``beams[i].distance`` where ``beams[i].valid`` and positive; A50 beam geometry.
- ``std_msgs/msg/String`` holding the Water Linked TCP JSON lines, parsed by
  :func:`seaspline.io.waterlinked.parse_report` (the live reader's parser); the bag's
  record time (the JSON has no usable clock: the A50's may be unset).

Navigation, REP-103/105 (ENU world, FLU body, quaternions; converted in :mod:`seaspline.frames`):
position and orientation from ``nav_msgs/msg/Odometry``, ``geometry_msgs/msg/PoseStamped``
or ``PoseWithCovarianceStamped``; orientation from ``sensor_msgs/msg/Imu`` (preferred for
attitude when present; an Imu whose ``orientation_covariance[0]`` is -1 has none). Both are
interpolated linearly to the DVL times (attitude as unwrapped angles); pings outside the
navigation's time span are dropped. Without a position the vehicle is dead-reckoned from the
DVL velocity (:mod:`seaspline.io.dead_reckoning`; dive.json ``navigation`` ``dead_reckoned``);
without any orientation the import is refused unless a heading is assumed.
"""

from __future__ import annotations

import dataclasses
import datetime as dt
import math
import os
import sqlite3
import struct
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from seaspline.errors import NoHeadingError, RosbagError, SeasplineError
from seaspline.frames import attitude_from_ros_quaternion, body_to_world
from seaspline.io import ros_msgs as rm
from seaspline.io.atomic import atomic_dir
from seaspline.io.dead_reckoning import gap_threshold_s, integrate_velocity, navigation_segments
from seaspline.io.dive import Beam, DiveMeta, Navigation, Noise, Samples, write_dive
from seaspline.io.mcap_check import check_mcap, mcap_files
from seaspline.io.output_folder import check_output_folder
from seaspline.io.waterlinked import A50_BEAMS, VelocityReport, parse_report

F64 = NDArray[np.float64]

#: The unit vectors Water Linked's ROS 2 driver (Robotic-Decision-Making-Lab/waterlinked_dvl,
#: ``waterlinked_dvl_driver.cpp``, commit e054d9c) puts in every Dvl message: (x, y, z) per
#: beam, 22.5 deg from the horizontal (docs/decisions/21-water-linked-beam-geometry.md).
WL_ROS2_UNIT_VECTORS = np.array(
    [
        [-0.6532814824381883, 0.6532814824381883, 0.38268343236508984],
        [-0.6532814824381883, -0.6532814824381883, 0.38268343236508984],
        [0.6532814824381883, -0.6532814824381883, 0.38268343236508984],
        [0.6532814824381883, 0.6532814824381883, 0.38268343236508984],
    ]
)


class DvlPings(NamedTuple):
    """The DVL topic read whole: n pings (bag order), k beams."""

    #: (n,) ping time, Unix s (header stamp or record time, plus the topic's offset).
    t_s: F64
    #: (n, k) slant range along each beam, m; NaN where not valid.
    ranges_m: F64
    #: (n, 3) DVL velocity over the bottom in the body frame (forward, starboard, down), m/s;
    #: NaN where not valid.
    velocity_frd_m_s: F64
    #: (n,) altitude the DVL reports, m; NaN where not valid.
    altitude_m: F64
    beams: tuple[Beam, ...]
    #: Where the beam geometry came from (summary and dive.json).
    beam_source: str
    #: Messages on the topic that were not velocity reports (JSON responses, dead reckoning).
    not_velocity: int


class NavTrack(NamedTuple):
    """Navigation read from a topic: m samples (bag order)."""

    t_s: F64
    #: (m, 3) position east, north, up, m; None for an attitude-only topic.
    position_enu_m: F64 | None
    #: (m, 4) orientation x, y, z, w (FLU body in ENU); NaN rows where a message had none.
    quaternion_xyzw: F64


@dataclass
class RosbagImportSummary:
    """What an import found, used and dropped."""

    bag: str
    storage: str
    #: topic -> (message type, message count), every topic in the bag.
    topics: dict[str, tuple[str, int]]
    dvl_topic: str
    dvl_type: str
    nav_topic: str | None
    imu_topic: str | None
    beam_source: str
    pings_read: int
    samples: int
    dropped_time: int
    dropped_outside_nav: int
    not_velocity: int
    #: (k,) pings with a valid range on each beam.
    beams_valid: tuple[int, ...]
    with_three_beams: int
    t0_unix_s: float
    duration_s: float
    position_source: str
    heading_source: str
    navigation: Navigation
    segments: int
    gap_threshold_s: float
    gaps: tuple[tuple[float, float], ...]
    time_offsets_s: dict[str, float] = field(default_factory=dict)
    #: One line per MCAP file: what its integrity check covered (:mod:`seaspline.io.mcap_check`).
    integrity: tuple[str, ...] = ()

    def lines(self) -> list[str]:
        """The summary printed by ``seaspline import rosbag``."""
        total = sum(n for _, n in self.topics.values())
        out = [f"bag: {self.bag} ({self.storage}; {len(self.topics)} topics, {total} messages)"]
        roles = {self.dvl_topic: "DVL", self.nav_topic: "navigation", self.imu_topic: "attitude"}
        for topic, (msgtype, n) in sorted(self.topics.items()):
            role = roles.get(topic)
            offset = self.time_offsets_s.get(topic)
            extra = (f"  <- {role}" if role else "") + (f" (time offset {offset:+g} s)" if offset else "")
            out.append(f"  {topic}  {msgtype}  {n}{extra}")
        out.append(f"DVL beams: {self.beam_source}")
        out.append(
            f"pings read: {self.pings_read}; samples written: {self.samples} (dropped "
            f"{self.dropped_time} with non-increasing time, {self.dropped_outside_nav} outside the "
            f"navigation's time span; {self.not_velocity} non-velocity reports skipped)"
        )
        per_beam = ", ".join(str(n) for n in self.beams_valid)
        out.append(
            f"valid ranges per beam: {per_beam}; samples with >= 3 valid beams: {self.with_three_beams}"
        )
        start = dt.datetime.fromtimestamp(self.t0_unix_s, dt.UTC).strftime("%Y-%m-%d %H:%M:%S.%f")[:-4]
        out.append(f"time span: {self.duration_s:.2f} s from {start} UTC")
        out.append(f"position: {self.position_source}")
        out.append(f"attitude: {self.heading_source}")
        out.append(
            f"navigation segments: {self.segments}; recording gaps (time step > "
            f"{self.gap_threshold_s:g} s): {len(self.gaps)}"
        )
        for start_s, duration in self.gaps:
            out.append(f"  gap at t = {start_s:.2f} s lasting {duration:.2f} s")
        out.extend(f"integrity: {line}" for line in self.integrity)
        return out


def _reader_errors() -> tuple[type[BaseException], ...]:
    """What ``rosbags`` and the storage libraries under it raise on a damaged bag (a truncated
    one of any of the three formats raises ``AnyReaderError`` on opening; tests). The ROS 1
    reader checks its index with ``assert``: a damaged chunk header raises AssertionError
    (found by ``python -m seaspline.reliability fuzz``)."""
    from rosbags.highlevel import AnyReaderError
    from rosbags.rosbag1 import ReaderError as Reader1Error
    from rosbags.rosbag2 import ReaderError as Reader2Error

    return (
        AnyReaderError,
        Reader1Error,
        Reader2Error,
        sqlite3.Error,
        struct.error,
        EOFError,
        OverflowError,
        AssertionError,
    )


@contextmanager
def _bag_errors(path: Path) -> Iterator[None]:
    """Turn a damaged bag's reader errors into one :class:`RosbagError` line."""
    try:
        yield
    except _reader_errors() as exc:
        what = " ".join(str(a) for a in exc.args) or type(exc).__name__
        raise RosbagError(f"{path}: cannot read the bag (truncated or damaged?): {what}") from None
    except MemoryError:
        # A damaged record length: the ROS 1 reader asks for up to 4 GiB at once, which fails
        # where the address space is capped (the fuzz harness's cases, a limited container).
        raise RosbagError(
            f"{path}: cannot read the bag (truncated or damaged?): a record claims more memory than "
            "this process may use"
        ) from None


def _deserialize(reader: Any, raw: bytes, conn: Any) -> Any:
    """One message of ``conn``; a message that does not decode as its type is a
    :class:`RosbagError` naming the topic (garbage bytes raise any of these)."""
    from rosbags.serde import SerdeError

    try:
        return reader.deserialize(raw, conn.msgtype)
    except (SerdeError, struct.error, ValueError, IndexError, KeyError) as exc:
        raise RosbagError(
            f"topic {conn.topic}: a message does not decode as {conn.msgtype} (damaged bag?): {exc}"
        ) from None


def _stamp_s(msg: Any) -> float:
    s = msg.header.stamp
    return float(s.sec) + 1e-9 * float(s.nanosec)


def _is_waterlinked_json(text: str) -> bool:
    try:
        parse_report(text)
    except SeasplineError:
        return False
    return True


def _beams_from_unit_vectors(vectors: F64) -> tuple[tuple[Beam, ...], str]:
    """Beams (azimuth from forward toward starboard, tilt from the DVL axis) of unit vectors
    (k, 3) in the DVL frame (x forward, z along the DVL axis, so y starboard)."""
    if np.allclose(vectors, WL_ROS2_UNIT_VECTORS, atol=1e-6):
        return A50_BEAMS, (
            "Water Linked A50 (22.5 deg from the axis); the message's beam_unit_vec are the Water "
            "Linked ROS 2 driver's constants (22.5 deg from the horizontal) and were replaced"
        )
    norm = np.linalg.norm(vectors, axis=1)
    if not (np.all(np.isfinite(norm)) and np.all(norm > 0.5)):
        raise RosbagError(
            f"beam_unit_vec is not set (norms {np.round(norm, 3).tolist()}): the beams are unknown"
        )
    v = vectors / norm[:, None]
    tilt = np.degrees(np.arccos(np.clip(v[:, 2], -1.0, 1.0)))
    if np.any(tilt >= 90.0):
        raise RosbagError(
            f"beam_unit_vec point away from the DVL axis (tilts {np.round(tilt, 2).tolist()} deg)"
        )
    az = np.degrees(np.arctan2(v[:, 1], v[:, 0])) % 360.0
    beams = tuple(Beam(float(a), float(t)) for a, t in zip(az, tilt, strict=True))
    return beams, "from the messages' beam_unit_vec (tilts " + ", ".join(f"{t:.2f}" for t in tilt) + " deg)"


def _read_dvl(reader: Any, conn: Any, offset_s: float) -> DvlPings:
    msgtype = conn.msgtype
    t, ranges, vel, alt = [], [], [], []
    beams: tuple[Beam, ...] = A50_BEAMS
    source = "Water Linked A50 (22.5 deg from the axis, docs/decisions/21-water-linked-beam-geometry.md)"
    not_velocity = 0
    first = True
    for _, t_ns, raw in reader.messages(connections=[conn]):
        msg = _deserialize(reader, raw, conn)
        if msgtype == rm.DVL_JSON:
            report = parse_report(msg.data)
            if not isinstance(report, VelocityReport):
                not_velocity += 1
                continue
            t.append(t_ns * 1e-9)
            ranges.append(report.ranges_m)
            v = [report.vx_m_s, report.vy_m_s, report.vz_m_s]
            vel.append(v if report.velocity_valid else [math.nan] * 3)
            alt.append(report.altitude_m if report.altitude_m > 0 else math.nan)
        elif msgtype == rm.DVL_WATERLINKED_ROS1:
            r = np.full(len(A50_BEAMS), np.nan)
            for b in msg.beams:
                if 0 <= b.id < len(r) and b.valid and b.distance > 0 and math.isfinite(b.distance):
                    r[b.id] = b.distance
            t.append(_stamp_s(msg))
            ranges.append(r)
            v = [msg.velocity.x, msg.velocity.y, msg.velocity.z]
            vel.append(v if msg.velocity_valid else [math.nan] * 3)
            alt.append(msg.altitude if msg.altitude > 0 else math.nan)
        else:
            if first:
                unit = np.array([[u.x, u.y, u.z] for u in msg.beam_unit_vec], dtype=float)
                beams, source = _beams_from_unit_vectors(unit)
            r = np.asarray(msg.range, dtype=float).copy()
            ok = bool(msg.beam_ranges_valid) & np.isfinite(r) & (r > 0)
            r[~ok] = np.nan
            t.append(_stamp_s(msg))
            ranges.append(r)
            v = [msg.velocity.x, msg.velocity.y, msg.velocity.z]
            good = msg.num_good_beams >= 3 and all(math.isfinite(c) for c in v)
            vel.append(v if good else [math.nan] * 3)
            alt.append(msg.altitude if msg.altitude > 0 else math.nan)
        first = False
    if not t:
        raise RosbagError(f"DVL topic {conn.topic}: no velocity reports")
    return DvlPings(
        t_s=np.asarray(t, dtype=float) + offset_s,
        ranges_m=np.asarray(ranges, dtype=float).reshape(len(t), -1),
        velocity_frd_m_s=np.asarray(vel, dtype=float),
        altitude_m=np.asarray(alt, dtype=float),
        beams=beams,
        beam_source=source,
        not_velocity=not_velocity,
    )


def _read_nav(reader: Any, conn: Any, offset_s: float) -> NavTrack:
    t, pos, quat = [], [], []
    for _, _, raw in reader.messages(connections=[conn]):
        msg = _deserialize(reader, raw, conn)
        t.append(_stamp_s(msg))
        if conn.msgtype == rm.IMU:
            o = msg.orientation
            has = msg.orientation_covariance[0] != -1.0
        else:
            pose = msg.pose.pose if conn.msgtype in (rm.ODOMETRY, rm.POSE_COV_STAMPED) else msg.pose
            pos.append([pose.position.x, pose.position.y, pose.position.z])
            o = pose.orientation
            has = True
        q = [o.x, o.y, o.z, o.w]
        has = has and math.hypot(*q) > 0.5
        quat.append(q if has else [math.nan] * 4)
    if not t:
        raise RosbagError(f"topic {conn.topic}: no messages")
    return NavTrack(
        t_s=np.asarray(t, dtype=float) + offset_s,
        position_enu_m=np.asarray(pos, dtype=float) if pos else None,
        quaternion_xyzw=np.asarray(quat, dtype=float).reshape(-1, 4),
    )


def _increasing(t: F64) -> NDArray[np.bool_]:
    keep = np.zeros(len(t), dtype=bool)
    last = -np.inf
    for i, v in enumerate(t):
        if np.isfinite(v) and v > last:
            keep[i] = True
            last = v
    return keep


def _interp_attitude(track: NavTrack, t: F64) -> tuple[F64, F64, F64]:
    """Heading, pitch, roll (deg) of ``track`` at times ``t`` (inside its span), linear in
    the unwrapped angles."""
    ok = np.all(np.isfinite(track.quaternion_xyzw), axis=1)
    h, p, r = attitude_from_ros_quaternion(track.quaternion_xyzw[ok])
    tt = track.t_s[ok]

    def lerp(a: F64) -> F64:
        return np.asarray(np.interp(t, tt, np.degrees(np.unwrap(np.radians(a)))))

    return lerp(h) % 360.0, lerp(p), (lerp(r) + 180.0) % 360.0 - 180.0


def _pick(
    connections: list[Any], wanted: str | None, types: tuple[str, ...], role: str, option: str
) -> Any | None:
    """The connection for a role: the one named by ``wanted`` (which must have one of
    ``types``), else, of the first of ``types`` (preference order) present, the topic with the
    most messages, else None."""
    if wanted is not None:
        named = [c for c in connections if c.topic == wanted]
        if not named:
            raise RosbagError(
                f"{option} {wanted}: no such topic (topics: {', '.join(c.topic for c in connections)})"
            )
        if named[0].msgtype not in types:
            raise RosbagError(
                f"{option} {wanted}: a {named[0].msgtype}, not a {role} type ({', '.join(types)})"
            )
        return named[0]
    for msgtype in types:
        cands = [c for c in connections if c.msgtype == msgtype]
        if cands:
            return max(cands, key=lambda c: c.msgcount)
    return None


def import_rosbag(
    path: str | os.PathLike[str],
    out: str | os.PathLike[str],
    *,
    dvl_topic: str | None = None,
    nav_topic: str | None = None,
    imu_topic: str | None = None,
    time_offsets_s: Mapping[str, float] | None = None,
    assume_heading_deg: float | None = None,
    offset_body_m: tuple[float, float, float] = (0.0, 0.0, 0.0),
    overwrite: bool = False,
) -> RosbagImportSummary:
    """Write the dive folder ``out`` (atomically: nothing is left on an error) from the ROS
    bag ``path`` (a ROS 1 ``.bag``, a ROS 2 bag folder, or a ROS 2 ``.db3`` / ``.mcap`` file).

    Parameters
    ----------
    dvl_topic, nav_topic, imu_topic
        Topics to use instead of the auto-detected ones (module docstring).
    time_offsets_s
        Seconds added to each named topic's times (to align clocks).
    assume_heading_deg
        Compass heading (deg) to use, with zero pitch and roll, when no topic has an orientation.
    offset_body_m
        DVL lever arm [forward, starboard, down], m (not read from ``/tf``).
    overwrite
        Replace an existing dive at ``out`` (never a live recording); without it one is refused.

    Raises
    ------
    RosbagError
        The bag cannot be read (truncated, damaged), has no DVL topic, or a named topic is
        missing or of the wrong type.
    NoHeadingError
        No orientation anywhere and no ``assume_heading_deg``.
    """
    from rosbags.highlevel import AnyReader

    bag = Path(path)
    if not bag.exists():
        raise RosbagError(f"{bag}: no such file or folder")
    check_output_folder(out, "dive", (path,), overwrite)
    offsets = dict(time_offsets_s or {})
    # Before rosbags reads them: it checks no CRC, and a damaged record length makes it allocate.
    integrity = tuple(check_mcap(f).line() for f in mcap_files(bag))
    with _bag_errors(bag), AnyReader([bag], default_typestore=rm.typestore()) as reader:
        conns = list(reader.connections)
        topics = {c.topic: (c.msgtype, c.msgcount) for c in conns}
        unknown = sorted(set(offsets) - set(topics))
        if unknown:
            raise RosbagError(f"time offset for {', '.join(unknown)}: no such topic")
        json_ok = [
            c
            for c in conns
            if c.msgtype != rm.DVL_JSON
            or (dvl_topic is not None and c.topic == dvl_topic)
            or _first_is_json(reader, c)
        ]
        dvl_conn = _pick(
            json_ok if dvl_topic is None else conns, dvl_topic, rm.DVL_TYPES, "DVL", "--dvl-topic"
        )
        if dvl_conn is None:
            raise RosbagError(
                f"{bag}: no DVL topic (looked for {', '.join(rm.DVL_TYPES)} with Water Linked JSON); "
                f"topics: {', '.join(f'{t} ({m})' for t, (m, _) in sorted(topics.items())) or 'none'}"
            )
        nav_conn = _pick(conns, nav_topic, rm.NAV_TYPES, "navigation", "--nav-topic")
        imu_conn = _pick(conns, imu_topic, (rm.IMU,), "IMU", "--imu-topic")
        pings = _read_dvl(reader, dvl_conn, offsets.get(dvl_conn.topic, 0.0))
        nav = _read_nav(reader, nav_conn, offsets.get(nav_conn.topic, 0.0)) if nav_conn else None
        imu = _read_nav(reader, imu_conn, offsets.get(imu_conn.topic, 0.0)) if imu_conn else None
        storage = "ROS 1" if not reader.is2 else f"ROS 2 {_storage(bag)}"
    summary = _write(
        bag,
        out,
        storage,
        topics,
        dvl_conn,
        nav_conn,
        imu_conn,
        pings,
        nav,
        imu,
        offsets,
        assume_heading_deg,
        offset_body_m,
    )
    return dataclasses.replace(summary, integrity=integrity)


def _first_is_json(reader: Any, conn: Any) -> bool:
    for _, _, raw in reader.messages(connections=[conn]):
        return _is_waterlinked_json(_deserialize(reader, raw, conn).data)
    return False


def _storage(bag: Path) -> str:
    if bag.suffix == ".mcap" or (bag.is_dir() and any(bag.glob("*.mcap"))):
        return "MCAP"
    return "sqlite3"


def _write(
    bag: Path,
    out: str | os.PathLike[str],
    storage: str,
    topics: dict[str, tuple[str, int]],
    dvl_conn: Any,
    nav_conn: Any | None,
    imu_conn: Any | None,
    pings: DvlPings,
    nav: NavTrack | None,
    imu: NavTrack | None,
    offsets: dict[str, float],
    assume_heading_deg: float | None,
    offset_body_m: tuple[float, float, float],
) -> RosbagImportSummary:
    keep = _increasing(pings.t_s)
    dropped_time = int((~keep).sum())
    # Attitude: the IMU's when it has one, else the navigation topic's, else the assumed heading.
    att_track = next(
        (
            tr
            for tr in (imu, nav)
            if tr is not None and np.isfinite(tr.quaternion_xyzw).all(axis=1).sum() >= 1
        ),
        None,
    )
    att_conn = imu_conn if att_track is imu else nav_conn
    if att_track is None and assume_heading_deg is None:
        raise NoHeadingError(
            f"{bag}: no orientation on any topic (no {rm.IMU} with an orientation, no "
            f"{', '.join(rm.NAV_TYPES)}); give --assume-heading-deg to import with a fixed heading"
        )
    span_tracks = [
        tr for tr in (att_track, nav if nav is not None and nav.position_enu_m is not None else None) if tr
    ]
    inside = np.ones(len(keep), dtype=bool)
    for tr in span_tracks:
        ok = np.isfinite(tr.quaternion_xyzw).all(axis=1) if tr is att_track else np.ones(len(tr.t_s), bool)
        inside &= (pings.t_s >= tr.t_s[ok].min()) & (pings.t_s <= tr.t_s[ok].max())
    dropped_outside = int((keep & ~inside).sum())
    keep &= inside
    if keep.sum() < 2:
        raise RosbagError(
            f"{bag}: {int(keep.sum())} DVL pings left ({dropped_time} with non-increasing time, "
            f"{dropped_outside} outside the navigation's time span): check --time-offset"
        )
    t_unix = pings.t_s[keep]
    t0 = float(t_unix[0])
    t = t_unix - t0
    n = len(t)
    assumed_heading_deg: float | None = None
    if att_track is not None:
        heading, pitch, roll = _interp_attitude(att_track, t_unix)
        assert att_conn is not None
        heading_source = (
            f"{att_conn.topic} ({att_conn.msgtype}), REP-103 orientation converted to compass heading, "
            "pitch, roll"
        )
    else:
        assert assume_heading_deg is not None
        assumed_heading_deg = float(assume_heading_deg) % 360.0
        heading = np.full(n, assumed_heading_deg)
        pitch, roll = np.zeros(n), np.zeros(n)
        heading_source = (
            f"assumed (--assume-heading-deg {assume_heading_deg:g}; no orientation in the bag), "
            "pitch and roll taken as 0"
        )
    segment = navigation_segments(t)
    navigation: Navigation
    if nav is not None and nav.position_enu_m is not None:
        pos = np.column_stack([np.interp(t_unix, nav.t_s, nav.position_enu_m[:, i]) for i in range(3)])
        assert nav_conn is not None
        position_source = f"{nav_conn.topic} ({nav_conn.msgtype}), taken as ENU (REP-105), interpolated"
        navigation = "absolute"
    else:
        v_enu = np.einsum("nij,nj->ni", body_to_world(heading, pitch, roll), pings.velocity_frd_m_s[keep])
        pos = integrate_velocity(v_enu, t, segment)
        position_source = (
            "dead reckoning of the DVL velocity (no position in the bag; the start is 0, 0, 0); "
            f"{int(np.isfinite(pings.velocity_frd_m_s[keep]).all(axis=1).sum())} of {n} pings with a velocity"
        )
        navigation = "dead_reckoned"
    ranges = pings.ranges_m[keep]
    samples = Samples(
        t_s=t,
        east_m=pos[:, 0],
        north_m=pos[:, 1],
        up_m=pos[:, 2],
        heading_deg=np.asarray(heading, dtype=float),
        pitch_deg=np.asarray(pitch, dtype=float),
        roll_deg=np.asarray(roll, dtype=float),
        ranges_m=ranges,
        altitude_m=pings.altitude_m[keep],
        segment=segment,
    )
    dt_s = np.diff(t)
    meta = DiveMeta(
        site=bag.stem,
        beams=pings.beams,
        offset_body_m=offset_body_m,
        rate_hz=float(1.0 / np.median(dt_s)),
        noise=Noise(dvl_range_frac=0.01, dvl_range_m=0.02, position_m=1.0, attitude_deg=0.5),
        navigation=navigation,
        extra={
            "source": {
                "format": f"{storage} bag",
                "file": bag.name,
                "t0_unix_s": t0,
                "dvl_topic": dvl_conn.topic,
                "dvl_type": dvl_conn.msgtype,
                "nav_topic": nav_conn.topic if nav_conn else None,
                "imu_topic": imu_conn.topic if imu_conn else None,
                "time_offsets_s": offsets,
                "beams": pings.beam_source,
                "position": position_source,
                "attitude": heading_source,
                "assumed_heading_deg": assumed_heading_deg,
            }
        },
    )
    with atomic_dir(out) as tmp:
        write_dive(tmp, meta, samples)
    gap_at = np.flatnonzero(np.diff(segment) > 0)
    valid = np.isfinite(ranges)
    return RosbagImportSummary(
        bag=bag.name,
        storage=storage,
        topics=topics,
        dvl_topic=dvl_conn.topic,
        dvl_type=dvl_conn.msgtype,
        nav_topic=nav_conn.topic if nav_conn else None,
        imu_topic=imu_conn.topic if imu_conn else None,
        beam_source=pings.beam_source,
        pings_read=len(pings.t_s),
        samples=n,
        dropped_time=dropped_time,
        dropped_outside_nav=dropped_outside,
        not_velocity=pings.not_velocity,
        beams_valid=tuple(int(v) for v in valid.sum(axis=0)),
        with_three_beams=int((valid.sum(axis=1) >= 3).sum()),
        t0_unix_s=t0,
        duration_s=float(t[-1]),
        position_source=position_source,
        heading_source=heading_source,
        navigation=navigation,
        segments=int(segment[-1]) + 1,
        gap_threshold_s=gap_threshold_s(t),
        gaps=tuple((float(t[i]), float(t[i + 1] - t[i])) for i in gap_at),
        time_offsets_s=offsets,
    )
