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

import dataclasses
import json
import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from seaspline._core import (
    SplineSurface,
    SplineTerrainMap,
)
from seaspline.errors import PipelineError
from seaspline.io.dem import Dem, read_dem
from seaspline.io.dive import Dive, DiveMeta
from seaspline.io.map_store import map_from_snapshot, read_map_snapshot
from seaspline.io.sensors import RaySet
from seaspline.replay.config import RunConfig, map_filter_settings, resolve_filter_settings
from seaspline.replay.maps import Box, WindowedMap
from seaspline.replay.registration import DemRegistration, RegistrationSettings
from seaspline.replay.screen import PingScreen
from seaspline.replay.spacing import CANDIDATES_CP_PER_KM, choose_spacing
from seaspline.replay.step import FineLevel, PingInput, StepRecord
from seaspline.replay.step_factory import build_step, default_site_box, dem_estimator_for
from seaspline.settings import FilterSettings

F64 = NDArray[np.float64]


#: The map's history for the MCAP export (docs/formats.md "Result folder"): a snapshot every
#: this many seconds of dive time ...
MAP_HISTORY_INTERVAL_S = 15.0
#: ... on a grid of at most this many vertices a side over the dive's track plus a margin.
MAP_HISTORY_SIDE = 40


@dataclass
class MapHistory:
    """The unbounded map over time: heights and one-sigma (k, a, b), m (float32), at times
    ``t_s`` (k,), s, on the grid ``east_m``, ``north_m`` (a, b), m."""

    t_s: F64
    east_m: F64
    north_m: F64
    up_m: NDArray[np.float32]
    sigma_m: NDArray[np.float32]


def map_history_grid(east_m: F64, north_m: F64, spacing_m: float, margin_m: float = 5.0) -> tuple[F64, F64]:
    """The history's grid (a, b) over the track's box plus ``margin_m``: a tenth of the knot
    ``spacing_m`` apart, at most :data:`MAP_HISTORY_SIDE` a side."""
    e0, e1 = float(np.nanmin(east_m)) - margin_m, float(np.nanmax(east_m)) + margin_m
    n0, n1 = float(np.nanmin(north_m)) - margin_m, float(np.nanmax(north_m)) + margin_m
    side = MAP_HISTORY_SIDE - 1
    step = max(spacing_m / 10.0, (e1 - e0) / side, (n1 - n0) / side)
    ee, nn = np.meshgrid(np.arange(e0, e1 + step / 2, step), np.arange(n0, n1 + step / 2, step))
    return ee, nn


@dataclass(kw_only=True)
class RunResult:
    """Everything a replay produced (written to a result folder by
    :func:`seaspline.replay.results.write_result`)."""

    #: The settings the replay ran with: with ``--cp-per-km auto``, the density and DEM sigma
    #: it chose (``requested`` keeps what was asked).
    config: RunConfig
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
    #: The unbounded map over time (None for the dense map), for the MCAP export.
    map_history: MapHistory | None = None
    #: What the input screen found (:meth:`seaspline.replay.screen.FaultLog.summary`).
    faults: dict[str, object] | None = None
    #: Each sample's time on the input screen's clock (n,), s: non-decreasing, re-based over
    #: clock resets (``t_s`` is the dive's own, as written to the result's CSVs).
    screen_t_s: F64 | None = None
    #: ``--cp-per-km auto``: the density chosen and its evidence (None with a fixed one).
    spacing_choice: dict[str, object] | None = None
    #: The settings as asked (``cp_per_km_auto`` still true, ``filter_overrides`` only the
    #: user's); None: the same as ``config``.
    requested: RunConfig | None = None
    #: The DEM the map was initialised from (None for an online initialisation).
    dem_path: Path | None = None
    #: Per range sensor of the dive (dive.json ``sensors``), what its pings did
    #: (:meth:`seaspline.replay.rays.SensorTally.summary`); empty for a DVL-only dive.
    sensors: dict[str, dict[str, object]] = field(default_factory=dict)


def _map_crs(store: Path) -> tuple[bool, str | None]:
    """(known, CRS) of a map store: a merged store's ``crs`` attribute, else the CRS of the dive
    named by the result folder's run.json beside it; (False, None) when neither says."""
    import zarr

    crs = zarr.open_group(str(store), mode="r").attrs.get("crs")
    if crs is not None:
        return True, str(crs)
    try:
        run = json.loads((store.parent / "run.json").read_text())
        meta = json.loads((Path(run["dive"]) / "dive.json").read_text())
        crs = meta.get("crs")
    except (OSError, KeyError, TypeError, ValueError, AttributeError):
        return False, None
    return True, None if crs is None else str(crs)


