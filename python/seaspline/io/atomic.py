"""Atomic file writes: write to a temporary name beside the target, then rename, so an
interrupted write never leaves a half-written file.

Temporaries are named ``.NAME.<pid>-<host>-<random>.tmp`` (folders: also ``.old``) after the
writing process and a tag of its machine; a process killed mid-write leaves its temporary
behind, and the next write of the same target on the same machine removes those whose process
is gone (:func:`remove_stale`)."""

from __future__ import annotations

import os
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import IO


def _umask() -> int:
    """The process's umask (read by setting it and setting it back)."""
    umask = os.umask(0)
    os.umask(umask)
    return umask


def _host_tag() -> str:
    """8 hex digits naming this machine (its host name), so a temporary written over a shared
    file system by another machine, whose process ids mean nothing here, is never judged."""
    import hashlib
    import socket

    return hashlib.sha1(socket.gethostname().encode()).hexdigest()[:8]


def _prefix(target: Path) -> str:
    return f".{target.name}.{os.getpid()}-{_host_tag()}-"


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True  # someone else's process
    return True


def remove_stale(path: str | os.PathLike[str]) -> list[Path]:
    """Remove the temporaries beside ``path`` left by writers on this machine that were killed
    (their process no longer exists); returns what was removed. A temporary of a live process,
    of another machine, or whose name carries no process id is kept."""
    import shutil

    target = Path(path)
    removed: list[Path] = []
    if not target.parent.is_dir():
        return removed
    head, host = f".{target.name}.", _host_tag()
    for p in target.parent.iterdir():
        name = p.name
        if not name.startswith(head) or not (".tmp" in name or name.endswith(".old")):
            continue
        parts = name[len(head) :].split("-", 2)
        if len(parts) < 3 or not parts[0].isdigit() or parts[1] != host or _alive(int(parts[0])):
            continue
        if p.is_dir() and not p.is_symlink():
            shutil.rmtree(p, ignore_errors=True)
        else:
            p.unlink(missing_ok=True)
        removed.append(p)
    return removed


@contextmanager
def atomic_path(path: str | os.PathLike[str], suffix: str = "") -> Iterator[Path]:
    """Yield a temporary path in the target's folder; rename it onto ``path`` on success.

    ``suffix`` keeps tools that choose a format by extension (``np.savez``) happy.
    """
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    remove_stale(target)
    fd, tmp = tempfile.mkstemp(prefix=_prefix(target), suffix=f".tmp{suffix}", dir=target.parent)
    os.close(fd)
    # mkstemp creates 0600; give the final file the usual umask-derived mode.
    os.chmod(tmp, 0o666 & ~_umask())
    tmp_path = Path(tmp)
    try:
        yield tmp_path
        os.replace(tmp_path, target)
    finally:
        if tmp_path.exists():
            tmp_path.unlink()


@contextmanager
def atomic_open(path: str | os.PathLike[str], mode: str = "w") -> Iterator[IO[str]]:
    """Open a text file for writing atomically (see :func:`atomic_path`)."""
    with atomic_path(path) as tmp, open(tmp, mode, encoding="utf-8", newline="") as f:
        yield f


def _exchange(a: Path, b: Path) -> bool:
    """Swap two paths atomically (Linux renameat2 RENAME_EXCHANGE); False where unsupported."""
    import ctypes
    import ctypes.util
    import sys

    if not sys.platform.startswith("linux"):
        return False
    libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
    renameat2 = getattr(libc, "renameat2", None)
    if renameat2 is None:
        return False
    at_fdcwd, rename_exchange = -100, 2
    rc = renameat2(at_fdcwd, os.fsencode(a), at_fdcwd, os.fsencode(b), rename_exchange)
    return bool(rc == 0)


@contextmanager
def atomic_dir(path: str | os.PathLike[str]) -> Iterator[Path]:
    """Yield a temporary folder beside ``path``; on success it replaces ``path`` so that at
    every moment ``path`` is the old folder or the complete new one, never a half-written one
    and never missing: an existing folder is swapped with the new one in one step (Linux
    ``renameat2(RENAME_EXCHANGE)``) and then removed; where that is not available it is moved
    aside first (a kill between the two renames leaves it beside ``path`` as ``.NAME.*.old``)."""
    import shutil

    # Absolute and normalised: `--out .` or `a/..` name a folder whose parent is elsewhere.
    target = Path(os.path.abspath(path))
    target.parent.mkdir(parents=True, exist_ok=True)
    remove_stale(target)
    tmp = Path(tempfile.mkdtemp(prefix=_prefix(target), suffix=".tmp", dir=target.parent))
    # mkdtemp creates 0700; give the final folder the mode mkdir would.
    os.chmod(tmp, 0o777 & ~_umask())
    old: Path | None = None
    try:
        yield tmp
        if target.exists() and _exchange(tmp, target):
            old, tmp = tmp, target  # tmp now holds the old folder
        else:
            if target.exists():
                old = Path(tempfile.mkdtemp(prefix=_prefix(target), suffix=".old", dir=target.parent))
                os.rmdir(old)
                os.replace(target, old)
            os.replace(tmp, target)
    finally:
        if tmp != target and tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
        if old is not None and old.exists():
            shutil.rmtree(old, ignore_errors=True)
