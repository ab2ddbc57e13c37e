"""The dive folder (docs/formats.md): ``dive.json`` + ``samples.csv`` (+ optional
``dem.tif``/``dem.asc``, + ``truth/`` for simulated dives). Reading validates everything and
names the file, line and column of the first problem."""

from __future__ import annotations

import csv
import hashlib
import json
import math
import os
import warnings
from collections.abc import Iterator
from dataclasses import dataclass, field, fields
from functools import cached_property
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal, NamedTuple, get_args

import numpy as np
from numpy.typing import NDArray

from seaspline.errors import DiveFormatError
from seaspline.frames import beam_directions_world, beam_vectors_body, lever_arm_world, world_hits_m
from seaspline.io.atomic import atomic_open

if TYPE_CHECKING:
    from seaspline.io.sensors import Sensor

F64 = NDArray[np.float64]
FORMAT = "seaspline-dive/1"
POSE_COLUMNS = ("t_s", "east_m", "north_m", "up_m", "heading_deg", "pitch_deg", "roll_deg")
OPTIONAL_COLUMNS = ("altitude_m", "pilot_heading_deg", "pilot_tilt_deg")
#: The simulated DVL and the dive format's default: four beams in an X, 30 deg from down
#: ((azimuth from forward toward starboard, tilt from down), degrees), the one table of it.
DEFAULT_BEAMS = ((45.0, 30.0), (135.0, 30.0), (225.0, 30.0), (315.0, 30.0))
#: The optional integer column: the navigation segment of each sample (0-based, non-decreasing).
SEGMENT_COLUMN = "segment"
#: The longest line of ``samples.csv`` read (a row of 20 beams is under 1000 characters).
MAX_LINE_CHARS = 1 << 16
#: The largest ``dive.json`` read (it holds a few hundred bytes of settings).
MAX_META_BYTES = 1 << 20
#: How the positions of ``samples.csv`` were made (``dive.json`` ``navigation``): ``absolute``
#: (tied to absolute fixes: GPS, USBL) or ``dead_reckoned`` (integrated velocity, so each
#: navigation segment has its own frame).
Navigation = Literal["absolute", "dead_reckoned"]


@dataclass(frozen=True)
class Beam:
    """One DVL beam: azimuth clockwise from body forward, tilt from body down (degrees)."""

    azimuth_deg: float
    tilt_deg: float


@dataclass(frozen=True)
class Noise:
    """Sensor noise settings (one sigma)."""

    dvl_range_frac: float = 0.005
    dvl_range_m: float = 0.02
    position_m: float = 0.5
    attitude_deg: float = 0.1


@dataclass
class DiveMeta:
    """Contents of ``dive.json``."""

    site: str
    beams: tuple[Beam, ...] = tuple(Beam(a, t) for a, t in DEFAULT_BEAMS)
    offset_body_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rate_hz: float | None = None
    crs: str | None = None
    noise: Noise = field(default_factory=Noise)
    site_box_m: tuple[float, float, float, float] | None = None
    #: How the positions were made; None = not stated (dive.json without ``navigation``).
    navigation: Navigation | None = None
    #: A dead-reckoned navigation's drift: its horizontal error's growth, percent of the
    #: distance run (dive.json ``navigation_drift_percent``); None = not stated.
    navigation_drift_percent: float | None = None
    extra: dict[str, Any] = field(default_factory=dict)


