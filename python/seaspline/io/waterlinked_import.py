"""A Water Linked DVL's raw TCP JSON stream imported as a dive folder (``seaspline import
waterlinked FILE``; docs/formats.md "Water Linked JSON").

The file holds one JSON report per line, either as the DVL sent it (``nc 192.168.2.95 16171 >
dvl.jsonl``) or as ``seaspline live --record`` keeps it (``raw/dvl.jsonl``: ``{"t_receive_s":
..., "line": "..."}``). Every protocol version is read by the live loop's own parser
(:func:`seaspline.io.waterlinked.parse_report`): ``json_v1`` (velocity reports without a
``type``, no time stamps, no dead reckoning) to ``json_v3.x``.

- Pings: the velocity reports (``velocity``; ``velocity_water`` has no bottom ranges and is
  skipped), their slant ``distance`` per transducer along the A50's beams.
- Time, per ping, by the first the stream has for every ping: ``time_of_validity`` (the DVL's
  clock), the recorder's ``t_receive_s``, else the reports' own ``time`` (ms since the
  previous report) summed from 0. A ping whose time does not increase is dropped and counted.
- Beams: the A50's, turned by the ``mounting_rotation_offset`` of a ``get_config`` reply in the
  stream (``seaspline live`` asks for one on every connection; 0 without).
- Navigation: the DVL's dead reckoning (``position_local``: x forward at its reset, taken as
  north, y east, z down; roll, pitch, yaw) interpolated to the pings (by ``ts`` against the
  validity times, else in stream order); without it (json_v1 firmware) the velocity over the
  bottom integrated (:mod:`seaspline.io.dead_reckoning`) with ``assume_heading_deg`` (zero
  pitch and roll), which must then be given.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from seaspline.errors import NoHeadingError, WaterLinkedFormatError
from seaspline.frames import body_to_world
from seaspline.io.atomic import atomic_dir
from seaspline.io.dead_reckoning import gap_threshold_s, integrate_velocity, navigation_segments
from seaspline.io.dive import Beam, DiveMeta, Navigation, Noise, Samples, write_dive
from seaspline.io.output_folder import check_output_folder
from seaspline.io.waterlinked import A50_BEAMS, DeadReckoningReport, VelocityReport, parse_report

F64 = NDArray[np.float64]
#: At most this many bytes a line (the live reader's limit); a longer one is refused.
MAX_LINE_BYTES = 1 << 20


@dataclass(frozen=True)
class WaterLinkedImportSummary:
    """What an import read, used and dropped."""

    file: str
    lines: int
    pings: int
    samples: int
    dead_reckoning_reports: int
    other_reports: int
    unusable_lines: dict[str, int]
    dropped_time: int
    formats: tuple[str, ...]
    time_source: str
    position_source: str
    #: The beams' turn from the stream's get_config reply (``mounting_rotation_offset``), deg.
    mounting_rotation_deg: float
    navigation: Navigation
    segments: int
    gap_threshold_s: float

    def summary_lines(self) -> list[str]:
        """The import's summary, a line each."""
        unusable = ", ".join(f"{n} {why}" for why, n in sorted(self.unusable_lines.items())) or "none"
        return [
            f"{self.file}: {self.lines} lines, protocol {', '.join(self.formats) or 'none'}",
            f"  {self.pings} velocity reports, {self.dead_reckoning_reports} dead-reckoning reports, "
            f"{self.other_reports} other reports; unusable lines: {unusable}",
            f"  {self.samples} samples ({self.dropped_time} dropped: time not increasing)",
            f"  time: {self.time_source}",
            f"  beams: the A50's, turned {self.mounting_rotation_deg:g} deg clockwise (the stream's "
            "get_config mounting_rotation_offset; 0 when it has none)",
            f"  position: {self.position_source} ({self.navigation}; {self.segments} navigation "
            f"segment(s), gap threshold {self.gap_threshold_s:.1f} s)",
        ]


