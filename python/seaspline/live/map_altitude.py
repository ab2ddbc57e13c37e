"""Terrain-following altitude from the map (``seaspline live --altitude-source``, ``--altitude``;
docs/live.md "Terrain-following altitude").

Per DVL ping, after the step:

- the **map's range**: the vertical distance from the DVL to the step's map surface
  (``ReplayStep.f.local_surface``, the survey-scale B-spline at the run's knot density, with
  its bias) below the point the vehicle reaches ``lookahead_s`` later at its horizontal
  velocity (the pings' own track, low-passed), corrected by the map's local error as the
  last 8 s of beams measured it (:class:`BeamRelief`): a map that is too deep or shifted is
  put back on the ground the beams see, and the rocks of the last metres are kept;
- the **guard**: the smallest vertical range any valid beam of this ping measured (slant range
  times the beam's downward component). The range sent is never more than the guard, so a
  map that is too deep, or shifted, can never make SURFTRAK descend into ground the beams see;
- with no map (not started, the vertical ray misses it, a range that is not finite or beyond
  the rangefinder's maximum) the DVL's own altitude goes instead, flagged and counted
  (``fallbacks``);
- ALT_HOLD depth targets (``--altitude M``): the map's surface height ahead plus M, never below
  the highest ground the beams see plus ``min_altitude_m``.

``--altitude-source dvl`` sends the DVL's raw altitude, as the BlueOS Water Linked extension
does (``bluerobotics/BlueOS-Water-Linked-DVL`` @ 0aca939cc7a6b05b5ce82c8f4f21fc7d09ef9fde,
``dvl-a50/mavlink2resthelper.py``: DISTANCE_SENSOR min 0, max 5000 cm, laser, PITCH_270,
skipped when the altitude is -1).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from seaspline.choices import AltitudeSource
from seaspline.errors import LiveConfigError
from seaspline.live.ardusub_vertical import RANGEFINDER_FILT_HZ
from seaspline.live.mavlink_out import MavlinkCommander, mavlink
from seaspline.replay.step import PingInput

F64 = NDArray[np.float64]
#: The look-ahead by default: the time constant of ArduSub's rangefinder low-pass (0.64 s at
#: RANGEFINDER_WPNAV_FILT_HZ 0.25) plus 0.3 s of link and control, s.
DEFAULT_LOOKAHEAD_S = 1.0 / (2.0 * math.pi * RANGEFINDER_FILT_HZ) + 0.3
#: DISTANCE_SENSOR limits the map's range is sent with, cm (those of the BlueOS extension's
#: max; the min is the A50's shortest range).
MIN_DISTANCE_CM = 5
MAX_DISTANCE_CM = 5000
#: The horizontal velocity's low-pass, s (the pings' positions carry navigation noise).
VELOCITY_TAU_S = 2.0


class AltitudeSample(NamedTuple):
    """What one ping gives: the range to send (NaN: nothing), m, and why."""

    t_s: float
    #: The range to send, m (NaN: none).
    range_m: float
    #: "map", "map-guarded" (the guard set it), "dvl" (the raw altitude by choice) or
    #: "dvl-fallback" (no valid map), or "none".
    source: str
    #: The map's vertical range ahead, m (NaN: no map).
    map_range_m: float
    #: The smallest beam-derived vertical range of this ping, m (NaN: no valid beam).
    guard_m: float
    #: The DVL's own altitude, m.
    dvl_altitude_m: float
    #: The map's surface height ahead, m (NaN: no map).
    surface_up_m: float


def beam_vertical_ranges_m(ranges_m: F64, directions: F64) -> F64:
    """Each beam's vertical range (k,), m: slant range times the beam's downward component
    (world-frame unit vectors, z up); NaN where there is no range."""
    r = np.asarray(ranges_m, dtype=float)
    d = np.asarray(directions, dtype=float)
    v = r * np.maximum(-d[:, 2], 0.0)
    return np.where(np.isfinite(r) & (r > 0), v, np.nan)


def min_beam_vertical_m(ranges_m: F64, directions: F64) -> float:
    """The guard: the smallest beam-derived vertical range, m (NaN without a valid beam)."""
    v = beam_vertical_ranges_m(ranges_m, directions)
    return float(np.nanmin(v)) if np.isfinite(v).any() else math.nan


class BeamRelief:
    """The map's local error as the beams measure it: the vertical residuals (hit height less
    the map's height at the hit) of the last ``capacity`` valid beams within ``window_s``, and
    their locally linear, Gaussian-weighted least-squares value at a point (``length_m``).

    A survey-scale map (knots metres apart) cannot hold the rocks of the next metre, and a map
    that is wrong (misregistered, a datum off) is wrong by a smooth offset; both are in these
    residuals. They are taken against the map as it is at the query (it is updated every
    ping). The locally linear fit (not a weighted mean) keeps a point near the edge of the
    hits, the look-ahead point under the vehicle's bow, from being pulled to the hits behind.
    """

    def __init__(self, capacity: int = 160, window_s: float = 8.0, length_m: float = 1.5) -> None:
        self.capacity, self.window_s, self.length_m = capacity, window_s, length_m
        self._rows = np.full((capacity, 4), np.nan)  # t_s, east_m, north_m, up_m of each hit
        self._next = 0

    def add(self, t_s: float, hits_m: F64) -> None:
        """The valid beams' hit points ``hits_m`` (k, 3) of the ping at ``t_s``."""
        hits = np.asarray(hits_m, dtype=float).reshape(-1, 3)
        for e, n, up in hits[np.isfinite(hits).all(1)]:
            self._rows[self._next] = (t_s, e, n, up)
            self._next = (self._next + 1) % self.capacity

    def at(self, t_s: float, east_north_m: F64, surface: object) -> tuple[float, int]:
        """The residual against ``surface`` (a SplineSurface) at ``east_north_m`` (2,), m (up:
        the ground is that much above the map), and the number of hits that weighed in (0:
        NaN, fewer than 4 within 3 lengths in the window)."""
        rows = self._rows[np.isfinite(self._rows[:, 0]) & (self._rows[:, 0] > t_s - self.window_s)]
        dx = rows[:, 1:3] - np.asarray(east_north_m, dtype=float)[None, :]
        d2 = (dx**2).sum(1)
        near = d2 < (3.0 * self.length_m) ** 2
        if near.sum() < 4:
            return math.nan, 0
        rows, dx, d2 = rows[near], dx[near], d2[near]
        above = rows[:, 1:4] + np.array([0.0, 0.0, 50.0])
        down = np.tile([0.0, 0.0, -1.0], (len(rows), 1))
        hit = surface.intersect(above, down, max_range_m=100.0)  # type: ignore[attr-defined]
        r: F64 = np.asarray(hit.range_m, dtype=np.float64)
        ok = np.isfinite(r)
        if ok.sum() < 4:
            return math.nan, 0
        dz = r[ok] - 50.0  # the hit above the map's surface below it
        w = np.exp(-0.5 * d2[ok] / self.length_m**2)
        a = np.column_stack([np.ones(int(ok.sum())), dx[ok]])
        # A small ridge on the slopes: hits along one line leave the cross-track slope free.
        lhs = (a * w[:, None]).T @ a + np.diag([0.0, 1e-3, 1e-3]) * w.sum()
        coef = np.linalg.solve(lhs, (a * w[:, None]).T @ dz)
        return float(coef[0]), int(ok.sum())