@dataclass
class Samples:
    """Columns of ``samples.csv``; every array has n rows, ``ranges_m`` is (n, k)."""

    t_s: F64
    east_m: F64
    north_m: F64
    up_m: F64
    heading_deg: F64
    pitch_deg: F64
    roll_deg: F64
    ranges_m: F64
    altitude_m: F64 | None = None
    pilot_heading_deg: F64 | None = None
    pilot_tilt_deg: F64 | None = None
    #: (n,) navigation segment per sample (0-based, non-decreasing); None = column absent.
    segment: NDArray[np.int64] | None = None

    def __len__(self) -> int:
        return len(self.t_s)

    @property
    def segment_ids(self) -> NDArray[np.int64]:
        """(n,) navigation segment per sample; all zeros when the column is absent."""
        if self.segment is None:
            return np.zeros(len(self.t_s), dtype=np.int64)
        return np.asarray(self.segment, dtype=np.int64)

    @property
    def position_m(self) -> F64:
        """(n, 3) navigated positions east, north, up."""
        return np.column_stack([self.east_m, self.north_m, self.up_m])

    def sha256(self) -> str:
        """The SHA-256 (hex) of the time, pose and range columns as float64: the same for a
        dive and its copy, different for another dive (``run.json`` ``dive_samples_sha256``)."""
        digest = hashlib.sha256()
        for a in (
            self.t_s,
            self.east_m,
            self.north_m,
            self.up_m,
            self.heading_deg,
            self.pitch_deg,
            self.roll_deg,
        ):
            digest.update(np.ascontiguousarray(a, dtype="<f8").tobytes())
        ranges = np.ascontiguousarray(self.ranges_m, dtype="<f8")
        digest.update(repr(ranges.shape).encode())
        digest.update(ranges.tobytes())
        return digest.hexdigest()


class BeamGeometry(NamedTuple):
    """A dive's beams in the world frame (:meth:`Dive.beam_geometry`)."""

    #: Unit beam vectors (k, 3) in the body frame (forward, starboard, down).
    body: F64
    #: The DVL's position (n, 3), ENU metres, per ping.
    dvl_position_m: F64
    #: Unit beam directions (n, k, 3), ENU, per ping.
    directions: F64


@dataclass
class Dive:
    """A dive folder read from disk."""

    path: Path
    meta: DiveMeta
    samples: Samples
    dem_path: Path | None

    @cached_property
    def sensors(self) -> list[Sensor]:
        """The dive's range sensors (``dive.json`` ``sensors``, kept in ``meta.extra``;
        docs/formats.md "Sensor store"), validated on first use; [] without them. Each
        sensor's pings are read when first asked for (``Sensor.data``)."""
        from seaspline.io.sensors import sensors_from_meta

        return sensors_from_meta(self.path, self.meta.extra.get("sensors"))

    def beam_geometry(self) -> BeamGeometry:
        """Where each ping's beams start and point (world ENU): the DVL's position, the
        navigation plus the lever arm turned by the attitude, and the beams' unit directions,
        from ``meta.beams`` and each sample's heading, pitch and roll."""
        s, meta = self.samples, self.meta
        body = beam_vectors_body([b.azimuth_deg for b in meta.beams], [b.tilt_deg for b in meta.beams])
        lever = lever_arm_world(s.heading_deg, s.pitch_deg, s.roll_deg, meta.offset_body_m)
        return BeamGeometry(
            body, s.position_m + lever, beam_directions_world(s.heading_deg, s.pitch_deg, s.roll_deg, body)
        )

    def beam_hits_m(self) -> F64:
        """Each ping's beam hits in the navigation frame (n, k, 3), m: the DVL's position plus
        each range along its beam (:meth:`beam_geometry`); NaN where the range is missing or
        not positive."""
        _, origin, dirs = self.beam_geometry()
        ranges = self.samples.ranges_m
        return world_hits_m(origin, np.where(ranges > 0, ranges, np.nan), dirs)

    def rows(self, rows: slice) -> Dive:
        """The dive cut to ``rows`` of every sample column (same folder, meta and DEM)."""
        s = self.samples
        cut = {f.name: (v[rows] if (v := getattr(s, f.name)) is not None else None) for f in fields(s)}
        return Dive(self.path, self.meta, Samples(**cut), self.dem_path)  # type: ignore[arg-type]


