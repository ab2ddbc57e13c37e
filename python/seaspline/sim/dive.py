"""``simulate_dive``: a pilot-driven survey over truth terrain, written as a dive folder
(docs/formats.md) with ``truth/``."""

from __future__ import annotations

import json
import os
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np
from numpy.typing import NDArray
from scipy.ndimage import gaussian_filter

from seaspline._core import HeightGrid
from seaspline.choices import SimNavigation, SimRoute
from seaspline.frames import beam_directions_world, beam_vectors_body, heading_from_vector, lever_arm_world
from seaspline.io.atomic import atomic_dir
from seaspline.io.dem import read_dem, write_dem
from seaspline.io.dive import DEFAULT_BEAMS, Beam, DiveMeta, Noise, Samples, write_columns, write_dive
from seaspline.io.output_folder import check_output_folder
from seaspline.io.sensors import add_sensor_entries, write_sensor
from seaspline.sim.dvl import DvlModel
from seaspline.sim.multibeam import MultibeamConfig, simulate_multibeam
from seaspline.sim.navigation import NavConfig, complementary_filter, dead_reckoning, usbl_fixes
from seaspline.sim.prior import apriori_blur_m, apriori_dem, most_featured_point, wrong_dem
from seaspline.sim.sites import DEFAULT_DURATION_S, DemVariant, get_site
from seaspline.sim.terrain import Terrain, site_terrain, terrain_from_dem

F64 = NDArray[np.float64]
#: The multibeam's random stream (with the seed): drawn apart from the DVL dive's.
MULTIBEAM_STREAM = 38


@dataclass
class SimConfig:
    """Simulation settings; defaults follow the paper's sec. 4.1 setup."""

    site: str = "soquel-4"
    seed: int = 1
    duration_s: float = DEFAULT_DURATION_S
    rate_hz: float = 5.0
    speed_m_s: float = 0.2
    altitude_m: float = 3.0
    grid_spacing_m: float = 0.25
    dvl_max_range_m: float = 60.0
    dvl_dropout_prob: float = 0.02
    dvl_outlier_prob: float = 0.005
    noise: Noise = field(
        default_factory=lambda: Noise(
            dvl_range_frac=0.005, dvl_range_m=0.02, position_m=0.5, attitude_deg=0.1
        )
    )
    nav: NavConfig = field(default_factory=NavConfig)
    pilot_lag_s: float = 15.0
    pilot_error_deg: float = 8.0
    dem_offset_m: tuple[float, float] = (1.5, -1.0)
    dem_noise_m: float = 0.1
    #: "good", or a DEM wrong where its error model says it is good: "shifted" 3 m more,
    #: "blurred" over twice the site's knot spacing, "feature-missing" (the route's most
    #: featured 20 m disc flattened) (:func:`seaspline.sim.prior.wrong_dem`).
    dem_variant: DemVariant = "good"
    beams: tuple[Beam, ...] = tuple(Beam(a, t) for a, t in DEFAULT_BEAMS)
    offset_body_m: tuple[float, float, float] = (0.0, 0.0, 0.3)
    #: The route (east, north), m, in place of the site's waypoints (or, with a terrain
    #: file, the built-in layout over its extent); flown at ``speed_m_s``, back along itself
    #: if ``duration_s`` outlasts it.
    waypoints: tuple[tuple[float, float], ...] | None = None
    #: "pilot": an ROV pilot turns the vehicle roughly uphill where the slope exceeds 3 deg
    #: (else along the track); "track": the vehicle faces its direction of travel, as an AUV
    #: does. Either way lagged by ``pilot_lag_s``, with ``pilot_error_deg`` of slow error.
    heading_mode: Literal["pilot", "track"] = "pilot"
    #: "usbl": USBL fixes fused with the DVL velocity (the paper's ROV, ``nav``); "dvl": a
    #: DVL-aided dead reckoning without USBL, started from one fix of ``dr_start_sigma_m``,
    #: drifting by ``nav_drift_percent`` % of the distance run
    #: (:func:`seaspline.sim.navigation.dead_reckoning`).
    navigation: SimNavigation = "usbl"
    nav_drift_percent: float = 1.0
    dr_start_sigma_m: float = 0.5
    #: "site": the site's waypoints (its legs flown out and back); "lawnmower": four parallel
    #: lines and three tie lines across them (12 crossings), sized to the dive's length and
    #: centred on the site's route (:func:`lawnmower_route`). Ignored when ``waypoints`` is set.
    route: SimRoute = "site"
    #: A multibeam beside the DVL (None: the DVL alone), stored as the dive's sensor ``mb0``.
    multibeam: MultibeamConfig | None = None


