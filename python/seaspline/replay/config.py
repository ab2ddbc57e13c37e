"""Replay settings: :class:`RunConfig` for the pipeline, and the filter settings a replay uses,
derived from the dive and the initialisation (:func:`replay_filter_settings`, reasons in
docs/decisions/08-replay-filter-defaults.md) with the user's changes on top."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any, Literal, cast, get_args

import numpy as np
from numpy.typing import ArrayLike

from seaspline.choices import Init
from seaspline.errors import SettingsError
from seaspline.io.dive import Dive, Noise
from seaspline.replay.maps import MapKind
from seaspline.replay.screen import ScreenSettings, validated
from seaspline.replay.survey_plane import SurveyPlaneSettings
from seaspline.settings import FilterSettings, parse_assignment, setting_types

BiasEstimator = Literal["navigation", "filter", "registration"]
#: ``--bias`` choices, read from :data:`BiasEstimator` (one source for the CLI and the config).
BIAS_ESTIMATORS: tuple[str, ...] = get_args(BiasEstimator)
#: The default with a DEM (docs/decisions/09-navigation-held-bias.md) where the navigation's
#: error does not grow.
DEFAULT_BIAS_ESTIMATOR: BiasEstimator = "navigation"
#: ``run --bias`` choices: ``auto`` (the default) resolves per dive (:func:`resolve_bias_estimator`).
BIAS_CHOICES: tuple[str, ...] = ("auto", *BIAS_ESTIMATORS)


def resolve_bias_estimator(choice: str, drift_percent: float | None) -> BiasEstimator:
    """``run --bias`` resolved: ``auto`` is ``registration`` for a navigation that drifts
    (``drift_percent`` > 0: the run's ``--nav-drift``, else dive.json's
    ``navigation_drift_percent``), else ``navigation`` (docs/decisions/42-bias-under-dead-reckoning.md);
    the others as given."""
    if choice == "auto":
        return "registration" if drift_percent is not None and drift_percent > 0.0 else DEFAULT_BIAS_ESTIMATOR
    if choice not in BIAS_ESTIMATORS:
        raise SettingsError(f"--bias must be one of {', '.join(BIAS_CHOICES)}, got {choice!r}")
    return cast(BiasEstimator, choice)


SettingValue = float | int | str | None


#: Control points along the unbounded map's window side: the one default of ``--window-cp``,
#: the replay, the live loop and the closed-loop survey (docs/decisions/28-unbounded-map.md).
DEFAULT_WINDOW_CP = 12


@dataclass
class RunConfig:
    """Replay settings (distances in metres, times in seconds, angles in degrees).

    ``filter_overrides`` changes named :class:`~seaspline.settings.FilterSettings` from the
    values :func:`replay_filter_settings` derives from the dive.
    """

    init: Init = "dem"
    cp_per_km: float = 50.0
    #: Choose ``cp_per_km`` from the dive's first minutes (:mod:`seaspline.replay.spacing`);
    #: ``cp_per_km`` is then only the fallback of an empty bank.
    cp_per_km_auto: bool = False
    #: A two-level map's prediction level (docs/decisions/13-survey-scale-choice.md "Two-level
    #: map"): its density, cp/km (None: one level), and its DEM-prior height sigma, m (None: the
    #: settings').
    #: ``--cp-per-km auto`` sets both where the one-ping-ahead prediction picks finer knots
    #: than the command level, unless ``two_level`` is off.
    two_level: bool = True
    fine_cp_per_km: float | None = None
    fine_sigma_z_m: float | None = None
    #: Spline extent (east0, north0, east1, north1); None = dive.json, DEM extent, or a square
    #: of ``site_half_width_m`` around the first position.
    site_box_m: tuple[float, float, float, float] | None = None
    site_half_width_m: float = 250.0
    #: Online initialisation: seconds of DVL-local normals averaged into the first plane.
    online_swath_s: float = 30.0
    #: Below this terrain slope the heading command holds.
    min_slope_deg: float = 3.0
    #: The spline command's normal is the plane of the map over a disk of this radius around
    #: the point below the vehicle, m; 0 = the normal at the point (the paper's). None = the
    #: survey scale, :data:`SURVEY_RADIUS_M`, with a DEM, and 0 online (there the map beyond
    #: the swath is the first plane's extrapolation). The camera's own footprint is the
    #: footprint blend's (docs/decisions/13-survey-scale-choice.md "Command at the survey scale").
    footprint_radius_m: float | None = None
    #: The camera tilt follows the footprint where the DVL-local plane predicts the ranges
    #: better than the map (:mod:`seaspline.replay.footprint`); the heading stays the map's.
    #: None: where the map sets the command (without the survey plane), not where the
    #: survey-scale plane does.
    footprint_blend: bool | None = None
    #: The one-ping-ahead range prediction adds the residual relief of the last beams near each
    #: new hit (:mod:`seaspline.replay.relief`); the map's update and the command never see it.
    relief_memory: bool = True
    #: Low-pass of the DVL normal's deviation from the map's, and of the two predictors'
    #: squared range errors, s.
    footprint_tau_s: float = 2.0
    footprint_error_tau_s: float = 20.0
    #: Track length between the map and the ping it predicts in the survey-scale prediction
    #: (``metrics.json`` ``prediction.spline_survey``; the command level's score), m.
    survey_lag_m: float = 10.0
    #: Time constant of the low-passed DVL-local command.
    dvl_lowpass_tau_s: float = 5.0
    #: Smoothing of the DEM fit (``SplineSurface.fit_dem``).
    dem_smoothing: float = 1e-4
    filter_overrides: dict[str, SettingValue] = field(default_factory=dict)
    #: "unbounded" (a window of ``window_cp`` x ``window_cp`` control points following the
    #: vehicle over a tiled lattice) or "dense" (one filter over the site box).
    map: MapKind = "unbounded"
    window_cp: int = DEFAULT_WINDOW_CP
    #: Lattice origin (east, north), m; None = the dive's first position rounded to the lattice.
    map_origin_en: tuple[float, float] | None = None
    #: A ``map.zarr`` saved by an earlier dive at the site: the unbounded map starts from it
    #: (on its lattice; the DEM or the online plane fills what it lacks).
    prior_map: str | None = None
    #: How the navigation-to-map offset B is treated with a DEM: "navigation" (B is held at
    #: zero: the navigation is trusted to ``position_sigma_m`` and the control points absorb
    #: the DEM's misregistration), "filter" (estimated jointly with the control points, the
    #: paper's eqs. 5-9; it slides on rough terrain) or "registration" (against the DEM at its
    #: own resolution, :mod:`seaspline.replay.registration`; the filter holds B). Online
    #: initialisation has no DEM and always leaves B to the filter.
    #: docs/decisions/09-navigation-held-bias.md has the comparison.
    bias_estimator: BiasEstimator = DEFAULT_BIAS_ESTIMATOR
    #: A dead-reckoned navigation's drift, percent of the distance run, for the registration's
    #: prior (``--nav-drift``); None: the dive's ``navigation_drift_percent`` (0 when absent).
    nav_drift_percent: float | None = None
    #: Thresholds of the input screen (:mod:`seaspline.replay.screen`); ``--set screen.NAME=V``.
    screen: ScreenSettings = field(default_factory=ScreenSettings)
    #: The command's normal is the survey-scale plane updated by the binned hits
    #: (:mod:`seaspline.replay.survey_plane`; with a DEM the DEM's plane is its prior, online the
    #: map's normal) instead of the map's; ``--set survey.NAME=V`` changes its settings.
    survey_plane: bool = True
    survey: SurveyPlaneSettings = field(default_factory=SurveyPlaneSettings)


#: The survey scale, m: the radius of the command's plane with a DEM (the truth's
#: survey-scale normal and heading in ``metrics.json`` are over the same 10 m).
SURVEY_RADIUS_M = 10.0
#: The command holds a heading whose one-sigma exceeds this, deg
#: (docs/decisions/13-survey-scale-choice.md "Command at the survey scale"); the replay's, the
#: live loop's and the closed loop's.
MAX_HEADING_SIGMA_DEG = 30.0
#: The command's heading follows a change of the map under the vehicle at most this fast,
#: deg/s (docs/decisions/14-heading-at-terrain-pace.md); the replay's, the live loop's
#: and the closed loop's.
MAX_HEADING_LEARNING_DEG_S = 1.0
#: The relief and the navigation error are taken as correlated over this many knot spacings
#: of new ground: a ping closer than that to the last one adds that share of a look
#: (docs/decisions/11-adaptive-relief-noise.md, docs/decisions/12-noise-consistency.md).
CORRELATION_SPACINGS = 0.25
#: The adaptive noise scale may bring the stated noise down to this fraction
#: (docs/decisions/12-noise-consistency.md: on by default since 2026-12-22).
NOISE_SCALE_MIN = 0.1


def run_config_from_dict(values: dict[str, Any]) -> RunConfig:
    """The :class:`RunConfig` that ``dataclasses.asdict`` wrote as ``values`` (JSON: lists back to
    tuples, ``screen`` back to :class:`ScreenSettings`); an unknown name is a
    :class:`~seaspline.errors.SettingsError` naming it."""
    from seaspline.errors import SettingsError

    names = {f.name for f in dataclasses.fields(RunConfig)}
    unknown = sorted(set(values) - names)
    if unknown:
        raise SettingsError(f"unknown run settings {', '.join(unknown)}; one of {', '.join(sorted(names))}")
    kw: dict[str, Any] = {k: tuple(v) if isinstance(v, list) else v for k, v in values.items()}
    if isinstance(kw.get("screen"), dict):
        screen_names = {f.name for f in dataclasses.fields(ScreenSettings)}
        unknown_screen = sorted(set(kw["screen"]) - screen_names)
        if unknown_screen:
            raise SettingsError(f"unknown screen settings {', '.join(unknown_screen)}")
        kw["screen"] = validated(ScreenSettings(**kw["screen"]))
    if isinstance(kw.get("survey"), dict):
        survey_names = {f.name for f in dataclasses.fields(SurveyPlaneSettings)}
        unknown_survey = sorted(set(kw["survey"]) - survey_names)
        if unknown_survey:
            raise SettingsError(f"unknown survey-plane settings {', '.join(unknown_survey)}")
        kw["survey"] = SurveyPlaneSettings(**kw["survey"])
    return RunConfig(**kw)


def command_radius_m(cfg: RunConfig, has_dem: bool) -> float:
    """The radius of the command's plane: ``cfg.footprint_radius_m``, or by default the survey
    scale with a DEM and the point's normal online."""
    if cfg.footprint_radius_m is not None:
        return cfg.footprint_radius_m
    return SURVEY_RADIUS_M if has_dem else 0.0


