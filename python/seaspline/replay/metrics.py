"""Metrics of a replay (``metrics.json``): heading smoothness, perpendicularity and map
error against truth (simulated dives), bias against the true navigation error, filter
health, latency, and the causal range-prediction error (real data, where no truth exists)."""

from __future__ import annotations

import csv
import json
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from seaspline._core import BEAM_PROJECTION_FAILED, BEAM_REJECTED, BEAM_SKIPPED, HeightGrid, SplineSurface
from seaspline.frames import camera_axis, heading_from_normal, wrap_deg
from seaspline.io.dive import Dive
from seaspline.io.truth import usable_truth
from seaspline.replay.baselines import prior_gain_deg

F64 = NDArray[np.float64]
WINDOW_S = 5.0


def heading_changes(t_s: F64, heading_deg: F64, mask: NDArray[np.bool_], window_s: float = WINDOW_S) -> F64:
    """|heading(t + window) - heading(t)| (wrap-aware) for every t where both ends are in
    ``mask``. Pairs more than ``window_s`` + max(1 s, 1.5 ping intervals) apart (across a gap
    in the pings) are left out: the change over a gap is not a change in 5 s."""
    j = np.searchsorted(t_s, t_s + window_s)
    ok = j < len(t_s)
    i = np.flatnonzero(ok)
    j = j[ok]
    dt = np.diff(t_s)
    step_s = float(np.median(dt[dt > 0])) if np.any(dt > 0) else 0.0
    near = t_s[j] - t_s[i] <= window_s + max(1.0, 1.5 * step_s)
    i, j = i[near], j[near]
    keep = mask[i] & mask[j] & np.isfinite(heading_deg[i]) & np.isfinite(heading_deg[j])
    return np.asarray(np.abs(wrap_deg(heading_deg[j[keep]] - heading_deg[i[keep]])))


def smoothness(t_s: F64, heading_deg: F64, mask: NDArray[np.bool_]) -> dict[str, float | int]:
    """Largest and 95th-percentile heading change over any 5 s window (paper sec. 4.3)."""
    d = heading_changes(t_s, heading_deg, mask)
    if len(d) == 0:
        return {"max_change_5s_deg": float("nan"), "p95_change_5s_deg": float("nan"), "n": 0}
    return {
        "max_change_5s_deg": float(d.max()),
        "p95_change_5s_deg": float(np.percentile(d, 95)),
        "n": len(d),
    }


#: What ``truth.perpendicularity_deg`` measures, for the tables that show it (the demo's, the
#: report's).
PERPENDICULARITY_NOTE = (
    "perp.: the angle between the commanded camera axis and the normal of the plane fitted to "
    "the true terrain within 2 m / 10 m of the point below the vehicle; 0 = the camera looks "
    "perpendicular to that plane"
)


def truth_normals(truth_dir: Path, en: F64, radii_m: tuple[float, ...] = (2.0, 10.0)) -> dict[float, F64]:
    """Normals (n, 3) of planes fitted to the true terrain within each radius of the points
    ``en`` (n, 2). Least-squares slopes over a disk are convolutions, so one FFT per radius."""
    # Here, not at the top: scipy.signal loads scipy.stats (2.5 s on the CI machines), and
    # only simulated dives (with a truth) need it.
    from scipy.signal import fftconvolve

    z = np.load(truth_dir / "truth_terrain.npz")
    e, n, up = z["east_m"], z["north_m"], z["up_m"]
    h = float(e[1] - e[0])
    out = {}
    for r in radii_m:
        k = int(np.ceil(r / h))
        yy, xx = np.mgrid[-k : k + 1, -k : k + 1] * h
        w = (xx**2 + yy**2 <= r * r).astype(float)
        # Slope a = sum w x z / sum w x^2 over the disk (centred, symmetric weights).
        kx = (w * xx)[::-1, ::-1] / np.sum(w * xx * xx)
        ky = (w * yy)[::-1, ::-1] / np.sum(w * yy * yy)
        gx = fftconvolve(up, kx, mode="same")
        gy = fftconvolve(up, ky, mode="same")
        fx = (en[:, 0] - e[0]) / h
        fy = (en[:, 1] - n[0]) / h
        from scipy.ndimage import map_coordinates

        sx = map_coordinates(gx, [fy, fx], order=1, mode="nearest")
        sy = map_coordinates(gy, [fy, fx], order=1, mode="nearest")
        nrm = np.column_stack([-sx, -sy, np.ones_like(sx)])
        out[r] = nrm / np.linalg.norm(nrm, axis=1, keepdims=True)
    return out


