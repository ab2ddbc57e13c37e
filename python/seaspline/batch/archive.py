"""What a batch runs: the dives of an archive (:func:`find_dives`) and every combination of
the swept settings (:func:`parse_sweep`, :func:`settings_grid`), each pair a result folder
under the batch's output (:func:`result_dir`)."""

from __future__ import annotations

import itertools
import os
import re
from pathlib import Path
from typing import Literal, NamedTuple

from seaspline.errors import BatchError, SeasplineError
from seaspline.replay.config import RunConfig, with_settings

SourceKind = Literal["dive", "pd0", "rosbag"]
#: File endings (lower case) of the logs a worker imports before the replay.
PD0_SUFFIXES = (".pd0", ".000")
ROSBAG_SUFFIXES = (".bag", ".mcap", ".db3")


class DiveSource(NamedTuple):
    """One dive of an archive: ``name`` is its path relative to the archive (``/`` kept),
    unique within it; ``path`` the dive folder or log, absolute; ``kind`` how to read it."""

    name: str
    path: Path
    kind: SourceKind


class SweepAxis(NamedTuple):
    """One ``--set NAME=V1,V2,...``: the setting and its values as given (text)."""

    name: str
    values: tuple[str, ...]


#: One combination of settings: ``NAME=VALUE`` items in the order of the ``--set`` options.
Settings = tuple[str, ...]


def _kind(path: Path) -> SourceKind | None:
    if path.is_dir():
        if (path / "dive.json").is_file():
            return "dive"
        if (path / "metadata.yaml").is_file():  # a ROS 2 bag folder
            return "rosbag"
        return None
    suffix = path.suffix.lower()
    if suffix in PD0_SUFFIXES:
        return "pd0"
    if suffix in ROSBAG_SUFFIXES:
        return "rosbag"
    return None


def find_dives(archive: str | os.PathLike[str]) -> list[DiveSource]:
    """Every dive under ``archive``, sorted by name: folders with a ``dive.json`` (not looked
    into further), PD0 logs (``*.PD0``, ``*.000``), ROS bags (``*.bag``, ``*.mcap``, ``*.db3``
    and ROS 2 bag folders). Hidden entries (``.name``) are skipped. ``archive`` may itself be
    one dive. Raises :class:`~seaspline.errors.BatchError` when there is none."""
    root = Path(archive).resolve()
    if not root.exists():
        raise BatchError(f"{archive}: no such archive folder")
    own = _kind(root)
    if own is not None:
        return [DiveSource(root.name, root, own)]
    found: list[DiveSource] = []
    for dirpath, dirnames, filenames in os.walk(root):
        here = Path(dirpath)
        keep = []
        for d in sorted(dirnames):
            if d.startswith("."):
                continue
            kind = _kind(here / d)
            if kind is None:
                keep.append(d)
            else:
                found.append(DiveSource((here / d).relative_to(root).as_posix(), here / d, kind))
        dirnames[:] = keep
        for f in sorted(filenames):
            kind = _kind(here / f) if not f.startswith(".") else None
            if kind is not None:
                found.append(DiveSource((here / f).relative_to(root).as_posix(), here / f, kind))
    if not found:
        raise BatchError(f"{archive}: no dive folders (dive.json), PD0 logs or ROS bags found")
    return sorted(found, key=lambda s: s.name)


def parse_sweep(items: list[str] | None) -> list[SweepAxis]:
    """``--set NAME=V1,V2,...`` items as sweep axes; each value is checked as ``seaspline run
    --set NAME=VALUE`` checks it (:func:`~seaspline.replay.config.with_settings`). A bad or
    repeated name, or an empty value list, raises :class:`~seaspline.errors.BatchError`."""
    axes: list[SweepAxis] = []
    for item in items or []:
        name, sep, text = item.partition("=")
        name = name.strip()
        values = tuple(v.strip() for v in text.split(",") if v.strip())
        if not sep or not name or not values:
            raise BatchError(f"--set {item!r}: expected NAME=V1,V2,... with at least one value")
        if any(a.name == name for a in axes):
            raise BatchError(f"--set {name} given twice; list all its values in one --set")
        for v in values:
            try:
                with_settings(RunConfig(), [f"{name}={v}"])
            except SeasplineError as exc:
                raise BatchError(str(exc)) from None
        axes.append(SweepAxis(name, values))
    return axes


def settings_grid(axes: list[SweepAxis]) -> list[Settings]:
    """Every combination of the axes' values (the first axis varies slowest); one empty
    combination (the defaults) without axes."""
    return [
        tuple(f"{a.name}={v}" for a, v in zip(axes, combo, strict=True))
        for combo in itertools.product(*(a.values for a in axes))
    ]


def settings_label(settings: Settings) -> str:
    """The folder name of a combination: ``NAME=VALUE`` items joined by ``,`` (``default``
    for none); characters other than letters, digits and ``._=,+-`` become ``_``."""
    if not settings:
        return "default"
    return re.sub(r"[^A-Za-z0-9._=,+-]", "_", ",".join(settings))


def dive_folder_name(name: str) -> str:
    """The folder name of a dive's results: its archive-relative name with ``/`` as ``__``."""
    return re.sub(r"[^A-Za-z0-9._=,+-]", "_", name.replace("/", "__"))


def result_dir(out: Path, dive: DiveSource, settings: Settings) -> Path:
    """Where the result of ``dive`` with ``settings`` goes: ``OUT/DIVE/SETTINGS``."""
    return out / dive_folder_name(dive.name) / settings_label(settings)
