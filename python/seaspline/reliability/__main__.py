"""``python -m seaspline.reliability fuzz --minutes N [--seed S] [--target NAME] --out DIR``."""

from __future__ import annotations

import argparse
import sys
import warnings
from collections.abc import Sequence
from pathlib import Path

from seaspline.reliability.targets import TARGETS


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
    args = parser.parse_args(argv)
    from seaspline.reliability.fuzz import fuzz

    out = Path(args.out)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        tallies = fuzz(out, args.minutes, args.seed, args.target, args.max_cases, args.cli_every)
    print(
        f"{'target':<12} {'cases':>6} {'cli':>4} {'ok':>5} {'errors':>6} {'crash':>5} {'hang':>4} {'viol':>4}"
    )
    bad = 0
    for name, t in tallies.items():
        print(
            f"{name:<12} {t.cases:>6} {t.cli_cases:>4} {t.ok:>5} {t.errors:>6} {t.crash:>5} {t.hang:>4} "
            f"{t.violation:>4}"
        )
        for sig, count in t.signatures.items():
            print(f"    {count:>4} x {sig}")
        bad += t.crash + t.hang + t.violation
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
