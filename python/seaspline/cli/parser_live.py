"""The parser of the vehicle and its simulated peer: ``live`` and ``sim-vehicle``."""

from __future__ import annotations

import argparse
from typing import get_args

from seaspline.choices import AltitudeSource, CommandMode, RangefinderFeed, TiltMessage, VerticalMode
from seaspline.cli import commands
from seaspline.cli.arguments import Subparsers, add_subcommand
from seaspline.io.waterlinked import DEFAULT_PORT as WATERLINKED_PORT
from seaspline.live.sim_waterlinked import DVL_LATENCY_S
from seaspline.replay.config import RunConfig
from seaspline.sim.sites import DEFAULT_SITE


def add_live(sub: Subparsers) -> None:
    """``seaspline live``."""
    p = add_subcommand(
        sub,
        "live",
        "run on a vehicle: a Water Linked or RDI DVL in, ArduSub MAVLink out, through a safety gate "
        "(docs/live.md)",
        "seaspline live --dvl waterlinked:127.0.0.1 --mavlink udpin:0.0.0.0:14550 --command heading+tilt "
        "--record dive1\n  seaspline live --dvl pd0:serial:/dev/ttyUSB0:115200 --nav dvl --record dive2",
    )
    _add_live_io(p)
    _add_live_session(p)
    _add_live_mounting(p)
    p.add_argument(
        "--foxglove",
        nargs="?",
        type=int,
        const=8765,
        default=None,
        metavar="PORT",
        help="serve the map, pose, beams and command to Foxglove (WebSocket on 127.0.0.1:PORT, default "
        "8765; docs/live.md); a slow client drops messages, never delays a command",
    )
    _add_live_altitude(p)
    p.set_defaults(func=commands.live)


def _add_live_io(p: argparse.ArgumentParser) -> None:
    """``live``'s DVL, navigation and MAVLink, what it sends and where it records."""
    p.add_argument(
        "--dvl",
        required=True,
        help=f"waterlinked:HOST[:PORT] (default port {WATERLINKED_PORT}), pd0:tcp:HOST:PORT, "
        "pd0:serial:DEVICE:BAUD or pd0:file:PATH (a PD0 log replayed at its own pace)",
    )
    p.add_argument(
        "--nav",
        default="mavlink",
        help="position from the vehicle's MAVLink (default), the DVL's own dead reckoning (dvl), or "
        "USBL NMEA GGA fixes fused with the DVL velocity: usbl:udp:[HOST:]PORT or usbl:tcp:HOST:PORT",
    )
    p.add_argument(
        "--mavlink",
        default="udpin:0.0.0.0:14550",
        help="pymavlink connection string (default udpin:0.0.0.0:14550)",
    )
    p.add_argument(
        "--command",
        dest="command_mode",
        choices=get_args(CommandMode),
        default="off",
        help="what to send: off (default: advisory, compute and log only), heading, heading+tilt",
    )
    p.add_argument("--record", metavar="DIR", help="record a dive folder as it goes (continued if it exists)")


def _add_live_session(p: argparse.ArgumentParser) -> None:
    """``live``'s map, its run and its input's pace."""
    p.add_argument(
        "--cp-per-km",
        type=float,
        default=RunConfig.cp_per_km,
        help=f"control points per km (default {RunConfig.cp_per_km:g})",
    )
    p.add_argument(
        "--duration-s",
        type=float,
        help="stop after this many seconds of wall time (default: until Ctrl-C; sim-vehicle's "
        "--duration-s is simulated time, so at --speed 4 a 600 s dive ends after 150 s)",
    )
    p.add_argument(
        "--enable-button",
        type=int,
        metavar="N",
        help="joystick button (0-15) that re-enables commanding after a pilot yaw override "
        "(SIGUSR1 does too: kill -USR1 PID)",
    )
    p.add_argument(
        "--dem",
        metavar="FILE",
        help="start the map from this a-priori DEM (any GDAL raster) instead of the online plane",
    )
    p.add_argument(
        "--dem-origin",
        default="auto",
        help="where the vehicle's local frame lies in the DEM: auto (default: the EKF origin from "
        "GPS_GLOBAL_ORIGIN when the DEM has a CRS, else the DEM is local), local, or E,N in the DEM's CRS",
    )
    p.add_argument(
        "--file-speed", type=float, default=1.0, help="pd0:file replays this many times faster (default 1)"
    )
    p.add_argument("--no-status", action="store_true", help="no status view (also when not a terminal)")


