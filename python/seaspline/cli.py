"""The ``seaspline`` command line.

Every command has ``--help`` with an example; bad input prints one line on stderr and exits
with status 2, never a traceback.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence
from typing import cast

from seaspline import __version__
from seaspline._core import SeasplineError
from seaspline.sites import DEFAULT_SITE, SITES

EPILOG = """\
examples:
  seaspline demo                                   simulate, run both initialisations, report
  seaspline sites                                  list the built-in survey sites
  seaspline simulate --site soquel-4 --out dive1   simulate a 30-minute survey
  seaspline run dive1 --out result1                replay a dive causally
  seaspline report result1                         figures and report.html
  seaspline import pd0 LOG.PD0 --out dive2         import a Teledyne RDI PD0 log
  seaspline survey --site soquel-4 --out survey1   closed loop: spline vs DVL-local vs pilot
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


def _cmd_run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from seaspline.dive import read_dive
    from seaspline.pipeline import RunConfig, run_dive, with_settings
    from seaspline.progress import stage_progress
    from seaspline.results import write_result

    dive = read_dive(args.dive)
    box = tuple(args.site_box) if args.site_box else None
    cfg = with_settings(
        RunConfig(
            init=args.init, cp_per_km=args.cp_per_km or _site_cp_per_km(dive.meta.site), site_box_m=box
        ),
        args.set or [],
    )
    if not cfg.cp_per_km > 0:
        raise ValueError(f"--cp-per-km must be positive, got {cfg.cp_per_km}")
    if box is not None and not (box[2] > box[0] and box[3] > box[1]):
        raise ValueError(f"--site-box must be E0 N0 E1 N1 with E1 > E0 and N1 > N0, got {args.site_box}")
    with stage_progress(f"replaying {dive.path.name}") as report:
        result = run_dive(dive, cfg, dem_path=Path(args.dem) if args.dem else None, progress=report)
    metrics = write_result(Path(args.out), dive, result)
    sm = metrics["smoothness"]
    print(
        f"{args.out}: {metrics['filter']['commands_valid']}/{metrics['samples']} valid commands; "
        f"p95 heading change in 5 s: spline {sm['spline']['p95_change_5s_deg']:.1f} deg, "
        f"DVL-local {sm['dvl']['p95_change_5s_deg']:.1f} deg"
    )
    return 0


def _site_cp_per_km(site: str) -> float:
    return SITES[site].cp_per_km if site in SITES else 50.0


def _cmd_report(args: argparse.Namespace) -> int:
    from pathlib import Path

    from seaspline.report import write_report

    path = write_report([Path(p) for p in args.results], Path(args.out) if args.out else None)
    print(f"report written to {path}")
    return 0


def _cmd_import(args: argparse.Namespace) -> int:
    from seaspline.pd0 import import_pd0

    summary = import_pd0(args.file, args.out)
    for line in summary.lines():
        print(line)
    print(f"dive written to {args.out}")
    return 0