def check_prior_map(dive: Dive, cfg: RunConfig, seed: dict[str, Any], store: Path) -> None:
    """Raise :class:`PipelineError` when the stored map ``seed`` (``--map store``) cannot be
    honoured for ``dive``: a fixed ``--cp-per-km`` other than the map's lattice (the map keeps
    its own), a CRS other than the dive's, or no track sample within two spacings of the
    ground the map estimated (all its tiles when it estimated none)."""
    map_from_snapshot(seed, store)  # the core's checks of the stored values first
    h = float(seed["spacing_m"])
    map_cp = 1000.0 / h
    if not cfg.cp_per_km_auto and not math.isclose(cfg.cp_per_km, map_cp, rel_tol=1e-9):
        raise PipelineError(
            f"--map {store}: its lattice is {h:g} m ({map_cp:g} cp/km), which --cp-per-km "
            f"{cfg.cp_per_km:g} cannot change; drop --cp-per-km (auto keeps the map's) or pass {map_cp:g}"
        )
    known, map_crs = _map_crs(store)
    if known and map_crs != dive.meta.crs:
        raise PipelineError(
            f"--map {store}: the map is in CRS {map_crs or 'none'}, the dive in {dive.meta.crs or 'none'}; "
            'a map seeds only dives in its own frame (set "crs" in dive.json if they are the same)'
        )
    keys = np.asarray(seed["tile_keys"], dtype=np.int64).reshape(-1, 2)
    source = np.asarray(seed["tile_source"])
    e, n = dive.samples.east_m, dive.samples.north_m
    ok = np.isfinite(e) & np.isfinite(n)
    if len(keys) == 0 or not ok.any():
        return
    t = source.shape[-1]
    o_e, o_n = (float(v) for v in np.asarray(seed["origin_en"], dtype=float))
    seen = [np.nonzero(src == 2) for src in source]
    if any(len(b) for b, _ in seen):
        ii = np.concatenate([k[0] * t + a for k, (b, a) in zip(keys, seen, strict=True)])
        jj = np.concatenate([k[1] * t + b for k, (b, a) in zip(keys, seen, strict=True)])
        what, pad = "estimated ground", 2.0
    else:
        ii = np.concatenate([keys[:, 0] * t, keys[:, 0] * t + t - 1])
        jj = np.concatenate([keys[:, 1] * t, keys[:, 1] * t + t - 1])
        what, pad = "tiles", 0.0
    e0, e1 = o_e + (ii.min() - pad) * h, o_e + (ii.max() + pad) * h
    n0, n1 = o_n + (jj.min() - pad) * h, o_n + (jj.max() + pad) * h
    e, n = e[ok], n[ok]
    if not ((e >= e0) & (e <= e1) & (n >= n0) & (n <= n1)).any():
        raise PipelineError(
            f"--map {store}: the dive does not overlap the map: its {what} span east {e0:.1f}..{e1:.1f}, "
            f"north {n0:.1f}..{n1:.1f} m; the track east {e.min():.1f}..{e.max():.1f}, "
            f"north {n.min():.1f}..{n.max():.1f} m"
        )


def check_dem_overlaps(dive: Dive, dem: Dem, dem_file: Path) -> None:
    """Raise :class:`PipelineError` when no sample of ``dive``'s track lies on ``dem``'s extent
    (pixel centres plus half a cell), naming both extents and CRSs."""
    e, n = dive.samples.east_m, dive.samples.north_m
    ok = np.isfinite(e) & np.isfinite(n)
    if not ok.any():
        return  # no position at all: the screen's business
    half = 0.5 * dem.resolution_m
    e0, n0, e1, n1 = dem.extent_m
    e, n = e[ok], n[ok]
    on = (e >= e0 - half) & (e <= e1 + half) & (n >= n0 - half) & (n <= n1 + half)
    if on.any():
        return
    crs_dem, crs_dive = dem.crs or "none", dive.meta.crs or "none"
    if "none" not in (crs_dem, crs_dive) and crs_dem != crs_dive:
        hint = ": different CRSs, reproject the DEM to the dive's"
    elif crs_dem != crs_dive:
        hint = ": one has no CRS, is the DEM of this site?"
    else:
        hint = ""
    raise PipelineError(
        f"{dem_file}: the DEM does not overlap the dive: DEM east {e0 - half:.1f}..{e1 + half:.1f}, "
        f"north {n0 - half:.1f}..{n1 + half:.1f} m (CRS {crs_dem}); track east {e.min():.1f}.."
        f"{e.max():.1f}, north {n.min():.1f}..{n.max():.1f} m (CRS {crs_dive}){hint}"
    )