@dataclass
class MapAltitude:
    """The altitude source of the module docstring, one :meth:`ping` per stepped DVL ping.

    Parameters
    ----------
    source : "off", "dvl" or "map"
        What to send as DISTANCE_SENSOR.
    lookahead_s : float
        How far ahead along the velocity the map is read, s.
    altitude_m : float, optional
        ALT_HOLD depth targets at this altitude above the map, m (None: none).
    min_altitude_m : float
        The depth target's floor above the highest ground the beams see, m.
    max_range_m : float
        Map ranges beyond this are not valid (the rangefinder's maximum), m.
    """

    source: AltitudeSource = "off"
    lookahead_s: float = DEFAULT_LOOKAHEAD_S
    altitude_m: float | None = None
    min_altitude_m: float = 1.0
    max_range_m: float = MAX_DISTANCE_CM / 100.0
    #: The guard allows the map's range this far beyond the beams' minimum, m (0: never more).
    guard_margin_m: float = 0.0
    #: Correct the map's range and surface by the beams' recent residuals (:class:`BeamRelief`;
    #: ``live --no-altitude-beam-relief`` turns it off).
    beam_relief: bool = True
    #: Pings that sent the map's range, those the guard cut, those that fell back to the DVL's
    #: altitude, and those with nothing to send.
    sent_map: int = 0
    guarded: int = 0
    fallbacks: int = 0
    nothing: int = 0
    #: Depth targets made and those the floor raised.
    depth_targets: int = 0
    depth_floored: int = 0
    _last: tuple[float, float, float] | None = field(default=None, repr=False)
    _relief: BeamRelief = field(default_factory=BeamRelief, repr=False)
    _velocity_en: F64 = field(default_factory=lambda: np.zeros(2), repr=False)

    def __post_init__(self) -> None:
        if self.source not in ("off", "dvl", "map"):
            raise LiveConfigError(f"--altitude-source {self.source!r}: expected off, dvl or map")
        if not (math.isfinite(self.lookahead_s) and self.lookahead_s >= 0.0):
            raise LiveConfigError(f"--altitude-lookahead-s must be >= 0, got {self.lookahead_s}")
        if self.altitude_m is not None and not self.altitude_m > 0.0:
            raise LiveConfigError(f"--altitude must be positive, got {self.altitude_m}")
        if not self.min_altitude_m >= 0.0:
            raise LiveConfigError(f"--min-altitude-m must be >= 0, got {self.min_altitude_m}")
        if self.altitude_m is not None and self.altitude_m < self.min_altitude_m:
            raise LiveConfigError(
                f"--altitude {self.altitude_m} is below --min-altitude-m {self.min_altitude_m}"
            )

    @property
    def active(self) -> bool:
        """Whether anything is sent (a range or depth targets)."""
        return self.source != "off" or self.altitude_m is not None

    def _velocity(self, t_s: float, east_m: float, north_m: float) -> F64:
        if self._last is not None:
            t0, e0, n0 = self._last
            dt = t_s - t0
            if 0.0 < dt < 5.0:
                v = np.array([east_m - e0, north_m - n0]) / dt
                a = 1.0 - math.exp(-dt / VELOCITY_TAU_S)
                self._velocity_en = self._velocity_en + a * (v - self._velocity_en)
            elif dt >= 5.0:
                self._velocity_en = np.zeros(2)
        self._last = (t_s, east_m, north_m)
        return self._velocity_en

    def map_range_m(
        self, surface: object | None, dvl_position_m: F64, velocity_en: F64
    ) -> tuple[float, float]:
        """The vertical range from the DVL to ``surface`` (a SplineSurface, or None) below the
        point ``lookahead_s`` ahead, and the surface's height there, m (NaN: no hit)."""
        if surface is None:
            return math.nan, math.nan
        p = np.asarray(dvl_position_m, dtype=float).copy()
        p[:2] += velocity_en * self.lookahead_s
        hit = surface.intersect(p[None, :], np.array([[0.0, 0.0, -1.0]]), max_range_m=self.max_range_m)  # type: ignore[attr-defined]
        r = float(hit.range_m[0])
        if not (math.isfinite(r) and r > 0.0):
            return math.nan, math.nan
        return r, float(p[2] - r)

    def _ground_ahead(self, t_s: float, surface: object | None, pos: F64, vel: F64) -> tuple[float, float]:
        """The vertical range to the map ``lookahead_s`` ahead and its ground height there, m,
        both corrected by the beams' relief when it is on (NaN: no map there)."""
        map_r, surface_up = self.map_range_m(surface, pos, vel)
        if self.beam_relief and surface is not None and math.isfinite(map_r):
            dz, _n = self._relief.at(t_s, pos[:2] + vel * self.lookahead_s, surface)
            if math.isfinite(dz):
                map_r, surface_up = map_r - dz, surface_up + dz
        return map_r, surface_up

    def ping(
        self,
        t_s: float,
        dvl_position_m: F64,
        directions: F64,
        ranges_m: F64,
        dvl_altitude_m: float,
        surface: object | None,
    ) -> AltitudeSample:
        """One ping: world-frame beam ``directions`` (k, 3), slant ``ranges_m`` (k,), the DVL's
        own altitude and the step's map surface (``step.f.local_surface``; None before the map
        starts)."""
        pos = np.asarray(dvl_position_m, dtype=float)
        vel = self._velocity(t_s, float(pos[0]), float(pos[1]))
        guard = min_beam_vertical_m(ranges_m, directions)
        if self.beam_relief:
            r = np.asarray(ranges_m, dtype=float)
            ok = np.isfinite(r) & (r > 0)
            self._relief.add(t_s, pos[None, :] + r[ok, None] * np.asarray(directions, dtype=float)[ok])
        map_r, surface_up = self._ground_ahead(t_s, surface, pos, vel)
        raw = dvl_altitude_m if math.isfinite(dvl_altitude_m) and dvl_altitude_m > 0 else math.nan
        if self.source == "map" and math.isfinite(map_r):
            if math.isfinite(guard) and map_r > guard + self.guard_margin_m:
                rng, why = guard + self.guard_margin_m, "map-guarded"
                self.guarded += 1
            else:
                rng, why = map_r, "map"
            self.sent_map += 1
        elif self.source == "map":
            rng, why = raw, "dvl-fallback"
            if math.isfinite(raw):
                self.fallbacks += 1
        elif self.source == "dvl":
            rng, why = raw, "dvl"
        else:
            rng, why = math.nan, "none"
        if self.source != "off" and not math.isfinite(rng):
            self.nothing += 1
            why = "none"
        return AltitudeSample(t_s, rng, why, map_r, guard, dvl_altitude_m, surface_up)

    def depth_target_up_m(self, sample: AltitudeSample, dvl_up_m: float) -> float:
        """The ALT_HOLD target height (m up, the vehicle's local frame) for ``sample``: the map's
        surface ahead plus ``altitude_m``, never below the highest ground the beams see
        (``dvl_up_m`` - guard) plus ``min_altitude_m``; without a map, the DVL's altitude's
        ground plus ``altitude_m``; NaN when there is neither."""
        if self.altitude_m is None:
            return math.nan
        ground = sample.surface_up_m
        if not math.isfinite(ground) and math.isfinite(sample.dvl_altitude_m) and sample.dvl_altitude_m > 0:
            ground = dvl_up_m - sample.dvl_altitude_m
        if not math.isfinite(ground):
            return math.nan
        target = ground + self.altitude_m
        if math.isfinite(sample.guard_m):
            floor = dvl_up_m - sample.guard_m + self.min_altitude_m
            if target < floor:
                target = floor
                self.depth_floored += 1
        self.depth_targets += 1
        return target

    def summary_line(self) -> str:
        """One line for the live summary."""
        relief = ", beam relief" if self.beam_relief else ""
        parts = [f"altitude ({self.source}, look-ahead {self.lookahead_s:.2f} s{relief}):"]
        if self.source == "map":
            parts.append(
                f"{self.sent_map} map ranges ({self.guarded} cut to the beams' minimum), "
                f"{self.fallbacks} DVL altitude fallbacks (no valid map), {self.nothing} with nothing to send"
            )
        elif self.source == "dvl":
            parts.append(f"DVL altitude, {self.nothing} pings with none")
        if self.altitude_m is not None:
            parts.append(
                f"; {self.depth_targets} depth targets at {self.altitude_m:g} m "
                f"({self.depth_floored} raised to --min-altitude-m {self.min_altitude_m:g})"
            )
        return " ".join(parts)


