"""One batch task, run on a Dask worker: import the dive if it is a log, replay it with one
combination of settings exactly as ``seaspline run DIVE --out RESULT --set ...`` does
(:func:`seaspline.replay.runner.replay_to_folder`), and write the result folder atomically
with ``task.json`` last, so a folder that exists is complete (:func:`is_complete`). A task
never raises: a failure comes back as a :class:`TaskOutcome` with its one-line error."""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal, NamedTuple

from seaspline.batch.archive import DiveSource, Settings, dive_folder_name, settings_label
from seaspline.io.atomic import atomic_dir, atomic_open
from seaspline.io.dive import dem_in

TASK_FILE = "task.json"
TASK_FORMAT = "seaspline-batch-task/1"
#: Where logs imported on a worker go, under the batch's output folder.
IMPORTED_DIR = "_imported"
Status = Literal["done", "skipped", "failed"]


@dataclass(frozen=True)
class TaskSpec:
    """One (dive, settings) task: the dive, its ``NAME=VALUE`` settings, the result folder,
    the batch's output folder (for imported logs), the initialisation (``--init``) and the
    knot density (``--cp-per-km``: a number, or "auto")."""

    dive: DiveSource
    settings: Settings
    result: Path
    out: Path
    init: str = "auto"
    cp_per_km: float | str = "auto"

    @property
    def key(self) -> str:
        """The task's name in reports: ``DIVE [SETTINGS]``."""
        return f"{self.dive.name} [{settings_label(self.settings)}]"


class TaskOutcome(NamedTuple):
    """What became of one task: ``status`` done (ran now), skipped (complete already) or
    failed (``error``: one line, ``ExceptionType: message``); ``seconds`` on the worker."""

    key: str
    result: str
    status: Status
    error: str
    seconds: float


def is_complete(result: Path) -> bool:
    """True when ``result`` is a complete task result (its ``task.json`` is written last,
    inside the folder that is renamed into place)."""
    return (result / TASK_FILE).is_file()


def read_task(result: Path) -> dict[str, Any]:
    """The ``task.json`` of a complete result (docs/formats.md "Batch results")."""
    data: dict[str, Any] = json.loads((result / TASK_FILE).read_text(encoding="utf-8"))
    return data


def one_line(exc: BaseException) -> str:
    """``ExceptionType: first line of the message``."""
    text = str(exc).strip().splitlines()
    return f"{type(exc).__name__}: {text[0] if text else ''}".rstrip(": ")


def dive_folder(spec: TaskSpec) -> Path:
    """The dive folder the task replays: the archive's own, or the log imported (once, atomically)
    into ``OUT/_imported/DIVE``."""
    if spec.dive.kind == "dive":
        return spec.dive.path
    target = spec.out / IMPORTED_DIR / dive_folder_name(spec.dive.name)
    if (target / "dive.json").is_file():
        return target
    with atomic_dir(target) as tmp:
        if spec.dive.kind == "pd0":
            from seaspline.io.pd0 import import_pd0

            import_pd0(spec.dive.path, tmp)
        else:
            from seaspline.errors import NoHeadingError
            from seaspline.io.rosbag_import import import_rosbag

            try:
                import_rosbag(spec.dive.path, tmp)
            except NoHeadingError as exc:
                # batch run takes no --assume-heading-deg: the import is the user's to make.
                why = str(exc).partition("; give --assume-heading-deg")[0]
                raise NoHeadingError(
                    f"{why}; import it yourself and put the dive folder in the archive in its place: "
                    f"seaspline import rosbag {spec.dive.path} --out DIVE --assume-heading-deg DEG"
                ) from None
    return target


def resolved_init(spec: TaskSpec) -> str:
    """The task's initialisation as ``seaspline run`` resolves it
    (:func:`seaspline.replay.runner.resolve_init`): logs have no DEM, dive folders may."""
    from seaspline.replay.runner import resolve_init

    return resolve_init(spec.init, has_dem=spec.dive.kind == "dive" and dem_in(spec.dive.path) is not None)


def completed(spec: TaskSpec) -> TaskOutcome | None:
    """The outcome of a task whose result is complete already: skipped, or failed when that
    result was run with another ``--init`` or ``--cp-per-km`` (the folder is named for the
    settings only: such a result is neither this task's nor overwritten); None when the
    result is not complete."""
    if not is_complete(spec.result):
        return None
    done = read_task(spec.result)
    ran = (done.get("init", "dem"), done.get("cp_per_km", "auto"))
    if ran != (resolved_init(spec), spec.cp_per_km):
        error = (
            f"BatchError: {spec.result} was run with --init {ran[0]} --cp-per-km {ran[1]}, this batch "
            f"asks --init {spec.init} --cp-per-km {spec.cp_per_km}: use another --out"
        )
        return TaskOutcome(spec.key, str(spec.result), "failed", error, 0.0)
    return TaskOutcome(spec.key, str(spec.result), "skipped", "", 0.0)


def run_task(spec: TaskSpec) -> TaskOutcome:
    """Run one task (on a worker); skip it when its result is complete already
    (:func:`completed`)."""
    t0 = time.perf_counter()
    before = completed(spec)
    if before is not None:
        return before
    try:
        from seaspline.io.dive import read_dive
        from seaspline.replay.runner import RunOptions, replay_to_folder

        dive = read_dive(dive_folder(spec))
        with atomic_dir(spec.result) as tmp:
            opts = RunOptions(init=spec.init, settings=spec.settings, cp_per_km=spec.cp_per_km)
            replay_to_folder(dive, tmp, opts)
            with atomic_open(tmp / TASK_FILE) as f:
                json.dump(
                    {
                        "format": TASK_FORMAT,
                        "dive": spec.dive.name,
                        "source": str(spec.dive.path),
                        "kind": spec.dive.kind,
                        "site": dive.meta.site,
                        "settings": list(spec.settings),
                        "init": resolved_init(spec),
                        "cp_per_km": spec.cp_per_km,
                        "seconds": time.perf_counter() - t0,
                    },
                    f,
                    indent=2,
                )
                f.write("\n")
    except Exception as exc:  # a task never stops the batch: report it
        return TaskOutcome(spec.key, str(spec.result), "failed", one_line(exc), time.perf_counter() - t0)
    return TaskOutcome(spec.key, str(spec.result), "done", "", time.perf_counter() - t0)
