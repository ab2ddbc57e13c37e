"""Progress display for long work (rich), silent when stderr is not a terminal."""

from __future__ import annotations

import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager

from rich.console import Console
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn


@contextmanager
def stage_progress(title: str) -> Iterator[Callable[[str, float], None]]:
    """Yield ``report(stage, fraction)``; shows a bar on an interactive terminal."""
    console = Console(stderr=True)
    if not sys.stderr.isatty():
        yield lambda stage, frac: None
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
