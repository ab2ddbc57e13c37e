"""``python -m seaspline.reliability fuzz --minutes N [--seed S] [--target NAME] --out DIR`` and
``python -m seaspline.reliability faults (--site NAME | --dive DIR) [--fault NAME] --out DIR`` and
``python -m seaspline.reliability soak --hours H --out DIR`` and
``python -m seaspline.reliability coverage [--target NAME] --runs N --out DIR`` (atheris)."""

from __future__ import annotations

import argparse
import sys
import warnings
from collections.abc import Sequence
from pathlib import Path

from seaspline.reliability.coverage_fuzz import FILE_OF
from seaspline.reliability.faults import ALL_FAULTS, SINGLE_FAULTS
from seaspline.reliability.targets import TARGETS


def _coverage(args: argparse.Namespace) -> int:
    """The ``coverage`` subcommand; exit 1 when any input broke the rule."""
    from seaspline.reliability.coverage_fuzz import run

    bad = 0
    for target in args.target or sorted(FILE_OF):
        r = run(target, args.runs, Path(args.out) / target, args.seed)
        crashes = ", ".join(r.crash_files) or "none"
        print(f"{target:<12} rc {r.returncode:<3} {r.last_status}  crashes: {crashes}")
        bad += r.returncode != 0 or bool(r.crash_files)
    return 1 if bad else 0


def _soak(args: argparse.Namespace) -> int:
    """The ``soak`` subcommand; exit 1 when a check fails (RSS growth >= 5 %, the last hour's
    process-CPU p99 beyond 1.1x the first's (wall time shows the machine's load too), an
    eigenvalue <= 0, a relative asymmetry above 1e-12, NaN)."""
    import dataclasses
    import json

    from seaspline.reliability.soak import SoakSettings, markdown, soak

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)

    def show(c: object) -> None:
        print(c, flush=True)

    report = soak(SoakSettings(hours=args.hours, check_every=args.check_every, seed=args.seed), show)
    text = markdown(report)
    print(text)
    (out / "soak.md").write_text(text + "\n")
    (out / "soak.json").write_text(json.dumps(dataclasses.asdict(report), indent=1))
    v = report.verdict()
    ok = (
        v["rss_growth"] < 0.05
        and (len(report.hours) < 2 or v["cpu_p99_last_over_first"] <= 1.1)
        and v["min_eigenvalue"] > 0
        and v["max_asymmetry"] <= 1e-12
        and v["nan"] == 0
    )
    return 0 if ok else 1


def _faults(args: argparse.Namespace) -> int:
    """The ``faults`` subcommand; exit 1 when a single fault breaks the goal."""
    import dataclasses
    import json

    from seaspline.io.dive import read_dive
    from seaspline.reliability.faults import compare, table
    from seaspline.replay.runner import RunOptions, replay_to_folder

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    if args.site:
        from seaspline.sim.dive import SimConfig, simulate_dive

        dive_dir = simulate_dive(
            SimConfig(site=args.site, seed=args.seed, duration_s=60.0 * args.minutes),
            out / "dive",
            overwrite=True,  # the harness's own dive, simulated again for each run
        )
    else:
        dive_dir = Path(args.dive)
    # One fixed density (the site's, else 50 per km) for the clean run and every fault: the
    # harness scores the command's degradation on the same map, not the bank's choice.
    opts = RunOptions(init=args.init, cp_per_km=None)

    def replay(dive: Path, result: Path) -> dict[str, object]:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return replay_to_folder(read_dive(dive), result, opts)

    faults = args.fault or [*SINGLE_FAULTS, ALL_FAULTS]
    scores = compare(dive_dir, out, faults, replay, args.seed, lambda m: print(f"replay: {m}", flush=True))
    text = table(scores)
    print(text)
    (out / "faults.md").write_text(text + "\n")
    (out / "faults.json").write_text(json.dumps([dataclasses.asdict(s) for s in scores], indent=1))
    clean = scores[0]
    broken = [
        s.fault
        for s in scores[1:]
        if s.fault != ALL_FAULTS
        and (
            s.perpendicularity_deg > 1.5 * clean.perpendicularity_deg
            # The table's own tolerance: equal to the clean maximum up to rounding is not beyond it.
            or s.max_heading_change_5s_deg > clean.max_heading_change_5s_deg + 1e-9
        )
    ]
    if broken:
        print(f"goal not met by: {', '.join(broken)}")
    return 1 if broken else 0