#: The prefix of the input screen's names for ``--set`` (``screen.nav_jump_m=5``).
SCREEN_PREFIX = "screen."


def screen_types() -> dict[str, type]:
    """``screen.NAME`` -> value type for every :class:`ScreenSettings` field."""
    return {
        SCREEN_PREFIX + f.name: int if str(f.type) == "int" else float
        for f in dataclasses.fields(ScreenSettings)
    }


#: The prefix of the survey-scale plane's names for ``--set`` (``survey.bin_m=4``).
SURVEY_PREFIX = "survey."


#: The survey-scale plane's settings that must be positive (a bin, a disc, a relief sigma).
SURVEY_POSITIVE = frozenset({"bin_m", "radius_m", "relief_floor_m", "relief_start_m", "map_slope_sigma_deg"})


def survey_types() -> dict[str, type]:
    """``survey.NAME`` -> value type (float) for every :class:`SurveyPlaneSettings` field."""
    return {SURVEY_PREFIX + f.name: float for f in dataclasses.fields(SurveyPlaneSettings)}


#: RunConfig fields that ``--set NAME=VALUE`` may change (besides every filter setting).
PIPELINE_TUNABLE: dict[str, type] = {
    "min_slope_deg": float,
    "footprint_radius_m": float,
    "footprint_tau_s": float,
    "footprint_error_tau_s": float,
    "dvl_lowpass_tau_s": float,
    "survey_lag_m": float,
    "online_swath_s": float,
    "dem_smoothing": float,
    "nav_drift_percent": float,
}


