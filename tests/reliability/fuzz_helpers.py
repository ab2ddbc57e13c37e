"""The fixed-seed short fuzz run the tests share (CI seed 16)."""

from __future__ import annotations

import warnings
from pathlib import Path

from seaspline.reliability.fuzz import Tally, fuzz

CI_SEED = 16


def short_fuzz(tmp_path: Path, target: str, n_cases: int, cli_every: int | None = None) -> Tally:
    """``n_cases`` damaged inputs through the reader of ``target`` (the command line for the
    first, and every ``cli_every``-th)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        tallies = fuzz(tmp_path, 10.0, CI_SEED, [target], max_cases=n_cases, cli_every=cli_every or n_cases)
    return tallies[target]


def broken(t: Tally) -> str:
    """The failures of ``t`` as text (empty: none)."""
    return "\n".join(f"{n} x {s}" for s, n in t.signatures.items())