def _track(waypoints: list[tuple[float, float]], t_s: F64, speed: float) -> tuple[F64, F64]:
    """Positions (n, 2) along a polyline at constant speed (looping back if time remains),
    and the unit direction of travel (n, 2)."""
    w = np.asarray(waypoints, dtype=float)
    w = np.vstack([w, w[::-1][1:]])  # out and back
    seg = np.diff(w, axis=0)
    seg_len = np.hypot(seg[:, 0], seg[:, 1])
    cum = np.concatenate([[0.0], np.cumsum(seg_len)])
    s = (speed * (t_s - t_s[0])) % cum[-1]
    k = np.clip(np.searchsorted(cum, s, side="right") - 1, 0, len(seg) - 1)
    frac = (s - cum[k]) / seg_len[k]
    pos = w[k] + frac[:, None] * seg[k]
    return pos, seg[k] / seg_len[k][:, None]


def _lowpass(x: F64, dt: float, tau: float) -> F64:
    out = np.empty_like(x)
    a = 1.0 - np.exp(-dt / tau)
    out[0] = x[0]
    for i in range(1, len(x)):
        out[i] = out[i - 1] + a * (x[i] - out[i - 1])
    return out


def _ar1(n: int, sigma: float, tau_samples: float, rng: np.random.Generator) -> F64:
    a = np.exp(-1.0 / tau_samples)
    e = rng.standard_normal(n) * sigma * np.sqrt(1 - a * a)
    out = np.empty(n)
    out[0] = sigma * rng.standard_normal()
    for i in range(1, n):
        out[i] = a * out[i - 1] + e[i]
    return out


def dem_route(terrain: Terrain) -> list[tuple[float, float]]:
    """The survey route over a user DEM's terrain (east, north m): three legs across its
    middle half, 20% of its height apart."""
    e0, n0, e1, n1 = terrain.east_m[0], terrain.north_m[0], terrain.east_m[-1], terrain.north_m[-1]
    w, h = e1 - e0, n1 - n0
    return [
        (float(e0 + w * a), float(n0 + h * b))
        for a, b in [(0.25, 0.3), (0.75, 0.32), (0.75, 0.5), (0.25, 0.52), (0.25, 0.7), (0.75, 0.72)]
    ]


#: The smallest lawnmower side, m (its lines 3.3 m apart), and the route length that gives it.
LAWNMOWER_MIN_SIDE_M = 10.0
LAWNMOWER_MIN_LENGTH_M = 35.0 + 8.75 * LAWNMOWER_MIN_SIDE_M


