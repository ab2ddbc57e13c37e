"""The result folder written by ``seaspline run`` (docs/formats.md): ``commands.csv``,
``dvl_commands.csv`` (+ ``dvl_lowpass_commands.csv``), ``bias.csv``, ``map.npz``,
``metrics.json``, ``run.json``. Every file is written atomically."""

from __future__ import annotations

import json
import math
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from seaspline._core import Command
from seaspline.frames import heading_from_normal
from seaspline.io.atomic import atomic_open, atomic_path
from seaspline.io.dive import Dive, write_columns
from seaspline.replay.footprint import FootprintTilt
from seaspline.replay.metrics import compute_metrics
from seaspline.replay.pipeline import RunResult

F64 = NDArray[np.float64]


def auto_choice(result: RunResult) -> dict[str, Any] | None:
    """What ``--cp-per-km auto`` chose (``run.json`` ``auto``), None when the density was
    fixed: the command level's density (cp/km), its DEM-prior height sigma (m; None: not
    chosen, online or set with ``--set sigma_z_m``), the prediction level's density and sigma
    (None: one level) and why the choice fell back (None: it did not). The evidence is
    ``metrics.json`` ``cp_per_km_auto``."""
    asked = result.requested or result.config
    if not asked.cp_per_km_auto or result.spacing_choice is None:
        return None
    return {
        "cp_per_km": result.config.cp_per_km,
        "sigma_z_m": result.spacing_choice.get("sigma_z_m"),
        "fine_cp_per_km": result.config.fine_cp_per_km,
        "fine_sigma_z_m": result.config.fine_sigma_z_m,
        "fallback": result.spacing_choice.get("fallback"),
    }


def command_columns(
    t_s: F64, cmds: list[Command], footprint: list[FootprintTilt | None] | None = None
) -> dict[str, F64]:
    """Columns of a command CSV from per-sample commands (rows never dropped). With the
    footprint blend, its tilt and normal replace the command's where it ran, and
    ``footprint_weight`` says how far (0 = the map's, 1 = the DVL footprint's)."""

    def col(attr: str) -> F64:
        return np.array([getattr(c, attr) if c.valid else np.nan for c in cmds], dtype=float)

    normal = np.array([c.normal if c.valid else [np.nan] * 3 for c in cmds], dtype=float).reshape(-1, 3)
    tilt = col("tilt_deg")
    weight = np.zeros(len(cmds))
    for i, fp in enumerate(footprint or []):
        if fp is not None and cmds[i].valid:
            normal[i], tilt[i], weight[i] = fp.normal, fp.tilt_deg, fp.weight
    cols = {
        "t_s": t_s,
        "heading_deg": col("heading_deg"),
        "tilt_deg": tilt,
        "slope_deg": col("slope_deg"),
        "normal_east": normal[:, 0],
        "normal_north": normal[:, 1],
        "normal_up": normal[:, 2],
        "valid": np.array([int(c.valid) for c in cmds], dtype=float),
        "heading_held": np.array([int(c.valid and c.heading_held) for c in cmds], dtype=float),
        "heading_sigma_deg": col("heading_sigma_deg"),
        "tilt_sigma_deg": col("tilt_sigma_deg"),
        "off_map": np.array([int(c.off_map) for c in cmds], dtype=float),
        "folded": np.array([int(c.folded) for c in cmds], dtype=float),
        "heading_limited": np.array([int(c.valid and c.heading_limited) for c in cmds], dtype=float),
    }
    if footprint is not None:
        cols["footprint_weight"] = np.where(np.isfinite(tilt), weight, np.nan)
    return cols


def lowpass_columns(
    t_s: F64, rows: list[tuple[float, float, float, bool]], min_slope_deg: float
) -> dict[str, F64]:
    """Command columns from low-passed DVL normals (heading held below the slope threshold)."""
    n = np.array([r[:3] for r in rows], dtype=float).reshape(-1, 3)
    valid = np.array([r[3] for r in rows], dtype=bool)
    slope = np.degrees(np.arccos(np.clip(n[:, 2], -1, 1)))
    heading = heading_from_normal(n)
    held = valid & (slope < min_slope_deg)
    # Hold the last heading through flat stretches.
    last = np.nan
    for i in range(len(heading)):
        if held[i] or not valid[i]:
            heading[i] = last if valid[i] else np.nan
        else:
            last = heading[i]
    nan = np.full(len(t_s), np.nan)
    return {
        "t_s": t_s,
        "heading_deg": heading,
        "tilt_deg": np.degrees(np.arcsin(np.clip(n[:, 2], -1, 1))),
        "slope_deg": slope,
        "normal_east": n[:, 0],
        "normal_north": n[:, 1],
        "normal_up": n[:, 2],
        "valid": valid.astype(float),
        "heading_held": held.astype(float),
        "heading_sigma_deg": nan,
        "tilt_sigma_deg": nan,
        "off_map": np.zeros(len(t_s)),
        "folded": np.zeros(len(t_s)),
        "heading_limited": np.zeros(len(t_s)),
    }


