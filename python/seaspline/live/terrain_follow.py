"""Terrain following in process: ``sim-vehicle``'s closed loop (the survey's vehicle, route,
A50 beams and DVL model; :func:`seaspline.closedloop.loop.run_survey`) with its height flown by
ArduSub's SURFTRAK or ALT_HOLD (:mod:`seaspline.live.sim_vertical`), fed by what ``seaspline
live`` would send (:mod:`seaspline.live.map_altitude`, on the live loop's step over the site's
a-priori DEM), with no sockets and no wall clock: the statistical test and the measurements of
docs/results.md "Terrain-following altitude".

Feeds: ``"dvl"`` (SURFTRAK on the DVL's raw altitude, the BlueOS extension), ``"map"``
(SURFTRAK on the map's guarded range), ``"althold"`` (ALT_HOLD on the map's depth targets).
The heading is the lagging uphill pilot's (``survey --controller pilot``).
"""

from __future__ import annotations

import dataclasses
import math
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray
from scipy.ndimage import gaussian_filter

from seaspline.errors import SettingsError
from seaspline.live.ardusub_vertical import VerticalParams
from seaspline.live.map_altitude import (
    DEFAULT_LOOKAHEAD_S,
    MAX_DISTANCE_CM,
    MIN_DISTANCE_CM,
    MapAltitude,
    min_beam_vertical_m,
)
from seaspline.live.sim_vertical import SimVertical

F64 = NDArray[np.float64]
Feed = Literal["dvl", "map", "althold"]
#: Metrics skip this first part of a run (SURFTRAK takes its target, the map starts), s.
SETTLE_S = 30.0


@dataclass(frozen=True)
class FollowConfig:
    """One in-process run (m, s). ``dem_shift_m`` moves the a-priori DEM the map starts from
    (east, north, up): a wrong map."""

    site: str = "rocky-reef"
    seed: int = 1
    feed: Feed = "map"
    speed_m_s: float = 0.3
    duration_s: float = 240.0
    altitude_m: float = 3.0
    lookahead_s: float = DEFAULT_LOOKAHEAD_S
    min_altitude_m: float = 1.0
    cp_per_km: float = 50.0
    dem_shift_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    guard_margin_m: float = 0.0
    beam_relief: bool = True
    #: A wrong map, injected after the step: its surface read displaced by (east, north) and
    #: this much deeper (up < 0), m; the DEM shift above is mostly learnt away by the map.
    map_fault_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    vertical: VerticalParams = field(default_factory=VerticalParams)


