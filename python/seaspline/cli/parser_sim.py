"""The parser of the simulated dives and surveys on the built-in sites: ``sites``, ``simulate``,
``survey`` and ``demo``."""

from __future__ import annotations

from typing import get_args

from seaspline.choices import Controller, SimNavigation, SimRoute
from seaspline.cli import commands
from seaspline.cli.arguments import Subparsers, add_subcommand, parse_camera_px
from seaspline.closedloop.camera import CameraConfig
from seaspline.closedloop.control import PdGains
from seaspline.sim.sites import DEFAULT_DURATION_S, DEFAULT_SITE, DEM_VARIANTS, SITES


def add_sites(sub: Subparsers) -> None:
    """``seaspline sites``."""
    p = add_subcommand(sub, "sites", "list the built-in survey sites, one line each", "seaspline sites")
    p.set_defaults(func=commands.sites)


def add_simulate(sub: Subparsers) -> None:
    """``seaspline simulate``."""
    p = add_subcommand(
        sub,
        "simulate",
        "simulate a pilot-driven survey over real or procedural terrain",
        "seaspline simulate --site soquel-4 --out dive1 --seed 2 --duration-s 600",
    )
    src = p.add_mutually_exclusive_group()
    src.add_argument("--site", help=f"built-in site ({', '.join(SITES)})")
    src.add_argument("--terrain", metavar="FILE", help="any GDAL-readable DEM to use as the truth terrain")
    p.add_argument("--out", required=True, metavar="DIR", help="dive folder to write")
    p.add_argument(
        "--overwrite",
        action="store_true",
        help="replace DIR when it is an existing dive (refused without it; a live recording, with raw/ or "
        "live_commands.csv, is refused even with it)",
    )
    p.add_argument("--seed", type=int, default=1, help="random seed (default 1)")
    p.add_argument(
        "--duration-s",
        type=float,
        default=DEFAULT_DURATION_S,
        help=f"dive length in seconds (default {DEFAULT_DURATION_S:g})",
    )
    p.add_argument(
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
    p.add_argument(
        "--nav",
        choices=get_args(SimNavigation),
        default="usbl",
        help="the vehicle's navigation: usbl (default: USBL fixes fused with the DVL's velocity, metres "
        "of error that do not grow) or dvl (a DVL-aided dead reckoning without USBL from one start fix, "
        "drifting by --nav-drift %% of the distance run; dive.json says navigation dead_reckoned)",
    )
    p.add_argument(
        "--nav-drift",
        type=float,
        default=1.0,
        metavar="PCT",
        help="with --nav dvl: the dead reckoning's drift, %% of the distance run (default 1)",
    )
    p.add_argument(
        "--route",
        choices=get_args(SimRoute),
        default="site",
        help="site (default: the site's survey legs, out and back) or lawnmower (four lines and three "
        "tie lines across them, 12 crossings, sized to --duration-s)",
    )
    p.add_argument(
        "--multibeam",
        metavar="N_BEAMS[,SWATH_DEG]",
        help="add a multibeam echosounder beside the DVL: N_BEAMS rays spread evenly across track over "
        "SWATH_DEG (default 130), pinging with the samples, ray-cast exactly against the truth with its "
        "own noise (2 cm + 0.1%% of the range, 0.1 deg pointing); stored as the dive's sensor mb0 "
        "(docs/formats.md 'Sensor store'). The DVL dive is the same with or without it. "
        "Example: --multibeam 256,130",
    )
    p.set_defaults(func=commands.simulate)


def add_survey(sub: Subparsers) -> None:
    """``seaspline survey``."""
    p = add_subcommand(
        sub,
        "survey",
        "closed-loop survey: heading loop, camera and image capture on a built-in site or any DEM",
        "seaspline survey --site soquel-4 --controller all --out survey1 --duration-s 600\n"
        "  seaspline survey --terrain my_bathymetry.tif --controller spline --out survey2\n"
        "  seaspline survey --site rocky-reef --camera 320x240 --hfov-deg 80 --out survey3",
    )
    p.add_argument("--site", help=f"built-in site (default {DEFAULT_SITE}; not with --terrain)")
    p.add_argument(
        "--terrain",
        metavar="FILE",
        help="any GDAL-readable DEM as the truth terrain instead of the site (route across its middle)",
    )
    p.add_argument(
        "--controller",
        choices=[*get_args(Controller), "all"],
        default="all",
        help="heading command source: spline (the paper's method), dvl (DVL-local plane of "
        "low-passed beam ranges, the paper's fig. 2 baseline), dvl-world (DVL-local normal "
        "low-passed in the world frame), pilot; default all, side by side",
    )
    p.add_argument("--out", required=True, metavar="DIR", help="output folder")
    p.add_argument("--seed", type=int, default=1, help="random seed (default 1)")
    p.add_argument("--duration-s", type=float, default=600.0, help="survey length in seconds (default 600)")
    p.add_argument(
        "--kp",
        type=float,
        default=None,
        help=f"heading PD proportional gain, N m per deg (default {PdGains.kp_nm_per_deg:g})",
    )
    p.add_argument(
        "--kd",
        type=float,
        default=None,
        help=f"heading PD derivative gain, N m per deg/s (default {PdGains.kd_nm_per_deg_s:g}; with --kd 0 "
        "the dvl loop oscillates as in paper fig. 2)",
    )
    p.add_argument(
        "--dvl-tau-s", type=float, default=5.0, help="DVL-local low-pass time constant, s (default 5)"
    )
    p.add_argument(
        "--camera",
        type=parse_camera_px,
        default=(CameraConfig.width, CameraConfig.height),
        metavar="WxH",
        help=f"the simulated camera's image size in pixels (default {CameraConfig.width}x"
        f"{CameraConfig.height}); rendering it is most of a survey's time",
    )
    p.add_argument(
        "--hfov-deg",
        type=float,
        default=CameraConfig.hfov_deg,
        help=f"the camera's horizontal field of view, deg (default {CameraConfig.hfov_deg:g})",
    )
    p.add_argument(
        "--no-footprint-blend",
        dest="footprint_blend",
        action="store_false",
        help="tilt the spline controller's camera for the map's normal alone (by default it follows "
        "the DVL-local plane where that predicts the ranges better, as in `run`; "
        "docs/decisions/20-footprint-blend.md)",
    )
    p.add_argument(
        "--multibeam",
        metavar="N_BEAMS[,SWATH_DEG]",
        help="fly a multibeam echosounder beside the DVL, as `simulate --multibeam` does: N_BEAMS rays "
        "across track over SWATH_DEG (default 130), one ping per step, ray-cast against the truth with "
        "its own noise; the spline controller fuses its rays into the DVL's map and metrics.json counts "
        "them under sensors (the other controllers steer by the DVL alone). Example: --multibeam 256",
    )
    p.set_defaults(func=commands.survey)


def add_demo(sub: Subparsers) -> None:
    """``seaspline demo``."""
    p = add_subcommand(
        sub,
        "demo",
        "simulate the default site, run both initialisations, write the report",
        "seaspline demo --site clam-field-south --out demo-out",
    )
    p.add_argument("--site", default=DEFAULT_SITE, help=f"built-in site (default {DEFAULT_SITE})")
    p.add_argument(
        "--out", default="seaspline-demo", metavar="DIR", help="output folder (default seaspline-demo)"
    )
    p.add_argument(
        "--duration-s",
        type=float,
        default=DEFAULT_DURATION_S,
        help=f"the simulated survey's length in seconds (default {DEFAULT_DURATION_S:g}: 30 minutes, "
        "about a minute to run on 2 cores; 300 gives a quick look in a fifth of that)",
    )
    p.set_defaults(func=commands.demo)
