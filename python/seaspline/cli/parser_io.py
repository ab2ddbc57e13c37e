"""The parser of the file formats in and out: ``export-map``, ``export`` and ``import``."""

from __future__ import annotations

from seaspline.cli import commands
from seaspline.cli.arguments import Subparsers, add_subcommand


def add_export_map(sub: Subparsers) -> None:
    """``seaspline export-map``."""
    p = add_subcommand(
        sub,
        "export-map",
        "export a result's map as a GeoTIFF: elevation and one-sigma bands where the dive's beams or "
        "the DEM saw the ground, NODATA elsewhere",
        "seaspline export-map result1 --out map.tif --resolution-m 1\n"
        "  seaspline export-map result1 --out site.tif --box 0 0 250 250",
    )
    p.add_argument("result", help="result folder of `seaspline run` (with map.zarr)")
    p.add_argument("--out", required=True, metavar="FILE", help="GeoTIFF to write (.tif or .tiff)")
    p.add_argument(
        "--resolution-m",
        type=float,
        default=None,
        help="cell size in metres (default: the map's spacing / 4)",
    )
    p.add_argument(
        "--box",
        type=float,
        nargs=4,
        metavar=("EAST0", "NORTH0", "EAST1", "NORTH1"),
        help="only the cells inside this box, metres in the dive's frame (default: the cells with data)",
    )
    p.set_defaults(func=commands.export_map)


def add_export(sub: Subparsers) -> None:
    """``seaspline export``."""
    p = add_subcommand(
        sub,
        "export",
        "export a result and its dive as MCAP for Foxglove and `ros2 bag play` (map mesh, pose, "
        "transforms, command arrows, DVL beams, plottable commands; ROS 2 PoseStamped, Vector3Stamped, "
        "marine_acoustic_msgs/Dvl; docs/ros.md)",
        "seaspline export mcap result1 --out dive1.mcap   (open in Foxglove with docs/foxglove-layout.json)",
    )
    p.add_argument("format", choices=["mcap"], help="file format")
    p.add_argument("result", help="result folder of `seaspline run` (with map.zarr)")
    p.add_argument("--dive", metavar="DIVE", help="the dive folder (default: the one run.json names)")
    p.add_argument("--out", required=True, metavar="FILE", help="MCAP file to write (.mcap)")
    p.set_defaults(func=commands.export)


def add_import(sub: Subparsers) -> None:
    """``seaspline import``."""
    p = add_subcommand(
        sub,
        "import",
        "import a vendor log or a ROS bag as a dive folder (format: pd0 = Teledyne RDI PD0; rosbag = "
        "ROS 1 .bag, ROS 2 sqlite3 or MCAP bag, read without ROS; waterlinked = a Water Linked DVL's "
        "TCP JSON lines, json_v1 to v3.x, as captured or as live --record keeps them in raw/dvl.jsonl; "
        "multibeam = a multibeam echosounder's log, XTF with R2Sonic BTH0 bathymetry, GSF or Kongsberg "
        ".all (XYZ 88; needs `pip install --no-deps themachinethatgoesping==0.35.1 tqdm`), its pings "
        "written as ray sets in the dive's sensor store and the vessel's pose at each ping in samples.csv)",
        "seaspline import pd0 ../shared/data/pd0/winriver02_transect.PD0 --out river1\n"
        "  seaspline import rosbag ../shared/data/waterlinked/dvl.bag --out a50 --assume-heading-deg 0\n"
        "  seaspline import rosbag dive.mcap --out dive3 --dvl-topic /dvl/velocity_report "
        "--nav-topic /odometry/filtered --time-offset /dvl/velocity_report=-0.05\n"
        "  seaspline import waterlinked capture.jsonl --out a50-raw --assume-heading-deg 0  "
        "(no position_local in the stream: json_v1, or sim-vehicle's)\n"
        "  seaspline import multibeam ../shared/data/multibeam/r2sonic2026_sfbay_0009.xtf --out sfbay "
        "--max-pings 200\n"
        "  seaspline import multibeam tests/data/kongsberg/0077_20221109_123655_Belgica.all --out belgica",
    )
    p.add_argument("format", choices=["pd0", "rosbag", "waterlinked", "multibeam"], help="log format")
    p.add_argument(
        "file",
        help="the log file (rosbag: a .bag, a ROS 2 bag folder, a .db3 or .mcap; waterlinked: JSON lines)",
    )
    p.add_argument("--out", required=True, metavar="DIVE", help="dive folder to write")
    p.add_argument(
        "--overwrite",
        action="store_true",
        help="replace DIVE when it is an existing dive (refused without it; a live recording, with raw/ or "
        "live_commands.csv, is refused even with it)",
    )
    ros = p.add_argument_group('rosbag options (docs/formats.md "ROS bags")')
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
    mb = p.add_argument_group(
        'multibeam options (docs/formats.md "Sensor store"; the format is read from the file: XTF or GSF)'
    )
    mb.add_argument(
        "--max-pings",
        type=int,
        metavar="N",
        help="import the first N bathymetry pings only (a quick look at a long log)",
    )
    mb.add_argument(
        "--sound-speed",
        type=float,
        metavar="M_S",
        help="XTF: the sound speed (m/s) that turns two-way times into ranges, instead of the one each "
        "ping records (R2Sonic's, at the transducer); refused for GSF, whose soundings are the file's own",
    )
    p.set_defaults(func=commands.import_log)
