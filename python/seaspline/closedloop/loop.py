"""Closed-loop survey (paper sec. 4.1, table 1, figs. 2 and 14): the heading loop tracks a
command from one of ``survey_controllers`` (the spline, the DVL-local plane filtered in the
beam or the world frame, or the pilot), while depth/altitude are held and the pilot slews the
vehicle along a route. The DVL beams turn with the vehicle,
so a command derived from them feeds back on itself.

Per step the camera (on a tilt unit at the vehicle, tilt from the controller) renders the truth
terrain; the capture trigger stores a new reference image whenever the tracked offset exceeds
its threshold, with the metadata and per-image quality of ``seaspline.closedloop.camera``."""

from __future__ import annotations

import dataclasses
import math
import os
from collections.abc import Callable, Sequence
from contextlib import AbstractContextManager, nullcontext
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray
from scipy.ndimage import gaussian_filter

from seaspline._core import HeightGrid
from seaspline.choices import Controller
from seaspline.closedloop.camera import (
    CameraConfig,
    Capture,
    CaptureTrigger,
    camera_rotation,
    coverage_m2,
    footprint_quality,
    tilt_for_heading_deg,
)
from seaspline.closedloop.control import HeadingPD, PdGains, YawParams, YawState, step_yaw
from seaspline.closedloop.controllers import CommandSource, Observation, StepSource, make_source
from seaspline.frames import (
    beam_directions_world,
    beam_vectors_body,
    camera_axis,
    heading_from_vector,
    lever_arm_world,
    wrap_deg,
)
from seaspline.io.dem import Dem
from seaspline.io.dive import DEFAULT_BEAMS, Noise
from seaspline.io.sensors import RaySet
from seaspline.replay.config import (
    DEFAULT_WINDOW_CP,
    MAX_HEADING_LEARNING_DEG_S,
    MAX_HEADING_SIGMA_DEG,
    RANGE_SENSOR_SETTINGS,
    RunConfig,
)
from seaspline.replay.maps import MapKind
from seaspline.replay.metrics import angle_deg
from seaspline.replay.step import PingInput
from seaspline.settings import FilterSettings
from seaspline.sim.dvl import DvlModel
from seaspline.sim.multibeam import MultibeamConfig, simulate_multibeam
from seaspline.sim.terrain import Terrain

F64 = NDArray[np.float64]


@dataclass
class SurveyConfig:
    """Closed-loop settings. The spline controller is the live loop's step
    (:class:`~seaspline.closedloop.controllers.StepSource`) over the a-priori DEM given to
    :func:`run_survey`."""

    controller: Controller = "spline"
    seed: int = 1
    duration_s: float = 600.0
    rate_hz: float = 5.0
    substeps: int = 10
    speed_m_s: float = 0.2
    altitude_m: float = 3.0
    dvl_tau_s: float = 5.0
    min_slope_deg: float = 3.0
    nav_noise_m: float = 0.3
    #: Vehicle pitch and roll: AR(1), this sigma and a 5 s correlation time (degrees).
    attitude_motion_deg: float = 1.0
    #: Attitude sensor noise (degrees, one sigma; the DVL plane inherits it directly).
    attitude_noise_deg: float = 0.1
    pilot_lag_s: float = 15.0
    dvl: DvlModel = field(default_factory=DvlModel)
    #: The spline controller's map density, control points per km (None: the built-in
    #: site's, 50 over a ``--terrain`` DEM or in :func:`run_survey` called directly).
    cp_per_km: float | None = None
    #: The spline controller's map: "unbounded" (a window of ``window_cp`` x ``window_cp``
    #: control points following the vehicle, tiles fitted from the a-priori DEM) or "dense"
    #: (one filter over the DEM's extent).
    map: MapKind = "unbounded"
    window_cp: int = DEFAULT_WINDOW_CP
    #: The spline controller's camera normal blended toward the DVL-local plane's where that
    #: predicts the ranges better (the live loop's footprint blend,
    #: docs/decisions/20-footprint-blend.md); its two time constants, s.
    footprint_blend: bool = True
    footprint_tau_s: float = 2.0
    footprint_error_tau_s: float = 20.0
    #: Filter settings changed from those the live step derives from the DVL's noise and its
    #: first ping (:func:`seaspline.replay.config.filter_settings_for`), as ``--set``.
    filter_overrides: dict[str, float | int | str | None] = field(default_factory=dict)
    yaw: YawParams = field(default_factory=YawParams)
    gains: PdGains = field(default_factory=PdGains)
    #: Tilt the camera for the heading the vehicle has, not the one it was commanded (the
    #: heading loop lags; the normal is known either way).
    tilt_for_actual_heading: bool = True
    #: Start this far (deg) off the uphill heading (a step for the loop to settle).
    initial_heading_offset_deg: float = 0.0
    #: The DVL's beams (azimuth from forward toward starboard, tilt from down; degrees).
    beams: tuple[tuple[float, float], ...] = DEFAULT_BEAMS
    #: The DVL's lever arm [forward, starboard, down] from the vehicle's reference point, m.
    dvl_offset_body_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    #: A multibeam echosounder beside the DVL (``survey --multibeam``): one ping per step,
    #: ray-cast from the true pose and stored in the believed one, as ``simulate --multibeam``
    #: does; the spline controller fuses its rays into the same map as the DVL's
    #: (:meth:`~seaspline.replay.step.ReplayStep.add_rays`), the others do not use it.
    multibeam: MultibeamConfig | None = None


