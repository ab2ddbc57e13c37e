"""The causal replay pipeline: one step per sample, in time order, exactly as the real-time
system would see it (paper secs. 4.2-4.4). No step looks at a future sample.

Per sample: predict (dt) -> update with the ping -> project the vehicle -> command; also the
DVL-local command (raw and low-passed) and, before the update, the map's predicted ranges
(for the prediction-error metric on real data, where no truth exists)."""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from seaspline._core import (
    BEAM_PROJECTION_FAILED,
    BEAM_REJECTED,
    BEAM_SKIPPED,
    BEAM_USED,
    Command,
    NormalLowPass,
    SeasplineError,
    SplineSurface,
    SplineTerrainFilter,
    dvl_local_command,
    fit_plane,
    plane_spline,
)
from seaspline.dem import Dem, read_dem
from seaspline.dive import Dive
from seaspline.frames import beam_directions_world, beam_vectors_body, lever_arm_world

F64 = NDArray[np.float64]
COMMAND_COLUMNS = (
    "t_s",
    "heading_deg",
    "tilt_deg",
    "slope_deg",
    "normal_east",
    "normal_north",
    "normal_up",
    "valid",
    "heading_held",
    "heading_sigma_deg",
    "tilt_sigma_deg",
)


class PipelineError(SeasplineError):
    """The pipeline cannot run on this input (e.g. no DEM for --init dem)."""


@dataclass
class RunConfig:
    """Replay settings. ``None`` means "derive from the dive" (see :func:`resolve`)."""

    init: Literal["dem", "online"] = "dem"
    cp_per_km: float = 50.0
    site_box_m: tuple[float, float, float, float] | None = None
    site_half_width_m: float = 250.0
    online_swath_s: float = 30.0
    min_slope_deg: float = 3.0
    dvl_lowpass_tau_s: float = 5.0
    sigma_xy_m: float | None = None
    sigma_z_m: float | None = None
    sigma_bias_m: float | None = None
    bias_walk_m_per_sqrt_s: float | None = None
    range_sigma_m: float | None = None
    position_sigma_m: float = 0.3
    #: Vertical position noise plus relief finer than the knots (m); None = position_sigma_m.
    vertical_sigma_m: float | None = None
    gate_chi2: float = 16.0
    #: Pings of mostly gated-out beams after which the map re-learns there (0 = never).
    relock_pings: int = 5
    #: Prior correlation length in control-point spacings; None = 1 (DEM init) or 2 (online).
    prior_correlation_spacings: float | None = None
    max_range_m: float = 200.0
    dem_smoothing: float = 1e-4
    extra: dict[str, Any] = field(default_factory=dict)


#: RunConfig fields that ``seaspline run --set NAME=VALUE`` may change, and their types.
TUNABLE: dict[str, type] = {
    "sigma_xy_m": float,
    "sigma_z_m": float,
    "sigma_bias_m": float,
    "bias_walk_m_per_sqrt_s": float,
    "range_sigma_m": float,
    "position_sigma_m": float,
    "vertical_sigma_m": float,
    "gate_chi2": float,
    "relock_pings": int,
    "prior_correlation_spacings": float,
    "max_range_m": float,
    "min_slope_deg": float,
    "dvl_lowpass_tau_s": float,
    "online_swath_s": float,
    "dem_smoothing": float,
}


def with_settings(cfg: RunConfig, settings: list[str]) -> RunConfig:
    """``cfg`` with ``NAME=VALUE`` settings applied (names in :data:`TUNABLE`); a bad name or
    value raises :class:`PipelineError` naming it and the valid names."""
    changes: dict[str, Any] = {}
    for item in settings:
        name, sep, text = item.partition("=")
        name = name.strip()
        if not sep or name not in TUNABLE:
            raise PipelineError(f"--set {item!r}: expected NAME=VALUE with NAME one of {', '.join(TUNABLE)}")
        kind = TUNABLE[name]
        try:
            value = kind(text)
        except ValueError:
            raise PipelineError(f"--set {item!r}: {text!r} is not a {kind.__name__}") from None
        if not math.isfinite(value) or value < 0:
            raise PipelineError(f"--set {item!r}: must be finite and non-negative")
        changes[name] = value
    return RunConfig(**{**asdict(cfg), **changes})


