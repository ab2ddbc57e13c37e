"""A live recording audited against its replay: the step's own command per ping, which
``seaspline live --record`` keeps in ``step_commands.csv``, against the ``commands.csv`` that
``seaspline run RECORDING --as-recorded`` writes (docs/live.md "Recording")."""

from __future__ import annotations

import math
from pathlib import Path
from typing import NamedTuple

import numpy as np

from seaspline.io.dive import read_columns

#: Floats agree within this (absolute, in each column's unit); flags and counts exactly.
AUDIT_ATOL = 1e-9


class AuditResult(NamedTuple):
    """How a replay's commands compare with the recording's."""

    rows: int
    equal: bool
    #: The largest absolute difference over the float columns (NaN where both are NaN).
    max_abs_diff: float
    #: The first difference beyond :data:`AUDIT_ATOL`: (row, column, recorded, replayed).
    first_difference: tuple[int, str, float, float] | None

    def line(self) -> str:
        """One line for the run summary."""
        if self.equal:
            return (
                f"audit: commands.csv equals the recording's step_commands.csv ({self.rows} rows, "
                f"largest difference {self.max_abs_diff:.1e} <= {AUDIT_ATOL:g})"
            )
        if self.first_difference is None:
            return (
                "audit: commands.csv and the recording's step_commands.csv differ in columns or "
                f"rows ({self.rows} rows replayed)"
            )
        i, name, a, b = self.first_difference
        return (
            f"audit: commands.csv differs from the recording's step_commands.csv: row {i + 1}, "
            f"{name} {a!r} recorded, {b!r} replayed"
        )


def audit_replay(recorded: Path, replayed: Path) -> AuditResult:
    """Compare ``recorded`` (step_commands.csv) with ``replayed`` (commands.csv), column by
    column: the same columns and rows, each value within :data:`AUDIT_ATOL` (NaN equal NaN)."""
    want, got = read_columns(recorded), read_columns(replayed)
    rows = len(next(iter(got.values()))) if got else 0
    if list(want) != list(got) or any(want[k].shape != got[k].shape for k in want):
        return AuditResult(rows, False, math.nan, None)
    worst = 0.0
    first: tuple[int, str, float, float] | None = None
    for name, a in want.items():
        b = got[name]
        both_nan = np.isnan(a) & np.isnan(b)
        diff = np.where(both_nan, 0.0, np.abs(a - b))
        diff = np.where(np.isnan(diff), np.inf, diff)  # NaN on one side only
        if len(diff):
            worst = max(worst, float(diff.max()))
        bad = np.flatnonzero(diff > AUDIT_ATOL)
        if len(bad) and (first is None or bad[0] < first[0]):
            first = (int(bad[0]), name, float(a[bad[0]]), float(b[bad[0]]))
    return AuditResult(rows, first is None, worst, first)