def survey_run_config(cfg: SurveyConfig) -> RunConfig:
    """The spline controller's step settings: ``seaspline live --dem``'s (a DEM start, no
    relief memory, the footprint blend as ``cfg`` says), with ``cfg``'s map, density and
    ``filter_overrides`` (refused here, before the loop runs, when one is not a filter
    setting: :class:`~seaspline.errors.SettingsError`); with a multibeam, the replay's
    :data:`~seaspline.replay.config.RANGE_SENSOR_SETTINGS` under them."""
    FilterSettings().replace(**cfg.filter_overrides)
    # A multibeam beside the DVL changes the settings as in the replay (RANGE_SENSOR_SETTINGS).
    overrides = (
        {**RANGE_SENSOR_SETTINGS, **cfg.filter_overrides}
        if cfg.multibeam is not None
        else cfg.filter_overrides
    )
    return RunConfig(
        init="dem",
        cp_per_km=cfg.cp_per_km if cfg.cp_per_km is not None else RunConfig.cp_per_km,
        relief_memory=False,
        footprint_blend=cfg.footprint_blend,
        footprint_tau_s=cfg.footprint_tau_s,
        footprint_error_tau_s=cfg.footprint_error_tau_s,
        min_slope_deg=cfg.min_slope_deg,
        map=cfg.map,
        window_cp=cfg.window_cp,
        filter_overrides=dict(overrides),
    )


def paper_filter_settings(cfg: SurveyConfig) -> FilterSettings:
    """The ``paper`` controller's filter settings: these, with ``cfg.filter_overrides`` applied.

    The map's prior about the a-priori DEM: a multibeam DEM is good to about a metre
    vertically (sigma_z 1 m); corners it smooths away are displaced by metres (sigma_xy 2 m);
    the survey's navigation error is simulated explicitly, so the bias stays small (0.05 m).
    The measurement noise is the simulated DVL's at the nominal 30-degree slant range and the
    navigation noise, isotropic. The command's heading rules are the replay's: it holds a
    heading the map does not know and follows a change of the map under the vehicle slowly.
    """
    slant_m = cfg.altitude_m / math.cos(math.radians(30))
    return FilterSettings(
        sigma_xy_m=2.0,
        sigma_z_m=1.0,
        sigma_bias_m=0.05,
        range_sigma_m=cfg.dvl.range_sigma_m + cfg.dvl.range_sigma_frac * slant_m,
        position_sigma_m=cfg.nav_noise_m,
        max_heading_sigma_deg=MAX_HEADING_SIGMA_DEG,
        max_heading_learning_deg_s=MAX_HEADING_LEARNING_DEG_S,
    ).replace(**cfg.filter_overrides)