def angle_deg(a: F64, b: F64) -> F64:
    """Angle (deg) between row vectors."""
    c = np.sum(a * b, axis=1) / (np.linalg.norm(a, axis=1) * np.linalg.norm(b, axis=1))
    return np.asarray(np.degrees(np.arccos(np.clip(c, -1.0, 1.0))))


def dem_bias_truth_m(nav_error_en_m: F64, truth_dir: Path) -> F64:
    """B's truth with a DEM (n, 2), m: the navigation error east/north ``nav_error_en_m``
    (n, 2), m, minus the DEM's misregistration (``dem_offset_m`` of ``truth.json``; zero
    without one): the DEM shows the terrain that lies ``dem_offset_m`` away."""
    truth_json = truth_dir / "truth.json"
    offset = np.zeros(2)
    if truth_json.exists():
        offset = np.asarray(json.loads(truth_json.read_text()).get("dem_offset_m", [0.0, 0.0]), float)
    out: F64 = nav_error_en_m - offset
    return out


def read_truth_samples(truth_dir: Path) -> dict[str, F64]:
    with open(truth_dir / "truth_samples.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    return {k: np.array([float(r[k]) for r in rows]) for k in rows[0]}


def summary(x: F64) -> dict[str, float]:
    x = x[np.isfinite(x)]
    if len(x) == 0:
        return {"median": float("nan"), "p95": float("nan"), "n": 0}
    return {"median": float(np.median(x)), "p95": float(np.percentile(x, 95)), "n": len(x)}


def spline_heights(surface: SplineSurface, en: F64) -> F64:
    """Height of the spline straight below/above each point (vertical ray cast)."""
    top = np.column_stack([en, np.full(len(en), 1e4)])
    down = np.tile([0.0, 0.0, -1.0], (len(en), 1))
    hit = surface.intersect(top, down, max_range_m=2e4)
    return np.asarray(1e4 - hit.range_m)


def prediction_errors(measured: F64, predicted: F64) -> dict[str, float | int]:
    """RMS, median and p95 absolute error of predicted vs measured ranges (finite pairs)."""
    ok = np.isfinite(measured) & np.isfinite(predicted) & (measured > 0)
    d = predicted[ok] - measured[ok]
    if len(d) == 0:
        return {"rms_m": float("nan"), "median_abs_m": float("nan"), "p95_abs_m": float("nan"), "n": 0}
    a = np.abs(d)
    return {
        "rms_m": float(np.sqrt(np.mean(d**2))),
        "median_abs_m": float(np.median(a)),
        "p95_abs_m": float(np.percentile(a, 95)),
        "n": len(d),
    }


def faults_summary(result: Any, ranges_m: F64, status: NDArray[np.int8]) -> dict[str, Any]:
    """``metrics.json`` ``faults``: what the input screen detected (per kind: count, first and
    last time, handling; the first events in full), and the beams without a range (dropouts)
    and those the innovation gate rejected (outliers)."""
    out: dict[str, Any] = dict(result.faults or {"detected": {}, "events": [], "events_truncated": False})
    out["beams"] = {
        "no_range": {
            "count": int(np.sum(~(np.isfinite(ranges_m) & (ranges_m > 0)))),
            "handling": "beam not used",
        },
        "rejected_by_gate": {
            "count": int((status == BEAM_REJECTED).sum()),
            "handling": "beam not used (innovation beyond the gate)",
        },
    }
    return out


def _finite_median(x: F64) -> float | None:
    """The median of the finite values of ``x``; None when there are none."""
    finite = x[np.isfinite(x)]
    return float(np.median(finite)) if len(finite) else None


def compute_metrics(dive: Dive, result: Any, columns: dict[str, dict[str, F64]]) -> dict[str, Any]:
    """All metrics of one replay. ``columns`` maps 'spline', 'dvl', 'dvl_lowpass' to the
    command columns written to CSV."""
    # The 5 s windows run on the input screen's clock (increasing, re-based over resets).
    t = result.screen_t_s if getattr(result, "screen_t_s", None) is not None else result.t_s
    sp = columns["spline"]
    slope_mask = (sp["valid"] > 0) & (sp["slope_deg"] > 3.0)
    # Per range sensor beside the DVL (a multibeam), what its pings did: seaspline.replay.rays.
    sensors: dict[str, dict[str, Any]] = dict(getattr(result, "sensors", None) or {})
    m: dict[str, Any] = {
        "init": result.config.init,
        "cp_per_km": result.config.cp_per_km,
        # The map's levels (docs/decisions/13-survey-scale-choice.md): the command level gives
        # the command, the saved map and the filter figures; the prediction level (None: one
        # level) the one-ping-ahead prediction. Its sigma_z_m is null where the bank did not
        # choose one (online, or a --set sigma_z_m that both levels share).
        "levels": {
            "command": {"cp_per_km": result.config.cp_per_km, "sigma_z_m": result.filter.sigma_z_m},
            "prediction": None
            if result.config.fine_cp_per_km is None
            else {"cp_per_km": result.config.fine_cp_per_km, "sigma_z_m": result.config.fine_sigma_z_m},
        },
        # Online initialisation has no DEM: B is always the filter's there.
        "bias_estimator": result.config.bias_estimator if result.config.init == "dem" else "filter",
        "samples": len(t),
        "init_time_s": result.init_time_s,
    }
    smooth = {
        name: smoothness(t, columns[name]["heading_deg"], slope_mask & (columns[name]["valid"] > 0))
        for name in ("spline", "dvl", "dvl_lowpass")
    }
    s = dive.samples
    if s.pilot_heading_deg is not None:
        smooth["pilot"] = smoothness(t, s.pilot_heading_deg, slope_mask)
    m["smoothness"] = smooth
    # The same over every valid command, flat stretches included: the steps where a held
    # heading is released onto the map's are there (the slope mask leaves them out).
    m["smoothness_all_valid"] = {
        name: smoothness(t, columns[name]["heading_deg"], columns[name]["valid"] > 0)
        for name in ("spline", "dvl", "dvl_lowpass")
    }
    relief = np.asarray(result.records.relief_sigma_m, dtype=float)
    if relief.size and np.isfinite(relief).any():
        m["relief_sigma_m"] = {
            "final": float(relief[np.isfinite(relief)][-1]),
            "median": float(np.nanmedian(relief)),
            "p90": float(np.nanpercentile(relief, 90)),
        }
    scale = np.asarray(result.records.noise_scale, dtype=float)
    if scale.size and np.isfinite(scale).any():
        m["noise_scale"] = {
            "final": float(scale[np.isfinite(scale)][-1]),
            "median": float(np.nanmedian(scale)),
        }
    if result.spacing_choice is not None:
        m["cp_per_km_auto"] = result.spacing_choice
    if result.registration is not None:
        m["registration"] = result.registration
    status = np.array(result.records.beam_status)
    lat = np.array(result.records.latency_s)
    nis = np.array(result.records.nis)
    m["filter"] = {
        "nis_mean": float(nis.mean()) if len(nis) else float("nan"),
        # The DVL's: the core's counter less the other range sensors' rays.
        "beams_used": int(result.stats["used"]) - sum(int(v["used"]) for v in sensors.values()),
        "beams_rejected": int((status == BEAM_REJECTED).sum()),
        "beams_skipped": int((status == BEAM_SKIPPED).sum()),
        "projections_not_converged": int((status == BEAM_PROJECTION_FAILED).sum()),
        "commands_valid": int((sp["valid"] > 0).sum()),
        "commands_off_map": int(np.sum(columns["spline"].get("off_map", np.zeros(len(t))) > 0)),
        "commands_folded": int(np.sum(columns["spline"].get("folded", np.zeros(len(t))) > 0)),
        "diagonal_floored": int(result.stats["diagonal_floored"]),
        "final_bias_m": [float(v) for v in result.bias_m],
    }
    m["faults"] = faults_summary(result, s.ranges_m, status)
    if sensors:
        m["sensors"] = sensors
    m["latency_ms"] = {
        "p50": float(np.percentile(lat, 50) * 1e3),
        "p99": float(np.percentile(lat, 99) * 1e3),
        "max": float(lat.max() * 1e3),
    }
    meas = s.ranges_m
    pred_any = np.isfinite(np.array(result.records.surface_predicted_range_m)).any(axis=1)
    m["prediction"] = {
        "spline": prediction_errors(meas, np.array(result.records.predicted_range_m)),
        # The predicting level's surface alone, without the relief memory.
        "spline_surface": prediction_errors(meas, np.array(result.records.surface_predicted_range_m)),
        "dvl_local": prediction_errors(meas, np.array(result.records.dvl_predicted_range_m)),
        "flat": prediction_errors(meas, np.array(result.records.flat_predicted_range_m)),
        # The map survey_lag_m of track back: its prediction of ground it had not yet seen.
        "spline_survey": {
            **prediction_errors(meas, np.array(result.records.survey_predicted_range_m)),
            "lag_m": result.config.survey_lag_m,
        },
    }
    lengths = np.array(result.records.relief_length_m, dtype=float)
    m["relief_memory"] = {
        "on": result.config.relief_memory,
        # Of the pings the map predicted, the share the memory corrected, and its lengths.
        "share_corrected": float(np.isfinite(lengths).sum() / max(int(pred_any.sum()), 1)),
        "length_m_median": float(np.nanmedian(lengths)) if np.isfinite(lengths).any() else None,
    }
    survey = np.array(result.records.survey_plane, dtype=float).reshape(-1, 3)
    set_by_plane = np.isfinite(survey[:, 0])
    # What the blend's default resolved to (run.json keeps what was asked: None = the default).
    m["footprint_blend"] = {"on": any(fp is not None for fp in result.records.footprint)}
    m["survey_plane"] = {
        "on": bool(set_by_plane.any()),
        # The share of the samples whose command the survey-scale plane set, and its state there.
        "share_of_samples": float(set_by_plane.mean()) if len(survey) else 0.0,
        "relief_sigma_m_median": float(np.median(survey[set_by_plane, 0])) if set_by_plane.any() else None,
        # None where no length was chosen yet on any of them (fewer than three bins each).
        "length_m_median": _finite_median(survey[set_by_plane, 1]),
        "bins_median": float(np.median(survey[set_by_plane, 2])) if set_by_plane.any() else None,
    }
    m["crossings"] = crossings_summary(dive, result)
    truth_dir, ignored = usable_truth(dive.path, len(dive.samples))
    if truth_dir is not None:
        m["truth"] = truth_metrics(dive, result, columns, truth_dir)
    elif ignored is not None:
        m["truth_ignored"] = ignored
    return m


def truth_metrics(
    dive: Dive, result: Any, columns: dict[str, dict[str, F64]], truth_dir: Path
) -> dict[str, Any]:
    """Perpendicularity error, map error and bias against the simulated truth."""
    ts = read_truth_samples(truth_dir)
    en_true = np.column_stack([ts["east_m"], ts["north_m"]])
    normals = truth_normals(truth_dir, en_true)
    out: dict[str, Any] = {"perpendicularity_deg": {}}
    axes = {}
    for name in ("spline", "dvl", "dvl_lowpass"):
        c = columns[name]
        n = np.column_stack([c["normal_east"], c["normal_north"], c["normal_up"]])
        axes[name] = -n
    s = dive.samples
    if s.pilot_heading_deg is not None and s.pilot_tilt_deg is not None:
        axes["pilot"] = camera_axis(s.pilot_heading_deg, s.pilot_tilt_deg)
    axes.update(_prior_axes(dive, result))
    for r, nt in normals.items():
        out["perpendicularity_deg"][f"within_{r:g}m"] = {
            name: summary(angle_deg(ax, -nt)) for name, ax in axes.items()
        }
    gain = prior_gain_deg(out["perpendicularity_deg"])
    if gain:
        out["prior_gain_deg"] = gain
    out.update(survey_scale_bounds(result, ts["t_s"], normals[2.0], normals[10.0]))
    ahead = command_ahead(dive, result, columns, truth_dir, en_true)
    if ahead:
        out["command_ahead_2s_deg"] = ahead
    z = np.load(truth_dir / "truth_terrain.npz")
    grid = HeightGrid(z["east_m"], z["north_m"], z["up_m"])
    smooth = HeightGrid(z["east_m"], z["north_m"], z["smooth_m"]) if "smooth_m" in z else grid
    # Surveyed area: ground under the track and the beams' footprints (every 5th sample).
    # The map lives in the navigation frame; compare it where the vehicle believed it was.
    en_nav = np.column_stack([s.east_m, s.north_m])[::5]
    heights = spline_heights(result.surface, en_nav)
    true_h = smooth.height(en_true[::5])
    err = heights - true_h
    out["map_rms_height_error_m"] = float(np.sqrt(np.nanmean(err**2)))
    out["map_rms_height_error_vs_rocks_m"] = float(
        np.sqrt(np.nanmean((heights - grid.height(en_true[::5])) ** 2))
    )
    nav_err = np.column_stack([s.east_m - ts["east_m"], s.north_m - ts["north_m"], s.up_m - ts["up_m"]])
    last = s.t_s >= s.t_s[-1] - 60.0
    out["nav_error_final_m"] = [float(v) for v in nav_err[last].mean(axis=0)]
    out["bias_final_m"] = [float(v) for v in result.bias_m]
    # B's target over time: with a DEM, the navigation error minus the DEM's misregistration
    # (the DEM shows the terrain that lies dem_offset_m away); online, B should stay at zero.
    bias = np.asarray(result.records.bias_m, dtype=float)
    if bias.shape == (len(s.t_s), 3):
        target = (
            dem_bias_truth_m(nav_err[:, :2], truth_dir)
            if result.config.init == "dem"
            else np.zeros((len(s.t_s), 2))
        )
        err = np.linalg.norm(bias[:, :2] - target, axis=1)
        ok = np.isfinite(err)
        if ok.any():
            out["bias_horizontal_error_m"] = {
                "median": float(np.median(err[ok])),
                "p95": float(np.percentile(err[ok], 95)),
                "max": float(err[ok].max()),
                "final": float(err[ok][-1]),
            }
        cov = np.asarray(result.records.bias_cov_en_m2, dtype=float).reshape(-1, 3)
        if cov.shape[0] == len(s.t_s) and np.isfinite(cov).all(axis=1).any():
            nees = bias_nees(bias[:, :2] - target, cov)
            ok = np.isfinite(nees)
            # Per degree of freedom (2): 1 when the sigma is honest.
            out["bias_nees_per_dof"] = {
                "mean": float(nees[ok].mean() / 2),
                "median": float(np.median(nees[ok]) / 2),
            }
    return out


def command_ahead(
    dive: Dive, result: Any, columns: dict[str, dict[str, F64]], truth_dir: Path, en_true: F64
) -> dict[str, Any]:
    """The command ahead (:mod:`seaspline.replay.ahead`) against the true 2 m plane at the
    point ahead (the navigation's error moved with it: the truth there is where the vehicle
    really will be): the map's normal there (``spline``) and the present command held for the
    two seconds (``hold``), in degrees; empty without records of it."""
    ahead = np.asarray(result.records.ahead, dtype=float).reshape(-1, 5)
    s = dive.samples
    if ahead.shape[0] != len(s.t_s) or not np.isfinite(ahead[:, 2]).any():
        return {}
    ok = np.isfinite(ahead).all(axis=1)
    shift = ahead[ok, :2] - np.column_stack([s.east_m, s.north_m])[ok]
    true_ahead = truth_normals(truth_dir, en_true[ok] + shift, (2.0,))[2.0]
    c = columns["spline"]
    held = np.column_stack([c["normal_east"], c["normal_north"], c["normal_up"]])[ok]
    return {
        "spline": summary(angle_deg(ahead[ok, 2:], true_ahead)),
        "hold": summary(angle_deg(held, true_ahead)),
        "samples": int(ok.sum()),
    }


def bias_nees(error_en_m: F64, cov_en_m2: F64) -> F64:
    """B's normalised estimation error squared (n,), 2 dof (mean 2 when consistent; metrics.json
    gives it per degree of freedom, 1 when consistent): ``error_en_m`` (n, 2), m, against
    the covariance (n, 3) as (ee, en, nn), m^2; NaN where either is."""
    ee, en, nn = cov_en_m2[:, 0], cov_en_m2[:, 1], cov_en_m2[:, 2]
    det = ee * nn - en * en
    x, y = error_en_m[:, 0], error_en_m[:, 1]
    with np.errstate(invalid="ignore", divide="ignore"):
        out: F64 = (nn * x * x - 2 * en * x * y + ee * y * y) / det
    return np.where(det > 0, out, np.nan)


def crossings_summary(dive: Dive, result: Any) -> dict[str, Any]:
    """Map self-consistency (:mod:`seaspline.replay.crossings`): the height disagreement
    between passes of the beam hits as navigated and with each ping's B taken out (the same
    where B is held at zero)."""
    from seaspline.replay.crossings import MIN_GAP_S, PAIR_RADIUS_M, crossing_disagreement

    s = dive.samples
    hits = dive.beam_hits_m()
    bias = np.asarray(result.records.bias_m, dtype=float)
    with_bias = (
        crossing_disagreement(s.t_s, hits, np.nan_to_num(bias, nan=0.0)).as_json()
        if bias.shape == (len(s.t_s), 3)
        else None
    )
    return {
        "radius_m": PAIR_RADIUS_M,
        "min_gap_s": MIN_GAP_S,
        "as_navigated": crossing_disagreement(s.t_s, hits).as_json(),
        "with_bias": with_bias,
    }


def _prior_axes(dive: Dive, result: Any) -> dict[str, F64]:
    """The DEM's own commands at the navigated positions (seaspline.replay.baselines), when the
    dive has a DEM; the DEM is read around the track only."""
    # The DEM the run started from (--dem, or the dive's own; the dive's for an online run).
    dem_path = getattr(result, "dem_path", None) or dive.dem_path
    if dem_path is None:
        return {}
    from seaspline.io.dem import read_dem_window
    from seaspline.replay.baselines import prior_axes

    s = dive.samples
    pos = np.column_stack([s.east_m, s.north_m, s.up_m])
    ok = np.all(np.isfinite(pos), axis=1)
    if not ok.any():
        return {}
    margin_m = 30.0
    box = (
        float(pos[ok, 0].min() - margin_m),
        float(pos[ok, 1].min() - margin_m),
        float(pos[ok, 0].max() + margin_m),
        float(pos[ok, 1].max() + margin_m),
    )
    dem = read_dem_window(dem_path, box)
    if dem is None or min(dem.up_m.shape) < 2:
        return {}
    return prior_axes(dem, float(result.config.cp_per_km), pos, smoothing=float(result.config.dem_smoothing))


def survey_scale_bounds(result: Any, t_true_s: F64, normal_2m: F64, normal_10m: F64) -> dict[str, Any]:
    """What the truth itself allows a command (docs/decisions/18-what-the-truth-allows.md).

    ``survey_heading_truth``: the smoothness of the truth's own survey-scale uphill heading
    (the bearing up the plane fitted within 10 m, where that plane is steeper than 3 deg),
    the issue's yardstick for the command's heading. ``bounds_deg``: two lower bounds on the
    perpendicularity error, from the true normals within 2 m (``n2``) and 10 m (``n10``)
    (n,) each (median, p95):

    - ``at_survey_heading_2m``: any camera axis in the vertical plane of the survey-scale
      heading is at least asin(|n2 . p|) from n2, p the horizontal unit vector across that
      heading: what a vehicle that turns no faster than the terrain can reach within 2 m;
    - ``between_2m_and_10m_normals``: angle(n2, n10); by the triangle inequality one axis's
      errors against the two normals sum to at least this.
    """
    t = result.screen_t_s if getattr(result, "screen_t_s", None) is not None else result.t_s
    t = np.asarray(t, dtype=float)
    if len(t) != len(t_true_s):
        t = np.asarray(t_true_s, dtype=float)
    slope_10m = np.degrees(np.arccos(np.clip(normal_10m[:, 2], -1.0, 1.0)))
    heading = heading_from_normal(normal_10m)
    steep = slope_10m > 3.0
    h = np.radians(heading)
    across = np.column_stack([np.cos(h), -np.sin(h), np.zeros_like(h)])
    off_plane = np.degrees(np.arcsin(np.clip(np.abs(np.sum(normal_2m * across, axis=1)), 0.0, 1.0)))
    between = angle_deg(normal_2m, normal_10m)
    return {
        "survey_heading_truth": smoothness(t, heading, steep),
        "bounds_deg": {
            "at_survey_heading_2m": summary(np.where(steep, off_plane, np.nan)),
            "between_2m_and_10m_normals": summary(between),
        },
    }