def _add_live_mounting(p: argparse.ArgumentParser) -> None:
    """``live``'s camera mount, MAVLink id, and the DVL's lever arm, rotation and clock."""
    p.add_argument(
        "--tilt-message",
        choices=get_args(TiltMessage),
        default="gimbal-manager",
        help="camera tilt as GIMBAL_MANAGER_SET_PITCHYAW (default) or MAV_CMD_DO_MOUNT_CONTROL",
    )
    p.add_argument(
        "--tilt-range",
        default="-90,30",
        metavar="MIN,MAX",
        help="the mount's pitch range, deg (negative down; MNT1_PITCH_MIN,MNT1_PITCH_MAX; default -90,30)",
    )
    p.add_argument("--system-id", type=int, default=1, help="this endpoint's MAVLink system id (default 1)")
    p.add_argument(
        "--dvl-offset",
        default="0,0,0",
        metavar="X,Y,Z",
        help="the DVL's lever arm from the point the navigation gives, m forward,starboard,down "
        "(default 0,0,0; recorded in dive.json so replays apply it)",
    )
    p.add_argument(
        "--dvl-rotation",
        type=float,
        metavar="DEG",
        help="the DVL's rotation about the vertical, deg clockwise from the bow (default: the DVL's "
        "own mounting_rotation_offset from get_config, else 0)",
    )
    p.add_argument(
        "--dvl-latency-s",
        type=float,
        default=0.0,
        metavar="S",
        help="a ping's delay from its time of validity to its arrival, for a DVL that reports neither "
        "a synced clock nor its transmission time (json_v1, PD0; measure it once; default 0). An A50 "
        "on v2+ needs none: docs/live.md 'Time alignment'",
    )
    p.add_argument(
        "--no-time-align",
        dest="time_align",
        action="store_false",
        help="place each ping with the latest pose at its arrival, not the pose at its time of validity",
    )


def _add_live_altitude(p: argparse.ArgumentParser) -> None:
    """``live``'s terrain following: DISTANCE_SENSOR and depth targets."""
    p.add_argument(
        "--altitude-source",
        choices=get_args(AltitudeSource),
        default="off",
        help="send ArduSub a DISTANCE_SENSOR (facing down, for SURFTRAK with RNGFND1_TYPE=10) every ping: "
        "off (default: nothing), dvl (the DVL's raw altitude, as the BlueOS extension) or map (the map's "
        "vertical range ahead, corrected by the recent beams, never more than the beams' shortest vertical "
        "range; the DVL's altitude, "
        "counted, where the map has none). Turn the extension's own forwarding off (docs/live.md)",
    )
    p.add_argument(
        "--altitude",
        type=float,
        metavar="M",
        help="ALT_HOLD depth targets (SET_POSITION_TARGET_GLOBAL_INT) at M metres above the map ahead, "
        "never closer than --min-altitude-m to the ground the beams see",
    )
    p.add_argument(
        "--min-altitude-m",
        type=float,
        default=1.0,
        help="--altitude's floor above the highest ground the DVL beams see, m (default 1.0)",
    )
    p.add_argument(
        "--altitude-lookahead-s",
        type=float,
        default=None,
        metavar="S",
        help="read the map this far ahead along the velocity, s (default 0.94: ArduSub's 0.25 Hz "
        "rangefinder filter plus 0.3 s)",
    )
    p.add_argument(
        "--no-altitude-beam-relief",
        dest="altitude_beam_relief",
        action="store_false",
        help="read the map's range and surface as they are; by default they are corrected by the map's "
        "local error as the last 8 s of beams measured it (a map too deep or shifted is put back on the "
        "ground the beams see; docs/live.md)",
    )


