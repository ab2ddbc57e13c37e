"""The ``seaspline`` command line.

Every command has ``--help`` with an example; bad input prints one line on stderr and exits
with status 2, never a traceback.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence

from seaspline import __version__
from seaspline._core import SeasplineError
from seaspline.sites import DEFAULT_SITE, SITES

EPILOG = """\
examples:
  seaspline sites                 list the built-in survey sites
  python -m seaspline.bench surface   spline-surface benchmarks against scipy and geomdl

The Kalman filter, simulator and replay pipeline (seaspline demo/simulate/run/report) are
being built; see the README for status.
"""


def _cmd_sites(args: argparse.Namespace) -> int:
    width = max(len(n) for n in SITES)
    for site in SITES.values():
        mark = " (default)" if site.name == DEFAULT_SITE else ""
        print(f"{site.name:<{width}}  {site.summary}{mark}")
    return 0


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
    p_sites = sub.add_parser(
        "sites",
        help="list the built-in survey sites",
        description="List the built-in survey sites, one line each.",
        epilog="example:\n  seaspline sites",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p_sites.set_defaults(func=_cmd_sites)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point; returns the process exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    func: Callable[[argparse.Namespace], int] | None = getattr(args, "func", None)
    if func is None:
        parser.print_help()
        return 0
    try:
        return func(args)
    except (SeasplineError, OSError, ValueError) as exc:
        print(f"seaspline {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"seaspline {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
