"""The ``seaspline`` argument parser: every subcommand with ``--help`` and an example. The
commands themselves are the typed functions of :mod:`seaspline.cli.commands`; each subcommand's
arguments are added by one function of :mod:`seaspline.cli.parser_sim` (``sites``,
``simulate``, ``survey``, ``demo``), :mod:`~seaspline.cli.parser_replay` (``run``, ``report``,
``batch``), :mod:`~seaspline.cli.parser_io` (``export-map``, ``export``, ``import``) and
:mod:`~seaspline.cli.parser_live` (``live``, ``sim-vehicle``)."""

from __future__ import annotations

import argparse
import sys
import warnings
from collections.abc import Callable, Sequence

from seaspline import __version__
from seaspline.blas_threads import limit_blas_threads
from seaspline.cli.parser_io import add_export, add_export_map, add_import
from seaspline.cli.parser_live import add_live, add_sim_vehicle
from seaspline.cli.parser_replay import add_batch, add_report, add_run
from seaspline.cli.parser_sim import add_demo, add_simulate, add_sites, add_survey
from seaspline.errors import SeasplineError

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
    # In this order: `seaspline --help` lists the subcommands as they are added.
    add_sites(sub)
    add_simulate(sub)
    add_run(sub)
    add_export_map(sub)
    add_export(sub)
    add_import(sub)
    add_batch(sub)
    add_survey(sub)
    add_report(sub)
    add_demo(sub)
    add_live(sub)
    add_sim_vehicle(sub)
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
        limit_blas_threads()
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