def main(argv: Sequence[str] | None = None) -> int:
    """Run the fuzzer and print one row per target; exit 1 when any case broke the rule."""
    parser = argparse.ArgumentParser(prog="python -m seaspline.reliability")
    sub = parser.add_subparsers(dest="command", required=True)
    fz = sub.add_parser("fuzz", help="damaged inputs through every reader and command line")
    fz.add_argument("--minutes", type=float, default=1.0, help="time budget (default 1)")
    fz.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    fz.add_argument(
        "--target", action="append", choices=sorted(TARGETS), help="only this target (repeatable)"
    )
    fz.add_argument("--max-cases", type=int, default=None, help="stop after this many cases per target")
    fz.add_argument("--cli-every", type=int, default=10, help="run the command line every Nth case (10)")
    fz.add_argument("--big-file", action="store_true", help="also the 2 GB sparse-file memory check")
    fz.add_argument("--out", required=True, help="folder for summary.json and failures/ reproducers")
    fl = sub.add_parser(
        "faults",
        help="faults injected into a dive: the command against the clean run",
        description="Replay a dive clean and with each fault injected (one at a time, then all at "
        "once) and print perpendicularity, deviation from the clean command and the largest "
        "heading change per run. Example: python -m seaspline.reliability faults --site soquel-4 "
        "--minutes 10 --out faults-soquel",
    )
    src = fl.add_mutually_exclusive_group(required=True)
    src.add_argument("--site", help="simulate this built-in site (with truth)")
    src.add_argument("--dive", help="an existing dive folder (e.g. an imported PD0 log)")
    fl.add_argument("--minutes", type=float, default=10.0, help="simulated dive length (default 10)")
    fl.add_argument("--seed", type=int, default=1, help="simulation and injection seed (default 1)")
    fl.add_argument("--init", choices=("dem", "online"), default="dem", help="map initialisation (dem)")
    fl.add_argument(
        "--fault",
        action="append",
        choices=(*SINGLE_FAULTS, ALL_FAULTS),
        help="only this fault (repeatable; default every single fault, then all)",
    )
    fl.add_argument("--out", required=True, help="work folder: dives, results, faults.md, faults.json")
    sk = sub.add_parser(
        "soak",
        help="a long simulated survey through the pipeline step: memory, latency, covariance",
        description="Fly a lawnmower over synthetic bathymetry for HOURS of simulated time at the "
        "full ping rate, as fast as the machine goes, and check RSS, the step's latency per hour, "
        "the window covariance (symmetric, smallest eigenvalue) and NaN every --check-every pings. "
        "Example: python -m seaspline.reliability soak --hours 24 --out soak-24h",
    )
    sk.add_argument("--hours", type=float, default=24.0, help="simulated hours (default 24)")
    sk.add_argument("--check-every", type=int, default=10_000, help="pings between checks (10000)")
    sk.add_argument("--seed", type=int, default=0, help="terrain and noise seed (default 0)")
    sk.add_argument("--out", required=True, help="folder for soak.md and soak.json")
    cv = sub.add_parser(
        "coverage",
        help="coverage-guided fuzzing of the file readers with atheris",
        description="libFuzzer (atheris) mutates each target's seed file, keeping inputs that reach "
        "new branches of the instrumented seaspline code; every input is judged by the outcome "
        "rule. Example: python -m seaspline.reliability coverage --runs 100000 --out cov",
    )
    cv.add_argument("--target", action="append", choices=sorted(FILE_OF), help="only this target")
    cv.add_argument("--runs", type=int, default=10_000, help="inputs per target (default 10000)")
    cv.add_argument("--seed", type=int, default=1, help="libFuzzer seed (default 1)")
    cv.add_argument("--out", required=True, help="folder for corpora, logs and crash inputs")
    args = parser.parse_args(argv)
    if args.command == "coverage":
        return _coverage(args)
    if args.command == "faults":
        return _faults(args)
    if args.command == "soak":
        return _soak(args)
    from seaspline.reliability.fuzz import fuzz

    out = Path(args.out)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        tallies = fuzz(out, args.minutes, args.seed, args.target, args.max_cases, args.cli_every)
    from seaspline.reliability.memory import RSS_BOUND_MB

    print(
        f"{'target':<12} {'cases':>6} {'cli':>4} {'ok':>5} {'errors':>6} {'crash':>5} {'hang':>4} {'viol':>4}"
        f" {'mem':>4} {'reader MB':>9} {'cli MB':>6}"
    )
    bad = 0
    for name, t in tallies.items():
        print(
            f"{name:<12} {t.cases:>6} {t.cli_cases:>4} {t.ok:>5} {t.errors:>6} {t.crash:>5} {t.hang:>4} "
            f"{t.violation:>4} {t.memory:>4} {t.reader_peak_rss_mb:>9.0f} {t.cli_peak_rss_mb:>6.0f}"
        )
        for sig, count in t.signatures.items():
            print(f"    {count:>4} x {sig}")
        bad += t.failures
    print(
        f"peak RSS: a reader call's growth and a command's own, largest per target; "
        f"bound {RSS_BOUND_MB:.0f} MB ('mem' counts the cases beyond it)"
    )
    if args.big_file:
        from seaspline.reliability.memory import RSS_LIMIT_MB, big_inputs, check_big

        big_dir = out / "big"
        big_dir.mkdir(exist_ok=True)
        for kind, path in big_inputs(big_dir).items():
            r = check_big(kind, path)
            over = not r.peak_rss_mb < RSS_LIMIT_MB
            bad += over
            print(
                f"2 GB {kind:<8} peak {r.peak_rss_mb:7.0f} MB {'OVER' if over else 'ok':<4} {r.result[:120]}"
            )
    print(
        f"{out / 'summary.json'}; failures kept in {out / 'failures'}" if bad else f"{out / 'summary.json'}"
    )
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