def lawnmower_route(
    centre_en_m: tuple[float, float], length_m: float, extent_m: tuple[float, float, float, float]
) -> list[tuple[float, float]]:
    """A survey with line crossings (east, north m): four east-west lines a third of the side
    apart, then three north-south tie lines a quarter apart, each across all four lines and
    5 m past the outer ones (12 crossings); the side chosen so the route is ``length_m`` long
    (8.75 sides + 35 m), and no larger than the extent less a 20 m margin (then the route is
    flown again, back along itself)."""
    e0, n0, e1, n1 = extent_m
    side = min((length_m - 35.0) / 8.75, e1 - e0 - 40.0, n1 - n0 - 40.0)
    if side < LAWNMOWER_MIN_SIDE_M:
        raise ValueError(
            f"a lawnmower needs a side of at least {LAWNMOWER_MIN_SIDE_M:g} m: a route of "
            f"{LAWNMOWER_MIN_LENGTH_M:g} m and an extent {2 * 20 + LAWNMOWER_MIN_SIDE_M:g} m wide; got "
            f"{length_m:g} m in {extent_m}"
        )
    ce = float(np.clip(centre_en_m[0], e0 + 20.0 + side / 2, e1 - 20.0 - side / 2))
    cn = float(np.clip(centre_en_m[1], n0 + 20.0 + side / 2, n1 - 20.0 - side / 2))
    west, east, south, north = ce - side / 2, ce + side / 2, cn - side / 2, cn + side / 2
    route: list[tuple[float, float]] = []
    for i in range(4):
        n = south + i * side / 3
        ends = [(west, n), (east, n)]
        route.extend(ends if i % 2 == 0 else ends[::-1])
    # The fourth line ends at the west side, on the north; the tie lines overshoot by 5 m.
    route.append((west, north + 5.0))
    for j in range(3):
        e = west + (j + 1) * side / 4
        ends = [(e, north + 5.0), (e, south - 5.0)]
        route.extend(ends if j % 2 == 0 else ends[::-1])
    return route


def dem_resolution_for(terrain: Terrain) -> float:
    """The a-priori DEM's cell size (m) for a user DEM's terrain: 8 grid cells, at least 5 m."""
    return max(5.0, terrain.spacing_m * 8)