def tunable_types() -> dict[str, type]:
    """Every name ``--set`` accepts with its value type: the filter settings, the replay's,
    the input screen's, then the survey-scale plane's."""
    return {**setting_types(), **PIPELINE_TUNABLE, **screen_types(), **survey_types()}


def with_settings(cfg: RunConfig, items: Iterable[str]) -> RunConfig:
    """``cfg`` with ``NAME=VALUE`` items applied (names in :func:`tunable_types`).

    Filter settings are validated by the Rust core; the replay's must be finite and >= 0. A
    bad name or value raises :class:`~seaspline.errors.SettingsError` naming it.
    """
    types = tunable_types()
    pipeline: dict[str, float] = {}
    screen: dict[str, Any] = {}
    survey: dict[str, float] = {}
    overrides = dict(cfg.filter_overrides)
    for item in items:
        name, value = parse_assignment(item, types)
        if name.startswith(SCREEN_PREFIX):
            assert isinstance(value, (float, int))
            if not (math.isfinite(value) and value >= 0):
                raise SettingsError(f"--set {item!r}: must be finite and non-negative")
            screen[name.removeprefix(SCREEN_PREFIX)] = value
        elif name.startswith(SURVEY_PREFIX):
            assert isinstance(value, float)
            if not (math.isfinite(value) and value >= 0):
                raise SettingsError(f"--set {item!r}: must be finite and non-negative")
            short = name.removeprefix(SURVEY_PREFIX)
            if short in SURVEY_POSITIVE and not value > 0:
                raise SettingsError(f"--set {item!r}: must be positive")
            if short == "relief_rate" and not value <= 1:
                raise SettingsError(f"--set {item!r}: a rate of at most 1")
            survey[short] = value
        elif name in PIPELINE_TUNABLE:
            assert isinstance(value, float)
            if not (math.isfinite(value) and value >= 0):
                raise SettingsError(f"--set {item!r}: must be finite and non-negative")
            if name == "survey_lag_m" and not value > 0:
                raise SettingsError(f"--set {item!r}: the survey-scale lag must be positive")
            pipeline[name] = value
        else:
            overrides[name] = value
    # Validate the filter changes now, against the core defaults, so a bad one fails before a replay.
    FilterSettings().replace(**overrides).validated()
    out = dataclasses.replace(
        cfg,
        filter_overrides=overrides,
        screen=validated(dataclasses.replace(cfg.screen, **screen)),
        survey=dataclasses.replace(cfg.survey, **survey),
    )
    for name, value in pipeline.items():
        setattr(out, name, value)
    return out