class _Probe:
    """The survey's command source: the pilot's heading; per ping, the live step and the
    altitude source, and what SURFTRAK / ALT_HOLD gets."""

    def __init__(self, cfg: FollowConfig, dem_path: Path, sim: SimVertical, pilot_lag_s: float) -> None:
        from seaspline.io.dem import read_dem

        self.cfg, self.sim, self.dem_path = cfg, sim, dem_path
        self.dem = read_dem(dem_path)
        self.pilot: Any = None
        self.pilot_lag_s = pilot_lag_s
        self.step_: Any = None
        self.source = MapAltitude(
            source="dvl" if cfg.feed == "dvl" else "map",
            lookahead_s=cfg.lookahead_s,
            altitude_m=cfg.altitude_m if cfg.feed == "althold" else None,
            min_altitude_m=cfg.min_altitude_m,
            guard_margin_m=cfg.guard_margin_m,
            beam_relief=cfg.beam_relief,
        )
        self.rows: list[tuple[float, ...]] = []

    def _new_step(self, ranges: F64, en: tuple[float, float], heading: float, t_s: float) -> Any:
        from seaspline.io.dive import Noise
        from seaspline.replay.config import RunConfig
        from seaspline.replay.step_factory import build_live_step

        run = RunConfig(init="dem", cp_per_km=self.cfg.cp_per_km, relief_memory=False, footprint_blend=True)
        return build_live_step(
            run,
            Noise(),
            ranges,
            dem=self.dem,
            dem_file=self.dem_path,
            start_en=en,
            first_heading_deg=heading,
            t0_s=t_s,
            max_records=1000,
        )

    def step(self, obs: Any, dt_s: float) -> tuple[float, F64 | None]:
        from seaspline.closedloop.controllers import PilotSource

        if self.pilot is None:
            self.pilot = PilotSource(obs.ping.heading_deg, self.pilot_lag_s, 3.0)
        t = float(obs.ping.t_s)
        ranges = np.asarray(obs.ping.ranges_m, dtype=float)
        dirs = np.asarray(obs.ping.directions, dtype=float)
        pos = np.asarray(obs.ping.dvl_position_m, dtype=float)
        valid = ranges[np.isfinite(ranges)]
        # The DVL's altitude as the sim-vehicle's Water Linked report gives it.
        raw = math.cos(math.radians(22.5)) * float(valid.mean()) if len(valid) else math.nan
        self.sim.dvl_altitude(raw)
        if self.step_ is None and np.isfinite(ranges).any():
            self.step_ = self._new_step(ranges, (float(pos[0]), float(pos[1])), obs.ping.heading_deg, t)
        if self.step_ is not None:
            # The terrain follower's map is the DVL's: the step runs at the DVL's position.
            ping = obs.ping._replace(t_s=t, position_m=pos, dvl_position_m=pos.copy())
            self.step_.step(ping)
        f = self.step_.f if self.step_ is not None else None
        surface = f.local_surface if f is not None else None
        if surface is not None and any(self.cfg.map_fault_m):
            surface = _FaultySurface(surface, self.cfg.map_fault_m)
        sample = self.source.ping(t, pos, dirs, ranges, raw, surface)
        sent = sample.range_m
        if self.cfg.feed == "map" and math.isfinite(sent):
            self.sim.distance_sensor(round(sent * 100.0), MIN_DISTANCE_CM, MAX_DISTANCE_CM, 25)
        target_up = math.nan
        if self.cfg.feed == "althold":
            target_up = self.source.depth_target_up_m(sample, float(pos[2]))
            if math.isfinite(target_up):
                self.sim.depth_target(target_up, 0b110111111011)
        self.rows.append(
            (
                t,
                float(pos[2]),
                sent,
                sample.guard_m,
                sample.map_range_m,
                raw,
                target_up,
                self.sim.rangefinder_target_m,
            )
        )
        heading, normal = self.pilot.step(obs, dt_s)
        return float(heading), normal


class _Hit:
    def __init__(self, range_m: F64) -> None:
        self.range_m = range_m


class _FaultySurface:
    """A map surface displaced by (east, north) and raised by up (negative: deeper), m, for
    vertical rays (what :class:`MapAltitude` casts)."""

    def __init__(self, surface: Any, fault_m: tuple[float, float, float]) -> None:
        self.surface, self.fault = surface, np.asarray(fault_m, dtype=float)

    def intersect(self, origins: F64, directions: F64, max_range_m: float = 1.0e4) -> _Hit:
        o = np.asarray(origins, dtype=float) - np.array([self.fault[0], self.fault[1], self.fault[2]])
        return _Hit(np.asarray(self.surface.intersect(o, directions, max_range_m=max_range_m).range_m))