def send_altitude(
    link: MavlinkCommander,
    source: MapAltitude,
    ping: PingInput,
    dvl_altitude_m: float,
    step_map: object | None,
) -> AltitudeSample:
    """The live loop's hook, once per stepped ping: :meth:`MapAltitude.ping` on the step's map
    (``step.f``, None before it starts), then DISTANCE_SENSOR (``source.source`` dvl or map)
    and the ALT_HOLD depth target (``source.altitude_m``) on ``link``."""
    surface = getattr(step_map, "local_surface", None) if step_map is not None else None
    pos = np.asarray(ping.dvl_position_m, dtype=float)
    sample = source.ping(ping.t_s, pos, ping.directions, ping.ranges_m, dvl_altitude_m, surface)
    if source.source != "off" and math.isfinite(sample.range_m):
        kind = (
            mavlink.MAV_DISTANCE_SENSOR_UNKNOWN
            if sample.source.startswith("map")
            else mavlink.MAV_DISTANCE_SENSOR_ULTRASOUND
        )
        link.send_distance_sensor(sample.range_m, MIN_DISTANCE_CM, MAX_DISTANCE_CM, kind)
    if source.altitude_m is not None:
        up = source.depth_target_up_m(sample, float(pos[2]))
        if math.isfinite(up):
            link.send_depth_target(up)
    return sample
