"""What an output folder may replace. Dives, results and surveys are written whole
(:func:`seaspline.io.atomic.atomic_dir`): the new folder takes the old one's place and the old
one is deleted. Before any work, :func:`check_output_folder` makes sure that what would be
deleted is only an earlier output of the same kind: not an input of the command, not a file,
not a folder of another kind or of unknown content (docs/reliability.md "Nothing lost"). A dive
is data that may exist nowhere else, so an existing dive is replaced only when asked
(``overwrite``, the command line's ``--overwrite``), and a live recording (its raw DVL and
MAVLink streams, its commands) never is."""

from __future__ import annotations

import os
from collections.abc import Iterable
from pathlib import Path
from typing import Literal

from seaspline.errors import OutputFolderError

OutputKind = Literal["dive", "result", "survey"]

# The file each kind of folder always has; what tells one kind from another.
MARKERS: dict[OutputKind, str] = {"dive": "dive.json", "result": "metrics.json", "survey": "survey.html"}

# What `seaspline live --record` writes beside the dive (seaspline.live.recorder): a folder
# holding one of these is a recording, whose streams were received once and exist nowhere else.
RECORDING_ENTRIES = ("raw", "live_commands.csv")


def folder_kind(path: Path) -> OutputKind | None:
    """The kind of output ``path`` is, by its marker file, or None."""
    for kind, marker in MARKERS.items():
        if (path / marker).is_file():
            return kind
    return None


def recording_entries(path: Path) -> list[str]:
    """The entries of ``path`` that make it a live recording (:data:`RECORDING_ENTRIES`)."""
    return [name for name in RECORDING_ENTRIES if (path / name).exists()]


def check_output_folder(
    out: str | os.PathLike[str],
    kind: OutputKind,
    inputs: Iterable[str | os.PathLike[str] | None] = (),
    overwrite: bool = False,
) -> Path:
    """Return ``out`` if a ``kind`` folder may be written there whole; raise
    :class:`~seaspline.errors.OutputFolderError` naming what would be lost otherwise.

    Parameters
    ----------
    out : path
        The output folder (``--out``). Missing, empty (hidden files aside; a hidden folder
        counts) or an earlier ``kind`` output: allowed, except that an earlier dive needs
        ``overwrite`` and a live recording is always refused.
    kind : {"dive", "result", "survey"}
        What the command writes there.
    inputs : iterable of paths or None
        The files and folders the command reads (None entries are skipped). ``out`` may be
        none of them, nor a folder that holds one.
    overwrite : bool
        ``kind`` "dive" only: replace an existing dive (never a live recording). Results and
        surveys, which a command can write again from their inputs, are replaced without it.
    """
    path = Path(out)
    where = path.resolve()
    for given in inputs:
        if given is None:
            continue
        source = Path(given).resolve()
        if source == where or where in source.parents:
            what = "is" if source == where else "holds"
            raise OutputFolderError(
                f"--out {path} {what} the input {given}: writing the {kind} there would delete it; "
                "choose another folder"
            )
    if not path.exists():
        return path
    if not path.is_dir():
        raise OutputFolderError(f"--out {path} is a file, not a folder")
    # Hidden files (.DS_Store) do not make a folder non-empty; hidden folders (.git) do.
    entries = sorted(p.name for p in path.iterdir() if not (p.name.startswith(".") and p.is_file()))
    if not entries:
        return path
    found = folder_kind(path)
    recording = recording_entries(path)
    if found == kind and kind == "dive" and recording:
        raise OutputFolderError(
            f"--out {path} is a live recording ({', '.join(recording)}): a new dive there would delete "
            "its raw streams, which exist nowhere else; choose another folder"
        )
    if found == kind == "dive" and not overwrite:
        raise OutputFolderError(
            f"--out {path} is an existing dive (dive.json): pass --overwrite to replace it, "
            "or choose another folder"
        )
    if found == kind:
        return path
    what = f"a {found} folder" if found else "not a seaspline output"
    if found:  # its marker first: what makes it a folder of that kind
        entries.remove(MARKERS[found])
        entries.insert(0, MARKERS[found])
    shown = ", ".join(entries[:4]) + (f" and {len(entries) - 4} more" if len(entries) > 4 else "")
    raise OutputFolderError(
        f"--out {path} is {what} ({shown}): writing the {kind} there would delete it; "
        "remove it or choose another folder"
    )