def follow_terrain(cfg: FollowConfig) -> dict[str, Any]:
    """Fly ``cfg``; returns ``series`` (per ping: t_s, up_m, sent_m, guard_m, map_range_m,
    dvl_altitude_m, target_up_m, rftarget_m, ground_up_m (the truth under the vehicle),
    follow_up_m (its 2 m-smoothed large-scale shape)) and ``metrics`` (:func:`altitude_metrics`)."""
    from seaspline.closedloop.loop import SurveyConfig, run_survey, site_survey_setup
    from seaspline.io.dem import Dem, read_dem
    from seaspline.io.waterlinked import A50_BEAMS
    from seaspline.live.sim_site import write_a_priori_dem

    if cfg.feed not in ("dvl", "map", "althold"):
        raise SettingsError(f"feed {cfg.feed!r}: expected dvl, map or althold")
    survey = SurveyConfig(
        seed=cfg.seed,
        duration_s=cfg.duration_s,
        speed_m_s=cfg.speed_m_s,
        altitude_m=cfg.altitude_m,
        controller="pilot",
        beams=tuple((b.azimuth_deg, b.tilt_deg) for b in A50_BEAMS),
    )
    terrain, dem, waypoints = site_survey_setup(cfg.site, cfg.seed)
    sim = SimVertical(
        "althold" if cfg.feed == "althold" else "surftrak",
        "mavlink" if cfg.feed == "map" else "dvl",
        target_m=cfg.altitude_m,
        params=cfg.vertical,
    )
    with tempfile.TemporaryDirectory(prefix="seaspline-follow-") as tmp:
        path = write_a_priori_dem(dem, Path(tmp) / "dem.tif")
        if any(cfg.dem_shift_m):
            from seaspline.io.dem import write_dem

            d = read_dem(path)
            de, dn, du = cfg.dem_shift_m
            write_dem(Dem(d.east_m + de, d.north_m + dn, d.up_m + du, d.crs), path)
        probe = _Probe(cfg, path, sim, survey.pilot_lag_s)
        result = run_survey(survey, terrain, waypoints, dem, source=probe, vertical=sim.up_at)
    rows = np.array(probe.rows, dtype=float)
    names = ("t_s", "up_m", "sent_m", "guard_m", "map_range_m", "dvl_altitude_m", "target_up_m", "rftarget_m")
    series = {k: rows[:, i] for i, k in enumerate(names)}
    # The truth under the vehicle: its true position is the navigated one less the navigation
    # error, which run_survey does not return; the route is known, so take it from there.
    from seaspline.closedloop.loop import _route

    en = np.array([_route(waypoints, cfg.speed_m_s * t) for t in series["t_s"]])
    follow = gaussian_filter(terrain.smooth_m, 2.0 / terrain.spacing_m)
    series["ground_up_m"] = terrain.sample(terrain.up_m, en)
    series["follow_up_m"] = terrain.sample(follow, en)
    metrics = altitude_metrics(series, cfg.altitude_m)
    metrics.update(
        {
            "site": cfg.site,
            "seed": cfg.seed,
            "feed": cfg.feed,
            "speed_m_s": cfg.speed_m_s,
            "lookahead_s": cfg.lookahead_s,
            "dem_shift_m": list(cfg.dem_shift_m),
            "map_fault_m": list(cfg.map_fault_m),
            "guarded": probe.source.guarded,
            "fallbacks": probe.source.fallbacks,
            "sent_map": probe.source.sent_map,
            "depth_floored": probe.source.depth_floored,
        }
    )
    return {"series": series, "metrics": metrics, "survey": result["metrics"]}


def altitude_metrics(series: dict[str, F64], target_m: float) -> dict[str, Any]:
    """After :data:`SETTLE_S`: the altitude over the truth's large-scale shape (2 m-smoothed,
    what the survey follows) less ``target_m`` (RMS and p99 of its magnitude), the same over
    the truth itself, the least altitude over the truth, and the pings whose sent range
    exceeded the beams' minimum (the guard; must be 0)."""
    t = series["t_s"]
    keep = t > min(SETTLE_S, 0.25 * float(t[-1]))
    up = series["up_m"][keep]
    err_follow = up - series["follow_up_m"][keep] - target_m
    err_truth = up - series["ground_up_m"][keep] - target_m
    sent, guard = series["sent_m"], series["guard_m"]
    both = np.isfinite(sent) & np.isfinite(guard)
    return {
        "rms_m": float(np.sqrt(np.mean(err_follow**2))),
        "p99_m": float(np.percentile(np.abs(err_follow), 99)),
        "rms_truth_m": float(np.sqrt(np.mean(err_truth**2))),
        "min_altitude_m": float(np.min(up - series["ground_up_m"][keep])),
        "guard_violations": int(np.sum(sent[both] > guard[both] + 1e-9)),
        "pings": len(t),
    }


def compare(
    site: str, seed: int, speed_m_s: float, duration_s: float = 240.0, **overrides: Any
) -> dict[str, dict[str, Any]]:
    """The three feeds on one site, seed and speed: metrics by feed."""
    out = {}
    for feed in ("dvl", "map", "althold"):
        cfg = dataclasses.replace(
            FollowConfig(site=site, seed=seed, speed_m_s=speed_m_s, duration_s=duration_s),
            feed=feed,
            **overrides,
        )
        out[feed] = follow_terrain(cfg)["metrics"]
    return out


__all__ = ["FollowConfig", "altitude_metrics", "compare", "follow_terrain", "min_beam_vertical_m"]