def _cmd_survey(args: argparse.Namespace) -> int:
    from pathlib import Path

    import numpy as np
    from rich.console import Console
    from rich.table import Table
    from scipy.ndimage import gaussian_filter

    from seaspline._core import SplineSurface
    from seaspline.camera import CameraConfig
    from seaspline.control import PdGains
    from seaspline.progress import stage_progress
    from seaspline.sim.survey import SITE_LAYOUT
    from seaspline.sim.terrain import apriori_blur_m, procedural_terrain
    from seaspline.sites import get_site
    from seaspline.survey import SurveyConfig, run_survey
    from seaspline.survey_controllers import CONTROLLERS, Controller
    from seaspline.survey_report import METRIC_KEYS, write_comparison, write_controller

    site = get_site(args.site)
    if not args.duration_s > 0:
        raise ValueError(f"--duration-s must be positive, got {args.duration_s}")
    extent, waypoints = SITE_LAYOUT[site.name]
    rng = np.random.default_rng(args.seed)
    terrain = procedural_terrain(site.name, extent, 0.25, rng)
    # The a-priori map: the large-scale terrain blurred (as the simulator's DEM), fitted.
    blur_m = apriori_blur_m(site.name, site.dem_resolution_m)
    low = gaussian_filter(terrain.smooth_m, blur_m / 0.25)[::8, ::8]
    prior = SplineSurface.fit_dem(terrain.east_m[::8], terrain.north_m[::8], low, site.cp_per_km)
    controllers = list(CONTROLLERS) if args.controller == "all" else [args.controller]
    default_gains = PdGains()
    gains = PdGains(
        args.kp if args.kp is not None else default_gains.kp_nm_per_deg,
        args.kd if args.kd is not None else default_gains.kd_nm_per_deg_s,
    )
    if not (gains.kp_nm_per_deg > 0 and gains.kd_nm_per_deg_s >= 0 and args.dvl_tau_s > 0):
        raise ValueError(f"need --kp > 0, --kd >= 0 and --dvl-tau-s > 0, got {gains} and {args.dvl_tau_s}")
    out = Path(args.out)
    metrics = {}
    for c in controllers:
        cfg = SurveyConfig(
            controller=cast(Controller, c),
            seed=args.seed,
            duration_s=args.duration_s,
            dvl_tau_s=args.dvl_tau_s,
            gains=gains,
        )
        with stage_progress(f"survey ({c})") as report:
            result = run_survey(cfg, terrain, list(waypoints), prior, progress=report, camera=CameraConfig())
        metrics[c] = write_controller(out / c, result)
    page = write_comparison(out, metrics)
    table = Table(title=f"closed-loop survey: {site.name}, {args.duration_s:g} s")
    table.add_column("metric")
    for c in controllers:
        table.add_column(c, justify="right")
    for k in METRIC_KEYS:
        table.add_row(
            k,
            *[
                _fmt1(metrics[c].get(k)) if isinstance(metrics[c].get(k), float) else str(metrics[c].get(k))
                for c in controllers
            ],
        )
    Console().print(table)
    print(f"report: {page}")
    return 0


def _fmt1(x: object) -> str:
    return f"{x:.1f}" if isinstance(x, float) else "-"