def simulate_dive(
    cfg: SimConfig,
    out: str | os.PathLike[str],
    terrain_file: str | os.PathLike[str] | None = None,
    progress: Callable[[str, float], None] | None = None,
    overwrite: bool = False,
) -> Path:
    """Simulate a survey and write the dive folder ``out`` (with ``dem.tif`` and ``truth/``).

    ``terrain_file`` replaces the site's procedural terrain with any DEM (refined
    bicubically to ``cfg.grid_spacing_m``); the site then only names the run.
    ``cfg.waypoints``, when given, replaces the route. The folder is written whole
    (:func:`~seaspline.io.atomic.atomic_dir`): an earlier dive there is replaced when
    ``overwrite`` is true (never mixed with the new one; never a live recording), and any other
    folder is refused (:func:`~seaspline.io.output_folder.check_output_folder`).
    """
    report = progress or (lambda stage, frac: None)
    rng = np.random.default_rng(cfg.seed)
    out_dir = check_output_folder(out, "dive", (terrain_file,), overwrite)
    site = get_site(cfg.site) if terrain_file is None else None
    report("terrain", 0.0)
    if terrain_file is not None:
        terrain = terrain_from_dem(read_dem(terrain_file), cfg.grid_spacing_m, rng)
        e0, n0, e1, n1 = terrain.east_m[0], terrain.north_m[0], terrain.east_m[-1], terrain.north_m[-1]
        waypoints = dem_route(terrain)
        dem_res, extent = dem_resolution_for(terrain), (e0, n0, e1, n1)
    else:
        assert site is not None
        extent = site.extent_m
        terrain = site_terrain(site, cfg.grid_spacing_m, rng)
        waypoints = list(site.waypoints) or dem_route(terrain)
        dem_res = site.dem_resolution_m
    if cfg.waypoints is not None:
        waypoints = [(float(e), float(n)) for e, n in cfg.waypoints]
    elif cfg.route == "lawnmower":
        w = np.asarray(waypoints, dtype=float)
        centre = (float(w[:, 0].min() + w[:, 0].max()) / 2, float(w[:, 1].min() + w[:, 1].max()) / 2)
        waypoints = lawnmower_route(centre, cfg.speed_m_s * cfg.duration_s, extent)
    report("vehicle", 0.3)
    dt = 1.0 / cfg.rate_hz
    t = np.arange(0.0, cfg.duration_s, dt)
    n = len(t)
    en, travel = _track(waypoints, t, cfg.speed_m_s)
    en += np.column_stack([_ar1(n, 0.3, 50 * cfg.rate_hz, rng), _ar1(n, 0.3, 50 * cfg.rate_hz, rng)])
    # Altitude hold follows the terrain smoothed over a few metres, with lag.
    follow = gaussian_filter(terrain.smooth_m, 2.0 / terrain.spacing_m)
    ground = terrain.sample(follow, en)
    up = _lowpass(ground, dt, 5.0) + cfg.altitude_m + _ar1(n, 0.1, 10 * cfg.rate_hz, rng)
    # Pilot: points the vehicle roughly uphill (smoothed terrain, lag, slowly varying error).
    big = gaussian_filter(terrain.smooth_m, 5.0 / terrain.spacing_m)
    gy, gx = np.gradient(big, terrain.spacing_m)
    grad = np.column_stack([terrain.sample(gx, en), terrain.sample(gy, en)])
    uphill = np.unwrap(np.radians(heading_from_vector(grad[:, 0], grad[:, 1])))
    slope = np.degrees(np.arctan(np.hypot(grad[:, 0], grad[:, 1])))
    travel_hdg = np.unwrap(np.radians(heading_from_vector(travel[:, 0], travel[:, 1])))
    target = np.where(slope > 3.0, uphill, travel_hdg) if cfg.heading_mode == "pilot" else travel_hdg
    pilot = _lowpass(np.unwrap(target), dt, cfg.pilot_lag_s)
    pilot += np.radians(_ar1(n, cfg.pilot_error_deg, 30 * cfg.rate_hz, rng))
    heading_true = np.degrees(pilot) % 360.0
    pilot_tilt = _lowpass(90.0 - slope, dt, cfg.pilot_lag_s)
    pitch_true = _ar1(n, 1.0, 5 * cfg.rate_hz, rng)
    roll_true = _ar1(n, 1.0, 5 * cfg.rate_hz, rng)
    pos_true = np.column_stack([en, up])

    report("dvl", 0.5)
    grid = HeightGrid(terrain.east_m, terrain.north_m, terrain.up_m)
    body = beam_vectors_body([b.azimuth_deg for b in cfg.beams], [b.tilt_deg for b in cfg.beams])
    dirs = beam_directions_world(heading_true, pitch_true, roll_true, body)  # (n, k, 3)
    origin = pos_true + lever_arm_world(heading_true, pitch_true, roll_true, cfg.offset_body_m)
    dvl = DvlModel(
        cfg.noise.dvl_range_m,
        cfg.noise.dvl_range_frac,
        cfg.dvl_dropout_prob,
        cfg.dvl_outlier_prob,
        max_range_m=cfg.dvl_max_range_m,
    )
    ranges = dvl.measure(grid, origin, dirs, rng)

    report("navigation", 0.7)
    vel = np.gradient(en, dt, axis=0)
    vel_meas = vel + cfg.nav.velocity_sigma_m_s * rng.standard_normal(vel.shape)
    if cfg.navigation == "usbl":
        t_fix, fixes = usbl_fixes(t, en, cfg.nav, rng)
        start = en[0] + cfg.nav.usbl_sigma_m * rng.standard_normal(2)
        fused = complementary_filter(t, vel_meas, t_fix, fixes, cfg.nav, start)
    else:
        t_fix = np.empty(0)
        start = en[0] + cfg.dr_start_sigma_m * rng.standard_normal(2)
        fused = dead_reckoning(t, vel_meas, start, cfg.nav_drift_percent, rng)
    att = cfg.noise.attitude_deg
    samples = Samples(
        t_s=t,
        east_m=fused[:, 0],
        north_m=fused[:, 1],
        up_m=up + 0.02 * rng.standard_normal(n),
        heading_deg=(heading_true + att * rng.standard_normal(n)) % 360.0,
        pitch_deg=pitch_true + att * rng.standard_normal(n),
        roll_deg=roll_true + att * rng.standard_normal(n),
        ranges_m=ranges,
        altitude_m=up - terrain.sample(terrain.up_m, en) + 0.05 * rng.standard_normal(n),
        pilot_heading_deg=heading_true,
        pilot_tilt_deg=pilot_tilt,
    )
    box = extent
    meta = DiveMeta(
        site=cfg.site if terrain_file is None else Path(terrain_file).stem,
        beams=cfg.beams,
        offset_body_m=cfg.offset_body_m,
        rate_hz=cfg.rate_hz,
        crs=None,
        noise=cfg.noise,
        site_box_m=(float(box[0]), float(box[1]), float(box[2]), float(box[3])),
        navigation=None if cfg.navigation == "usbl" else "dead_reckoned",
        navigation_drift_percent=None if cfg.navigation == "usbl" else cfg.nav_drift_percent,
    )
    multibeam = None
    if cfg.multibeam is not None:
        report("multibeam", 0.75)
        # Its own stream: the dive without the multibeam is the same dive.
        mb_rng = np.random.default_rng([cfg.seed, MULTIBEAM_STREAM])
        recorded = (samples.position_m, samples.heading_deg, samples.pitch_deg, samples.roll_deg)
        true_pose = (pos_true, heading_true, pitch_true, roll_true)
        multibeam = simulate_multibeam(cfg.multibeam, grid, t, true_pose, recorded, mb_rng)
        add_sensor_entries(meta.extra, [cfg.multibeam.meta()])
    # Written whole: a simulation killed at any moment leaves the earlier dive or none.
    with atomic_dir(out_dir) as tmp_dir:
        write_dive(tmp_dir, meta, samples)
        if multibeam is not None and cfg.multibeam is not None:
            write_sensor(tmp_dir, cfg.multibeam.meta(), multibeam)

        report("a-priori DEM", 0.8)
        blur_m = apriori_blur_m(site.name if site is not None else "", dem_res)
        dem = apriori_dem(terrain, blur_m, dem_res, cfg.dem_offset_m, cfg.dem_noise_m, rng)
        if cfg.dem_variant != "good":
            # The good DEM's draw above is kept, so a variant's dive is the good one's dive.
            knot_m = 1000.0 / (site.cp_per_km if site is not None else 50.0)
            feature = most_featured_point(dem, en[:: max(1, int(5.0 / (cfg.speed_m_s * dt)))])
            dem = wrong_dem(
                cfg.dem_variant,
                terrain,
                blur_m,
                dem_res,
                cfg.dem_offset_m,
                cfg.dem_noise_m,
                rng,
                knot_m,
                feature,
            )
        write_dem(dem, tmp_dir / "dem.tif")

        report("truth", 0.9)
        truth = tmp_dir / "truth"
        truth.mkdir(exist_ok=True)
        # Inside the temporary folder: plain writes (the folder is swapped in whole).
        np.savez_compressed(
            truth / "truth_terrain.npz",
            east_m=terrain.east_m,
            north_m=terrain.north_m,
            up_m=terrain.up_m,
            smooth_m=terrain.smooth_m,
        )
        write_columns(
            truth / "truth_samples.csv",
            {
                "t_s": t,
                "east_m": en[:, 0],
                "north_m": en[:, 1],
                "up_m": up,
                "heading_deg": heading_true,
                "pitch_deg": pitch_true,
                "roll_deg": roll_true,
            },
        )
        settings = asdict(cfg)
        settings["terrain_file"] = None if terrain_file is None else str(terrain_file)
        settings["usbl_fixes"] = len(t_fix)
        (truth / "truth.json").write_text(json.dumps(settings, indent=2, default=list) + "\n")
    report("done", 1.0)
    return out_dir