def _json_safe(x: Any, infinity: str | None = None) -> Any:
    """``x`` with NaN as null and an infinity as null, or (``infinity="inf"``) as the strings
    "inf" / "-inf" (a setting such as ``gate_chi2=inf`` means "no gate", not "unset")."""
    if isinstance(x, dict):
        return {k: _json_safe(v, infinity) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_json_safe(v, infinity) for v in x]
    if isinstance(x, float) and math.isinf(x) and infinity is not None:
        return infinity if x > 0 else f"-{infinity}"
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def bias_columns(result: RunResult) -> dict[str, F64]:
    """``bias.csv``: B per sample (east, north, up), m, and the registration's horizontal
    covariance (ee, en, nn), m^2 (NaN without the registration, or before the map starts)."""
    n = len(result.t_s)
    bias = np.asarray(result.records.bias_m, dtype=float).reshape(-1, 3)
    cov = np.asarray(result.records.bias_cov_en_m2, dtype=float).reshape(-1, 3)
    if bias.shape[0] != n:
        bias = np.full((n, 3), np.nan)
    if cov.shape[0] != n:
        cov = np.full((n, 3), np.nan)
    return {
        "t_s": np.asarray(result.t_s, dtype=float),
        "bias_east_m": bias[:, 0],
        "bias_north_m": bias[:, 1],
        "bias_up_m": bias[:, 2],
        "cov_ee_m2": cov[:, 0],
        "cov_en_m2": cov[:, 1],
        "cov_nn_m2": cov[:, 2],
    }


def write_result(out: Path, dive: Dive, result: RunResult) -> dict[str, Any]:
    """Write the result folder; returns the metrics."""
    out.mkdir(parents=True, exist_ok=True)
    cols = {
        "spline": command_columns(result.t_s, result.records.spline, result.records.footprint),
        "dvl": command_columns(result.t_s, result.records.dvl),
        "dvl_lowpass": lowpass_columns(result.t_s, result.records.dvl_lowpass, result.config.min_slope_deg),
    }
    write_columns(out / "commands.csv", cols["spline"])
    write_columns(out / "dvl_commands.csv", cols["dvl"])
    write_columns(out / "dvl_lowpass_commands.csv", cols["dvl_lowpass"])
    write_columns(out / "bias.csv", bias_columns(result))
    h = result.map_history
    if h is not None:
        with atomic_path(out / "map_history.npz", suffix=".npz") as tmp:
            np.savez_compressed(
                tmp, t_s=h.t_s, east_m=h.east_m, north_m=h.north_m, up_m=h.up_m, sigma_m=h.sigma_m
            )
    s = result.surface
    with atomic_path(out / "map.npz", suffix=".npz") as tmp:
        init = result.initial_surface
        np.savez_compressed(
            tmp,
            format=np.array("seaspline-map/1"),
            knots_u=s.knots_u,
            knots_v=s.knots_v,
            degree=np.array(s.degree),
            control_points=s.control_points,
            bias_m=result.bias_m,
            covariance_diag=result.covariance_diag,
            state=result.state,
            initial_control_points=init.control_points if init is not None else np.zeros((0, 0, 3)),
            init=np.array(result.config.init),
        )
    with atomic_path(out / "ranges.npz", suffix=".npz") as tmp:
        np.savez_compressed(
            tmp,
            t_s=result.t_s,
            measured_m=dive.samples.ranges_m,
            spline_m=np.array(result.records.predicted_range_m),
            spline_surface_m=np.array(result.records.surface_predicted_range_m),
            dvl_local_m=np.array(result.records.dvl_predicted_range_m),
            flat_m=np.array(result.records.flat_predicted_range_m),
        )
    if result.map is not None:
        from seaspline.io.map_store import save_map

        save_map(result.map, out / "map.zarr")
    metrics: dict[str, Any] = _json_safe(compute_metrics(dive, result, cols))
    with atomic_open(out / "metrics.json") as f:
        json.dump(metrics, f, indent=2)
        f.write("\n")
    with atomic_open(out / "run.json") as f:
        json.dump(
            _json_safe(
                {
                    "format": "seaspline-run/1",
                    "dive": str(dive.path.resolve()),
                    "dive_samples_sha256": dive.samples.sha256(),
                    "dem": None if result.dem_path is None else str(result.dem_path),
                    "config": asdict(result.requested or result.config),
                    "auto": auto_choice(result),
                    "filter": result.filter.as_dict(),
                },
                infinity="inf",
            ),
            f,
            indent=2,
        )
        f.write("\n")
    return metrics