def resolve(cfg: RunConfig, dive: Dive) -> RunConfig:
    """Fill the dive-dependent defaults (docs/decisions.md): DEM init gives the map's shape
    sigma_z 3 m and sigma_xy 2 m (a-priori DEMs miss and displace features such as corners by
    metres) and lets the bias absorb the
    navigation-to-map offset (2 m, random walk 0.002 m/sqrt(s)); online init starts from a
    plane (sigma_z 10 m) and keeps B small and still, since B is not observable apart from P
    there (DESIGN.md)."""
    noise = dive.meta.noise
    dem = cfg.init == "dem"
    # The range-proportional noise is taken at the first ping's ranges: a live system cannot
    # know the dive's median range in advance.
    r = dive.samples.ranges_m
    first = next((row for row in r if np.isfinite(row).any()), np.array([5.0]))
    med = float(np.nanmedian(first))
    return RunConfig(
        **{
            **asdict(cfg),
            "sigma_xy_m": cfg.sigma_xy_m if cfg.sigma_xy_m is not None else (2.0 if dem else 0.5),
            "sigma_z_m": cfg.sigma_z_m if cfg.sigma_z_m is not None else (3.0 if dem else 10.0),
            "sigma_bias_m": cfg.sigma_bias_m if cfg.sigma_bias_m is not None else (2.0 if dem else 0.05),
            "bias_walk_m_per_sqrt_s": cfg.bias_walk_m_per_sqrt_s
            if cfg.bias_walk_m_per_sqrt_s is not None
            else (0.002 if dem else 0.0),
            "prior_correlation_spacings": cfg.prior_correlation_spacings
            if cfg.prior_correlation_spacings is not None
            else (1.0 if dem else 2.0),
            "range_sigma_m": cfg.range_sigma_m
            if cfg.range_sigma_m is not None
            else noise.dvl_range_m + noise.dvl_range_frac * med,
        }
    )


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


@dataclass
class RunResult:
    """Everything a replay produced (written to the result folder by ``run_to_folder``)."""

    config: RunConfig
    t_s: F64
    records: StepRecord
    surface: SplineSurface
    initial_surface: SplineSurface | None
    bias_m: F64
    covariance_diag: F64
    state: F64
    init_time_s: float
    stats: dict[str, int]


def default_site_box(cfg: RunConfig, dive: Dive, dem: Dem | None) -> tuple[float, float, float, float]:
    """--site-box, else dive.json's site_box_m, else the DEM extent (DEM init), else a square
    of site_half_width_m around the first position (online: the future track is unknown)."""
    if cfg.site_box_m is not None:
        return cfg.site_box_m
    if dive.meta.site_box_m is not None:
        return dive.meta.site_box_m
    if cfg.init == "dem" and dem is not None:
        return dem.extent_m
    e, n = float(dive.samples.east_m[0]), float(dive.samples.north_m[0])
    w = cfg.site_half_width_m
    return (e - w, n - w, e + w, n + w)


def _make_filter(surface: SplineSurface, cfg: RunConfig) -> SplineTerrainFilter:
    assert cfg.sigma_xy_m is not None and cfg.sigma_z_m is not None and cfg.sigma_bias_m is not None
    assert cfg.bias_walk_m_per_sqrt_s is not None and cfg.range_sigma_m is not None
    assert cfg.prior_correlation_spacings is not None
    return SplineTerrainFilter(
        surface,
        sigma_xy_m=cfg.sigma_xy_m,
        sigma_z_m=cfg.sigma_z_m,
        sigma_bias_m=cfg.sigma_bias_m,
        bias_walk_m_per_sqrt_s=cfg.bias_walk_m_per_sqrt_s,
        range_sigma_m=cfg.range_sigma_m,
        position_sigma_m=cfg.position_sigma_m,
        vertical_sigma_m=cfg.vertical_sigma_m,
        gate_chi2=cfg.gate_chi2,
        relock_pings=cfg.relock_pings,
        prior_correlation_spacings=cfg.prior_correlation_spacings,
        max_range_m=cfg.max_range_m,
    )


