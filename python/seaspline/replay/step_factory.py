"""The one place a :class:`~seaspline.replay.step.ReplayStep` is built, for ``seaspline run``,
``seaspline live`` and the soak alike, so each flies what the others fly: the DEM map with the
settings :func:`~seaspline.replay.config.map_filter_settings` derives from the step's (with a
DEM the filter holds B on the navigation unless ``--bias filter``), the DEM map started only at
a ping over the DEM, and the step's site box. :func:`build_live_step` is the step of a vehicle
in the water (``seaspline live``, the closed-loop survey), built at its first ping."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from seaspline.io.dem import Dem, height_grid
from seaspline.io.dive import Dive, Noise
from seaspline.replay.config import RunConfig, filter_settings_for, map_filter_settings
from seaspline.replay.maps import Box, DenseMap, WindowedMap, dem_map, square_box
from seaspline.replay.registration import DemRegistration
from seaspline.replay.screen import PingScreen
from seaspline.replay.step import FineLevel, ReplayStep
from seaspline.replay.survey_plane import (
    DemPlanePrior,
    MapPlanePrior,
    PlanePrior,
    SurveyPlane,
    settings_for_dem,
)
from seaspline.settings import FilterSettings


def dem_estimator_for(
    cfg: RunConfig,
    map_settings: FilterSettings,
    dem: Dem,
    dem_file: Path,
    box: Box,
    seed: dict[str, Any] | None,
) -> Callable[[tuple[float, float]], DenseMap | WindowedMap]:
    """The map a DEM-initialised step builds at its first ping's position (east, north m):
    :func:`~seaspline.replay.maps.dem_map` with ``cfg``'s map kind, spacing and window (the
    fine level of a replay starts its DEM map here too)."""

    def build(start_en: tuple[float, float]) -> DenseMap | WindowedMap:
        return dem_map(
            cfg.map,
            map_settings,
            cp_per_km=cfg.cp_per_km,
            dem=dem,
            dem_file=dem_file,
            box=box,
            start_en=start_en,
            window_cp=cfg.window_cp,
            smoothing=cfg.dem_smoothing,
            origin_en=cfg.map_origin_en,
            seed=seed,
        )

    return build


def default_site_box(
    cfg: RunConfig,
    dive: Dive,
    dem: Dem | None,
    start: int = 0,
    position_en: tuple[float, float] | None = None,
) -> tuple[float, float, float, float]:
    """--site-box, else dive.json's site_box_m, else the DEM extent (DEM init), else a square
    of site_half_width_m around ``position_en`` or the position of sample ``start`` (the
    first of the map frame; online: the future track is unknown)."""
    if cfg.site_box_m is not None:
        return cfg.site_box_m
    if dive.meta.site_box_m is not None:
        return dive.meta.site_box_m
    if cfg.init == "dem" and dem is not None:
        return dem.extent_m
    if position_en is not None:
        e, n = position_en
    else:
        ok = np.flatnonzero(
            np.isfinite(dive.samples.east_m[start:]) & np.isfinite(dive.samples.north_m[start:])
        )
        i = start + (int(ok[0]) if len(ok) else 0)
        e, n = float(dive.samples.east_m[i]), float(dive.samples.north_m[i])
    return square_box(e, n, cfg.site_half_width_m)


def dem_covers(dem: Dem, margin_m: float) -> Callable[[tuple[float, float]], bool]:
    """Whether a position (east, north m) lies within the DEM's extent grown by ``margin_m``
    (a map window there overlaps the DEM)."""
    e0, n0, e1, n1 = dem.extent_m

    def covers(en: tuple[float, float]) -> bool:
        return e0 - margin_m <= en[0] <= e1 + margin_m and n0 - margin_m <= en[1] <= n1 + margin_m

    return covers


def build_step(
    cfg: RunConfig,
    settings: FilterSettings,
    k_beams: int,
    *,
    dem: Dem | None,
    dem_file: Path | None,
    box: Box,
    online_box: Callable[[tuple[float, float]], Box],
    first_heading_deg: float,
    t0_s: float,
    seed: dict[str, Any] | None = None,
    new_registration: Callable[[], DemRegistration | None] | None = None,
    fine: FineLevel | None = None,
    screen: PingScreen | None = None,
    score_only: bool = False,
    max_records: int | None = None,
) -> ReplayStep:
    """A step for ``cfg`` with the filter ``settings`` (the dive- or ping-derived defaults and
    ``--set``), ``k_beams`` beams a ping, over ``box`` (east0, north0, east1, north1, m); with a
    ``dem`` (and its ``dem_file``) the map starts from it, else online within ``online_box`` of
    the first position. ``seed`` a stored map, ``new_registration`` the DEM registration (None:
    none), ``fine`` the prediction level, ``screen`` the input screen, ``score_only`` a spacing
    bank's trial, ``max_records`` the records kept (None: all)."""
    dem_estimator = None
    covers = None
    if dem is not None and dem_file is not None:
        dem_estimator = dem_estimator_for(
            cfg, map_filter_settings(cfg, settings, True), dem, dem_file, box, seed
        )
        covers = dem_covers(dem, 0.5 * cfg.window_cp * 1000.0 / cfg.cp_per_km)
    survey_plane: tuple[SurveyPlane, PlanePrior] | None = None
    if dem is not None and cfg.survey_plane and not score_only:
        grid = height_grid(dem)
        survey_settings = settings_for_dem(cfg.survey, dem)
        survey_plane = (
            SurveyPlane(grid.height, survey_settings),
            DemPlanePrior(grid, dem.resolution_m, survey_settings),
        )
    elif cfg.survey_plane and not score_only:
        survey_plane = (SurveyPlane(None, cfg.survey), MapPlanePrior(cfg.survey))

    step = ReplayStep(
        cfg,
        settings,
        k_beams,
        dem_estimator=dem_estimator,
        new_registration=new_registration or (lambda: None),
        online_box=online_box,
        seed=seed,
        first_heading_deg=first_heading_deg,
        t0_s=t0_s,
        max_records=max_records,
        fine=fine,
        screen=screen,
        score_only=score_only,
        dem_covers=covers,
        survey_plane=survey_plane,
    )
    step.box = box
    return step