def _lines(path: Path) -> list[tuple[float, str]]:
    """(t_receive_s or NaN, JSON line) per non-empty line, unwrapping the recorder's format."""
    out: list[tuple[float, str]] = []
    with open(path, "rb") as f:
        for number, raw in enumerate(f, start=1):
            if len(raw) > MAX_LINE_BYTES:
                raise WaterLinkedFormatError(f"{path}: line {number} is over {MAX_LINE_BYTES} bytes")
            text = raw.decode("utf-8", "replace").strip()
            if not text:
                continue
            t_receive = math.nan
            if text.startswith('{"t_receive_s"'):
                try:
                    rec = json.loads(text)
                    t_receive, text = float(rec["t_receive_s"]), str(rec["line"]).strip()
                except (json.JSONDecodeError, KeyError, TypeError, ValueError):
                    pass  # not the recorder's wrapper after all: parsed (and judged) as it is
            out.append((t_receive, text))
    return out


def import_waterlinked(
    path: str | os.PathLike[str],
    out: str | os.PathLike[str],
    *,
    assume_heading_deg: float | None = None,
    overwrite: bool = False,
) -> WaterLinkedImportSummary:
    """Write the dive folder ``out`` (atomically) from the Water Linked JSON lines in ``path``
    (module docstring).

    Raises
    ------
    WaterLinkedFormatError
        No velocity report with a range, or a line over :data:`MAX_LINE_BYTES`.
    NoHeadingError
        No dead reckoning in the stream (json_v1) and no ``assume_heading_deg``.
    """
    p = Path(path)
    if not p.is_file():
        raise WaterLinkedFormatError(f"{p}: no such file")
    check_output_folder(out, "dive", (path,), overwrite)
    lines = _lines(p)
    unusable: dict[str, int] = {}
    formats: set[str] = set()
    pings: list[tuple[float, float, float, VelocityReport]] = []  # (tov, t_receive, t_sum, report)
    poses: list[tuple[float, int, DeadReckoningReport]] = []  # (ts, index of the next ping, report)
    other = 0
    rotation_deg = 0.0  # the DVL's mounting_rotation_offset, from a get_config reply in the stream
    t_sum = 0.0
    for t_receive, text in lines:
        try:
            report = parse_report(text)
        except WaterLinkedFormatError as exc:
            why = str(exc).split(":", 1)[0][:60]
            unusable[why] = unusable.get(why, 0) + 1
            continue
        formats.add(getattr(report, "format", "?"))
        if isinstance(report, VelocityReport) and not report.water_track:
            t_sum += report.time_ms * 1e-3 if math.isfinite(report.time_ms) else math.nan
            tov = report.time_of_validity_us * 1e-6 if report.time_of_validity_us is not None else math.nan
            pings.append((tov, t_receive, t_sum, report))
        elif isinstance(report, DeadReckoningReport):
            poses.append((report.ts_s, len(pings), report))
        else:
            other += 1
            result = getattr(report, "result", None)
            if getattr(report, "response_to", "") == "get_config" and isinstance(result, dict):
                value = result.get("mounting_rotation_offset")
                if isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value):
                    rotation_deg = float(value)
    if not any(np.isfinite(r.ranges_m).any() for *_, r in pings):
        raise WaterLinkedFormatError(
            f"{p}: no velocity report with a range among {len(lines)} lines "
            f"({len(pings)} velocity reports; unusable: {unusable or 'none'})"
        )
    if not poses and assume_heading_deg is None:
        raise NoHeadingError(
            f"{p}: no dead reckoning (position_local) in the stream, as json_v1 firmware sends "
            "none; give --assume-heading-deg to integrate the velocity with a fixed heading"
        )
    columns = np.array([(a, b, c) for a, b, c, _ in pings], dtype=float).reshape(len(pings), 3)
    sources = (
        "the DVL's time_of_validity",
        "the recorder's receive time",
        "the reports' own 'time' (ms since the previous) summed",
    )
    found = [k for k in range(3) if np.isfinite(columns[:, k]).all()]
    if found:
        t_all, time_source = columns[:, found[0]], sources[found[0]]
    else:
        t_all, time_source = np.arange(len(pings), dtype=float), "none in the stream: the ping index (s)"
    on_dvl_clock = bool(found) and found[0] == 0
    keep = np.zeros(len(t_all), dtype=bool)
    last = -math.inf
    for i, t in enumerate(t_all):
        if t > last:
            keep[i], last = True, t
    reports = [r for (*_, r), k in zip(pings, keep, strict=True) if k]
    t = t_all[keep]
    n = len(t)
    ranges = np.array([r.ranges_m for r in reports], dtype=float).reshape(n, len(A50_BEAMS))
    segment = navigation_segments(t - t[0])
    navigation: Navigation = "dead_reckoned"
    if poses:
        # The pose's own time where the pings have the DVL's clock, else its place in the stream.
        by_clock = on_dvl_clock and all(math.isfinite(ts) for ts, _, _ in poses)
        index = np.arange(len(pings), dtype=float)
        x = np.array([ts if by_clock else float(np.interp(i - 0.5, index, t_all)) for ts, i, _ in poses])
        order = np.argsort(x, kind="stable")
        x = x[order]
        dr = [poses[j][2] for j in order]
        east = np.interp(t, x, [r.y_m for r in dr])
        north = np.interp(t, x, [r.x_m for r in dr])
        up = -np.interp(t, x, [r.z_m for r in dr])
        yaw = np.degrees(np.unwrap(np.radians([r.yaw_deg for r in dr])))
        heading = np.interp(t, x, yaw) % 360.0
        pitch = np.interp(t, x, [r.pitch_deg for r in dr])
        roll = np.interp(t, x, [r.roll_deg for r in dr])
        position_source = (
            f"the DVL's dead reckoning (position_local, {len(poses)} reports), interpolated "
            f"{'by its ts' if by_clock else 'in stream order'}"
        )
    else:
        assert assume_heading_deg is not None
        heading = np.full(n, float(assume_heading_deg) % 360.0)
        pitch, roll = np.zeros(n), np.zeros(n)
        v_body = np.array(
            [(r.vx_m_s, r.vy_m_s, r.vz_m_s) if r.velocity_valid else (math.nan,) * 3 for r in reports],
            dtype=float,
        ).reshape(n, 3)
        v_enu = np.einsum("nij,nj->ni", body_to_world(heading, pitch, roll), v_body)
        pos = integrate_velocity(v_enu, t - t[0], segment)
        east, north, up = pos[:, 0], pos[:, 1], pos[:, 2]
        position_source = (
            f"the velocity over the bottom integrated with an assumed heading (--assume-heading-deg "
            f"{assume_heading_deg:g}; no position_local in the stream), pitch and roll 0"
        )
    altitude = np.array([r.altitude_m if r.altitude_m > 0 else math.nan for r in reports], dtype=float)
    samples = Samples(
        t_s=t,
        east_m=np.asarray(east, dtype=float),
        north_m=np.asarray(north, dtype=float),
        up_m=np.asarray(up, dtype=float),
        heading_deg=np.asarray(heading, dtype=float),
        pitch_deg=np.asarray(pitch, dtype=float),
        roll_deg=np.asarray(roll, dtype=float),
        ranges_m=ranges,
        altitude_m=altitude,
        segment=segment,
    )
    dt = np.diff(t)
    meta = DiveMeta(
        site=p.stem,
        beams=tuple(Beam((b.azimuth_deg + rotation_deg) % 360.0, b.tilt_deg) for b in A50_BEAMS),
        rate_hz=float(1.0 / np.median(dt)) if len(dt) else None,
        noise=Noise(dvl_range_frac=0.01, dvl_range_m=0.02, position_m=1.0, attitude_deg=0.5),
        navigation=navigation,
        extra={"source": {"format": "Water Linked JSON", "file": p.name, "protocol": sorted(formats)}},
    )
    with atomic_dir(out) as tmp:
        write_dive(tmp, meta, samples)
    return WaterLinkedImportSummary(
        file=p.name,
        lines=len(lines),
        pings=len(pings),
        samples=n,
        dead_reckoning_reports=len(poses),
        other_reports=other,
        unusable_lines=unusable,
        dropped_time=int((~keep).sum()),
        formats=tuple(sorted(formats)),
        time_source=time_source,
        position_source=position_source,
        mounting_rotation_deg=rotation_deg,
        navigation=navigation,
        segments=int(segment[-1]) + 1,
        gap_threshold_s=gap_threshold_s(t),
    )