def _cmd_demo(args: argparse.Namespace) -> int:
    import multiprocessing
    import os
    from concurrent.futures import ProcessPoolExecutor
    from pathlib import Path

    from rich.console import Console
    from rich.table import Table

    from seaspline.dive import read_dive
    from seaspline.pipeline import RunConfig, run_dive
    from seaspline.progress import stage_progress
    from seaspline.report import write_report
    from seaspline.results import replay_to_folder, write_result
    from seaspline.sim import SimConfig, simulate_dive
    from seaspline.sites import get_site

    site = get_site(args.site)
    out = Path(args.out)
    with stage_progress(f"simulating {site.name}") as report:
        dive_dir = simulate_dive(SimConfig(site=site.name, seed=site.seed), out / "dive", progress=report)
    dive = read_dive(dive_dir)
    metrics = {}
    # The online replay runs in a second process while this one replays with DEM init and
    # shows its progress (both are single-threaded); in turn on a one-core machine.
    online_args = (dive_dir, "online", site.cp_per_km, out / "run_online")
    spawn = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=1, mp_context=spawn) as pool:
        online = pool.submit(replay_to_folder, *online_args) if (os.cpu_count() or 1) > 1 else None
        with stage_progress("replaying (dem init)") as report:
            res = run_dive(dive, RunConfig(init="dem", cp_per_km=site.cp_per_km), progress=report)
        metrics["dem"] = write_result(out / "run_dem", dive, res)
        with stage_progress("replaying (online init)") as report:
            metrics["online"] = online.result() if online is not None else replay_to_folder(*online_args)
    page = write_report([out / "run_dem", out / "run_online"], out)
    table = Table(
        title=f"seaspline demo: {site.name} ({len(dive.samples)} samples, {site.cp_per_km:g} cp/km)"
    )
    for col in (
        "command",
        "p95 |dheading| in 5 s",
        "max |dheading| in 5 s",
        "perp. 2 m median",
        "perp. 10 m median",
    ):
        table.add_column(col, justify="right")
    rows = [
        ("spline, DEM init", metrics["dem"], "spline"),
        ("spline, online init", metrics["online"], "spline"),
        ("DVL-local", metrics["dem"], "dvl"),
        ("DVL-local low-passed", metrics["dem"], "dvl_lowpass"),
        ("pilot", metrics["dem"], "pilot"),
    ]
    for label, m, key in rows:
        sm = m["smoothness"].get(key, {})
        perp = m.get("truth", {}).get("perpendicularity_deg", {})
        table.add_row(
            label,
            _fmt1(sm.get("p95_change_5s_deg")),
            _fmt1(sm.get("max_change_5s_deg")),
            _fmt1(perp.get("within_2m", {}).get(key, {}).get("median")),
            _fmt1(perp.get("within_10m", {}).get(key, {}).get("median")),
        )
    Console().print(table)
    print("(all angles in degrees)")
    print(f"report: {page}")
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
    p_run = _sub(
        sub,
        "run",
        "replay a dive causally and write commands, map and metrics",
        "seaspline run dive1 --out result1 --init online --cp-per-km 50",
    )
    p_run.add_argument("dive", help="dive folder (dive.json + samples.csv)")
    p_run.add_argument("--out", required=True, metavar="RESULT", help="result folder to write")
    p_run.add_argument("--dem", metavar="FILE", help="a-priori DEM (default: dem.tif/dem.asc in the dive)")
    p_run.add_argument("--cp-per-km", type=float, help="control points per km (default: the site's, else 50)")
    p_run.add_argument(
        "--init", choices=["dem", "online"], default="dem", help="initialisation (default dem)"
    )
    p_run.add_argument(
        "--set",
        action="append",
        metavar="NAME=VALUE",
        help="change a filter or pipeline setting, repeatable, e.g. --set sigma_z_m=1 "
        "--set vertical_sigma_m=0.1 (names: docs/decisions.md, seaspline.pipeline.TUNABLE)",
    )
    p_run.add_argument(
        "--site-box",
        type=float,
        nargs=4,
        metavar=("E0", "N0", "E1", "N1"),
        help="spline extent in metres (default: dive.json, DEM extent, or 250 m around start)",
    )
    p_run.set_defaults(func=_cmd_run)
    p_imp = _sub(
        sub,
        "import",
        "import a vendor log as a dive folder (format: pd0 = Teledyne RDI PD0)",
        "seaspline import pd0 ../shared/data/pd0/winriver02_transect.PD0 --out river1",
    )
    p_imp.add_argument("format", choices=["pd0"], help="log format")
    p_imp.add_argument("file", help="the log file")
    p_imp.add_argument("--out", required=True, metavar="DIVE", help="dive folder to write")
    p_imp.set_defaults(func=_cmd_import)
    p_srv = _sub(
        sub,
        "survey",
        "closed-loop survey: heading loop, camera and image capture on a built-in site",
        "seaspline survey --site soquel-4 --controller all --out survey1 --duration-s 600",
    )
    p_srv.add_argument("--site", default=DEFAULT_SITE, help=f"built-in site (default {DEFAULT_SITE})")
    p_srv.add_argument(
        "--controller",
        choices=["spline", "dvl", "dvl-world", "pilot", "all"],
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
    p_srv.set_defaults(func=_cmd_survey)
    p_rep = _sub(
        sub,
        "report",
        "figures (PNG) and a self-contained report.html for result folders",
        "seaspline report result1 result2 --out report",
    )
    p_rep.add_argument("results", nargs="+", metavar="RESULT", help="result folders of the same dive")
    p_rep.add_argument("--out", metavar="DIR", help="where to write (default: the first result folder)")
    p_rep.set_defaults(func=_cmd_report)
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
    p_demo.set_defaults(func=_cmd_demo)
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