def build_live_step(
    run: RunConfig,
    noise: Noise,
    first_ranges_m: ArrayLike,
    *,
    dem: Dem | None,
    dem_file: Path | None,
    start_en: tuple[float, float],
    first_heading_deg: float,
    t0_s: float,
    max_records: int | None,
) -> ReplayStep:
    """The step of a vehicle in the water (``seaspline live`` and the closed-loop survey's
    ``spline`` controller), built at its first ping with a range: the filter settings
    :func:`~seaspline.replay.config.filter_settings_for` derives from ``noise`` (the DVL's)
    and that ping's ranges (m), with ``run.filter_overrides``; with a ``dem`` (read from
    ``dem_file``) the map starts from it (as ``seaspline run REC --init dem --dem FILE``), else
    online. The site box is ``run.site_box_m``, else the DEM's extent, else a square of
    ``run.site_half_width_m`` around the first position (east, north m)."""
    settings = filter_settings_for(run.init, noise, first_ranges_m, run.cp_per_km).replace(
        **run.filter_overrides
    )

    def online_box(en: tuple[float, float]) -> Box:
        # As default_site_box for a recording (it has no site box of its own).
        if run.site_box_m is not None:
            return run.site_box_m
        if dem is not None:
            return dem.extent_m
        return square_box(en[0], en[1], run.site_half_width_m)

    return build_step(
        run,
        settings,
        int(np.asarray(first_ranges_m).shape[0]),
        dem=dem,
        dem_file=dem_file,
        box=online_box(start_en),
        online_box=online_box,
        first_heading_deg=first_heading_deg,
        t0_s=t0_s,
        max_records=max_records,
    )
