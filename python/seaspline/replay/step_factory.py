"""The one place a :class:`~seaspline.replay.step.ReplayStep` is built, for ``seaspline run``,
``seaspline live`` and the soak alike, so each flies what the others fly: the DEM map with the
settings :func:`~seaspline.replay.config.map_filter_settings` derives from the step's (with a
DEM the filter holds B on the navigation unless ``--bias filter``), the DEM map started only at
a ping over the DEM, and the step's site box."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

from seaspline.io.dem import Dem, height_grid
from seaspline.replay.config import RunConfig, map_filter_settings
from seaspline.replay.maps import Box, DenseMap, WindowedMap, dem_map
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