def _float(value: Any, path: Path, key: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise DiveFormatError(path, f"{key} must be a finite number, got {value!r}")
    return float(value)


def read_meta(path: str | os.PathLike[str]) -> DiveMeta:
    """Read and validate ``dive.json``."""
    p = Path(path)
    if p.is_file() and p.stat().st_size > MAX_META_BYTES:
        raise DiveFormatError(p, f"{p.stat().st_size} bytes; a dive.json is under {MAX_META_BYTES} bytes")
    try:
        raw = json.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise DiveFormatError(p, "missing (a dive folder needs dive.json and samples.csv)") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise DiveFormatError(p, f"not valid JSON ({exc})") from None
    if not isinstance(raw, dict):
        raise DiveFormatError(p, "must hold a JSON object")
    fmt = raw.get("format")
    if fmt != FORMAT:
        raise DiveFormatError(p, f"unknown format {fmt!r}; this version reads {FORMAT!r}")
    dvl = raw.get("dvl", {})
    if not isinstance(dvl, dict):
        raise DiveFormatError(p, "dvl must be an object")
    beams_raw = dvl.get("beams", [{"azimuth_deg": a, "tilt_deg": t} for a, t in DEFAULT_BEAMS])
    if not isinstance(beams_raw, list) or len(beams_raw) < 3:
        raise DiveFormatError(p, f"dvl.beams must list at least 3 beams, got {beams_raw!r}")
    beams = []
    for i, b in enumerate(beams_raw):
        if not isinstance(b, dict) or "azimuth_deg" not in b or "tilt_deg" not in b:
            raise DiveFormatError(p, f"dvl.beams[{i}] needs azimuth_deg and tilt_deg, got {b!r}")
        tilt = _float(b["tilt_deg"], p, f"dvl.beams[{i}].tilt_deg")
        if not 0.0 <= tilt < 90.0:
            raise DiveFormatError(p, f"dvl.beams[{i}].tilt_deg must be in [0, 90), got {tilt}")
        beams.append(Beam(_float(b["azimuth_deg"], p, f"dvl.beams[{i}].azimuth_deg"), tilt))
    off = dvl.get("offset_body_m", [0.0, 0.0, 0.0])
    if not isinstance(off, list) or len(off) != 3:
        raise DiveFormatError(p, f"dvl.offset_body_m must be [forward, starboard, down], got {off!r}")
    offset = tuple(_float(v, p, "dvl.offset_body_m") for v in off)
    noise_raw = raw.get("noise", {}) or {}
    noise = Noise(
        **{k: _float(v, p, f"noise.{k}") for k, v in noise_raw.items() if k in Noise.__dataclass_fields__}
    )
    box = raw.get("site_box_m")
    site_box = None
    if box is not None:
        if not isinstance(box, list) or len(box) != 4:
            raise DiveFormatError(p, f"site_box_m must be [e0, n0, e1, n1], got {box!r}")
        e0, n0, e1, n1 = (_float(v, p, "site_box_m") for v in box)
        if not (e1 > e0 and n1 > n0):
            raise DiveFormatError(p, f"site_box_m must have e1 > e0 and n1 > n0, got {box!r}")
        site_box = (e0, n0, e1, n1)
    rate = raw.get("rate_hz")
    nav = raw.get("navigation")
    if nav is not None and nav not in get_args(Navigation):
        raise DiveFormatError(
            p, f"navigation must be one of {', '.join(get_args(Navigation))} or absent, got {nav!r}"
        )
    drift_raw = raw.get("navigation_drift_percent")
    drift = None if drift_raw is None else _float(drift_raw, p, "navigation_drift_percent")
    if drift is not None and not (np.isfinite(drift) and drift >= 0.0):
        raise DiveFormatError(p, f"navigation_drift_percent must be finite and >= 0, got {drift_raw!r}")
    known = {
        "format",
        "site",
        "crs",
        "rate_hz",
        "dvl",
        "noise",
        "site_box_m",
        "navigation",
        "navigation_drift_percent",
    }
    return DiveMeta(
        site=str(raw.get("site", "")),
        beams=tuple(beams),
        offset_body_m=(offset[0], offset[1], offset[2]),
        rate_hz=None if rate is None else _float(rate, p, "rate_hz"),
        crs=None if raw.get("crs") is None else str(raw["crs"]),
        noise=noise,
        site_box_m=site_box,
        navigation=nav,
        navigation_drift_percent=drift,
        extra={k: v for k, v in raw.items() if k not in known},
    )


class CutRowWarning(UserWarning):
    """samples.csv ended in an incomplete row (dropped)."""


def read_samples(path: str | os.PathLike[str], n_beams: int) -> Samples:
    """Read and validate ``samples.csv`` for ``n_beams`` range columns."""
    p = Path(path)
    range_cols = tuple(f"range{i + 1}_m" for i in range(n_beams))
    if not p.exists():
        raise DiveFormatError(p, "missing")
    # A file that does not end in a newline was cut mid-row (a recording stopped by a crash,
    # docs/formats.md): its last row may be dropped, with a warning, if it is incomplete.
    with open(p, "rb") as fb:
        fb.seek(0, os.SEEK_END)
        size = fb.tell()
        if size:
            fb.seek(size - 1)
        cut_tail = size > 0 and fb.read(1) != b"\n"
    with open(p, newline="", encoding="utf-8") as f:
        reader = csv.reader(_bounded_lines(f, p))
        try:
            return _parse_samples(p, reader, range_cols, cut_tail)
        except csv.Error as exc:
            raise DiveFormatError(p, f"not CSV ({exc})", line=reader.line_num) from None


def _bounded_lines(f: Any, path: Path) -> Iterator[str]:
    """The lines of the text file ``f``, each read with a bound (a garbage file without newlines
    is never read whole); a line that is too long or not UTF-8 is a :class:`DiveFormatError`."""
    line_no = 0
    while True:
        try:
            line = f.readline(MAX_LINE_CHARS + 1)
        except UnicodeDecodeError as exc:
            # The text layer decodes ahead in blocks: find the line in the bytes.
            bad_line, offset, bad = _first_bad_utf8(path)
            raise DiveFormatError(
                path, f"not UTF-8 text: byte {bad!r} at offset {offset} ({exc.reason})", line=bad_line
            ) from None
        if not line:
            return
        line_no += 1
        if len(line) > MAX_LINE_CHARS and not line.endswith("\n"):
            raise DiveFormatError(
                path, f"line longer than {MAX_LINE_CHARS} characters, starting {line[:20]!r}", line=line_no
            )
        yield line


def _first_bad_utf8(path: Path) -> tuple[int, int, bytes]:
    """(line, byte offset in the file, the byte) of the first byte of ``path`` that is not
    UTF-8, read line by line with the bound of :data:`MAX_LINE_CHARS` (4 bytes a character)."""
    offset, line_no = 0, 1
    with open(path, "rb") as fb:
        while chunk := fb.readline(4 * MAX_LINE_CHARS + 4):
            try:
                chunk.decode("utf-8")
            except UnicodeDecodeError as exc:
                return line_no, offset + exc.start, chunk[exc.start : exc.start + 1]
            offset += len(chunk)
            line_no += chunk.endswith(b"\n")
    return line_no, offset, b""


def _count_lines(path: Path) -> int:
    """The number of lines of ``path`` (read in 1 MiB blocks)."""
    n_newlines = 0
    with open(path, "rb") as fb:
        while block := fb.read(1 << 20):
            n_newlines += block.count(b"\n")
    return n_newlines + 1  # the last line has no newline (only called for a cut file)


def _parse_samples(p: Path, reader: Any, range_cols: tuple[str, ...], cut_tail: bool) -> Samples:
    """The rows of ``samples.csv`` (after the header) validated into :class:`Samples`."""
    try:
        header = [h.strip() for h in next(reader)]
    except StopIteration:
        raise DiveFormatError(p, "empty file (no header)", line=1) from None
    for col in POSE_COLUMNS + range_cols:
        if col not in header:
            raise DiveFormatError(p, f"missing column (header has {', '.join(header)})", line=1, column=col)
    idx = {h: i for i, h in enumerate(header)}
    wanted = POSE_COLUMNS + range_cols + tuple(c for c in OPTIONAL_COLUMNS if c in idx)
    data: dict[str, list[float]] = {c: [] for c in wanted}
    segment: list[int] | None = [] if SEGMENT_COLUMN in idx else None
    for line_no, row in enumerate(reader, start=2):
        if not row or all(not c.strip() for c in row):
            continue
        if len(row) < len(header) and cut_tail and line_no == _count_lines(p):
            warnings.warn(
                f"{p}:{line_no}: last row cut short ({len(row)} of {len(header)} fields, no final "
                "newline: a recording stopped mid-write); dropped",
                CutRowWarning,
                stacklevel=3,
            )
            break
        if len(row) != len(header):
            hint = " (truncated line?)" if len(row) < len(header) else ""
            raise DiveFormatError(p, f"expected {len(header)} fields, got {len(row)}{hint}", line=line_no)
        for col in wanted:
            text = row[idx[col]].strip()
            try:
                value = float(text) if text else math.nan
            except ValueError:
                raise DiveFormatError(p, f"not a number: {text!r}", line=line_no, column=col) from None
            # A missing pose value (empty or nan: a sensor dropout) and a time that does not
            # increase are data faults the replay's input screen drops and counts
            # (seaspline.replay.screen); an infinite value or a missing time is a broken file.
            if col in POSE_COLUMNS and (math.isinf(value) or (col == "t_s" and not math.isfinite(value))):
                raise DiveFormatError(p, f"must be finite, got {text!r}", line=line_no, column=col)
            data[col].append(value)
        if segment is not None:
            segment.append(_segment(row[idx[SEGMENT_COLUMN]], segment, p, line_no))
    if not data["t_s"]:
        raise DiveFormatError(p, "no samples", line=2)
    arr = {k: np.asarray(v, dtype=float) for k, v in data.items()}
    ranges = np.column_stack([arr[c] for c in range_cols])
    return Samples(
        t_s=arr["t_s"],
        east_m=arr["east_m"],
        north_m=arr["north_m"],
        up_m=arr["up_m"],
        heading_deg=arr["heading_deg"],
        pitch_deg=arr["pitch_deg"],
        roll_deg=arr["roll_deg"],
        ranges_m=ranges,
        altitude_m=arr.get("altitude_m"),
        pilot_heading_deg=arr.get("pilot_heading_deg"),
        pilot_tilt_deg=arr.get("pilot_tilt_deg"),
        segment=None if segment is None else np.asarray(segment, dtype=np.int64),
    )


def _segment(cell: str, previous: list[int], path: Path, line_no: int) -> int:
    """One ``segment`` cell: an integer >= 0 (``2`` or ``2.0``), not below the previous row's."""
    text = cell.strip()
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and value == int(value) and value >= 0):
        raise DiveFormatError(
            path, f"must be an integer >= 0, got {text!r}", line=line_no, column=SEGMENT_COLUMN
        )
    if previous and int(value) < previous[-1]:
        raise DiveFormatError(
            path,
            f"segment must not decrease: {int(value)} after {previous[-1]}",
            line=line_no,
            column=SEGMENT_COLUMN,
        )
    return int(value)


