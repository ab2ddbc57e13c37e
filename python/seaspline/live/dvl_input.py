"""Every live DVL as one stream of events for the loop (docs/live.md "Inputs"):

- :class:`DvlPing`: one ping's slant ranges along the DVL's beams (:attr:`DvlInput.beams`,
  the body frame of :mod:`seaspline.frames`), its altitude and both time stamps;
- :class:`DvlPose`: the DVL's own navigation (``--nav dvl``): a Water Linked
  ``position_local`` report (its dead reckoning and attitude), or for an RDI DVL the
  ensemble's heading, pitch and roll with the bottom-track velocity integrated here, which
  comes just before that ensemble's ping.

Each input hands every byte it receives to ``raw`` (the recording's raw stream, in the file
named :attr:`DvlInput.raw_name`). Frames: a Water Linked ``position_local`` is x forward-at-
reset (north here), y right (east), z down, yaw clockwise from x (the DVL's dead-reckoning
frame; north only when the DVL was given a heading, docs/live.md).
"""

from __future__ import annotations

import collections
import math
import statistics
from collections.abc import Callable, Iterator
from typing import NamedTuple, Protocol

import numpy as np

from seaspline.io.dead_reckoning import GAP_MEDIAN_FACTOR, GAP_MIN_S
from seaspline.io.dive import Beam
from seaspline.io.pd0 import janus_beams, vehicle_attitude, vertical_altitude_m
from seaspline.io.waterlinked import A50_BEAMS, DeadReckoningReport, VelocityReport
from seaspline.live.dvl_reader import WaterLinkedReader
from seaspline.live.pd0_reader import ByteSource, Pd0Ensemble, Pd0Reader

NAN = math.nan
#: PD0 dead reckoning's gap rule takes the median of the last this many ensemble intervals (the
#: importer's takes the whole log's; the two agree on any log of up to this many ensembles).
INTERVALS_KEPT = 1000
RawSink = Callable[[float, bytes], None]


class DvlPing(NamedTuple):
    """One ping: ranges (n_beams,) m, NaN where a beam has none."""

    t_receive_s: float
    #: The DVL's own time stamp (Unix s), NaN when it gives none.
    t_sensor_s: float
    ranges_m: tuple[float, ...]
    altitude_m: float
    #: The DVL's velocity over the bottom in its own frame (forward, starboard, down), m/s,
    #: when it has one (Water Linked, bottom lock) ...
    velocity_body_m_s: tuple[float, float, float] | None = None
    #: ... or already east/north, m/s (RDI, from bottom track).
    velocity_en_m_s: tuple[float, float] | None = None
    #: When the DVL sent the report by its own clock (Unix s; Water Linked
    #: ``time_of_transmission``), NaN when it does not say.
    t_transmission_s: float = NAN

    @property
    def valid_beams(self) -> int:
        """Beams with a range."""
        return sum(1 for r in self.ranges_m if math.isfinite(r))


class DvlPose(NamedTuple):
    """The DVL's navigation: ENU metres of its own frame, compass degrees."""

    t_receive_s: float
    east_m: float
    north_m: float
    up_m: float
    heading_deg: float
    pitch_deg: float
    roll_deg: float
    #: Navigation segment: a new one after a gap the dead reckoning did not integrate over.
    segment: int = 0


class DvlInput(Protocol):
    """A DVL as the loop reads it."""

    #: Beam geometry, known once the first ping arrived (PD0: from the fixed leader).
    beams: tuple[Beam, ...] | None
    raw_name: str

    def events(self, stop: Callable[[], bool]) -> Iterator[DvlPing | DvlPose]: ...

    @property
    def mounting_rotation_deg(self) -> float | None:
        """The rotation the DVL reports it is mounted with, degrees clockwise from the bow
        (None: it does not say)."""
        ...

    def input_line(self) -> str:
        """What the input read, one line for the live summary (lines or ensembles, and what
        could not be used, by reason)."""
        ...

    def close(self) -> None: ...


class WaterLinkedInput:
    """A Water Linked DVL-A50 / A125 (:class:`~seaspline.live.dvl_reader.WaterLinkedReader`)."""

    beams: tuple[Beam, ...] | None = A50_BEAMS
    raw_name = "dvl.jsonl"

    def __init__(self, host: str, port: int, raw: RawSink | None = None) -> None:
        self.reader = WaterLinkedReader(host, port, raw=raw)

    def events(self, stop: Callable[[], bool]) -> Iterator[DvlPing | DvlPose]:
        """Pings (velocity reports) and poses (``position_local``)."""
        for rec in self.reader.reports(stop):
            r = rec.report
            if isinstance(r, VelocityReport):
                tov, tot = r.time_of_validity_us, r.time_of_transmission_us
                yield DvlPing(
                    rec.t_receive_s,
                    tov * 1e-6 if tov is not None else NAN,
                    tuple(float(x) for x in r.ranges_m),
                    r.altitude_m,
                    (r.vx_m_s, r.vy_m_s, r.vz_m_s) if r.velocity_valid else None,
                    t_transmission_s=tot * 1e-6 if tot is not None else NAN,
                )
            elif isinstance(r, DeadReckoningReport):
                yield DvlPose(
                    rec.t_receive_s, r.y_m, r.x_m, -r.z_m, r.yaw_deg % 360.0, r.pitch_deg, r.roll_deg
                )

    @property
    def mounting_rotation_deg(self) -> float | None:
        """The DVL's ``mounting_rotation_offset`` from its ``get_config`` reply, degrees
        clockwise from the bow (None until a reply with one arrived)."""
        cfg = self.reader.config
        value = cfg.get("mounting_rotation_offset") if isinstance(cfg, dict) else None
        if isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value):
            return float(value)
        return None

    def input_line(self) -> str:
        """Lines read, reports parsed, unusable lines by reason."""
        return self.reader.counts.line()

    def close(self) -> None:
        """Close the connection."""
        self.reader.close()


