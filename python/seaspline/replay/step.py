"""One step of the causal pipeline, the same for a replay and for live operation: a ping
(the vehicle's navigated position, the DVL's position and beams, its ranges) goes in; the
map is predicted, scored on this ping's ranges before they are used, updated, and the
spline command, the DVL-local command and the footprint blend come out, each appended to
:class:`StepRecord`. :func:`seaspline.replay.pipeline.run_dive` feeds it a dive's samples;
the live loop feeds it pings as they arrive, so a recording replays to the live commands.

Per ping, each phase a method of :class:`ReplayStep`: ``step`` screens the ping
(:mod:`seaspline.replay.screen`), then ``_step`` runs the rest in order:
``_restart_frame`` (a new map frame) -> ``_follow_track`` (the track's box) ->
``_predict_ranges`` (this ping's ranges predicted by the map, the relief memory, the
previous DVL plane, a flat floor and the survey scale, before the ping is used) -> the
maps' time update -> ``_dvl_local`` (the DVL-local command) -> ``_initialise_online``
(the first swath, without a DEM) -> ``_register`` (the DEM registration's B) ->
``_update`` (the map's update and the command) -> ``_blend`` (the footprint blend) ->
``_dvl_baselines`` (the DVL-local command and its low-pass).

Other range sensors (a multibeam: :mod:`seaspline.replay.rays`) come in between pings through
``add_rays``: predicted by the map before use, then one batch update of the map(s).
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from seaspline._core import (
    BEAM_REJECTED,
    BEAM_SKIPPED,
    BEAM_USED,
    Command,
    IntersectionResult,
    NormalLowPass,
    SplineSurface,
    command_from_normal,
    dvl_local_command,
    fit_plane,
)
from seaspline.frames import world_hits_m
from seaspline.io.sensors import RaySet
from seaspline.replay.ahead import NO_AHEAD, LookAhead
from seaspline.replay.config import RunConfig, command_radius_m
from seaspline.replay.footprint import FootprintBlend, FootprintTilt
from seaspline.replay.maps import Box, DenseMap, WindowedMap, plane_map
from seaspline.replay.predictors import SurveyScalePredictor, flat_prediction, plane_prediction
from seaspline.replay.rays import SensorTally, bin_rays
from seaspline.replay.registration import DemRegistration
from seaspline.replay.relief import ReliefMemory, surface_normals, vertical_residual_m
from seaspline.replay.screen import PingScreen
from seaspline.replay.survey_plane import PlanePrior, SurveyPlane
from seaspline.settings import FilterSettings

F64 = NDArray[np.float64]
#: The online map starts from a swath of at least this many DVL planes (over ``online_swath_s``
#: of bottom lock): never from one stray ping's plane.
MIN_SWATH_PLANES = 10
Estimator = DenseMap | WindowedMap
SeedMap = dict[str, object] | None


@dataclass
class StepRecord:
    """Per-sample outputs, as columns."""

    spline: list[Command] = field(default_factory=list)
    dvl: list[Command] = field(default_factory=list)
    dvl_lowpass: list[tuple[float, float, float, bool]] = field(default_factory=list)
    latency_s: list[float] = field(default_factory=list)
    #: The map's one-ping-ahead prediction (k,) per ping, m: the predicting level's surface
    #: with the relief memory's correction (docs/decisions/13-survey-scale-choice.md "Relief memory").
    predicted_range_m: list[F64] = field(default_factory=list)
    #: The same level's surface alone (k,) per ping, m.
    surface_predicted_range_m: list[F64] = field(default_factory=list)
    #: The relief memory's correlation length that predicted each ping, m (NaN: the surface
    #: alone predicted, or no prediction).
    relief_length_m: list[float] = field(default_factory=list)
    dvl_predicted_range_m: list[F64] = field(default_factory=list)
    flat_predicted_range_m: list[F64] = field(default_factory=list)
    #: The map's prediction from ``RunConfig.survey_lag_m`` of track earlier (k,) per ping, m.
    survey_predicted_range_m: list[F64] = field(default_factory=list)
    nis: list[float] = field(default_factory=list)
    beam_status: list[NDArray[np.int8]] = field(default_factory=list)
    #: The map's bias B after the update, m (NaN before the map starts).
    bias_m: list[F64] = field(default_factory=list)
    #: The DEM registration's horizontal covariance of B per sample, (east-east, east-north,
    #: north-north) m^2 (NaN without the registration or before the map starts).
    bias_cov_en_m2: list[tuple[float, float, float]] = field(default_factory=list)
    #: The filter's relief sigma after the update, m (NaN before the map starts).
    relief_sigma_m: list[float] = field(default_factory=list)
    #: The adaptive factor on the position noise after the update (NaN before the map starts).
    noise_scale: list[float] = field(default_factory=list)
    #: The survey-scale plane per sample, [relief sigma (m), correlation length (m), bins in
    #: the disc] (NaN where it did not set the command).
    survey_plane: list[tuple[float, float, float]] = field(default_factory=list)
    #: The footprint blend per sample (None where it is off or there is no command).
    footprint: list[FootprintTilt | None] = field(default_factory=list)
    #: The command ahead per sample (:mod:`seaspline.replay.ahead`): the point the vehicle
    #: reaches in 2 s (east, north m) and the map's normal there (NaN where there is none).
    ahead: list[tuple[float, float, float, float, float]] = field(default_factory=list)
    #: Each sample's time on the input screen's clock, s (a dropped ping: the last good time).
    t_s: list[float] = field(default_factory=list)


@dataclass(frozen=True)
class FineLevel:
    """The prediction level of a two-level map (docs/decisions/13-survey-scale-choice.md
    "Two-level map"): a second, finer map over the same pings at its own density and settings.
    It predicts each ping's ranges before the ping is used (``StepRecord.predicted_range_m``);
    the command level keeps the command, the footprint blend, the saved map and the filter's
    statistics.

    ``settings`` are the map's (B held with a DEM, as the command level's); ``dem_estimator``
    builds its DEM-initialised map at a start position (None: online, from the same plane as
    the command level).
    """

    cp_per_km: float
    settings: FilterSettings
    dem_estimator: Callable[[tuple[float, float]], Estimator] | None


class PingInput(NamedTuple):
    """One ping in world ENU metres and degrees."""

    t_s: float
    #: The vehicle's navigated position (3,), m.
    position_m: F64
    #: The DVL transducer's position (3,), m.
    dvl_position_m: F64
    #: Beam unit vectors (k, 3), world frame.
    directions: F64
    #: Slant ranges (k,), m (NaN or <= 0: no bottom lock).
    ranges_m: F64
    heading_deg: float
    #: The previous ping's altitude, m (NaN when unknown), for the flat-floor predictor.
    previous_altitude_m: float
    #: The navigation starts a new frame here (a dead-reckoned segment): restart the map.
    new_frame: bool = False


class ReplayStep:
    """The pipeline's state between pings, and the step.

    Parameters
    ----------
    cfg, settings : RunConfig, FilterSettings
        The run's settings and the filter's (resolved).
    k_beams : int
        Beams per ping.
    dem_estimator : callable, optional
        Builds the DEM-initialised map at a start position (east, north); None: online.
    new_registration : callable
        A fresh DEM registration (None without one), for every map frame.
    online_box : callable
        The site box of an online initialisation around a position (east, north).
    seed : dict, optional
        A stored map to start from (``prior_map``).
    first_heading_deg, t0_s : float
        The vehicle's heading at the first ping (the DVL command's held heading) and its time.
    max_records : int, optional
        Keep only (about) the last this many pings in :attr:`rec` (the live loop: memory stays
        flat however long it runs); None keeps every ping (a replay writes them all).
    fine : FineLevel, optional
        A second, prediction level (two-level map); None: one map does everything.
    screen : PingScreen, optional
        The input screen (None: a new one with ``cfg.screen``; a knot-spacing bank passes a
        :class:`~seaspline.replay.screen.ReplayedScreen`).
    score_only : bool
        Only the map, its range predictions and the command's projection (which moves an
        unbounded map's window; the command is the point's normal without the heading limit):
        no footprint blend, DVL-local plane prediction or low-pass (their records hold the
        invalid command and NaN). The map reads none of them, so its predictions are those of
        a full step; a knot-spacing bank scores candidates on predictions alone at about 0.6
        of the cost.
    """

    def __init__(
        self,
        cfg: RunConfig,
        settings: FilterSettings,
        k_beams: int,
        *,
        dem_estimator: Callable[[tuple[float, float]], Estimator] | None,
        new_registration: Callable[[], DemRegistration | None],
        online_box: Callable[[tuple[float, float]], Box],
        seed: SeedMap,
        first_heading_deg: float,
        t0_s: float,
        max_records: int | None = None,
        fine: FineLevel | None = None,
        screen: PingScreen | None = None,
        score_only: bool = False,
        dem_covers: Callable[[tuple[float, float]], bool] | None = None,
        survey_plane: tuple[SurveyPlane, PlanePrior] | None = None,
    ) -> None:
        self.cfg, self.settings, self.k_beams = cfg, settings, k_beams
        #: Whether the DEM lies under a position (east, north m): a DEM map starts only there.
        self.dem_covers = dem_covers
        self.dem_estimator, self.new_registration, self.online_box = (
            dem_estimator,
            new_registration,
            online_box,
        )
        self.seed = seed
        self.f: Estimator | None = None
        self.fine = fine
        #: The fine level's map (None: one level, or not started).
        self.g: Estimator | None = None
        self.registration = new_registration()
        self.box: Box = (math.nan, math.nan, math.nan, math.nan)
        self.rec = StepRecord()
        self.lowpass = NormalLowPass(cfg.dvl_lowpass_tau_s)
        self.survey = SurveyScalePredictor(cfg.survey_lag_m)
        self.look_ahead = LookAhead()
        #: The survey-scale update and the prior plane around a navigated position (east,
        #: north m) it updates (None: the command is the map's plane).
        self.survey_plane: SurveyPlane | None = None
        self.survey_prior: PlanePrior | None = None
        if survey_plane is not None:
            self.survey_plane, self.survey_prior = survey_plane
        # The blend tilts toward the 2 m footprint; by default only where the map sets the command
        # (docs/decisions/16-survey-scale-plane-update.md: it costs the survey scale).
        blend = cfg.footprint_blend if cfg.footprint_blend is not None else survey_plane is None
        self.blend = FootprintBlend(cfg.footprint_tau_s, cfg.footprint_error_tau_s) if blend else None
        self.swath_normals: list[F64] = []
        self.swath_hits: list[F64] = []
        # When the online swath's first DVL plane came: the swath is online_swath_s of bottom
        # lock, not of the frame (a log may begin minutes before its first range).
        self.swath_start_t: float | None = None
        #: Range-sensor pings in the first swath (:meth:`_sensor_swath`).
        self.swath_sensor_pings = 0
        self.swath_last_t: float | None = None
        self.prev_hit_uv: F64 | None = None
        self.last_plane: tuple[F64, F64] | None = None  # previous ping's DVL-local (normal, centroid)
        self.last_heading = first_heading_deg
        self.init_time = math.nan
        self.last_t: float | None = None
        self.done_stats: dict[str, int] = {}  # counters of the map frames already closed
        self.last_done: Estimator | None = None
        self.reinitialisations = 0
        self._started = False
        self._t0 = t0_s
        # The input screen (cfg.screen's thresholds); what it found is in self.screen.log.
        self.screen = screen if screen is not None else PingScreen(cfg.screen)
        self.score_only = score_only
        # The relief memory only predicts; a bank scoring surfaces goes without it.
        self.relief = ReliefMemory() if cfg.relief_memory and not score_only else None
        if max_records is not None and max_records < 1:
            raise ValueError(f"max_records must be >= 1 or None, got {max_records}")
        self.max_records = max_records
        #: Pings stepped so far (the records may hold fewer: ``max_records``).
        self.pings = 0
        self._pending_new_frame = False
        self._navigation_reset = False
        #: (east0, north0, east1, north1), m, of the screened positions stepped since the start
        #: or the last navigation reset (the result's surface stays within it: a ping the screen
        #: dropped, or the place before a reset, must not stretch it across the jump).
        self.track_box_m: tuple[float, float, float, float] | None = None
        #: ``track_box_m`` of the frame before the last navigation reset.
        self.last_done_track_box_m: tuple[float, float, float, float] | None = None
        #: Per range sensor (its id), what its pings did (:meth:`add_rays`).
        self.sensors: dict[str, SensorTally] = {}

    def sensor_summaries(self) -> dict[str, dict[str, Any]]:
        """Per range sensor, what its pings did (``metrics.json`` ``sensors``:
        :meth:`~seaspline.replay.rays.SensorTally.summary`); empty without one."""
        return {k: tally.summary() for k, tally in self.sensors.items()}

    def add_rays(self, rays: RaySet) -> None:
        """A range sensor's ping (``rays``, in the navigation frame of the DVL's pings): its
        ranges predicted by the map and by the sensor's previous ping (held back), then all its
        rays in one batch update of the map (and of the prediction level). Before the map
        starts, or in score-only steps, the ping is counted and left out."""
        tally = self.sensors.get(rays.sensor_id)
        if tally is None:
            tally = self.sensors[rays.sensor_id] = SensorTally(rays.sensor_id)
        tally.pings += 1
        tally.rays += len(rays.ranges_m)
        f = self.f
        if f is None and self.dem_estimator is None and not self.score_only:
            self._sensor_swath(rays)
        if f is None or self.score_only:
            tally.pings_before_map += f is None
            tally.previous = rays
            return
        k = len(rays.ranges_m)
        if k == 0:
            tally.previous = rays
            return
        origins = np.repeat(np.asarray(rays.origin_m, dtype=float)[None, :], k, 0)
        max_range_m = self.settings.max_range_m
        hit = f.local_surface.intersect(origins, rays.directions, max_range_m=max_range_m)
        # The prediction on record is the prediction level's, as for the DVL's beams.
        pred = hit
        if self.g is not None:
            pred = self.g.local_surface.intersect(origins, rays.directions, max_range_m=max_range_m)
        tally.predicted(rays, pred.range_m, max_range_m)
        used_rays = self._consistent_rays(rays, f, hit)
        # One super-ray per relief correlation cell (rays.bin_rays), each level at its own.
        binned = bin_rays(used_rays, self.settings.relief_correlation_m)
        window = f.map.window_origin if isinstance(f, WindowedMap) else None
        rep = f.update_rays(binned.origin_m, binned.directions, binned.ranges_m, binned.sigma_m)
        if isinstance(f, WindowedMap) and f.map.window_origin != window:
            # The window followed the swath: the DVL's warm start is in the old window's (u, v).
            self.prev_hit_uv = None
        status = np.asarray(rep.status)
        tally.used += int(np.sum(status == BEAM_USED))
        tally.rejected += int(np.sum(status == BEAM_REJECTED))
        tally.skipped += int(np.sum((status != BEAM_USED) & (status != BEAM_REJECTED)))
        tally.super_rays += len(binned.ranges_m)
        if self.g is not None and self.fine is not None:
            fine = bin_rays(used_rays, self.fine.settings.relief_correlation_m)
            self.g.update_rays(fine.origin_m, fine.directions, fine.ranges_m, fine.sigma_m)
        if self.survey_plane is not None:
            # The survey-scale plane bins every sounding, as it bins the DVL's hits (map frame).
            hits = used_rays.points_m() - np.asarray(f.bias, dtype=float)[None, :]
            self.survey_plane.add(rays.t_s, hits)
        tally.previous = rays

    def _start_frame(self, ping: PingInput) -> None:
        en = (float(ping.position_m[0]), float(ping.position_m[1]))
        self.swath_start_t = self.swath_last_t = None
        self.f = self.dem_estimator(en) if self.dem_estimator is not None else None
        self.g = None
        if self.f is not None and self.fine is not None and self.fine.dem_estimator is not None:
            self.g = self.fine.dem_estimator(en)
        if self.f is not None and math.isnan(self.init_time):
            self.init_time = ping.t_s

    def step(self, ping: PingInput) -> Command | None:
        """One ping; returns the spline command (None before the map starts, or when the
        input screen drops the ping)."""
        t0 = time.perf_counter()
        self.pings += 1
        if ping.new_frame and self._started:
            # Motion before a new navigation frame says nothing about motion after it.
            self.screen.reset()
            self._pending_new_frame = True
        attitude_ok = bool(np.isfinite(ping.directions).all() and np.isfinite(ping.dvl_position_m).all())
        scr = self.screen.screen(ping.t_s, ping.position_m, ping.heading_deg, attitude_ok, ping.ranges_m)
        if scr is None:
            self._dropped(t0)
            return None
        if not self._started and self.dem_estimator is not None and self.dem_covers is not None:
            en = (float(scr.position_m[0]), float(scr.position_m[1]))
            if not self.dem_covers(en):
                # A first fix off the DEM (a navigation far from the site, an outlier the screen
                # cannot yet tell): the DEM map starts at the first ping the DEM lies under.
                self.screen.log.add(scr.t_s, "off_dem", f"at ({en[0]:.0f}, {en[1]:.0f}) m")
                self._dropped(t0)
                return None
        if scr.after_gap:
            self.prev_hit_uv = None
        ping = ping._replace(
            t_s=scr.t_s,
            position_m=scr.position_m,
            dvl_position_m=ping.dvl_position_m + scr.position_correction_m,
            ranges_m=scr.ranges_m,
            new_frame=self._pending_new_frame or scr.new_frame,
        )
        self._navigation_reset = scr.new_frame
        self._pending_new_frame = False
        return self._step(ping, t0)

    def _remember_relief(
        self, level: Estimator, origins: F64, dirs: F64, measured: F64, status: NDArray[np.int8]
    ) -> None:
        """Score the relief memory's prediction on this ping's ``measured`` ranges (NaN: no
        return) and keep the residuals the updated surface leaves on the beams its update used."""
        assert self.relief is not None
        self.relief.score(measured)
        used = status == BEAM_USED
        if not used.any():
            return
        surface = level.local_surface
        hit = surface.intersect(origins[used], dirs[used], max_range_m=self.settings.max_range_m)
        dz = vertical_residual_m(measured[used], hit.range_m, surface_normals(surface, hit.uv), dirs[used])
        self.relief.remember(world_hits_m(origins[0], measured[used], dirs[used]), dz)

    def _bias_cov(self) -> tuple[float, float, float]:
        """The registration's horizontal covariance of B (ee, en, nn), m^2; NaN without it."""
        return _NO_BIAS_COV if self.registration is None else self.registration.estimate().cov_en_m2

    def _survey_command(
        self, cmd: Command, t: float, pos: F64, dvl_pos: F64, dirs: F64, ranges: F64, f: Estimator
    ) -> tuple[Command, tuple[float, float, float]]:
        """The command from the survey-scale plane (:mod:`seaspline.replay.survey_plane`) in
        place of the map's ``cmd``, where the map has one and the prior covers the position,
        and the plane's record (:attr:`StepRecord.survey_plane`)."""
        assert self.survey_plane is not None and self.survey_prior is not None
        bias = np.asarray(f.bias, dtype=float)
        hits = world_hits_m(dvl_pos, ranges, dirs) - bias[None, :]
        self.survey_plane.add(t, hits)
        if not cmd.valid:
            return cmd, _NO_SURVEY_PLANE
        # The hits and the DEM's plane are in the map's frame: so is the disc's centre (the
        # navigated position less B; with B held at zero, the navigated position itself).
        e, n = float(pos[0] - bias[0]), float(pos[1] - bias[1])
        prior = self.survey_prior(e, n, cmd.normal)
        if prior is None:
            return cmd, _NO_SURVEY_PLANE
        plane = self.survey_plane
        est = plane.estimate(t, e, n, prior)
        state = (plane.relief_sigma_m, plane.length_m, float(est.bins))
        heading_sigma = est.heading_sigma_deg
        # A heading the plane does not know holds, as the map's command does.
        held = not heading_sigma <= self.settings.max_heading_sigma_deg
        survey_cmd = command_from_normal(
            est.normal,
            90.0 if held else self.cfg.min_slope_deg,
            self.last_heading,
            heading_sigma,
            est.tilt_sigma_deg,
        )
        return survey_cmd, state

    def _dropped(self, t0: float) -> None:
        """The records of a ping the screen dropped: no command, no prediction, no update."""
        rec, k = self.rec, self.k_beams
        nan_k = np.full(k, np.nan)
        rec.t_s.append(self.screen.last_t_s if self.screen.last_t_s is not None else math.nan)
        rec.predicted_range_m.append(nan_k)
        rec.surface_predicted_range_m.append(nan_k)
        rec.relief_length_m.append(math.nan)
        rec.dvl_predicted_range_m.append(nan_k)
        rec.flat_predicted_range_m.append(nan_k)
        rec.survey_predicted_range_m.append(nan_k)
        rec.beam_status.append(np.full(k, BEAM_SKIPPED, dtype=np.int8))
        rec.bias_m.append(
            np.asarray(self.f.bias, dtype=float).copy() if self.f is not None else np.full(3, np.nan)
        )
        rec.bias_cov_en_m2.append(self._bias_cov() if self.f is not None else _NO_BIAS_COV)
        rec.relief_sigma_m.append(self.f.relief_sigma_m if self.f is not None else math.nan)
        rec.noise_scale.append(self.f.noise_scale if self.f is not None else math.nan)
        rec.spline.append(NO_COMMAND)
        rec.dvl.append(NO_COMMAND)
        rec.dvl_lowpass.append((np.nan, np.nan, np.nan, False))
        rec.footprint.append(None)
        rec.ahead.append(NO_AHEAD)
        rec.survey_plane.append(_NO_SURVEY_PLANE)
        rec.latency_s.append(time.perf_counter() - t0)
        self._trim()

    def _trim(self) -> None:
        """Drop the oldest records once there are twice ``max_records`` (amortised O(1))."""
        keep = self.max_records
        if keep is None or len(self.rec.t_s) < 2 * keep:
            return
        for f in dataclasses.fields(self.rec):
            column = getattr(self.rec, f.name)
            # The NIS is one value per used beam: keep the same share of it.
            n = keep * self.k_beams if f.name == "nis" else keep
            del column[: max(len(column) - n, 0)]

    def _step(self, ping: PingInput, t0: float) -> Command | None:
        """The phases of one screened ping, in order (the module docstring names them)."""
        self.rec.t_s.append(ping.t_s)
        first = not self._started
        if first:
            self._started = True
            self._start_frame(ping)
        elif ping.new_frame:
            self._restart_frame(ping)
        self._follow_track(ping)
        in_frame = not first and not ping.new_frame
        dt = ping.t_s - self.last_t if self.last_t is not None else 0.0
        origins = np.repeat(ping.dvl_position_m[None, :], self.k_beams, 0)
        pred = self._predict_ranges(ping, origins, in_frame)
        if self.f is not None and in_frame:
            self.f.predict(dt)
            if self.g is not None:
                self.g.predict(dt)
        dvl_cmd = self._dvl_local(ping)
        if self.f is None:
            self._initialise_online(ping, dvl_cmd)
        if self.f is not None and self.registration is not None:
            self._register(ping, dt, in_frame)
        measured = np.where(ping.ranges_m > 0, ping.ranges_m, np.nan)
        cmd: Command | None = None
        if self.f is not None:
            cmd = self._update(ping, origins, measured)
        else:
            self._no_map()
        self.rec.latency_s.append(time.perf_counter() - t0)
        self.rec.spline.append(cmd if cmd is not None else NO_COMMAND)
        self._blend(ping, cmd, dvl_cmd, pred, measured)
        if cmd is not None and cmd.valid:
            self.last_heading = cmd.heading_deg
        self._dvl_baselines(ping, dvl_cmd)
        self.last_t = ping.t_s
        self._trim()
        return cmd

    def _restart_frame(self, ping: PingInput) -> None:
        """A new dead-reckoned frame: restart the map as at the first sample."""
        if self.f is not None:
            self.done_stats = {k: self.done_stats.get(k, 0) + int(v) for k, v in self.f.stats.items()}
            self.last_done = self.f
        self.reinitialisations += 1
        self._start_frame(ping)
        self.registration = self.new_registration()
        if self.f is None:
            self.box = self.online_box((float(ping.position_m[0]), float(ping.position_m[1])))
        self.swath_normals, self.swath_hits = [], []
        self.swath_sensor_pings = 0
        self.prev_hit_uv, self.last_plane = None, None
        if self.blend is not None:
            self.blend.reset()
        self.survey.reset()
        self.look_ahead.reset()
        if self.survey_plane is not None:
            self.survey_plane.reset()
        if self.relief is not None:
            self.relief.reset()

    def _follow_track(self, ping: PingInput) -> None:
        """Grow the screened track's box (:attr:`track_box_m`) by this ping's position."""
        e, n = float(ping.position_m[0]), float(ping.position_m[1])
        if self.track_box_m is None or self._navigation_reset:
            # The map before a reset keeps its own box (the result may fall back to it).
            self.last_done_track_box_m = self.track_box_m
            self.track_box_m = (e, n, e, n)
        else:
            e0, n0, e1, n1 = self.track_box_m
            self.track_box_m = (min(e0, e), min(n0, n), max(e1, e), max(n1, n))

    def _predict_ranges(self, ping: PingInput, origins: F64, in_frame: bool) -> F64:
        """Record this ping's ranges as each predictor saw them before the ping is used (map,
        relief memory, previous DVL plane, flat floor, survey scale); returns the command
        level's own prediction (k,) m, which the footprint blend scores."""
        rec, settings, f, k_beams = self.rec, self.settings, self.f, self.k_beams
        dvl_pos, dirs = ping.dvl_position_m, ping.directions
        pred = np.full(k_beams, np.nan)
        if f is not None:
            f_surface = f.local_surface
            hit = f_surface.intersect(
                origins,
                dirs,
                max_range_m=settings.max_range_m,
                uv0=self.prev_hit_uv if self.prev_hit_uv is not None else None,
            )
            pred = hit.range_m
            if np.isfinite(hit.uv).all():
                self.prev_hit_uv = hit.uv
        # The one-ping-ahead prediction on record is the prediction level's, if there is one;
        # the footprint blend scores the command level's own (``pred``).
        surface_pred = pred
        level_view: tuple[SplineSurface, IntersectionResult] | None = None
        if self.g is not None:
            g_surface = self.g.local_surface
            level_view = (g_surface, g_surface.intersect(origins, dirs, max_range_m=settings.max_range_m))
            surface_pred = level_view[1].range_m
        elif f is not None:
            level_view = (f_surface, hit)
        rec.surface_predicted_range_m.append(surface_pred)
        if self.relief is not None and level_view is not None and in_frame:
            level_surface, level_hit = level_view
            normal = surface_normals(level_surface, level_hit.uv)
            rec.predicted_range_m.append(self.relief.predict(surface_pred, level_hit.point, normal, dirs))
            chosen = self.relief.chosen
            rec.relief_length_m.append(chosen.length_m if chosen is not None else math.nan)
        else:
            rec.predicted_range_m.append(surface_pred)
            rec.relief_length_m.append(math.nan)
        nan_k = np.full(k_beams, np.nan)
        score_only = self.score_only
        rec.dvl_predicted_range_m.append(
            nan_k if score_only else plane_prediction(self.last_plane, dvl_pos, dirs)
        )
        rec.flat_predicted_range_m.append(
            nan_k if score_only else flat_prediction(ping.previous_altitude_m, dirs)
        )
        rec.survey_predicted_range_m.append(
            self.survey.predict(ping.position_m, dvl_pos, dirs, settings.max_range_m)
            if f is not None and in_frame
            else nan_k
        )
        return pred

    def _dvl_local(self, ping: PingInput) -> Command:
        """This ping's DVL-local command; its plane is the next ping's plane predictor."""
        dvl_pos, dirs, ranges = ping.dvl_position_m, ping.directions, ping.ranges_m
        # Score only: the DVL-local plane is needed just for the online initialisation.
        dvl_cmd = (
            NO_COMMAND
            if self.score_only and self.f is not None
            else dvl_local_command(dvl_pos, dirs, ranges, self.cfg.min_slope_deg, self.last_heading)
        )
        if dvl_cmd.valid and not self.score_only:
            ok = np.isfinite(ranges) & (ranges > 0)
            self.last_plane = fit_plane(dvl_pos + ranges[ok, None] * dirs[ok])
        return dvl_cmd

    def _consistent_rays(self, rays: RaySet, f: Estimator, hit: IntersectionResult) -> RaySet:
        """The rays whose range the map ``f`` predicts (``hit``: its intersection of the rays)
        within 3 sigma: the map's height sigma at its predicted hit, the relief and the ray's
        own, over the ray's incidence on the surface. A swath's far rays can hit ground the map
        places far off (the foot of a wall): their closest point on the map is not where they
        crossed it. On canyon-wall (seed 5, 2026-12-25) the map's RMS height error is 11.0 m
        without this check and 6.5 m with it, against 1.4 m for the DVL alone (docs/results.md
        "Multibeam beside the DVL"). A map without height sigmas (the dense one) keeps every
        ray the map intersects."""
        surface = f.local_surface
        keep = np.isfinite(hit.range_m)
        if isinstance(f, WindowedMap) and keep.any():
            normal = surface_normals(surface, hit.uv)
            cos_inc = np.abs(np.einsum("ij,ij->i", normal, rays.directions))
            _, sigma_h = f.map.height(hit.point[:, 0], hit.point[:, 1])
            var = np.asarray(sigma_h, dtype=float) ** 2 + f.relief_sigma_m**2 + rays.sigma_m**2
            with np.errstate(invalid="ignore", divide="ignore"):
                limit = 3.0 * np.sqrt(var) / cos_inc
            keep &= np.abs(hit.range_m - rays.ranges_m) <= np.where(np.isfinite(limit), limit, np.inf)
        return rays._replace(
            directions=rays.directions[keep], ranges_m=rays.ranges_m[keep], sigma_m=rays.sigma_m[keep]
        )

    def _sensor_swath(self, rays: RaySet) -> None:
        """A range sensor's soundings before an online map starts: they join the first swath
        (a dive without DVL lock starts its map from them alone)."""
        hits = rays.points_m()
        hits = hits[np.all(np.isfinite(hits), axis=1)]
        if len(hits) == 0:
            return
        t = rays.t_s
        if self.swath_last_t is not None and t - self.swath_last_t > self.cfg.online_swath_s:
            self.swath_normals, self.swath_hits, self.swath_start_t = [], [], None
            self.swath_sensor_pings = 0
        self.swath_hits.extend(hits)
        self.swath_sensor_pings += 1
        if self.swath_start_t is None:
            self.swath_start_t = t
        self.swath_last_t = t

    def _initialise_online(self, ping: PingInput, dvl_cmd: Command) -> None:
        """Online initialisation: collect the first swath's DVL-local normals and hits, and
        start the map from their mean plane once the swath is long enough."""
        cfg, t = self.cfg, ping.t_s
        dvl_pos, dirs, ranges = ping.dvl_position_m, ping.directions, ping.ranges_m
        if dvl_cmd.valid:
            if self.swath_last_t is not None and t - self.swath_last_t > cfg.online_swath_s:
                # A lock lost for longer than a swath: what came before is a stray ping.
                self.swath_normals, self.swath_hits, self.swath_start_t = [], [], None
                self.swath_sensor_pings = 0
            ok = np.isfinite(ranges) & (ranges > 0)
            self.swath_normals.append(dvl_cmd.normal)
            self.swath_hits.extend(dvl_pos + ranges[ok, None] * dirs[ok])
            if self.swath_start_t is None:
                self.swath_start_t = t
            self.swath_last_t = t
        if (
            self.swath_start_t is None
            or t - self.swath_start_t < cfg.online_swath_s
            or len(self.swath_normals) + self.swath_sensor_pings < MIN_SWATH_PLANES
        ):
            return
        if self.swath_normals:
            normal = np.mean(self.swath_normals, axis=0)
        else:
            # The range sensors' soundings alone (a multibeam's pings are lines across track: one
            # plane through the whole swath, not a mean of per-ping planes).
            normal, _ = fit_plane(np.asarray(self.swath_hits))
        normal /= np.linalg.norm(normal)
        centre = np.mean(self.swath_hits, axis=0)
        start_en = (float(ping.position_m[0]), float(ping.position_m[1]))

        def level(level_settings: FilterSettings, cp_per_km: float, seed: SeedMap) -> Estimator:
            return plane_map(
                cfg.map,
                level_settings,
                cp_per_km,
                normal,
                centre,
                self.box,
                start_en,
                cfg.window_cp,
                cfg.map_origin_en,
                seed,
            )

        self.f = level(self.settings, cfg.cp_per_km, self.seed)
        if self.fine is not None:
            # The prediction level starts from the same plane (the stored map is the
            # command level's lattice).
            self.g = level(self.fine.settings, self.fine.cp_per_km, None)
        if np.isnan(self.init_time):
            self.init_time = t

    def _register(self, ping: PingInput, dt: float, in_frame: bool) -> None:
        """The DEM registration's update with this ping's hits; its B goes to the map(s)."""
        assert self.f is not None and self.registration is not None
        if in_frame:
            self.registration.predict(dt)
        hits = world_hits_m(ping.dvl_position_m, ping.ranges_m, ping.directions)
        self.registration.update(hits, ping.position_m[:2])
        self.f.set_bias(self.registration.estimate().bias_m)
        if self.g is not None:
            self.g.set_bias(self.registration.estimate().bias_m)

    def _update(self, ping: PingInput, origins: F64, measured: F64) -> Command:
        """The map's measurement update with this ping's ranges and the command it gives (the
        survey-scale plane's where there is one), recorded."""
        cfg, rec = self.cfg, self.rec
        f = self.f
        assert f is not None
        t, pos, dvl_pos, dirs, ranges = (
            ping.t_s,
            ping.position_m,
            ping.dvl_position_m,
            ping.directions,
            ping.ranges_m,
        )
        rep = f.update(dvl_pos, dirs, ranges)
        rec.nis.extend(rep.nis[rep.status == BEAM_USED].tolist())
        rec.beam_status.append(rep.status)
        radius_m = command_radius_m(cfg, self.dem_estimator is not None)
        # Made even when only scoring, where the projection alone is needed: an unbounded
        # map's window follows the vehicle there (the plane and the heading limit are not).
        cmd = (
            f.command(pos, ping.heading_deg, cfg.min_slope_deg)
            if self.score_only
            else f.command(pos, ping.heading_deg, cfg.min_slope_deg, radius_m, t)
        )
        survey_state = _NO_SURVEY_PLANE
        if self.survey_plane is not None and self.survey_prior is not None:
            cmd, survey_state = self._survey_command(cmd, t, pos, dvl_pos, dirs, ranges, f)
        rec.survey_plane.append(survey_state)
        level_status = rep.status
        if self.g is not None:
            level_status = self.g.update(dvl_pos, dirs, ranges).status
        if self.relief is not None:
            self._remember_relief(self.g if self.g is not None else f, origins, dirs, measured, level_status)
        rec.bias_m.append(np.asarray(f.bias, dtype=float).copy())
        rec.bias_cov_en_m2.append(self._bias_cov())
        rec.relief_sigma_m.append(f.relief_sigma_m)
        rec.noise_scale.append(f.noise_scale)
        self.survey.keep(lambda: f.local_surface)
        rec.ahead.append(
            NO_AHEAD
            if self.score_only
            else self.look_ahead.normal(f.local_surface, t, pos, self.settings.max_range_m)
        )
        return cmd

    def _no_map(self) -> None:
        """The records of a ping before the map starts (no update, no command)."""
        rec = self.rec
        rec.bias_m.append(np.full(3, np.nan))
        rec.bias_cov_en_m2.append(_NO_BIAS_COV)
        rec.relief_sigma_m.append(float("nan"))
        rec.noise_scale.append(float("nan"))
        rec.beam_status.append(np.full(self.k_beams, BEAM_SKIPPED, dtype=np.int8))
        rec.survey_plane.append(_NO_SURVEY_PLANE)
        rec.ahead.append(NO_AHEAD)

    def _blend(
        self, ping: PingInput, cmd: Command | None, dvl_cmd: Command, pred: F64, measured: F64
    ) -> None:
        """The footprint blend's update from both predictors' errors on this ping's ranges."""
        rec = self.rec
        if self.blend is None or cmd is None or not cmd.valid or self.score_only:
            rec.footprint.append(None)
            return
        dvl_now = rec.dvl_predicted_range_m[-1]
        rec.footprint.append(
            self.blend.update(
                ping.t_s,
                cmd.normal,
                cmd.heading_deg,
                dvl_cmd.normal if dvl_cmd.valid else None,
                pred - measured,
                dvl_now - measured,
            )
        )

    def _dvl_baselines(self, ping: PingInput, dvl_cmd: Command) -> None:
        """Record the DVL-local command and its world-frame low-pass (the baselines)."""
        rec = self.rec
        rec.dvl.append(dvl_cmd)
        if dvl_cmd.valid and not self.score_only:
            nl = self.lowpass.update(ping.t_s, dvl_cmd.normal)
            rec.dvl_lowpass.append((float(nl[0]), float(nl[1]), float(nl[2]), True))
        else:
            rec.dvl_lowpass.append((np.nan, np.nan, np.nan, False))


#: The survey-scale plane's record where it did not set the command.
_NO_SURVEY_PLANE = (math.nan, math.nan, math.nan)
_NO_BIAS_COV = (math.nan, math.nan, math.nan)

#: The command recorded where there is none (invalid).
NO_COMMAND = dvl_local_command([0.0, 0.0, 0.0], np.zeros((0, 3)), np.zeros(0))