def survey_noise(cfg: SurveyConfig) -> Noise:
    """The simulated sensors' noise as the step's noise model (one sigma)."""
    return Noise(
        dvl_range_frac=cfg.dvl.range_sigma_frac,
        dvl_range_m=cfg.dvl.range_sigma_m,
        position_m=cfg.nav_noise_m,
        attitude_deg=cfg.attitude_noise_deg,
    )


def _route(waypoints: list[tuple[float, float]], s_m: float) -> F64:
    w = np.asarray(waypoints, dtype=float)
    seg = np.diff(w, axis=0)
    lengths = np.hypot(seg[:, 0], seg[:, 1])
    cum = np.concatenate([[0.0], np.cumsum(lengths)])
    s = s_m % cum[-1]
    k = min(int(np.searchsorted(cum, s, side="right") - 1), len(seg) - 1)
    return np.asarray(w[k] + (s - cum[k]) / lengths[k] * seg[k])


def run_survey(
    cfg: SurveyConfig,
    terrain: Terrain,
    waypoints: list[tuple[float, float]],
    dem: Dem,
    progress: Callable[[str, float], None] | None = None,
    camera: CameraConfig | None = None,
    source: CommandSource | None = None,
    tilt_command: Callable[[], float | None] | None = None,
    vertical: Callable[[float, F64, float], float] | None = None,
) -> dict[str, Any]:
    """Run the closed loop over ``terrain``; the spline controller's map starts from the
    a-priori ``dem`` (:func:`survey_dem`).
    With ``camera``, renders every step and captures images. Returns per-step series,
    captures and summary metrics.

    ``source`` replaces ``cfg.controller``'s command source (``seaspline sim-vehicle`` puts
    the vehicle's MAVLink input there), and ``tilt_command``, when it returns a tilt (deg
    below the horizontal), sets the camera tilt directly instead of from the source's normal.
    ``vertical(t_s, east_north_m, held_up_m)``, when given, returns the vehicle's height at
    each step instead of the held one (2 m-smoothed terrain + ``cfg.altitude_m``, which it is
    given): a vertical model (:mod:`seaspline.live.ardusub_vertical`) flies it.
    """
    report = progress or (lambda stage, frac: None)
    rng = np.random.default_rng(cfg.seed)
    dt = 1.0 / cfg.rate_hz
    n = int(cfg.duration_s * cfg.rate_hz)
    grid = HeightGrid(terrain.east_m, terrain.north_m, terrain.up_m)
    follow = gaussian_filter(terrain.smooth_m, 2.0 / terrain.spacing_m)
    big = gaussian_filter(terrain.smooth_m, 5.0 / terrain.spacing_m)
    gy, gx = np.gradient(big, terrain.spacing_m)
    body = beam_vectors_body([az for az, _ in cfg.beams], [tilt for _, tilt in cfg.beams])
    pd = HeadingPD(cfg.gains, cfg.yaw)
    a_att = math.exp(-dt / 5.0)
    attitude = cfg.attitude_motion_deg * rng.standard_normal(2)
    en0 = _route(waypoints, 0.0)
    grad0 = [float(terrain.sample(gx, en0[None])[0]), float(terrain.sample(gy, en0[None])[0])]
    state = YawState(
        (float(heading_from_vector(grad0[0], grad0[1])) + cfg.initial_heading_offset_deg) % 360.0
    )
    source = source or make_source(
        cfg.controller,
        dem,
        survey_run_config(cfg),
        noise=survey_noise(cfg),
        paper_settings=paper_filter_settings(cfg),
        start_en=(float(en0[0]), float(en0[1])),
        tau_s=cfg.dvl_tau_s,
        min_slope_deg=cfg.min_slope_deg,
        pilot_lag_s=cfg.pilot_lag_s,
        start_heading_deg=state.heading_deg,
        n_beams=len(cfg.beams),
    )
    nav_err = np.zeros(3)
    a_nav = math.exp(-dt / 60.0)
    # The multibeam draws from its own stream: the DVL's survey is the same with or without it.
    mb_rng = np.random.default_rng([cfg.seed, 0x6D62])
    held = state.heading_deg
    tilt = 90.0  # straight down until a controller has a normal
    trigger = CaptureTrigger(camera) if camera is not None else None
    captures: list[Capture] = []
    rec: dict[str, list[float]] = {
        k: []
        for k in ("t_s", "command_deg", "heading_deg", "rate_deg_s", "torque_nm", "tilt_deg", "incidence_deg")
    }
    for i in range(n):
        t = i * dt
        en = _route(waypoints, cfg.speed_m_s * t)
        up = float(terrain.sample(follow, en[None])[0]) + cfg.altitude_m
        if vertical is not None:
            up = vertical(t, en, up)
        pos = np.array([en[0], en[1], up])
        attitude = a_att * attitude + math.sqrt(1 - a_att**2) * cfg.attitude_motion_deg * rng.standard_normal(
            2
        )
        pitch, roll = attitude
        true_dirs = beam_directions_world(state.heading_deg, pitch, roll, body)
        dvl_pos = pos + lever_arm_world(state.heading_deg, pitch, roll, cfg.dvl_offset_body_m)
        ranges = cfg.dvl.measure(grid, dvl_pos, true_dirs, rng)[0]
        # What the vehicle believes: attitude from its AHRS.
        h_m, p_m, r_m = np.array(
            [state.heading_deg, pitch, roll]
        ) + cfg.attitude_noise_deg * rng.standard_normal(3)
        dirs = beam_directions_world(h_m, p_m, r_m, body)[0]
        nav_err = a_nav * nav_err + math.sqrt(1 - a_nav**2) * cfg.nav_noise_m * rng.standard_normal(3)
        nav_err[2] = 0.0
        lever = lever_arm_world(h_m, p_m, r_m, cfg.dvl_offset_body_m).reshape(3)
        nav = pos + nav_err + lever  # the DVL's navigated position
        grad = [float(terrain.sample(gx, en[None])[0]), float(terrain.sample(gy, en[None])[0])]
        # The vehicle's navigated position is the DVL's less the lever arm; no altitude record.
        ping = PingInput(t, nav - lever, nav, dirs, ranges, state.heading_deg, math.nan)
        rays: tuple[RaySet, ...] = ()
        if cfg.multibeam is not None:
            rays = (
                _multibeam_ping(
                    cfg.multibeam,
                    grid,
                    t,
                    (pos, state.heading_deg, pitch, roll),
                    (nav - lever, float(h_m), float(p_m), float(r_m)),
                    mb_rng,
                ),
            )
        obs = Observation(ping, held, (grad[0], grad[1]), (float(h_m), float(p_m), float(r_m)), rays)
        command, normal = source.step(obs, dt)
        held = command
        tau = 0.0
        for _ in range(cfg.substeps):
            tau = pd.torque(command, state)
            state = step_yaw(state, tau, dt / cfg.substeps, cfg.yaw)
        commanded_tilt = tilt_command() if tilt_command is not None else None
        if commanded_tilt is not None:
            tilt = commanded_tilt
        elif normal is not None:  # else the tilt unit holds
            facing = state.heading_deg if cfg.tilt_for_actual_heading else command
            tilt = tilt_for_heading_deg(normal, facing)
        # Incidence: camera axis (actual heading, commanded tilt) vs the true terrain normal.
        axis = camera_axis(state.heading_deg, tilt)[None]
        true_normal = np.array([[-grad[0], -grad[1], 1.0]])
        if trigger is not None and camera is not None:
            rot = camera_rotation(state.heading_deg, tilt)
            img, corners = grid.render(
                pos, rot, camera.width, camera.height, camera.hfov_deg, 50.0, camera.seed
            )
            if trigger.offer(img):
                q_inc, q_dist = footprint_quality(grid, corners, rot[:, 2])
                captures.append(
                    Capture(
                        t,
                        (float(pos[0]), float(pos[1]), float(pos[2])),
                        state.heading_deg,
                        tilt,
                        corners,
                        q_inc,
                        q_dist,
                        img,
                    )
                )
        rec["t_s"].append(t)
        rec["command_deg"].append(command)
        rec["heading_deg"].append(state.heading_deg)
        rec["rate_deg_s"].append(state.rate_deg_s)
        rec["torque_nm"].append(tau)
        rec["tilt_deg"].append(tilt)
        rec["incidence_deg"].append(float(angle_deg(axis, -true_normal)[0]))
        if i % 100 == 0:
            report("survey", i / n)
    series = {k: np.asarray(v) for k, v in rec.items()}
    err = np.array(
        [wrap_deg(c - h) for c, h in zip(series["command_deg"], series["heading_deg"], strict=True)]
    )
    # Skip the initial turn: the first minute, or the first third of a short run.
    settle = series["t_s"] > min(60.0, cfg.duration_s / 3.0)
    inc = series["incidence_deg"][settle]
    metrics: dict[str, Any] = {
        "controller": cfg.controller,
        "heading_error_rms_deg": float(np.sqrt(np.mean(err[settle] ** 2))),
        "heading_rate_rms_deg_s": float(np.sqrt(np.mean(series["rate_deg_s"][settle] ** 2))),
        "thruster_effort_rms_nm": float(np.sqrt(np.mean(series["torque_nm"][settle] ** 2))),
        "incidence_steps_deg_median": float(np.median(inc)),
        "incidence_steps_deg_p95": float(np.percentile(inc, 95)),
    }
    tallies = source.sensors() if isinstance(source, StepSource) else {}
    if tallies:
        metrics["sensors"] = tallies
    if camera is not None:
        img_inc = np.array([c.incidence_deg for c in captures])
        img_inc = img_inc[np.isfinite(img_inc)]
        dist = np.array([c.distortion for c in captures])
        metrics.update(
            {
                "captured_images": len(captures),
                "incidence_deg_median": float(np.median(img_inc)) if len(img_inc) else float("nan"),
                "incidence_deg_p95": float(np.percentile(img_inc, 95)) if len(img_inc) else float("nan"),
                "distortion_median": float(np.nanmedian(dist)) if len(dist) else float("nan"),
                "coverage_m2": coverage_m2([c.footprint_m for c in captures]),
                # The camera the images were taken with (`seaspline survey --camera`).
                "camera_width_px": camera.width,
                "camera_height_px": camera.height,
                "camera_hfov_deg": camera.hfov_deg,
            }
        )
    report("survey", 1.0)
    return {"metrics": metrics, "series": series, "captures": captures}