def dem_in(folder: str | os.PathLike[str]) -> Path | None:
    """A dive folder's a-priori DEM (``dem.tif``, else ``dem.asc``), None without one."""
    d = Path(folder)
    return next((d / n for n in ("dem.tif", "dem.asc") if (d / n).exists()), None)


def read_dive(folder: str | os.PathLike[str]) -> Dive:
    """Read a dive folder."""
    d = Path(folder)
    if not d.exists():
        raise DiveFormatError(d, "not a dive folder: no such file or folder")
    if d.is_file():
        # Vendor logs and bags become dive folders by import first.
        raise DiveFormatError(
            d,
            "not a dive folder but a file; a PD0 log or a ROS bag is imported first: "
            f"seaspline import pd0|rosbag {d} --out DIVE",
        )
    meta = read_meta(d / "dive.json")
    samples = read_samples(d / "samples.csv", len(meta.beams))
    return Dive(d, meta, samples, dem_in(d))


def write_meta(path: str | os.PathLike[str], meta: DiveMeta) -> None:
    """Write ``dive.json`` atomically (unknown keys in ``meta.extra`` are kept)."""
    out: dict[str, Any] = {"format": FORMAT, "site": meta.site}
    if meta.crs is not None:
        out["crs"] = meta.crs
    if meta.rate_hz is not None:
        out["rate_hz"] = meta.rate_hz
    out["dvl"] = {
        "beams": [{"azimuth_deg": b.azimuth_deg, "tilt_deg": b.tilt_deg} for b in meta.beams],
        "offset_body_m": list(meta.offset_body_m),
    }
    out["noise"] = {k: getattr(meta.noise, k) for k in Noise.__dataclass_fields__}
    if meta.site_box_m is not None:
        out["site_box_m"] = list(meta.site_box_m)
    if meta.navigation is not None:
        out["navigation"] = meta.navigation
    if meta.navigation_drift_percent is not None:
        out["navigation_drift_percent"] = meta.navigation_drift_percent
    out.update(meta.extra)
    with atomic_open(path) as f:
        json.dump(out, f, indent=2)
        f.write("\n")