class Pd0Input:
    """An RDI DVL's PD0 stream (:class:`~seaspline.live.pd0_reader.Pd0Reader`). Dead
    reckoning as the PD0 importer's (:mod:`seaspline.io.pd0`), causally: each ensemble moves
    by its velocity over the ground times the time since the previous one, holding the last
    good velocity without lock, and a step longer than the gap threshold (the importer's rule
    on the last :data:`INTERVALS_KEPT` intervals) starts a new segment without moving."""

    raw_name = "dvl.pd0"

    def __init__(
        self, source: ByteSource, *, pace: bool = False, speed: float = 1.0, raw: RawSink | None = None
    ) -> None:
        self.reader = Pd0Reader(source, pace=pace, speed=speed, raw=raw)
        self.beams: tuple[Beam, ...] | None = None
        self._en = np.zeros(2)
        self._velocity = np.zeros(2)
        self._last_t = NAN
        # The last INTERVALS_KEPT intervals: a day's ensembles would grow the list (and the
        # median taken at every ensemble) without bound.
        self._intervals: collections.deque[float] = collections.deque(maxlen=INTERVALS_KEPT)
        self.segment = 0

    def _gap(self, dt_s: float) -> bool:
        median = statistics.median(self._intervals) if self._intervals else 0.0
        return dt_s > max(GAP_MEDIAN_FACTOR * median, GAP_MIN_S)

    def _pose(self, e: Pd0Ensemble) -> DvlPose:
        v = np.asarray(e.velocity_en_m_s)
        t = e.t_sensor_s
        if math.isfinite(t) and math.isfinite(self._last_t) and t > self._last_t:
            dt = t - self._last_t
            if self._gap(dt):
                # As the importer: the segment's first ensemble does not move, and its velocity
                # (zero without lock) is the one held after it.
                self.segment += 1
                self._velocity = v if np.isfinite(v).all() else np.zeros(2)
            else:
                self._intervals.append(dt)
                if np.isfinite(v).all():
                    self._velocity = v
                self._en = self._en + self._velocity * dt
        elif not math.isfinite(self._last_t) and np.isfinite(v).all():
            self._velocity = v
        if math.isfinite(t) and not (math.isfinite(self._last_t) and t <= self._last_t):
            self._last_t = t
        h, p, r = vehicle_attitude(
            e.fixed, np.array([e.heading_deg]), np.array([e.pitch_deg]), np.array([e.roll_deg])
        )
        return DvlPose(
            e.t_receive_s,
            float(self._en[0]),
            float(self._en[1]),
            -e.depth_m,
            float(h[0]) % 360.0,
            float(p[0]),
            float(r[0]),
            self.segment,
        )

    def events(self, stop: Callable[[], bool]) -> Iterator[DvlPing | DvlPose]:
        """For each ensemble its pose, then its ping (slant ranges along the Janus beams)."""
        for e in self.reader.ensembles(stop):
            if self.beams is None:
                self.beams = janus_beams(e.fixed)
            yield self._pose(e)
            bt = np.array([e.bt_range_m])
            cos_tilt = math.cos(math.radians(self.beams[0].tilt_deg))
            altitude = vertical_altitude_m(
                bt, np.array([e.heading_deg]), np.array([e.pitch_deg]), np.array([e.roll_deg])
            )
            v_en = e.velocity_en_m_s
            yield DvlPing(
                e.t_receive_s,
                e.t_sensor_s,
                tuple(float(r) / cos_tilt for r in bt[0]),
                float(altitude[0]),
                velocity_en_m_s=v_en if all(map(math.isfinite, v_en)) else None,
            )

    @property
    def mounting_rotation_deg(self) -> float | None:
        """None: the beam geometry is the PD0's own (its fixed leader)."""
        return None

    def input_line(self) -> str:
        """Ensembles read and the damage skipped."""
        c = self.reader.counts
        return (
            f"DVL: {c.ensembles} PD0 ensembles, {c.bad_checksum} with a bad checksum, {c.truncated} "
            f"truncated, {c.garbage_bytes} bytes between ensembles skipped"
        )

    def close(self) -> None:
        """Close the source."""
        self.reader.close()