def run_dive(
    dive: Dive,
    cfg: RunConfig,
    dem_path: Path | None = None,
    progress: Callable[[str, float], None] | None = None,
) -> RunResult:
    """Replay ``dive`` causally."""
    report = progress or (lambda stage, frac: None)
    cfg = resolve(cfg, dive)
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
    f: SplineTerrainFilter | None = None
    initial: SplineSurface | None = None
    if dem is not None:
        initial = SplineSurface.fit_dem(
            dem.east_m, dem.north_m, dem.up_m, cfg.cp_per_km, site_box=list(box), smoothing=cfg.dem_smoothing
        )
        f = _make_filter(initial, cfg)
    swath_normals: list[F64] = []
    swath_hits: list[F64] = []
    rec = StepRecord()
    lowpass = NormalLowPass(cfg.dvl_lowpass_tau_s)
    prev_hit_uv: F64 | None = None
    last_plane: tuple[F64, F64] | None = None  # previous ping's DVL-local (normal, centroid)
    last_heading = float(s.heading_deg[0])
    init_time = float(s.t_s[0]) if f is not None else float("nan")
    k_beams = body.shape[0]
    for i in range(n):
        t0 = time.perf_counter()
        t = float(s.t_s[i])
        pos, dvl_pos, dirs, ranges = pos_all[i], dvl_pos_all[i], dirs_all[i], s.ranges_m[i]
        # Prediction of this ping's ranges before it is used (map, previous DVL plane, flat).
        pred = np.full(k_beams, np.nan)
        if f is not None:
            hit = f.surface.intersect(
                np.repeat(dvl_pos[None, :], k_beams, 0),
                dirs,
                max_range_m=cfg.max_range_m,
                uv0=prev_hit_uv if prev_hit_uv is not None else None,
            )
            pred = hit.range_m
            if np.isfinite(hit.uv).all():
                prev_hit_uv = hit.uv
        rec.predicted_range_m.append(pred)
        rec.dvl_predicted_range_m.append(_plane_prediction(last_plane, dvl_pos, dirs))
        rec.flat_predicted_range_m.append(_flat_prediction(s.altitude_m, i, dirs))
        if f is not None and i > 0:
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
            if t - float(s.t_s[0]) >= cfg.online_swath_s and swath_normals:
                normal = np.mean(swath_normals, axis=0)
                normal /= np.linalg.norm(normal)
                centre = np.mean(swath_hits, axis=0)
                initial = plane_spline(list(box), cfg.cp_per_km, normal, centre)
                f = _make_filter(initial, cfg)
                init_time = t
        if f is not None:
            rep = f.update(dvl_pos, dirs, ranges)
            rec.nis.extend(rep.nis[rep.status == BEAM_USED].tolist())
            rec.beam_status.append(rep.status)
            cmd = f.command(pos, float(s.heading_deg[i]), cfg.min_slope_deg)
        else:
            rec.beam_status.append(np.full(k_beams, BEAM_SKIPPED, dtype=np.int8))
            cmd = None
        rec.latency_s.append(time.perf_counter() - t0)
        rec.spline.append(cmd if cmd is not None else _NO_COMMAND)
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
    if f is None:
        raise PipelineError(f"{dive.path}: online initialisation never completed (no valid DVL-local normal)")
    report("replay", 1.0)
    cov = f.covariance()
    return RunResult(
        cfg,
        s.t_s.copy(),
        rec,
        f.surface,
        initial,
        f.bias.copy(),
        np.diag(cov).copy(),
        f.state(),
        init_time,
        dict(f.stats),
    )


_NO_COMMAND = dvl_local_command([0.0, 0.0, 0.0], np.zeros((0, 3)), np.zeros(0))


def _plane_prediction(plane: tuple[F64, F64] | None, origin: F64, dirs: F64) -> F64:
    """Ranges predicted by the previous ping's DVL-local plane (normal, centroid)."""
    if plane is None:
        return np.full(len(dirs), np.nan)
    n, c = plane
    denom = dirs @ n
    safe = np.where(np.abs(denom) > 1e-9, denom, np.nan)
    t = ((c - origin) @ n) / safe
    return np.asarray(np.where(t > 0, t, np.nan))


def _flat_prediction(altitude_m: F64 | None, i: int, dirs: F64) -> F64:
    """Ranges predicted by a flat seafloor at the previous sample's altitude."""
    k = len(dirs)
    if altitude_m is None or i == 0 or not np.isfinite(altitude_m[i - 1]):
        return np.full(k, np.nan)
    dz = -dirs[:, 2]
    return np.asarray(np.where(dz > 1e-6, altitude_m[i - 1] / np.where(dz > 1e-6, dz, 1.0), np.nan))


__all__ = [
    "BEAM_PROJECTION_FAILED",
    "BEAM_REJECTED",
    "COMMAND_COLUMNS",
    "PipelineError",
    "RunConfig",
    "RunResult",
    "run_dive",
]