def write_columns(path: str | os.PathLike[str], columns: dict[str, NDArray[Any]]) -> None:
    """Write equal-length columns as CSV atomically (float64 round-trips exactly)."""
    names = list(columns)
    arrays = [np.asarray(columns[n]) for n in names]
    with atomic_open(path) as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(names)
        for row in zip(*arrays, strict=True):
            w.writerow(
                [
                    ""
                    if isinstance(v, float) and math.isnan(v)
                    else repr(float(v))
                    if isinstance(v, float | np.floating)
                    else int(v)
                    for v in row
                ]
            )


def read_columns(path: str | os.PathLike[str]) -> dict[str, F64]:
    """The columns of a CSV written by :func:`write_columns` (a result's ``commands.csv``),
    as float arrays; an empty cell is NaN."""
    with open(path, newline="", encoding="utf-8") as f:
        rows = list(csv.reader(f))
    header, body = rows[0], rows[1:]
    return {h: np.array([float(r[i]) if r[i] else np.nan for r in body]) for i, h in enumerate(header)}


def samples_columns(s: Samples) -> dict[str, NDArray[Any]]:
    """The CSV columns of ``s`` in docs/formats.md order (``segment`` last, when present)."""
    cols: dict[str, NDArray[Any]] = {c: getattr(s, c) for c in POSE_COLUMNS}
    for i in range(s.ranges_m.shape[1]):
        cols[f"range{i + 1}_m"] = s.ranges_m[:, i]
    for c in OPTIONAL_COLUMNS:
        v = getattr(s, c)
        if v is not None:
            cols[c] = v
    if s.segment is not None:
        cols[SEGMENT_COLUMN] = np.asarray(s.segment, dtype=np.int64)
    return cols


def write_dive(folder: str | os.PathLike[str], meta: DiveMeta, samples: Samples) -> Path:
    """Write ``dive.json`` and ``samples.csv`` into ``folder`` (created if needed)."""
    d = Path(folder)
    d.mkdir(parents=True, exist_ok=True)
    if samples.ranges_m.shape[1] != len(meta.beams):
        raise DiveFormatError(d, f"{samples.ranges_m.shape[1]} range columns for {len(meta.beams)} beams")
    if samples.segment is not None:
        seg = np.asarray(samples.segment)
        if seg.shape != (len(samples),) or not np.issubdtype(seg.dtype, np.integer):
            raise DiveFormatError(d, f"segment must be {len(samples)} integers, got {seg.dtype} {seg.shape}")
        if len(seg) and (seg.min() < 0 or np.any(np.diff(seg) < 0)):
            raise DiveFormatError(d, "segment must be >= 0 and non-decreasing")
    write_meta(d / "dive.json", meta)
    write_columns(d / "samples.csv", samples_columns(samples))
    return d