def run_dive(
    dive: Dive,
    cfg: RunConfig,
    dem_path: Path | None = None,
    progress: Callable[[str, float], None] | None = None,
    *,
    screen: PingScreen | None = None,
    score_only: bool = False,
) -> RunResult:
    """Replay ``dive`` causally with ``cfg``; ``dem_path`` overrides the dive's own DEM;
    ``progress(stage, fraction)`` is called every 200 samples. ``screen`` and ``score_only``
    are :class:`~seaspline.replay.step.ReplayStep`'s (a knot-spacing bank's candidates: the
    records then hold the map's predictions but no command, and no map history is kept)."""
    report = progress or (lambda stage, frac: None)
    choice: dict[str, object] | None = None
    requested = cfg
    dem_file = dem_path or dive.dem_path
    dem: Dem | None = None
    if cfg.init == "dem":
        if dem_file is None:
            raise PipelineError(
                f"{dive.path}: --init dem needs a DEM (dem.tif/dem.asc in the dive or --dem FILE)"
            )
        dem = read_dem(dem_file)
        if not score_only:  # a bank's trial replays only the dive's first minutes
            check_dem_overlaps(dive, dem, Path(dem_file))
    seed = read_map_snapshot(cfg.prior_map) if cfg.prior_map and cfg.map == "unbounded" else None
    if seed is not None and cfg.prior_map and not score_only:
        check_prior_map(dive, cfg, seed, Path(cfg.prior_map))
    if cfg.cp_per_km_auto:
        report("knot spacing", 0.0)
        densities = CANDIDATES_CP_PER_KM
        if seed is not None:
            # A stored map fixes the lattice: only the DEM sigma is left to choose.
            densities = (1000.0 / float(seed["spacing_m"]),)
        picked = choose_spacing(dive, cfg, run_dive, dem_path, candidates_cp_per_km=densities)
        cfg = picked.applied_to(cfg)
        choice = picked.as_json()
    settings = resolve_filter_settings(cfg, dive)
    s = dive.samples
    n = len(s)
    meta = dive.meta
    body, dvl_pos_all, dirs_all = dive.beam_geometry()
    pos_all = s.position_m
    box = default_site_box(cfg, dive, dem)
    registering = dem is not None and cfg.bias_estimator == "registration"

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
                drift_percent=nav_drift_percent(cfg, meta),
            ),
        )

    fine: FineLevel | None = None
    if cfg.fine_cp_per_km is not None:
        sigma = {} if cfg.fine_sigma_z_m is None else {"sigma_z_m": cfg.fine_sigma_z_m}
        fine_cfg = dataclasses.replace(
            cfg, cp_per_km=cfg.fine_cp_per_km, filter_overrides={**cfg.filter_overrides, **sigma}
        )
        # Without a DEM map_filter_settings returns the settings unchanged (online B is the filter's).
        resolved = resolve_filter_settings(fine_cfg, dive)
        fine_settings = map_filter_settings(fine_cfg, resolved, dem is not None)
        fine = FineLevel(
            cfg.fine_cp_per_km,
            fine_settings,
            dem_estimator_for(fine_cfg, fine_settings, dem, Path(dem_file), box, None)
            if dem is not None and dem_file is not None
            else None,
        )
    step = build_step(
        cfg,
        settings,
        body.shape[0],
        dem=dem,
        dem_file=None if dem_file is None else Path(dem_file),
        box=box,
        online_box=lambda en: default_site_box(cfg, dive, dem, position_en=en),
        first_heading_deg=_first_finite(s.heading_deg),
        t0_s=float(s.t_s[0]),
        seed=seed,
        new_registration=new_registration,
        fine=fine,
        screen=screen,
        score_only=score_only,
    )
    segment = s.segment_ids
    untied = meta.navigation != "absolute"
    altitude = s.altitude_m
    hist_e, hist_n = map_history_grid(s.east_m, s.north_m, 1000.0 / cfg.cp_per_km)
    hist_t: list[float] = []
    hist_up: list[NDArray[np.float32]] = []
    hist_sig: list[NDArray[np.float32]] = []
    next_history_s = -math.inf
    sensor_pings = _sensor_pings(dive) if not score_only else iter(())
    pending = next(sensor_pings, None)
    for i in range(n):
        # The range sensors' pings up to this sample's time go in before it (its command sees them).
        while pending is not None and not pending.t_s > s.t_s[i]:
            step.add_rays(pending)
            pending = next(sensor_pings, None)
        step.step(
            PingInput(
                t_s=float(s.t_s[i]),
                position_m=pos_all[i],
                dvl_position_m=dvl_pos_all[i],
                directions=dirs_all[i],
                ranges_m=s.ranges_m[i],
                heading_deg=float(s.heading_deg[i]),
                previous_altitude_m=float(altitude[i - 1]) if altitude is not None and i > 0 else math.nan,
                new_frame=untied and i > 0 and bool(segment[i] != segment[i - 1]),
            )
        )
        # The map's history (read only: the replay's results do not depend on it).
        t_now = step.rec.t_s[-1]  # on the input screen's clock
        if not score_only and t_now >= next_history_s and isinstance(step.f, WindowedMap):
            up, sig = step.f.map.height(hist_e.ravel(), hist_n.ravel())
            hist_t.append(t_now)
            hist_up.append(up.reshape(hist_e.shape).astype(np.float32))
            hist_sig.append(sig.reshape(hist_e.shape).astype(np.float32))
            next_history_s = t_now + MAP_HISTORY_INTERVAL_S
        if i % 200 == 0:
            report("replay", i / n)
    f, rec, box = step.f, step.rec, step.box
    done_stats, last_done, reinitialisations, init_time = (
        step.done_stats,
        step.last_done,
        step.reinitialisations,
        step.init_time,
    )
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
        # The last frame's map, or the one before it when the last never started.
        frame_box = step.track_box_m if f is step.f else step.last_done_track_box_m
        if frame_box is not None:
            # Within the track as the screen passed it (plus a reset's distance): a navigation
            # jump it dropped, or reset the map at, must not stretch the surface across it.
            grow = max(step.screen.s.nav_reset_m, 3.0 * 1000.0 / cfg.cp_per_km)
            tb = frame_box
            out_box = (
                max(out_box[0], min(tb[0], box[0]) - grow),
                max(out_box[1], min(tb[1], box[1]) - grow),
                min(out_box[2], max(tb[2], box[2]) + grow),
                min(out_box[3], max(tb[3], box[3]) + grow),
            )
        surface, initial, windowed = f.final_surface(out_box), f.initial_surface(out_box), f.map
        stats.update({f"map_{k}": int(v) for k, v in f.map.map_stats.items()})
    else:
        surface, initial, windowed = f.final_surface(box), f.initial, None
    return RunResult(
        config=cfg,
        filter=settings,
        t_s=s.t_s.copy(),
        records=rec,
        surface=surface,
        initial_surface=initial,
        bias_m=f.bias.copy(),
        covariance_diag=np.diag(cov).copy(),
        state=f.state(),
        init_time_s=init_time,
        stats=stats,
        map=windowed,
        registration=_registration_summary(step.registration),
        map_history=MapHistory(np.asarray(hist_t), hist_e, hist_n, np.asarray(hist_up), np.asarray(hist_sig))
        if hist_t
        else None,
        faults=step.screen.log.summary(),
        screen_t_s=_filled(np.asarray(rec.t_s, dtype=float)),
        spacing_choice=choice,
        requested=requested,
        dem_path=Path(dem_file).resolve() if dem is not None and dem_file is not None else None,
        sensors=step.sensor_summaries(),
    )


