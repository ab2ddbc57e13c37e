"""The causal replay pipeline: one step per sample, in time order, exactly as the real-time
system would see it (paper secs. 4.2-4.4). No step looks at a future sample.

Per sample: predict (dt) -> update with the ping -> project the vehicle -> command; also the
DVL-local command (raw and low-passed) and, before the update, the map's predicted ranges
(for the prediction-error metric on real data, where no truth exists).

Navigation segments (the ``segment`` column of samples.csv): unless dive.json says the
positions are ``absolute`` (fixes tie the segments into one frame), each segment is its own
map frame. Where the segment number changes the map restarts as at the first sample: DEM
initialisation from the same DEM prior, online initialisation by collecting a new swath (its
default site box centred on the segment's first position); the projection warm start and the
previous ping's DVL-local plane are dropped."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from seaspline._core import (
    BEAM_SKIPPED,
    BEAM_USED,
    Command,
    NormalLowPass,
    SplineSurface,
    SplineTerrainMap,
    dvl_local_command,
    fit_plane,
)
from seaspline.errors import PipelineError
from seaspline.frames import beam_directions_world, beam_vectors_body, lever_arm_world
from seaspline.io.dem import Dem, read_dem
from seaspline.io.dive import Dive
from seaspline.io.map_store import read_map_snapshot
from seaspline.replay.config import RunConfig, resolve_filter_settings
from seaspline.replay.footprint import FootprintBlend, FootprintTilt
from seaspline.replay.maps import Box, DenseMap, WindowedMap, dem_map, plane_map
from seaspline.replay.predictors import flat_prediction, plane_prediction
from seaspline.replay.registration import DemRegistration, RegistrationSettings
from seaspline.settings import FilterSettings

F64 = NDArray[np.float64]


@dataclass
class StepRecord:
    """Per-sample outputs, as columns."""

    spline: list[Command] = field(default_factory=list)
    dvl: list[Command] = field(default_factory=list)
    dvl_lowpass: list[tuple[float, float, float, bool]] = field(default_factory=list)
    latency_s: list[float] = field(default_factory=list)
    predicted_range_m: list[F64] = field(default_factory=list)
    dvl_predicted_range_m: list[F64] = field(default_factory=list)
    flat_predicted_range_m: list[F64] = field(default_factory=list)
    nis: list[float] = field(default_factory=list)
    beam_status: list[NDArray[np.int8]] = field(default_factory=list)
    #: The map's bias B after the update, m (NaN before the map starts).
    bias_m: list[F64] = field(default_factory=list)
    #: The filter's relief sigma after the update, m (NaN before the map starts).
    relief_sigma_m: list[float] = field(default_factory=list)
    #: The footprint blend per sample (None where it is off or there is no command).
    footprint: list[FootprintTilt | None] = field(default_factory=list)


@dataclass
class RunResult:
    """Everything a replay produced (written to a result folder by
    :func:`seaspline.io.results.write_result`)."""

    config: RunConfig
    #: The filter settings the replay used (dive-derived defaults plus overrides).
    filter: FilterSettings
    t_s: F64
    records: StepRecord
    surface: SplineSurface
    initial_surface: SplineSurface | None
    bias_m: F64
    covariance_diag: F64
    state: F64
    #: When the first map started, s.
    init_time_s: float
    #: The filter's counters summed over every map frame, plus ``segments`` (navigation
    #: segments in the dive) and ``reinitialisations`` (map restarts at a segment change).
    #: ``surface``, ``initial_surface`` and the state are the last map frame's.
    stats: dict[str, int]
    #: The unbounded map itself (None for the dense filter), saved as ``map.zarr``.
    map: SplineTerrainMap | None = None
    #: The DEM registration's final estimate and counters (None without it).
    registration: dict[str, object] | None = None


def default_site_box(
    cfg: RunConfig, dive: Dive, dem: Dem | None, start: int = 0
) -> tuple[float, float, float, float]:
    """--site-box, else dive.json's site_box_m, else the DEM extent (DEM init), else a square
    of site_half_width_m around the position of sample ``start`` (the first of the map frame;
    online: the future track is unknown)."""
    if cfg.site_box_m is not None:
        return cfg.site_box_m
    if dive.meta.site_box_m is not None:
        return dive.meta.site_box_m
    if cfg.init == "dem" and dem is not None:
        return dem.extent_m
    e, n = float(dive.samples.east_m[start]), float(dive.samples.north_m[start])
    w = cfg.site_half_width_m
    return (e - w, n - w, e + w, n + w)


def run_dive(
    dive: Dive,
    cfg: RunConfig,
    dem_path: Path | None = None,
    progress: Callable[[str, float], None] | None = None,
) -> RunResult:
    """Replay ``dive`` causally with ``cfg``; ``dem_path`` overrides the dive's own DEM;
    ``progress(stage, fraction)`` is called every 200 samples."""
    report = progress or (lambda stage, frac: None)
    settings = resolve_filter_settings(cfg, dive)
    s = dive.samples
    n = len(s)
    meta = dive.meta
    body = beam_vectors_body([b.azimuth_deg for b in meta.beams], [b.tilt_deg for b in meta.beams])
    dirs_all = beam_directions_world(s.heading_deg, s.pitch_deg, s.roll_deg, body)
    lever = lever_arm_world(s.heading_deg, s.pitch_deg, s.roll_deg, meta.offset_body_m)
    pos_all = s.position_m
    dvl_pos_all = pos_all + lever
    dem: Dem | None = None
    dem_file = dem_path or dive.dem_path
    if cfg.init == "dem":
        if dem_file is None:
            raise PipelineError(
                f"{dive.path}: --init dem needs a DEM (dem.tif/dem.asc in the dive or --dem FILE)"
            )
        dem = read_dem(dem_file)
    box = default_site_box(cfg, dive, dem)
    registering = dem is not None and cfg.bias_estimator == "registration"
    # With the DEM registration the filter holds B (zero prior, no walk) and is told it.
    map_settings = settings.replace(sigma_bias_m=0.0, bias_walk_m_per_sqrt_s=0.0) if registering else settings

    def new_registration() -> DemRegistration | None:
        if not registering:
            return None
        assert dem is not None
        return DemRegistration(
            dem,
            RegistrationSettings(
                sigma_h_m=max(settings.sigma_bias_m, 0.1),
                sigma_z_m=max(settings.sigma_bias_m, 0.1),
                walk_m_per_sqrt_s=settings.bias_walk_m_per_sqrt_s,
            ),
        )

    registration = new_registration()
    seed = read_map_snapshot(cfg.prior_map) if cfg.prior_map and cfg.map == "unbounded" else None

    def start_en(i: int) -> tuple[float, float]:
        return (float(s.east_m[i]), float(s.north_m[i]))

    def dem_estimator(i: int) -> DenseMap | WindowedMap:
        assert dem is not None and dem_file is not None
        return dem_map(
            cfg.map,
            map_settings,
            cfg.cp_per_km,
            dem,
            Path(dem_file),
            box,
            start_en(i),
            cfg.window_cp,
            cfg.dem_smoothing,
            cfg.map_origin_en,
            seed,
        )

    f: DenseMap | WindowedMap | None = dem_estimator(0) if dem is not None else None
    swath_normals: list[F64] = []
    swath_hits: list[F64] = []
    rec = StepRecord()
    blend = FootprintBlend(cfg.footprint_tau_s, cfg.footprint_error_tau_s) if cfg.footprint_blend else None
    lowpass = NormalLowPass(cfg.dvl_lowpass_tau_s)
    prev_hit_uv: F64 | None = None
    last_plane: tuple[F64, F64] | None = None  # previous ping's DVL-local (normal, centroid)
    last_heading = float(s.heading_deg[0])
    init_time = float(s.t_s[0]) if f is not None else float("nan")
    k_beams = body.shape[0]
    segment = s.segment_ids
    untied = meta.navigation != "absolute"
    frame_start = 0  # first sample of the current map frame
    done_stats: dict[str, int] = {}  # counters of the map frames already closed
    last_done: DenseMap | WindowedMap | None = None
    reinitialisations = 0
    for i in range(n):
        t0 = time.perf_counter()
        t = float(s.t_s[i])
        if untied and i > 0 and segment[i] != segment[i - 1]:
            # A new dead-reckoned frame: restart the map as at the first sample.
            if f is not None:
                done_stats = {k: done_stats.get(k, 0) + int(v) for k, v in f.stats.items()}
                last_done = f
            reinitialisations += 1
            frame_start = i
            f = dem_estimator(i) if dem is not None else None
            registration = new_registration()
            if f is None:
                box = default_site_box(cfg, dive, dem, start=i)
            swath_normals, swath_hits = [], []
            prev_hit_uv, last_plane = None, None
            if blend is not None:
                blend.reset()
        pos, dvl_pos, dirs, ranges = pos_all[i], dvl_pos_all[i], dirs_all[i], s.ranges_m[i]
        # Prediction of this ping's ranges before it is used (map, previous DVL plane, flat).
        pred = np.full(k_beams, np.nan)
        if f is not None:
            hit = f.local_surface.intersect(
                np.repeat(dvl_pos[None, :], k_beams, 0),
                dirs,
                max_range_m=settings.max_range_m,
                uv0=prev_hit_uv if prev_hit_uv is not None else None,
            )
            pred = hit.range_m
            if np.isfinite(hit.uv).all():
                prev_hit_uv = hit.uv
        rec.predicted_range_m.append(pred)
        rec.dvl_predicted_range_m.append(plane_prediction(last_plane, dvl_pos, dirs))
        rec.flat_predicted_range_m.append(flat_prediction(s.altitude_m, i, dirs))
        if f is not None and i > frame_start:
            f.predict(t - float(s.t_s[i - 1]))
        dvl_cmd = dvl_local_command(dvl_pos, dirs, ranges, cfg.min_slope_deg, last_heading)
        ok = np.isfinite(ranges) & (ranges > 0)
        if dvl_cmd.valid:
            last_plane = fit_plane(dvl_pos + ranges[ok, None] * dirs[ok])
        if f is None:
            # Online initialisation: collect the first swath's DVL-local normals and hits.
            if dvl_cmd.valid:
                swath_normals.append(dvl_cmd.normal)
                swath_hits.extend(dvl_pos + ranges[ok, None] * dirs[ok])
            if t - float(s.t_s[frame_start]) >= cfg.online_swath_s and swath_normals:
                normal = np.mean(swath_normals, axis=0)
                normal /= np.linalg.norm(normal)
                centre = np.mean(swath_hits, axis=0)
                f = plane_map(
                    cfg.map,
                    settings,
                    cfg.cp_per_km,
                    normal,
                    centre,
                    box,
                    start_en(i),
                    cfg.window_cp,
                    cfg.map_origin_en,
                    seed,
                )
                if np.isnan(init_time):
                    init_time = t
        if f is not None and registration is not None:
            if i > frame_start:
                registration.predict(t - float(s.t_s[i - 1]))
            registration.update(dvl_pos + ranges[:, None] * dirs, pos[:2])
            f.set_bias(registration.estimate().bias_m)
        if f is not None:
            rep = f.update(dvl_pos, dirs, ranges)
            rec.nis.extend(rep.nis[rep.status == BEAM_USED].tolist())
            rec.beam_status.append(rep.status)
            cmd = f.command(pos, float(s.heading_deg[i]), cfg.min_slope_deg, cfg.footprint_radius_m)
            rec.bias_m.append(np.asarray(f.bias, dtype=float).copy())
            rec.relief_sigma_m.append(f.relief_sigma_m)
        else:
            rec.bias_m.append(np.full(3, np.nan))
            rec.relief_sigma_m.append(float("nan"))
            rec.beam_status.append(np.full(k_beams, BEAM_SKIPPED, dtype=np.int8))
            cmd = None
        rec.latency_s.append(time.perf_counter() - t0)
        rec.spline.append(cmd if cmd is not None else _NO_COMMAND)
        if blend is not None and cmd is not None and cmd.valid:
            dvl_now = rec.dvl_predicted_range_m[-1]
            measured = np.where(ranges > 0, ranges, np.nan)
            rec.footprint.append(
                blend.update(
                    t,
                    cmd.normal,
                    cmd.heading_deg,
                    dvl_cmd.normal if dvl_cmd.valid else None,
                    pred - measured,
                    dvl_now - measured,
                )
            )
        else:
            rec.footprint.append(None)
        if cmd is not None and cmd.valid:
            last_heading = cmd.heading_deg
        rec.dvl.append(dvl_cmd)
        if dvl_cmd.valid:
            nl = lowpass.update(t, dvl_cmd.normal)
            rec.dvl_lowpass.append((float(nl[0]), float(nl[1]), float(nl[2]), True))
        else:
            rec.dvl_lowpass.append((np.nan, np.nan, np.nan, False))
        if i % 200 == 0:
            report("replay", i / n)
    stats = dict(done_stats)
    if f is not None:
        stats = {k: stats.get(k, 0) + int(v) for k, v in f.stats.items()}
    else:
        # The last frame's online initialisation did not complete: report the last map.
        f = last_done
    if f is None:
        raise PipelineError(f"{dive.path}: online initialisation never completed (no valid DVL-local normal)")
    stats["segments"] = len(np.unique(segment))
    stats["reinitialisations"] = reinitialisations
    report("replay", 1.0)
    cov = f.covariance()
    if isinstance(f, WindowedMap):
        # The result covers the whole track (and the site box): the map has no edges.
        out_box = _track_box(s.east_m, s.north_m, box, 3.0 * 1000.0 / cfg.cp_per_km)
        surface, initial, windowed = f.final_surface(out_box), f.initial_surface(out_box), f.map
        stats.update({f"map_{k}": int(v) for k, v in f.map.map_stats.items()})
    else:
        surface, initial, windowed = f.final_surface(box), f.initial, None
    return RunResult(
        cfg,
        settings,
        s.t_s.copy(),
        rec,
        surface,
        initial,
        f.bias.copy(),
        np.diag(cov).copy(),
        f.state(),
        init_time,
        stats,
        windowed,
        _registration_summary(registration),
    )


def _registration_summary(reg: DemRegistration | None) -> dict[str, object] | None:
    """The registration's final estimate, sigma, residual sigma and counters (metrics.json)."""
    if reg is None:
        return None
    est = reg.estimate()
    return {
        "bias_m": [float(v) for v in est.bias_m],
        "sigma_m": [float(v) for v in np.sqrt(np.diag(est.covariance_m2))],
        "residual_sigma_m": reg.sigma_m,
        "correlation_m": reg.correlation_m,
        **reg.stats,
    }


def _track_box(east_m: F64, north_m: F64, site_box: Box, margin_m: float) -> Box:
    """The bounding box of the track and ``site_box``, grown by ``margin_m``."""
    e0 = min(float(np.nanmin(east_m)), site_box[0]) - margin_m
    n0 = min(float(np.nanmin(north_m)), site_box[1]) - margin_m
    e1 = max(float(np.nanmax(east_m)), site_box[2]) + margin_m
    n1 = max(float(np.nanmax(north_m)), site_box[3]) + margin_m
    return (e0, n0, e1, n1)


_NO_COMMAND = dvl_local_command([0.0, 0.0, 0.0], np.zeros((0, 3)), np.zeros(0))


__all__ = ["PipelineError", "RunConfig", "RunResult", "StepRecord", "run_dive"]