def _multibeam_ping(
    mb: MultibeamConfig,
    grid: HeightGrid,
    t_s: float,
    true_pose: tuple[F64, float, float, float],
    believed_pose: tuple[F64, float, float, float],
    rng: np.random.Generator,
) -> RaySet:
    """One multibeam ping at ``t_s``: ray-cast from the true pose (position (3,) ENU m,
    heading, pitch, roll deg), stored in the believed one (:func:`simulate_multibeam`)."""

    def one(pose: tuple[F64, float, float, float]) -> tuple[F64, F64, F64, F64]:
        position, heading, pitch, roll = pose
        return (
            np.asarray(position, dtype=float).reshape(1, 3),
            np.array([heading]),
            np.array([pitch]),
            np.array([roll]),
        )

    data = simulate_multibeam(mb, grid, np.array([t_s]), one(true_pose), one(believed_pose), rng)
    return data.ping(0)


class SiteSurvey(NamedTuple):
    """What :func:`survey_site` wrote: metrics per controller and the comparison page."""

    metrics: dict[str, dict[str, Any]]
    page: Path


def site_survey_setup(site_name: str, seed: int) -> tuple[Terrain, Dem, list[tuple[float, float]]]:
    """A built-in site's survey: the truth terrain (the site's procedural terrain for ``seed``,
    0.25 m grid), its a-priori DEM (:func:`seaspline.sim.prior.survey_dem` at the site's blur
    and resolution; what ``sim-vehicle`` writes for ``live --dem``) and the route's waypoints
    (ENU m)."""
    from seaspline.sim.dive import dem_route
    from seaspline.sim.prior import apriori_blur_m, survey_dem
    from seaspline.sim.sites import get_site
    from seaspline.sim.terrain import site_terrain

    site = get_site(site_name)
    terrain = site_terrain(site, 0.25, np.random.default_rng(seed))
    dem = survey_dem(terrain, apriori_blur_m(site.name, site.dem_resolution_m), site.dem_resolution_m)
    return terrain, dem, list(site.waypoints) or dem_route(terrain)


