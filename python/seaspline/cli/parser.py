"""The ``seaspline`` argument parser: every subcommand with ``--help`` and an example. The
commands themselves are the typed functions of :mod:`seaspline.cli.commands`."""

from __future__ import annotations

import argparse
import sys
import warnings
from collections.abc import Callable, Sequence
from typing import get_args

from seaspline import __version__
from seaspline.choices import (
    AltitudeSource,
    CommandMode,
    Controller,
    Init,
    RangefinderFeed,
    SimNavigation,
    SimRoute,
    TiltMessage,
    VerticalMode,
)
from seaspline.cli import commands
from seaspline.closedloop.camera import CameraConfig
from seaspline.errors import SeasplineError
from seaspline.replay.config import BIAS_CHOICES, DEFAULT_WINDOW_CP, tunable_types
from seaspline.sim.sites import DEFAULT_SITE, DEM_VARIANTS, SITES

EPILOG = """\
examples:
  seaspline demo                                   simulate, run both initialisations, report
  seaspline sites                                  list the built-in survey sites
  seaspline simulate --site soquel-4 --out dive1   simulate a 30-minute survey
  seaspline run dive1 --out result1                replay a dive causally
  seaspline report result1                         figures and report.html
  seaspline import pd0 LOG.PD0 --out dive2         import a Teledyne RDI PD0 log
  seaspline import rosbag DIVE.bag --out dive3     import a ROS 1 / ROS 2 / MCAP bag (no ROS needed)
  seaspline export-map result1 --out map.tif       the map as a GeoTIFF (elevation, sigma)
  seaspline export mcap result1 --out r1.mcap      the result for Foxglove / ros2 bag play
  seaspline batch run archive/ --out sweep1        every dive x every --set value on Dask
  seaspline survey --site soquel-4 --out survey1   closed loop: spline vs DVL-local vs pilot
  seaspline sim-vehicle --site soquel-4            a simulated DVL + ArduSub on loopback
  seaspline live --dvl waterlinked:127.0.0.1       the map and the command on a vehicle
"""


def _cp_per_km(text: str) -> float | str:
    """``--cp-per-km``: a positive number or ``auto``."""
    if text.strip().lower() == "auto":
        return "auto"
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number or 'auto', got {text!r}") from None


def _camera_px(text: str) -> tuple[int, int]:
    """``--camera``: WIDTHxHEIGHT in pixels, each 16-4096."""
    w, sep, h = text.strip().lower().partition("x")
    if not (sep and w.isdigit() and h.isdigit() and 16 <= int(w) <= 4096 and 16 <= int(h) <= 4096):
        raise argparse.ArgumentTypeError(f"expected WIDTHxHEIGHT in pixels (16-4096 each), got {text!r}")
    return int(w), int(h)


