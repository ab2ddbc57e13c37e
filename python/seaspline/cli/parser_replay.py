"""The parser of the replay and what it writes: ``run``, ``report`` and ``batch`` (its
``run``, ``summary`` and ``merge-maps``)."""

from __future__ import annotations

import argparse
from typing import get_args

from seaspline.choices import Init
from seaspline.cli import commands
from seaspline.cli.arguments import Subparsers, add_subcommand, parse_cp_per_km
from seaspline.replay.config import BIAS_CHOICES, DEFAULT_WINDOW_CP, tunable_types
from seaspline.replay.runner import RunOptions


def add_run(sub: Subparsers) -> None:
    """``seaspline run``."""
    p = add_subcommand(
        sub,
        "run",
        "replay a dive causally and write commands, map and metrics",
        "seaspline run dive1 --out result1 --init online --cp-per-km 50",
    )
    p.add_argument("dive", help="dive folder (dive.json + samples.csv)")
    p.add_argument("--out", required=True, metavar="RESULT", help="result folder to write")
    p.add_argument("--dem", metavar="FILE", help="a-priori DEM (default: dem.tif/dem.asc in the dive)")
    _add_run_map_options(p)
    _add_run_bias_options(p)
    _add_run_command_options(p)
    p.add_argument(
        "--as-recorded",
        action="store_true",
        help="replay a live recording (live --record) with the settings its step ran with and the DEM "
        "it started from (dive.json recorded_with) instead of the options here; --set still applies. "
        "The result's commands.csv then equals the recording's step_commands.csv (docs/live.md)",
    )
    p.set_defaults(func=commands.run)


def _add_run_map_options(p: argparse.ArgumentParser) -> None:
    """``run``'s map: its knots, its start, its settings, its extent and kind."""
    p.add_argument(
        "--cp-per-km",
        type=parse_cp_per_km,
        default=RunOptions.cp_per_km,
        help="control points per km, or auto (the default): a bank over the first 3 minutes tries "
        "25-140 cp/km and, with a DEM, DEM height sigmas 0.1-3 m, and keeps the most parsimonious whose "
        "prediction of the ranges 10 m of track ahead is within 10%% or half a range sigma of the best; "
        "a finer level predicts the next ping where that wants finer knots "
        "(docs/decisions/13-survey-scale-choice.md)",
    )
    p.add_argument(
        "--init",
        choices=["auto", *get_args(Init)],
        default=RunOptions.init,
        help="how the map starts: dem (from the a-priori DEM), online (from the first pings), or "
        "auto (the default): dem when the dive has a DEM (dem.tif/dem.asc) or --dem is given, else "
        "online (PD0 logs and bags)",
    )
    p.add_argument(
        "--set",
        action="append",
        metavar="NAME=VALUE",
        help="change a filter or replay setting, repeatable, e.g. --set sigma_z_m=1 "
        f"--set vertical_sigma_m=0.1; names: {', '.join(tunable_types())} (units and meaning: "
        'docs/formats.md "Settings")',
    )
    p.add_argument(
        "--site-box",
        type=float,
        nargs=4,
        metavar=("E0", "N0", "E1", "N1"),
        help="spline extent in metres (default: dive.json, DEM extent, or 250 m around start)",
    )
    p.add_argument(
        "--dense",
        action="store_true",
        help="one dense filter over the site box (the paper's formulation) instead of the unbounded "
        "map (a window that follows the vehicle over tiles)",
    )
    p.add_argument(
        "--window-cp",
        type=int,
        default=DEFAULT_WINDOW_CP,
        help=f"unbounded map: control points along the window's side (default {DEFAULT_WINDOW_CP})",
    )
    p.add_argument(
        "--map",
        metavar="PRIOR_MAP",
        help="unbounded map: start from a map.zarr saved by an earlier dive at the same site (its lattice "
        "is used: a --cp-per-km other than its own is refused, as are a map in another CRS or one the "
        "track does not reach; the DEM fills what it lacks)",
    )


def _add_run_bias_options(p: argparse.ArgumentParser) -> None:
    """``run``'s navigation-to-map offset B."""
    p.add_argument(
        "--bias",
        choices=BIAS_CHOICES,
        default=RunOptions.bias,
        help="DEM init: how the navigation-to-map offset B is treated. auto (default): registration when "
        "the navigation drifts (dive.json navigation_drift_percent or --nav-drift above 0: a dead "
        "reckoning without USBL), else navigation (docs/decisions/42-bias-under-dead-reckoning.md); "
        "navigation: held at zero, the control points absorb the DEM's misregistration and the map cannot "
        "slide; filter: estimated jointly with the map (the paper's; it slides on rough terrain); "
        "registration: matched against the DEM at its own resolution "
        "(docs/decisions/09-navigation-held-bias.md, docs/decisions/10-dem-registration.md)",
    )
    p.add_argument(
        "--nav-drift",
        dest="nav_drift_percent",
        type=float,
        metavar="PCT",
        help="with --bias registration: the navigation's drift, %% of the distance run, so B's prior "
        "widens as a dead reckoning's error grows (default: dive.json navigation_drift_percent, else 0: "
        "a USBL-aided navigation whose error does not grow)",
    )