def add_sim_vehicle(sub: Subparsers) -> None:
    """``seaspline sim-vehicle``."""
    p = add_subcommand(
        sub,
        "sim-vehicle",
        "a simulated ArduSub with a Water Linked DVL on loopback, flying `survey`'s closed loop with the "
        "heading `live` sends over MAVLink (the peer of `live`; docs/live.md)",
        "seaspline sim-vehicle --site soquel-4 --duration-s 600 --speed 4 --out simv1\n"
        "  (then, in another terminal: seaspline live --dvl waterlinked:127.0.0.1 --command heading+tilt "
        "--dem simv1/dem.tif --record dive1)",
    )
    _add_sim_vehicle_flight(p)
    p.add_argument(
        "--serve-pd0",
        metavar="LOG",
        help="instead: serve this PD0 log over TCP at its own pace (--speed), as an RDI DVL or a "
        "serial-to-TCP server would, for live --dvl pd0:tcp:127.0.0.1:PORT --nav dvl",
    )
    p.add_argument("--pd0-port", type=int, default=9002, help="PD0 TCP port (default 9002)")
    _add_sim_vehicle_dvl(p)
    p.add_argument(
        "--serve-dive",
        metavar="DIVE",
        help="instead: serve this simulated dive folder as recorded (open loop, A50 beams)",
    )
    _add_sim_vehicle_vertical(p)
    p.set_defaults(func=commands.sim_vehicle)


def _add_sim_vehicle_flight(p: argparse.ArgumentParser) -> None:
    """``sim-vehicle``'s site, dive, pace, ports and output folder."""
    p.add_argument("--site", help=f"built-in site (default {DEFAULT_SITE}; not with --terrain)")
    p.add_argument(
        "--terrain",
        metavar="FILE",
        help="any GDAL-readable DEM as the truth terrain instead of the site (with a CRS, the vehicle "
        "reports GPS_GLOBAL_ORIGIN at the DEM's centre)",
    )
    p.add_argument("--seed", type=int, default=1, help="simulation seed (default 1)")
    p.add_argument("--duration-s", type=float, default=600.0, help="dive length, simulated s (default 600)")
    p.add_argument("--speed", type=float, default=1.0, help="times faster than real time (default 1)")
    p.add_argument(
        "--dvl-port",
        type=int,
        default=WATERLINKED_PORT,
        help=f"Water Linked TCP port (default {WATERLINKED_PORT})",
    )
    p.add_argument(
        "--mavlink",
        default="udpout:127.0.0.1:14550",
        help="where to send MAVLink (default udpout:127.0.0.1:14550)",
    )
    p.add_argument(
        "--out",
        default="sim-vehicle-out",
        metavar="DIR",
        help="output folder: the site DEM (dem.tif, for live --dem) first; images, metrics, figures last",
    )


def _add_sim_vehicle_dvl(p: argparse.ArgumentParser) -> None:
    """``sim-vehicle``'s DVL: its clock, its mounting, and lost bottom lock."""
    p.add_argument(
        "--dvl-latency-s",
        type=float,
        default=DVL_LATENCY_S,
        metavar="S",
        help="send each DVL report this long after its time of validity, stamped so (default "
        f"{DVL_LATENCY_S:g}, as users measure an A50)",
    )
    p.add_argument(
        "--dvl-offset",
        default="0,0,0",
        metavar="X,Y,Z",
        help="fly with the DVL this far from the vehicle's reference point, m forward,starboard,down "
        "(live needs the same --dvl-offset)",
    )
    p.add_argument(
        "--dvl-rotation",
        type=float,
        default=0.0,
        metavar="DEG",
        help="fly with the DVL turned this far clockwise from the bow; reported as its "
        "mounting_rotation_offset, which live applies",
    )
    p.add_argument(
        "--lock-loss",
        action="append",
        default=[],
        metavar="T:S",
        help="no beam has bottom lock for S s from simulated time T (the tether across the beams); "
        "repeat for more",
    )
    p.add_argument(
        "--bubbles-per-min",
        type=float,
        default=0.0,
        metavar="N",
        help="bubble clouds under the DVL at random, N a minute (each 0.5-2 s, dropping beams at "
        "random; default 0)",
    )


def _add_sim_vehicle_vertical(p: argparse.ArgumentParser) -> None:
    """``sim-vehicle``'s height: who flies it and SURFTRAK's range."""
    p.add_argument(
        "--vertical",
        choices=("off", *get_args(VerticalMode)),
        default="off",
        help="who flies the height: off (default: held at altitude over the 2 m-smoothed terrain), "
        "surftrak (ArduSub's SURFTRAK, mode 21, on --rangefinder) or althold (ALT_HOLD following "
        "SET_POSITION_TARGET_GLOBAL_INT depth targets)",
    )
    p.add_argument(
        "--rangefinder",
        choices=get_args(RangefinderFeed),
        default="dvl",
        help="SURFTRAK's range: the DVL's raw altitude (dvl, default: the BlueOS extension) or the "
        "DISTANCE_SENSOR received over MAVLink (mavlink: from live --altitude-source)",
    )
