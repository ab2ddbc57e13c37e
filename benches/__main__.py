"""``python -m benches {surface,filter,simulate,map,live,batch,registration,raybatch,targets}``: run a suite
and print ratios (``targets``: the perpendicularity targets of result folders, drawn)."""

from __future__ import annotations

import argparse
import sys

from benches import batch as batch_bench
from benches import filter as filter_bench
from benches import live as live_bench
from benches import map as map_bench
from benches import raybatch as raybatch_bench
from benches import registration as registration_bench
from benches import simulate as simulate_bench
from benches import surface
from benches import targets as targets_figure


def main() -> None:
    parser = argparse.ArgumentParser(prog="python -m benches", description=__doc__)
    parser.add_argument(
        "suite",
        choices=[
            "surface",
            "filter",
            "simulate",
            "map",
            "live",
            "batch",
            "registration",
            "raybatch",
            "targets",
        ],
        help="which benchmark suite to run",
    )
    if sys.argv[1:2] == ["registration"]:
        # Its own options (dives, --walk, --memory-s, --help).
        registration_bench.main(sys.argv[2:])
        return
    if sys.argv[1:2] == ["raybatch"]:
        # Its own options (--quick): a 512-ray ping, batch against the sequential update.
        raybatch_bench.main(sys.argv[2:])
        return
    if sys.argv[1:2] == ["targets"]:
        targets_figure.main(sys.argv[2:])
        return
    args = parser.parse_args()
    if args.suite == "surface":
        surface.main()
    elif args.suite == "filter":
        filter_bench.main()
    elif args.suite == "simulate":
        simulate_bench.main()
    elif args.suite == "map":
        map_bench.main()
    elif args.suite == "live":
        live_bench.main()
    elif args.suite == "batch":
        batch_bench.main()


if __name__ == "__main__":
    main()
