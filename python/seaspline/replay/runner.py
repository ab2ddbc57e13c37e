"""One replay as ``seaspline run`` does it: the command line's options turned into a
:class:`~seaspline.replay.config.RunConfig` (:func:`run_config`) and a dive replayed into a
result folder (:func:`replay_to_folder`). ``seaspline run`` and ``seaspline batch run`` both
come through here, so the same options give byte-identical result files."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, cast

from seaspline._core import n_ctrl_for_extent
from seaspline.choices import Init
from seaspline.errors import SettingsError
from seaspline.io.dive import Dive
from seaspline.replay.config import (
    DEFAULT_WINDOW_CP,
    RunConfig,
    resolve_bias_estimator,
    with_settings,
)
from seaspline.sim.sites import SITES


@dataclass(frozen=True)
class RunOptions:
    """The options of ``seaspline run`` (docs/formats.md "Settings" for ``settings``).

    ``cp_per_km`` "auto" (the default) = the map's levels chosen from the dive's first
    minutes (:mod:`seaspline.replay.spacing`), None = the dive's built-in site's density,
    else 50 per km, a number = that density; ``init`` "dem", "online" or "auto" (the
    default: "dem" when the dive has a DEM or ``dem`` is given, else "online"); ``site_box_m``
    (east0, north0, east1, north1), m; ``settings`` are ``NAME=VALUE`` items of ``--set``.
    """

    dem: str | None = None
    cp_per_km: float | str | None = "auto"
    init: str = "auto"
    settings: tuple[str, ...] = ()
    site_box_m: tuple[float, float, float, float] | None = None
    dense: bool = False
    window_cp: int = DEFAULT_WINDOW_CP
    prior_map: str | None = None
    bias: str = "auto"
    #: ``--nav-drift``: the navigation's drift, % of the distance run (None: the dive's).
    nav_drift_percent: float | None = None
    footprint_blend: bool | None = None
    survey_plane: bool = True
    relief_memory: bool = True
    #: Replay a live recording with the step's own settings (dive.json ``recorded_with.run``)
    #: instead of the options above; ``--set`` still applies on top.
    as_recorded: bool = False


def recorded_run_config(dive: Dive) -> RunConfig:
    """The settings a live recording's step ran with (dive.json ``recorded_with.run``);
    :class:`~seaspline.errors.SettingsError` when the dive holds none."""
    from seaspline.replay.config import run_config_from_dict

    recorded = dive.meta.extra.get("recorded_with", {})
    run = recorded.get("run") if isinstance(recorded, dict) else None
    if not isinstance(run, dict):
        raise SettingsError(
            f"{dive.path}: --as-recorded replays a live recording with its step's settings, and this "
            "dive.json holds none (recorded_with.run; recordings made before 2026-12-24 have none)"
        )
    return run_config_from_dict(run)


def recorded_dem(dive: Dive) -> str | None:
    """The DEM a live recording's step started from (dive.json ``recorded_with.dem``), if any."""
    recorded = dive.meta.extra.get("recorded_with", {})
    dem = recorded.get("dem") if isinstance(recorded, dict) else None
    return str(dem) if isinstance(dem, str) else None


def resolve_init(init: str, has_dem: bool) -> str:
    """``--init`` with "auto" resolved: "dem" when a DEM is at hand, else "online"; "dem"
    and "online" as given; anything else raises :class:`~seaspline.errors.SettingsError`."""
    if init not in ("auto", "dem", "online"):
        raise SettingsError(f"--init must be auto, dem or online, got {init!r}")
    if init == "auto":
        return "dem" if has_dem else "online"
    return init


def run_config(dive: Dive, opts: RunOptions) -> RunConfig:
    """The replay settings ``opts`` give for ``dive``; a bad option raises
    :class:`~seaspline.errors.SettingsError` naming it."""
    if opts.as_recorded:
        return with_settings(recorded_run_config(dive), opts.settings)
    box = opts.site_box_m
    if box is not None and not (box[2] > box[0] and box[3] > box[1]):
        raise SettingsError(f"--site-box must be E0 N0 E1 N1 with E1 > E0 and N1 > N0, got {list(box)}")
    site_cp = SITES[dive.meta.site].cp_per_km if dive.meta.site in SITES else 50.0
    if opts.dense and opts.prior_map is not None:
        raise SettingsError("--map seeds the unbounded map; it cannot be used with --dense")
    if opts.window_cp < 6:
        raise SettingsError(f"--window-cp must be at least 6, got {opts.window_cp}")
    auto = opts.cp_per_km == "auto"
    if isinstance(opts.cp_per_km, str) and not auto:
        raise SettingsError(f"--cp-per-km must be a number or 'auto', got {opts.cp_per_km!r}")
    fixed = None if auto else cast("float | None", opts.cp_per_km)
    init = resolve_init(opts.init, has_dem=opts.dem is not None or dive.dem_path is not None)
    cfg = with_settings(
        RunConfig(
            init=cast(Init, init),
            cp_per_km=fixed or site_cp,
            cp_per_km_auto=auto,
            site_box_m=box,
            map="dense" if opts.dense else "unbounded",
            window_cp=opts.window_cp,
            prior_map=opts.prior_map,
            bias_estimator=resolve_bias_estimator(opts.bias, None),
            nav_drift_percent=opts.nav_drift_percent,
            footprint_blend=opts.footprint_blend,
            survey_plane=opts.survey_plane,
            relief_memory=opts.relief_memory,
        ),
        opts.settings,
    )
    if not cfg.cp_per_km > 0:
        raise SettingsError(f"--cp-per-km must be positive, got {cfg.cp_per_km}")
    drift = cfg.nav_drift_percent
    if drift is not None and not (math.isfinite(drift) and drift >= 0.0):
        raise SettingsError(f"--nav-drift must be a percentage >= 0, got {drift}")
    if opts.bias == "auto":
        # After --set, which may set nav_drift_percent too.
        stated = drift if drift is not None else dive.meta.navigation_drift_percent
        cfg = dataclasses.replace(cfg, bias_estimator=resolve_bias_estimator("auto", stated))
    return cfg


