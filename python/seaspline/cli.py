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
  seaspline sites                                  list the built-in survey sites
  seaspline simulate --site soquel-4 --out dive1   simulate a 30-minute survey
  python -m seaspline.bench surface                benchmarks against scipy and geomdl
"""


def _cmd_sites(args: argparse.Namespace) -> int:
    width = max(len(n) for n in SITES)
    for site in SITES.values():
        mark = " (default)" if site.name == DEFAULT_SITE else ""
        print(f"{site.name:<{width}}  {site.summary}{mark}")
    return 0


def _cmd_simulate(args: argparse.Namespace) -> int:
    from seaspline.progress import stage_progress
    from seaspline.sim import SimConfig, simulate_dive

    if args.site is None and args.terrain is None:
        raise ValueError("give --site NAME or --terrain FILE")
    site = args.site or DEFAULT_SITE
    if args.site is not None:
        from seaspline.sites import get_site

        get_site(args.site)
    if not args.duration_s > 0:
        raise ValueError(f"--duration-s must be positive, got {args.duration_s}")
    cfg = SimConfig(site=site, seed=args.seed, duration_s=args.duration_s)
    with stage_progress("simulating") as report:
        out = simulate_dive(cfg, args.out, terrain_file=args.terrain, progress=report)
    print(f"dive written to {out}")
    return 0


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
    p_sites.set_defaults(func=_cmd_sites)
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
    p_sim.add_argument("--seed", type=int, default=1, help="random seed (default 1)")
    p_sim.add_argument(
        "--duration-s", type=float, default=1800.0, help="dive length in seconds (default 1800)"
    )
    p_sim.set_defaults(func=_cmd_simulate)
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