def terrain_survey_setup(
    terrain_file: str | os.PathLike[str], seed: int, grid_spacing_m: float = 0.25
) -> tuple[Terrain, Dem, list[tuple[float, float]], float, str | None]:
    """A survey over any DEM (``--terrain``): the truth terrain (the DEM refined to
    ``grid_spacing_m`` with local relief, as ``seaspline simulate --terrain``), its a-priori
    DEM (:func:`seaspline.sim.prior.survey_dem` over one cell), the route
    (:func:`seaspline.sim.dive.dem_route`), the a-priori DEM's resolution (m) and the DEM's
    CRS."""
    from seaspline.io.dem import read_dem
    from seaspline.sim.dive import dem_resolution_for, dem_route
    from seaspline.sim.prior import survey_dem
    from seaspline.sim.terrain import terrain_from_dem

    given = read_dem(terrain_file)
    terrain = terrain_from_dem(given, grid_spacing_m, np.random.default_rng(seed))
    dem_res = dem_resolution_for(terrain)
    return terrain, survey_dem(terrain, dem_res, dem_res, given.crs), dem_route(terrain), dem_res, given.crs


def survey_site(
    site_name: str,
    controllers: Sequence[Controller],
    out: Path,
    cfg: SurveyConfig | None = None,
    camera: CameraConfig | None = None,
    progress: Callable[[str], AbstractContextManager[Callable[[str, float], None]]] | None = None,
    terrain_file: str | Path | None = None,
) -> SiteSurvey:
    """Fly each controller over a built-in site (or the DEM ``terrain_file``) and write
    ``out/<controller>/`` and the comparison page ``out/survey.html`` (:mod:`seaspline.closedloop.outputs`).

    The truth terrain is the site's procedural terrain for ``cfg.seed`` (0.25 m grid) and the
    spline controller's map starts from its a-priori DEM (:func:`site_survey_setup`, at the
    site's density unless ``cfg.cp_per_km``). ``progress(title)``
    gives a context manager yielding ``report(stage, fraction)`` per controller.
    """
    from seaspline.closedloop.outputs import write_comparison, write_controller
    from seaspline.sim.sites import get_site

    base = cfg or SurveyConfig()
    if terrain_file is not None:
        terrain, dem, waypoints, _, _ = terrain_survey_setup(terrain_file, base.seed)
    else:
        terrain, dem, waypoints = site_survey_setup(site_name, base.seed)
        if base.cp_per_km is None:
            base = dataclasses.replace(base, cp_per_km=get_site(site_name).cp_per_km)
    metrics: dict[str, dict[str, Any]] = {}
    for c in controllers:
        run_cfg = dataclasses.replace(base, controller=c)
        ctx = progress(f"survey ({c})") if progress is not None else nullcontext(None)
        with ctx as report:
            result = run_survey(run_cfg, terrain, waypoints, dem, progress=report, camera=camera)
        metrics[c] = write_controller(out / c, result)
    return SiteSurvey(metrics, write_comparison(out, metrics))