def _sub(
    sub: argparse._SubParsersAction[argparse.ArgumentParser], name: str, help_: str, example: str
) -> argparse.ArgumentParser:
    return sub.add_parser(
        name,
        help=help_,
        description=help_[0].upper() + help_[1:] + ".",
        epilog=f"example:\n  {example}\n",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="seaspline",
        description="Keep a survey camera perpendicular to non-planar seafloor "
        "(B-spline terrain from DVL ranges).",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--version", action="version", version=f"seaspline {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    p_sites = _sub(sub, "sites", "list the built-in survey sites, one line each", "seaspline sites")
    p_sites.set_defaults(func=commands.sites)
    p_sim = _sub(
        sub,
        "simulate",
        "simulate a pilot-driven survey over real or procedural terrain",
        "seaspline simulate --site soquel-4 --out dive1 --seed 2 --duration-s 600",
    )
    src = p_sim.add_mutually_exclusive_group()
    src.add_argument("--site", help=f"built-in site ({', '.join(SITES)})")
    src.add_argument("--terrain", metavar="FILE", help="any GDAL-readable DEM to use as the truth terrain")
    p_sim.add_argument("--out", required=True, metavar="DIR", help="dive folder to write")
    p_sim.add_argument(
        "--overwrite",
        action="store_true",
        help="replace DIR when it is an existing dive (refused without it; a live recording, with raw/ or "
        "live_commands.csv, is refused even with it)",
    )
    p_sim.add_argument("--seed", type=int, default=1, help="random seed (default 1)")
    p_sim.add_argument(
        "--duration-s", type=float, default=1800.0, help="dive length in seconds (default 1800)"
    )
    p_sim.add_argument(
        "--dem-variant",
        choices=DEM_VARIANTS,
        default="good",
        help="which a-priori dem.tif the dive gets (the samples and the truth are the same for all four): "
        "good (default: what a survey would deliver, the truth smoothed over one cell, misregistered "
        "1.8 m, 0.1 m noise), or one that is wrong in a way the DEM itself does not show: shifted "
        "(misregistered 3 m more), blurred (smoothed over twice the site's knot spacing, 20-67 m on the "
        "built-in sites), feature-missing (the 20 m disc of the route where the ground is least planar "
        "replaced by a plane); for testing that the run improves on a wrong prior",
    )
    p_sim.add_argument(
        "--nav",
        choices=get_args(SimNavigation),
        default="usbl",
        help="the vehicle's navigation: usbl (default: USBL fixes fused with the DVL's velocity, metres "
        "of error that do not grow) or dvl (a DVL-aided dead reckoning without USBL from one start fix, "
        "drifting by --nav-drift %% of the distance run; dive.json says navigation dead_reckoned)",
    )
    p_sim.add_argument(
        "--nav-drift",
        type=float,
        default=1.0,
        metavar="PCT",
        help="with --nav dvl: the dead reckoning's drift, %% of the distance run (default 1)",
    )
    p_sim.add_argument(
        "--route",
        choices=get_args(SimRoute),
        default="site",
        help="site (default: the site's survey legs, out and back) or lawnmower (four lines and three "
        "tie lines across them, 12 crossings, sized to --duration-s)",
    )
    p_sim.set_defaults(func=commands.simulate)
    p_run = _sub(
        sub,
        "run",
        "replay a dive causally and write commands, map and metrics",
        "seaspline run dive1 --out result1 --init online --cp-per-km 50",
    )
    p_run.add_argument("dive", help="dive folder (dive.json + samples.csv)")
    p_run.add_argument("--out", required=True, metavar="RESULT", help="result folder to write")
    p_run.add_argument("--dem", metavar="FILE", help="a-priori DEM (default: dem.tif/dem.asc in the dive)")
    p_run.add_argument(
        "--cp-per-km",
        type=_cp_per_km,
        default="auto",
        help="control points per km, or auto (the default): a bank over the first 3 minutes tries "
        "25-140 cp/km and, with a DEM, DEM height sigmas 0.1-3 m, and keeps the most parsimonious whose "
        "prediction of the ranges 10 m of track ahead is within 10%% or half a range sigma of the best; "
        "a finer level predicts the next ping where that wants finer knots "
        "(docs/decisions/13-survey-scale-choice.md)",
    )
    p_run.add_argument(
        "--init",
        choices=["auto", *get_args(Init)],
        default="auto",
        help="how the map starts: dem (from the a-priori DEM), online (from the first pings), or "
        "auto (the default): dem when the dive has a DEM (dem.tif/dem.asc) or --dem is given, else "
        "online (PD0 logs and bags)",
    )
    p_run.add_argument(
        "--set",
        action="append",
        metavar="NAME=VALUE",
        help="change a filter or replay setting, repeatable, e.g. --set sigma_z_m=1 "
        f"--set vertical_sigma_m=0.1; names: {', '.join(tunable_types())} (units and meaning: "
        'docs/formats.md "Settings")',
    )
    p_run.add_argument(
        "--site-box",
        type=float,
        nargs=4,
        metavar=("E0", "N0", "E1", "N1"),
        help="spline extent in metres (default: dive.json, DEM extent, or 250 m around start)",
    )
    p_run.add_argument(
        "--dense",
        action="store_true",
        help="one dense filter over the site box (the paper's formulation) instead of the unbounded "
        "map (a window that follows the vehicle over tiles)",
    )
    p_run.add_argument(
        "--window-cp",
        type=int,
        default=DEFAULT_WINDOW_CP,
        help=f"unbounded map: control points along the window's side (default {DEFAULT_WINDOW_CP})",
    )
    p_run.add_argument(
        "--map",
        metavar="PRIOR_MAP",
        help="unbounded map: start from a map.zarr saved by an earlier dive at the same site (its lattice "
        "is used: a --cp-per-km other than its own is refused, as are a map in another CRS or one the "
        "track does not reach; the DEM fills what it lacks)",
    )
    p_run.add_argument(
        "--bias",
        choices=BIAS_CHOICES,
        default="auto",
        help="DEM init: how the navigation-to-map offset B is treated. auto (default): registration when "
        "the navigation drifts (dive.json navigation_drift_percent or --nav-drift above 0: a dead "
        "reckoning without USBL), else navigation (docs/decisions/42-bias-under-dead-reckoning.md); "
        "navigation: held at zero, the control points absorb the DEM's misregistration and the map cannot "
        "slide; filter: estimated jointly with the map (the paper's; it slides on rough terrain); "
        "registration: matched against the DEM at its own resolution "
        "(docs/decisions/09-navigation-held-bias.md, docs/decisions/10-dem-registration.md)",
    )
    p_run.add_argument(
        "--nav-drift",
        dest="nav_drift_percent",
        type=float,
        metavar="PCT",
        help="with --bias registration: the navigation's drift, %% of the distance run, so B's prior "
        "widens as a dead reckoning's error grows (default: dive.json navigation_drift_percent, else 0: "
        "a USBL-aided navigation whose error does not grow)",
    )
    p_run.add_argument(
        "--footprint-blend",
        dest="footprint_blend",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="tilt the camera toward the plane of each ping's own DVL beams where that predicts the ranges "
        "better than the map: closer to the ground under the camera (2 m), further from the 10 m survey "
        "scale. Default: off (the survey-scale plane sets the command), on with --no-survey-plane; "
        "--no-footprint-blend turns it off there too (docs/decisions/20-footprint-blend.md, "
        "docs/decisions/16-survey-scale-plane-update.md)",
    )
    p_run.add_argument(
        "--no-survey-plane",
        dest="survey_plane",
        action="store_false",
        help="command the spline map's normal (with a DEM its plane over the 10 m disc; with the "
        "footprint blend unless --no-footprint-blend) instead of the default survey-scale plane: with "
        "a DEM the DEM's own 10 m plane corrected by the DVL hits' heights above it, online the map's "
        "normal corrected by the hits' heights within 10 m "
        "(docs/decisions/16-survey-scale-plane-update.md)",
    )
    p_run.add_argument(
        "--no-relief-memory",
        dest="relief_memory",
        action="store_false",
        help="predict each ping's ranges (metrics.json prediction.spline) from the map's surface alone; "
        "by default the residual relief of the last beams near each hit is added "
        "(docs/decisions/13-survey-scale-choice.md 'Relief memory'). The map, the command and the "
        "filter are the same either way",
    )
    p_run.add_argument(
        "--as-recorded",
        action="store_true",
        help="replay a live recording (live --record) with the settings its step ran with and the DEM "
        "it started from (dive.json recorded_with) instead of the options here; --set still applies. "
        "The result's commands.csv then equals the recording's step_commands.csv (docs/live.md)",
    )
    p_run.set_defaults(func=commands.run)
    p_exp = _sub(
        sub,
        "export-map",
        "export a result's map as a GeoTIFF: elevation and one-sigma bands where the dive's beams or "
        "the DEM saw the ground, NODATA elsewhere",
        "seaspline export-map result1 --out map.tif --resolution-m 1\n"
        "  seaspline export-map result1 --out site.tif --box 0 0 250 250",
    )
    p_exp.add_argument("result", help="result folder of `seaspline run` (with map.zarr)")
    p_exp.add_argument("--out", required=True, metavar="FILE", help="GeoTIFF to write (.tif or .tiff)")
    p_exp.add_argument(
        "--resolution-m",
        type=float,
        default=None,
        help="cell size in metres (default: the map's spacing / 4)",
    )
    p_exp.add_argument(
        "--box",
        type=float,
        nargs=4,
        metavar=("EAST0", "NORTH0", "EAST1", "NORTH1"),
        help="only the cells inside this box, metres in the dive's frame (default: the cells with data)",
    )
    p_exp.set_defaults(func=commands.export_map)
    p_mcap = _sub(
        sub,
        "export",
        "export a result and its dive as MCAP for Foxglove and `ros2 bag play` (map mesh, pose, "
        "transforms, command arrows, DVL beams, plottable commands; ROS 2 PoseStamped, Vector3Stamped, "
        "marine_acoustic_msgs/Dvl; docs/ros.md)",
        "seaspline export mcap result1 --out dive1.mcap   (open in Foxglove with docs/foxglove-layout.json)",
    )
    p_mcap.add_argument("format", choices=["mcap"], help="file format")
    p_mcap.add_argument("result", help="result folder of `seaspline run` (with map.zarr)")
    p_mcap.add_argument("--dive", metavar="DIVE", help="the dive folder (default: the one run.json names)")
    p_mcap.add_argument("--out", required=True, metavar="FILE", help="MCAP file to write (.mcap)")
    p_mcap.set_defaults(func=commands.export)
    p_imp = _sub(
        sub,
        "import",
        "import a vendor log or a ROS bag as a dive folder (format: pd0 = Teledyne RDI PD0; rosbag = "
        "ROS 1 .bag, ROS 2 sqlite3 or MCAP bag, read without ROS; waterlinked = a Water Linked DVL's "
        "TCP JSON lines, json_v1 to v3.x, as captured or as live --record keeps them in raw/dvl.jsonl)",
        "seaspline import pd0 ../shared/data/pd0/winriver02_transect.PD0 --out river1\n"
        "  seaspline import rosbag ../shared/data/waterlinked/dvl.bag --out a50 --assume-heading-deg 0\n"
        "  seaspline import rosbag dive.mcap --out dive3 --dvl-topic /dvl/velocity_report "
        "--nav-topic /odometry/filtered --time-offset /dvl/velocity_report=-0.05\n"
        "  seaspline import waterlinked capture.jsonl --out a50-raw --assume-heading-deg 0  "
        "(no position_local in the stream: json_v1, or sim-vehicle's)",
    )
    p_imp.add_argument("format", choices=["pd0", "rosbag", "waterlinked"], help="log format")
    p_imp.add_argument(
        "file",
        help="the log file (rosbag: a .bag, a ROS 2 bag folder, a .db3 or .mcap; waterlinked: JSON lines)",
    )
    p_imp.add_argument("--out", required=True, metavar="DIVE", help="dive folder to write")
    p_imp.add_argument(
        "--overwrite",
        action="store_true",
        help="replace DIVE when it is an existing dive (refused without it; a live recording, with raw/ or "
        "live_commands.csv, is refused even with it)",
    )
    ros = p_imp.add_argument_group('rosbag options (docs/formats.md "ROS bags")')
    ros.add_argument(
        "--dvl-topic",
        help="DVL topic (default: by type, marine_acoustic_msgs/Dvl, else waterlinked_a50_ros_driver/DVL, "
        "else Water Linked JSON in std_msgs/String; of several of one type, the one with most messages)",
    )
    ros.add_argument(
        "--nav-topic",
        help="position and orientation topic (default: by type, nav_msgs/Odometry, else "
        "PoseWithCovarianceStamped, else PoseStamped; the one with most messages)",
    )
    ros.add_argument(
        "--imu-topic",
        help="attitude topic, sensor_msgs/Imu (default: the one with most messages); preferred over the "
        "navigation topic's orientation",
    )
    ros.add_argument(
        "--time-offset",
        action="append",
        metavar="TOPIC=SECONDS",
        help="add SECONDS to the times of TOPIC (repeatable), to align clocks",
    )
    ros.add_argument(
        "--assume-heading-deg",
        type=float,
        help="compass heading to use (pitch and roll 0) when the bag has no orientation, or the Water "
        "Linked stream no position_local (json_v1); without it such a log is refused",
    )
    p_imp.set_defaults(func=commands.import_log)
    p_batch = _sub(
        sub,
        "batch",
        "run dive archives and settings sweeps on Dask, tabulate their metrics, merge a site's maps "
        "(docs/batch.md)",
        "seaspline batch run archive/ --out sweep1 --set sigma_z_m=1,2,3 --workers 2\n"
        "  seaspline batch summary sweep1 --out sweep1.csv\n"
        "  seaspline batch merge-maps sweep1 --site soquel-4 --where sigma_z_m=2 --out soquel-4.zarr",
    )
    bsub = p_batch.add_subparsers(dest="batch_action", metavar="ACTION", required=True)
    p_brun = _sub(
        bsub,
        "run",
        "replay every dive under ARCHIVE (dive folders; PD0 logs and ROS bags, imported on the worker) "
        "with every combination of --set values, one Dask task each, skipping results already complete",
        "seaspline batch run archive/ --out sweep1 --set sigma_z_m=1,2,3 --set relief_sigma_m=0.05,0.1",
    )
    p_brun.add_argument("archive", help="folder of dives (searched recursively) or one dive")
    p_brun.add_argument("--out", required=True, metavar="RESULTS", help="batch output folder")
    p_brun.add_argument(
        "--set",
        dest="sweep",
        action="append",
        metavar="NAME=V1,V2,...",
        help="sweep a `seaspline run --set` setting over these values (repeatable: every combination runs)",
    )
    p_brun.add_argument(
        "--init",
        choices=["auto", *get_args(Init)],
        default="auto",
        help="initialisation of every task, as `seaspline run --init` (default auto: dem for each dive "
        "with a DEM, online for the others, PD0 logs and bags)",
    )
    p_brun.add_argument(
        "--cp-per-km",
        type=_cp_per_km,
        default="auto",
        help="knot density of every task, as `seaspline run --cp-per-km` (default auto: each dive "
        "chooses its own; give a number for maps you will merge with `batch merge-maps`, which "
        "needs one lattice)",
    )
    p_brun.add_argument(
        "--scheduler",
        metavar="ADDR",
        help="a running Dask scheduler, e.g. tcp://HOST:8786 (default: a LocalCluster of processes); "
        "workers read ARCHIVE and write RESULTS by path: a shared file system",
    )
    p_brun.add_argument(
        "--workers", type=int, metavar="N", help="LocalCluster worker processes (default: one per core)"
    )
    p_brun.set_defaults(func=commands.batch_run)
    p_bsum = _sub(
        bsub,
        "summary",
        "one table row per (dive, settings) with every metric, and an HTML page of sweep plots",
        "seaspline batch summary sweep1 --out sweep1.parquet",
    )
    p_bsum.add_argument("results", metavar="RESULTS", help="output folder of `batch run`")
    p_bsum.add_argument(
        "--out",
        required=True,
        metavar="TABLE",
        help="table to write: .csv or .parquet (the page: TABLE.html)",
    )
    p_bsum.set_defaults(func=commands.batch_summary)
    p_bmerge = _sub(
        bsub,
        "merge-maps",
        "fuse the maps of every result at a site (inverse-variance per control point) into one map store",
        "seaspline batch merge-maps sweep1 --site soquel-4 --where sigma_z_m=2 --out soquel-4.zarr",
    )
    p_bmerge.add_argument("results", metavar="RESULTS", help="output folder of `batch run`")
    p_bmerge.add_argument("--site", required=True, help="the dives' site (dive.json `site`)")
    p_bmerge.add_argument(
        "--where",
        action="append",
        metavar="NAME=VALUE",
        help="only results run with this setting (repeatable); each dive may enter the merge once",
    )
    p_bmerge.add_argument("--out", required=True, metavar="STORE", help="map store to write (.zarr)")
    p_bmerge.set_defaults(func=commands.batch_merge_maps)
    p_srv = _sub(
        sub,
        "survey",
        "closed-loop survey: heading loop, camera and image capture on a built-in site or any DEM",
        "seaspline survey --site soquel-4 --controller all --out survey1 --duration-s 600\n"
        "  seaspline survey --terrain my_bathymetry.tif --controller spline --out survey2\n"
        "  seaspline survey --site rocky-reef --camera 320x240 --hfov-deg 80 --out survey3",
    )
    p_srv.add_argument("--site", help=f"built-in site (default {DEFAULT_SITE}; not with --terrain)")
    p_srv.add_argument(
        "--terrain",
        metavar="FILE",
        help="any GDAL-readable DEM as the truth terrain instead of the site (route across its middle)",
    )
    p_srv.add_argument(
        "--controller",
        choices=[*get_args(Controller), "all"],
        default="all",
        help="heading command source: spline (the paper's method), dvl (DVL-local plane of "
        "low-passed beam ranges, the paper's fig. 2 baseline), dvl-world (DVL-local normal "
        "low-passed in the world frame), pilot; default all, side by side",
    )
    p_srv.add_argument("--out", required=True, metavar="DIR", help="output folder")
    p_srv.add_argument("--seed", type=int, default=1, help="random seed (default 1)")
    p_srv.add_argument(
        "--duration-s", type=float, default=600.0, help="survey length in seconds (default 600)"
    )
    p_srv.add_argument(
        "--kp", type=float, default=None, help="heading PD proportional gain, N m per deg (default 2.4)"
    )
    p_srv.add_argument(
        "--kd",
        type=float,
        default=None,
        help="heading PD derivative gain, N m per deg/s (default 12; with --kd 0 the dvl loop "
        "oscillates as in paper fig. 2)",
    )
    p_srv.add_argument(
        "--dvl-tau-s", type=float, default=5.0, help="DVL-local low-pass time constant, s (default 5)"
    )
    p_srv.add_argument(
        "--camera",
        type=_camera_px,
        default=(CameraConfig.width, CameraConfig.height),
        metavar="WxH",
        help=f"the simulated camera's image size in pixels (default {CameraConfig.width}x"
        f"{CameraConfig.height}); rendering it is most of a survey's time",
    )
    p_srv.add_argument(
        "--hfov-deg",
        type=float,
        default=CameraConfig.hfov_deg,
        help=f"the camera's horizontal field of view, deg (default {CameraConfig.hfov_deg:g})",
    )
    p_srv.add_argument(
        "--no-footprint-blend",
        dest="footprint_blend",
        action="store_false",
        help="tilt the spline controller's camera for the map's normal alone (by default it follows "
        "the DVL-local plane where that predicts the ranges better, as in `run`; "
        "docs/decisions/20-footprint-blend.md)",
    )
    p_srv.set_defaults(func=commands.survey)
    p_rep = _sub(
        sub,
        "report",
        "figures (PNG) and a self-contained report.html for result folders",
        "seaspline report result1 result2 --out report",
    )
    p_rep.add_argument("results", nargs="+", metavar="RESULT", help="result folders of the same dive")
    p_rep.add_argument("--out", metavar="DIR", help="where to write (default: the first result folder)")
    p_rep.set_defaults(func=commands.report)
    p_demo = _sub(
        sub,
        "demo",
        "simulate the default site, run both initialisations, write the report",
        "seaspline demo --site clam-field-south --out demo-out",
    )
    p_demo.add_argument("--site", default=DEFAULT_SITE, help=f"built-in site (default {DEFAULT_SITE})")
    p_demo.add_argument(
        "--out", default="seaspline-demo", metavar="DIR", help="output folder (default seaspline-demo)"
    )
    p_demo.set_defaults(func=commands.demo)
    p_live = _sub(
        sub,
        "live",
        "run on a vehicle: a Water Linked or RDI DVL in, ArduSub MAVLink out, through a safety gate "
        "(docs/live.md)",
        "seaspline live --dvl waterlinked:127.0.0.1 --mavlink udpin:0.0.0.0:14550 --command heading+tilt "
        "--record dive1\n  seaspline live --dvl pd0:serial:/dev/ttyUSB0:115200 --nav dvl --record dive2",
    )
    p_live.add_argument(
        "--dvl",
        required=True,
        help="waterlinked:HOST[:PORT] (default port 16171), pd0:tcp:HOST:PORT, pd0:serial:DEVICE:BAUD "
        "or pd0:file:PATH (a PD0 log replayed at its own pace)",
    )
    p_live.add_argument(
        "--nav",
        default="mavlink",
        help="position from the vehicle's MAVLink (default), the DVL's own dead reckoning (dvl), or "
        "USBL NMEA GGA fixes fused with the DVL velocity: usbl:udp:[HOST:]PORT or usbl:tcp:HOST:PORT",
    )
    p_live.add_argument(
        "--mavlink",
        default="udpin:0.0.0.0:14550",
        help="pymavlink connection string (default udpin:0.0.0.0:14550)",
    )
    p_live.add_argument(
        "--command",
        dest="command_mode",
        choices=get_args(CommandMode),
        default="off",
        help="what to send: off (default: advisory, compute and log only), heading, heading+tilt",
    )
    p_live.add_argument(
        "--record", metavar="DIR", help="record a dive folder as it goes (continued if it exists)"
    )
    p_live.add_argument("--cp-per-km", type=float, default=50.0, help="control points per km (default 50)")
    p_live.add_argument(
        "--duration-s",
        type=float,
        help="stop after this many seconds of wall time (default: until Ctrl-C; sim-vehicle's "
        "--duration-s is simulated time, so at --speed 4 a 600 s dive ends after 150 s)",
    )
    p_live.add_argument(
        "--enable-button",
        type=int,
        metavar="N",
        help="joystick button (0-15) that re-enables commanding after a pilot yaw override "
        "(SIGUSR1 does too: kill -USR1 PID)",
    )
    p_live.add_argument(
        "--dem",
        metavar="FILE",
        help="start the map from this a-priori DEM (any GDAL raster) instead of the online plane",
    )
    p_live.add_argument(
        "--dem-origin",
        default="auto",
        help="where the vehicle's local frame lies in the DEM: auto (default: the EKF origin from "
        "GPS_GLOBAL_ORIGIN when the DEM has a CRS, else the DEM is local), local, or E,N in the DEM's CRS",
    )
    p_live.add_argument(
        "--file-speed", type=float, default=1.0, help="pd0:file replays this many times faster (default 1)"
    )
    p_live.add_argument("--no-status", action="store_true", help="no status view (also when not a terminal)")
    p_live.add_argument(
        "--tilt-message",
        choices=get_args(TiltMessage),
        default="gimbal-manager",
        help="camera tilt as GIMBAL_MANAGER_SET_PITCHYAW (default) or MAV_CMD_DO_MOUNT_CONTROL",
    )
    p_live.add_argument(
        "--tilt-range",
        default="-90,30",
        metavar="MIN,MAX",
        help="the mount's pitch range, deg (negative down; MNT1_PITCH_MIN,MNT1_PITCH_MAX; default -90,30)",
    )
    p_live.add_argument(
        "--system-id", type=int, default=1, help="this endpoint's MAVLink system id (default 1)"
    )
    p_live.add_argument(
        "--dvl-offset",
        default="0,0,0",
        metavar="X,Y,Z",
        help="the DVL's lever arm from the point the navigation gives, m forward,starboard,down "
        "(default 0,0,0; recorded in dive.json so replays apply it)",
    )
    p_live.add_argument(
        "--dvl-rotation",
        type=float,
        metavar="DEG",
        help="the DVL's rotation about the vertical, deg clockwise from the bow (default: the DVL's "
        "own mounting_rotation_offset from get_config, else 0)",
    )
    p_live.add_argument(
        "--dvl-latency-s",
        type=float,
        default=0.0,
        metavar="S",
        help="a ping's delay from its time of validity to its arrival, for a DVL that reports neither "
        "a synced clock nor its transmission time (json_v1, PD0; measure it once; default 0). An A50 "
        "on v2+ needs none: docs/live.md 'Time alignment'",
    )
    p_live.add_argument(
        "--no-time-align",
        dest="time_align",
        action="store_false",
        help="place each ping with the latest pose at its arrival, not the pose at its time of validity",
    )
    p_live.add_argument(
        "--foxglove",
        nargs="?",
        type=int,
        const=8765,
        default=None,
        metavar="PORT",
        help="serve the map, pose, beams and command to Foxglove (WebSocket on 127.0.0.1:PORT, default "
        "8765; docs/live.md); a slow client drops messages, never delays a command",
    )
    p_live.add_argument(
        "--altitude-source",
        choices=get_args(AltitudeSource),
        default="off",
        help="send ArduSub a DISTANCE_SENSOR (facing down, for SURFTRAK with RNGFND1_TYPE=10) every ping: "
        "off (default: nothing), dvl (the DVL's raw altitude, as the BlueOS extension) or map (the map's "
        "vertical range ahead, corrected by the recent beams, never more than the beams' shortest vertical "
        "range; the DVL's altitude, "
        "counted, where the map has none). Turn the extension's own forwarding off (docs/live.md)",
    )
    p_live.add_argument(
        "--altitude",
        type=float,
        metavar="M",
        help="ALT_HOLD depth targets (SET_POSITION_TARGET_GLOBAL_INT) at M metres above the map ahead, "
        "never closer than --min-altitude-m to the ground the beams see",
    )
    p_live.add_argument(
        "--min-altitude-m",
        type=float,
        default=1.0,
        help="--altitude's floor above the highest ground the DVL beams see, m (default 1.0)",
    )
    p_live.add_argument(
        "--altitude-lookahead-s",
        type=float,
        default=None,
        metavar="S",
        help="read the map this far ahead along the velocity, s (default 0.94: ArduSub's 0.25 Hz "
        "rangefinder filter plus 0.3 s)",
    )
    p_live.add_argument(
        "--no-altitude-beam-relief",
        dest="altitude_beam_relief",
        action="store_false",
        help="read the map's range and surface as they are; by default they are corrected by the map's "
        "local error as the last 8 s of beams measured it (a map too deep or shifted is put back on the "
        "ground the beams see; docs/live.md)",
    )
    p_live.set_defaults(func=commands.live)
    p_simv = _sub(
        sub,
        "sim-vehicle",
        "a simulated ArduSub with a Water Linked DVL on loopback, flying `survey`'s closed loop with the "
        "heading `live` sends over MAVLink (the peer of `live`; docs/live.md)",
        "seaspline sim-vehicle --site soquel-4 --duration-s 600 --speed 4 --out simv1\n"
        "  (then, in another terminal: seaspline live --dvl waterlinked:127.0.0.1 --command heading+tilt "
        "--dem simv1/dem.tif --record dive1)",
    )
    p_simv.add_argument("--site", help=f"built-in site (default {DEFAULT_SITE}; not with --terrain)")
    p_simv.add_argument(
        "--terrain",
        metavar="FILE",
        help="any GDAL-readable DEM as the truth terrain instead of the site (with a CRS, the vehicle "
        "reports GPS_GLOBAL_ORIGIN at the DEM's centre)",
    )
    p_simv.add_argument("--seed", type=int, default=1, help="simulation seed (default 1)")
    p_simv.add_argument(
        "--duration-s", type=float, default=600.0, help="dive length, simulated s (default 600)"
    )
    p_simv.add_argument("--speed", type=float, default=1.0, help="times faster than real time (default 1)")
    p_simv.add_argument("--dvl-port", type=int, default=16171, help="Water Linked TCP port (default 16171)")
    p_simv.add_argument(
        "--mavlink",
        default="udpout:127.0.0.1:14550",
        help="where to send MAVLink (default udpout:127.0.0.1:14550)",
    )
    p_simv.add_argument(
        "--out",
        default="sim-vehicle-out",
        metavar="DIR",
        help="output folder: the site DEM (dem.tif, for live --dem) first; images, metrics, figures last",
    )
    p_simv.add_argument(
        "--serve-pd0",
        metavar="LOG",
        help="instead: serve this PD0 log over TCP at its own pace (--speed), as an RDI DVL or a "
        "serial-to-TCP server would, for live --dvl pd0:tcp:127.0.0.1:PORT --nav dvl",
    )
    p_simv.add_argument("--pd0-port", type=int, default=9002, help="PD0 TCP port (default 9002)")
    p_simv.add_argument(
        "--dvl-latency-s",
        type=float,
        default=0.3,
        metavar="S",
        help="send each DVL report this long after its time of validity, stamped so (default 0.3, as "
        "users measure an A50)",
    )
    p_simv.add_argument(
        "--dvl-offset",
        default="0,0,0",
        metavar="X,Y,Z",
        help="fly with the DVL this far from the vehicle's reference point, m forward,starboard,down "
        "(live needs the same --dvl-offset)",
    )
    p_simv.add_argument(
        "--dvl-rotation",
        type=float,
        default=0.0,
        metavar="DEG",
        help="fly with the DVL turned this far clockwise from the bow; reported as its "
        "mounting_rotation_offset, which live applies",
    )
    p_simv.add_argument(
        "--lock-loss",
        action="append",
        default=[],
        metavar="T:S",
        help="no beam has bottom lock for S s from simulated time T (the tether across the beams); "
        "repeat for more",
    )
    p_simv.add_argument(
        "--bubbles-per-min",
        type=float,
        default=0.0,
        metavar="N",
        help="bubble clouds under the DVL at random, N a minute (each 0.5-2 s, dropping beams at "
        "random; default 0)",
    )
    p_simv.add_argument(
        "--serve-dive",
        metavar="DIVE",
        help="instead: serve this simulated dive folder as recorded (open loop, A50 beams)",
    )
    p_simv.add_argument(
        "--vertical",
        choices=("off", *get_args(VerticalMode)),
        default="off",
        help="who flies the height: off (default: held at altitude over the 2 m-smoothed terrain), "
        "surftrak (ArduSub's SURFTRAK, mode 21, on --rangefinder) or althold (ALT_HOLD following "
        "SET_POSITION_TARGET_GLOBAL_INT depth targets)",
    )
    p_simv.add_argument(
        "--rangefinder",
        choices=get_args(RangefinderFeed),
        default="dvl",
        help="SURFTRAK's range: the DVL's raw altitude (dvl, default: the BlueOS extension) or the "
        "DISTANCE_SENSOR received over MAVLink (mavlink: from live --altitude-source)",
    )
    p_simv.set_defaults(func=commands.sim_vehicle)
    return parser


def _one_line_warnings(command: str) -> Callable[..., str]:
    """``warnings.formatwarning`` for the command line: seaspline's own warnings (a cut last
    row, a fallback taken) are for the user, one line each like the errors; other packages'
    keep their source line, which is for developers. (Formatting, not showing: a recording
    ``catch_warnings`` still records them.)"""
    default = warnings.formatwarning

    def fmt(
        message: Warning | str, category: type[Warning], filename: str, lineno: int, line: str | None = None
    ) -> str:
        if category.__module__.startswith("seaspline"):
            return f"seaspline {command}: warning: {message}\n"
        return default(message, category, filename, lineno, line)

    return fmt


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point; returns the process exit status (0 ok, 2 bad input, 130 interrupted)."""
    parser = build_parser()
    args = parser.parse_args(argv)
    func: Callable[..., int] | None = getattr(args, "func", None)
    if func is None:
        parser.print_help()
        return 0
    kwargs = {k: v for k, v in vars(args).items() if k not in ("func", "command", "batch_action")}
    try:
        # catch_warnings restores showwarning, not formatwarning: put it back by hand.
        default_format = warnings.formatwarning
        warnings.formatwarning = _one_line_warnings(args.command)
        try:
            return func(**kwargs)
        finally:
            warnings.formatwarning = default_format
    except (SeasplineError, OSError) as exc:
        # The project's own errors and file-system errors are the user's to fix; anything
        # else is a bug and keeps its traceback.
        print(f"seaspline {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"seaspline {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