def replay_filter_settings(init: Init, dive: Dive, cp_per_km: float = 50.0) -> FilterSettings:
    """The filter settings a replay starts from (docs/decisions/08-replay-filter-defaults.md).

    DEM init gives the map's shape sigma_z 3 m and sigma_xy 2 m (a-priori DEMs miss and
    displace features such as corners by metres) and lets the bias absorb the
    navigation-to-map offset (2 m, random walk 0.002 m/sqrt(s)); online init starts from a
    plane (sigma_z 10 m) and keeps B small and still, since B is not observable apart from P
    there. The range noise is the dive's DVL noise model at the first ping's median range (a
    live system cannot know the dive's median range in advance). The stated noise is scaled
    down to what the innovations show (to 0.1 of it at most), with the relief and the
    navigation error tempered over a quarter knot spacing of new ground.
    """
    first = next((row for row in dive.samples.ranges_m if np.isfinite(row).any()), np.array([5.0]))
    return filter_settings_for(init, dive.meta.noise, first, cp_per_km)


def filter_settings_for(
    init: Init, noise: Noise, first_ranges_m: ArrayLike, cp_per_km: float
) -> FilterSettings:
    """:func:`replay_filter_settings` from its inputs: the DVL noise model and the first ping
    with a range (the live loop calls it with the first ping it receives)."""
    dem = init == "dem"
    spacing_m = 1000.0 / cp_per_km
    median_range_m = float(np.nanmedian(np.asarray(first_ranges_m, dtype=float)))
    return FilterSettings(
        sigma_xy_m=2.0 if dem else 0.5,
        sigma_z_m=3.0 if dem else 10.0,
        sigma_bias_m=2.0 if dem else 0.05,
        bias_walk_m_per_sqrt_s=0.002 if dem else 0.0,
        range_sigma_m=noise.dvl_range_m + noise.dvl_range_frac * median_range_m,
        position_sigma_m=0.3,
        prior_correlation_spacings=1.0 if dem else 2.0,
        # Relief finer than the knots: adaptive, at least 0.1 m, tempered over a quarter knot
        # spacing (docs/decisions/11-adaptive-relief-noise.md).
        relief_sigma_m=0.1,
        noise_adapt_rate=0.002,
        relief_correlation_m=CORRELATION_SPACINGS * spacing_m,
        # The stated noise scaled down to what the innovations show (NIS near 1), and the
        # navigation's share tempered over the same quarter spacing, so that a consistent
        # noise does not make the map follow each ping's navigation error
        # (docs/decisions/12-noise-consistency.md, 2026-12-22).
        noise_scale_min=NOISE_SCALE_MIN,
        navigation_correlation_m=CORRELATION_SPACINGS * spacing_m,
        # A heading the map does not know holds (docs/decisions/13-survey-scale-choice.md "Command
        # at the survey scale"),
        # and one the map changes under the vehicle follows slowly ("Heading at the terrain's pace").
        max_heading_sigma_deg=MAX_HEADING_SIGMA_DEG,
        max_heading_learning_deg_s=MAX_HEADING_LEARNING_DEG_S,
    )