#: ``--dense`` warns before the work when its filters' covariances exceed this, bytes: on the
#: river log's 500 m box, 50 cp/km (28 MB) took 4.2 s and 145 MB, 100 cp/km (450 MB) 26 s and
#: 0.86 GB, auto (140 cp/km with a 100 cp/km command level, 2.2 GB) 76 s and 2.7 GB; without
#: --dense 3.9 s and 0.10 GB (2026-12-24, docs/decisions/38-degraded-run-warnings.md).
DENSE_WARN_BYTES = 200e6


@dataclass(frozen=True)
class DenseCost:
    """What ``--dense`` builds over ``box_m`` (east0, north0, east1, north1, m): per filter it
    holds at once (a command level and, with ``--cp-per-km auto``, a finer prediction level at
    worst), its density, cp/km, its control points (east x north) and its state size (three
    coordinates per control point and the 3-D bias); the covariances together, bytes."""

    box_m: tuple[float, float, float, float]
    cp_per_km: tuple[float, ...]
    control_points: tuple[tuple[int, int], ...]
    states: tuple[int, ...]
    covariance_bytes: float

    def line(self) -> str:
        """One line for the warning."""
        e0, n0, e1, n1 = self.box_m
        worst = max(range(len(self.states)), key=lambda i: self.states[i])
        ne, nn = self.control_points[worst]
        return (
            f"--dense over the {e1 - e0:.0f} x {n1 - n0:.0f} m box at up to {self.cp_per_km[worst]:g} cp/km "
            f"holds a {self.states[worst]:,}-state filter ({ne} x {nn} control points) and "
            f"{self.covariance_bytes / 1e9:.2f} GB of covariance, updated whole at every ping (up to "
            "twice that in memory; without --dense the map follows the vehicle, or give a smaller "
            "--site-box or --cp-per-km)"
        )


def dense_cost(dive: Dive, opts: RunOptions) -> DenseCost:
    """What ``opts`` (with ``dense``) would build for ``dive``, from the site box and the
    densities the run may use, before any work (a DEM is read only for its extent)."""
    from seaspline.io.dem import read_dem
    from seaspline.replay.spacing import CANDIDATES_CP_PER_KM
    from seaspline.replay.step_factory import default_site_box

    cfg = run_config(dive, opts)
    dem_file = opts.dem or dive.dem_path
    boxed = cfg.site_box_m is not None or dive.meta.site_box_m is not None
    dem = read_dem(dem_file) if cfg.init == "dem" and dem_file is not None and not boxed else None
    box = default_site_box(cfg, dive, dem)
    # auto: the bank tries every candidate, and the run may keep the two finest as its levels.
    levels = tuple(sorted(CANDIDATES_CP_PER_KM)[-2:]) if cfg.cp_per_km_auto else (cfg.cp_per_km,)
    cps = tuple(
        (n_ctrl_for_extent(box[2] - box[0], cp), n_ctrl_for_extent(box[3] - box[1], cp)) for cp in levels
    )
    states = tuple(3 * ne * nn + 3 for ne, nn in cps)
    return DenseCost(box, levels, cps, states, float(sum(8.0 * n * n for n in states)))


def replay_to_folder(
    dive: Dive,
    out: Path,
    opts: RunOptions,
    progress: Callable[[str, float], None] | None = None,
) -> dict[str, Any]:
    """Replay ``dive`` with ``opts`` and write the result folder ``out`` (docs/formats.md
    "Result folder"); returns its metrics (metrics.json)."""
    from seaspline.replay.pipeline import run_dive
    from seaspline.replay.results import write_result

    cfg = run_config(dive, opts)
    dem = opts.dem or (recorded_dem(dive) if opts.as_recorded else None)
    result = run_dive(dive, cfg, dem_path=Path(dem) if dem else None, progress=progress)
    return write_result(out, dive, result)
