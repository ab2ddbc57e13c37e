"""Progress display for long work: a bar (rich) on an interactive terminal, else a line on
stderr at each new stage and every 10 % of the work, at most one per 10 s within a stage (logs,
CI, pipes)."""

from __future__ import annotations

import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager

from rich.console import Console
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn


@contextmanager
def stage_progress(title: str) -> Iterator[Callable[[str, float], None]]:
    """Yield ``report(stage, fraction)``; shows a bar on an interactive terminal."""
    console = Console(stderr=True)
    if not sys.stderr.isatty():
        yield _log_lines(title)
        return
    with Progress(
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        TextColumn("{task.fields[stage]}"),
        TimeElapsedColumn(),
        console=console,
        transient=True,
    ) as bar:
        task = bar.add_task(title, total=1.0, stage="")

        def report(stage: str, frac: float) -> None:
            bar.update(task, completed=frac, stage=stage)

        yield report


def _log_lines(title: str, min_interval_s: float = 10.0) -> Callable[[str, float], None]:
    """``report(stage, fraction)`` that prints ``title: stage, NN % (T s)`` lines."""
    start = time.monotonic()
    last_stage: str | None = None
    last_frac, last_t = -1.0, -min_interval_s

    def report(stage: str, frac: float) -> None:
        nonlocal last_stage, last_frac, last_t
        now = time.monotonic() - start
        if stage != last_stage or (frac - last_frac >= 0.1 and now - last_t >= min_interval_s):
            print(f"{title}: {stage}, {100 * frac:.0f} % ({now:.0f} s)", file=sys.stderr, flush=True)
            last_stage, last_frac, last_t = stage, frac, now

    return report