def _add_run_command_options(p: argparse.ArgumentParser) -> None:
    """``run``'s camera command and range prediction."""
    p.add_argument(
        "--footprint-blend",
        dest="footprint_blend",
        action=argparse.BooleanOptionalAction,
        default=RunOptions.footprint_blend,
        help="tilt the camera toward the plane of each ping's own DVL beams where that predicts the ranges "
        "better than the map: closer to the ground under the camera (2 m), further from the 10 m survey "
        "scale. Default: off (the survey-scale plane sets the command), on with --no-survey-plane; "
        "--no-footprint-blend turns it off there too (docs/decisions/20-footprint-blend.md, "
        "docs/decisions/16-survey-scale-plane-update.md)",
    )
    p.add_argument(
        "--no-survey-plane",
        dest="survey_plane",
        action="store_false",
        help="command the spline map's normal (with a DEM its plane over the 10 m disc; with the "
        "footprint blend unless --no-footprint-blend) instead of the default survey-scale plane: with "
        "a DEM the DEM's own 10 m plane corrected by the DVL hits' heights above it, online the map's "
        "normal corrected by the hits' heights within 10 m "
        "(docs/decisions/16-survey-scale-plane-update.md)",
    )
    p.add_argument(
        "--no-relief-memory",
        dest="relief_memory",
        action="store_false",
        help="predict each ping's ranges (metrics.json prediction.spline) from the map's surface alone; "
        "by default the residual relief of the last beams near each hit is added "
        "(docs/decisions/13-survey-scale-choice.md 'Relief memory'). The map, the command and the "
        "filter are the same either way",
    )


def add_report(sub: Subparsers) -> None:
    """``seaspline report``."""
    p = add_subcommand(
        sub,
        "report",
        "figures (PNG) and a self-contained report.html for result folders",
        "seaspline report result1 result2 --out report",
    )
    p.add_argument("results", nargs="+", metavar="RESULT", help="result folders of the same dive")
    p.add_argument("--out", metavar="DIR", help="where to write (default: the first result folder)")
    p.set_defaults(func=commands.report)


def add_batch(sub: Subparsers) -> None:
    """``seaspline batch`` and its actions."""
    p = add_subcommand(
        sub,
        "batch",
        "run dive archives and settings sweeps on Dask, tabulate their metrics, merge a site's maps "
        "(docs/batch.md)",
        "seaspline batch run archive/ --out sweep1 --set sigma_z_m=1,2,3 --workers 2\n"
        "  seaspline batch summary sweep1 --out sweep1.csv\n"
        "  seaspline batch merge-maps sweep1 --site soquel-4 --where sigma_z_m=2 --out soquel-4.zarr",
    )
    bsub = p.add_subparsers(dest="batch_action", metavar="ACTION", required=True)
    _add_batch_run(bsub)
    _add_batch_summary(bsub)
    _add_batch_merge_maps(bsub)


def _add_batch_run(bsub: Subparsers) -> None:
    """``seaspline batch run``."""
    p = add_subcommand(
        bsub,
        "run",
        "replay every dive under ARCHIVE (dive folders; PD0 logs and ROS bags, imported on the worker) "
        "with every combination of --set values, one Dask task each, skipping results already complete",
        "seaspline batch run archive/ --out sweep1 --set sigma_z_m=1,2,3 --set relief_sigma_m=0.05,0.1",
    )
    p.add_argument("archive", help="folder of dives (searched recursively) or one dive")
    p.add_argument("--out", required=True, metavar="RESULTS", help="batch output folder")
    p.add_argument(
        "--set",
        dest="sweep",
        action="append",
        metavar="NAME=V1,V2,...",
        help="sweep a `seaspline run --set` setting over these values (repeatable: every combination runs)",
    )
    p.add_argument(
        "--init",
        choices=["auto", *get_args(Init)],
        default=RunOptions.init,
        help="initialisation of every task, as `seaspline run --init` (default auto: dem for each dive "
        "with a DEM, online for the others, PD0 logs and bags)",
    )
    p.add_argument(
        "--cp-per-km",
        type=parse_cp_per_km,
        default=RunOptions.cp_per_km,
        help="knot density of every task, as `seaspline run --cp-per-km` (default auto: each dive "
        "chooses its own; give a number for maps you will merge with `batch merge-maps`, which "
        "needs one lattice)",
    )
    p.add_argument(
        "--scheduler",
        metavar="ADDR",
        help="a running Dask scheduler, e.g. tcp://HOST:8786 (default: a LocalCluster of processes); "
        "workers read ARCHIVE and write RESULTS by path: a shared file system",
    )
    p.add_argument(
        "--workers", type=int, metavar="N", help="LocalCluster worker processes (default: one per core)"
    )
    p.set_defaults(func=commands.batch_run)


def _add_batch_summary(bsub: Subparsers) -> None:
    """``seaspline batch summary``."""
    p = add_subcommand(
        bsub,
        "summary",
        "one table row per (dive, settings) with every metric, and an HTML page of sweep plots",
        "seaspline batch summary sweep1 --out sweep1.parquet",
    )
    p.add_argument("results", metavar="RESULTS", help="output folder of `batch run`")
    p.add_argument(
        "--out",
        required=True,
        metavar="TABLE",
        help="table to write: .csv or .parquet (the page: TABLE.html)",
    )
    p.set_defaults(func=commands.batch_summary)


def _add_batch_merge_maps(bsub: Subparsers) -> None:
    """``seaspline batch merge-maps``."""
    p = add_subcommand(
        bsub,
        "merge-maps",
        "fuse the maps of every result at a site (inverse-variance per control point) into one map store",
        "seaspline batch merge-maps sweep1 --site soquel-4 --where sigma_z_m=2 --out soquel-4.zarr",
    )
    p.add_argument("results", metavar="RESULTS", help="output folder of `batch run`")
    p.add_argument("--site", required=True, help="the dives' site (dive.json `site`)")
    p.add_argument(
        "--where",
        action="append",
        metavar="NAME=VALUE",
        help="only results run with this setting (repeatable); each dive may enter the merge once",
    )
    p.add_argument("--out", required=True, metavar="STORE", help="map store to write (.zarr)")
    p.set_defaults(func=commands.batch_merge_maps)