#: A dive's range sensors reach this far beyond their longest sounding before a ray is out of
#: range (the map's ``max_range_m`` is the DVL's otherwise: 200 m).
SENSOR_RANGE_MARGIN = 1.25
#: Filter settings that change when a range sensor (a multibeam) maps beside the DVL, unless
#: ``--set`` names them: no relock (docs/decisions/46-no-relock-with-a-range-sensor.md; the
#: swath's rays follow a depth change the map missed, and a relock's raised variance let them
#: carry the map metres off on canyon-wall).
RANGE_SENSOR_SETTINGS: dict[str, float | int | str | None] = {"relock_pings": 0}


def resolve_filter_settings(cfg: RunConfig, dive: Dive) -> FilterSettings:
    """:func:`replay_filter_settings` with ``cfg.filter_overrides`` applied. A dive with range
    sensors gets :data:`RANGE_SENSOR_SETTINGS` where ``--set`` does not name them; one whose
    sensors sound farther than ``max_range_m`` (a deep-water multibeam: 1.5-3.5 km) gets
    ``max_range_m`` 1.25 x its longest sounding, unless ``--set max_range_m`` says otherwise:
    at the DVL's 200 m every ray of such a sensor would be out of range."""
    settings = replay_filter_settings(cfg.init, dive, cfg.cp_per_km).replace(**cfg.filter_overrides)
    if dive.sensors:
        settings = settings.replace(
            **{k: v for k, v in RANGE_SENSOR_SETTINGS.items() if k not in cfg.filter_overrides}
        )
    if "max_range_m" not in cfg.filter_overrides and dive.sensors:
        longest = max(
            (float(np.nanmax(r)) for r in (s.data.ranges_m for s in dive.sensors) if np.isfinite(r).any()),
            default=0.0,
        )
        if longest > settings.max_range_m:
            settings = settings.replace(max_range_m=SENSOR_RANGE_MARGIN * longest)
    return settings


def map_filter_settings(cfg: RunConfig, settings: FilterSettings, has_dem: bool) -> FilterSettings:
    """The filter settings a map is built with: with a DEM and ``cfg.bias_estimator``
    "navigation" or "registration" the filter holds B (zero prior, no random walk); otherwise
    ``settings`` (docs/decisions/09-navigation-held-bias.md)."""
    if has_dem and cfg.bias_estimator != "filter":
        return settings.replace(sigma_bias_m=0.0, bias_walk_m_per_sqrt_s=0.0)
    return settings