def _sensor_pings(dive: Dive) -> Iterator[RaySet]:
    """The pings of every range sensor of ``dive`` in time order (a sensor's own order where
    times are equal)."""
    data = [sensor.data for sensor in dive.sensors]
    order = sorted((float(t), k, j) for k, d in enumerate(data) for j, t in enumerate(d.t_s))
    return (data[k].ping(j) for _, k, j in order)


def _filled(t_s: F64) -> F64:
    """``t_s`` with the NaN of pings dropped before any was accepted set to the first time."""
    ok = np.isfinite(t_s)
    return np.where(ok, t_s, t_s[ok][0]) if ok.any() else np.zeros_like(t_s)


def _first_finite(x: F64) -> float:
    """The first finite value of ``x`` (0.0 if there is none)."""
    ok = np.flatnonzero(np.isfinite(x))
    return float(x[ok[0]]) if len(ok) else 0.0


def nav_drift_percent(cfg: RunConfig, meta: DiveMeta) -> float:
    """The navigation's drift for the registration's prior, % of the distance run: the run's
    ``nav_drift_percent``, else the dive's ``navigation_drift_percent``, else 0 (bounded)."""
    if cfg.nav_drift_percent is not None:
        return cfg.nav_drift_percent
    return meta.navigation_drift_percent or 0.0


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


__all__ = ["PipelineError", "RunConfig", "RunResult", "StepRecord", "run_dive"]
