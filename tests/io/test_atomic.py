"""The atomic writers: the final file or folder has the mode a plain write would give it, and
a write that fails leaves the previous one and nothing beside it."""

from __future__ import annotations

import os
import stat
from pathlib import Path

import pytest

from seaspline.io.atomic import atomic_dir, atomic_path


def _mode(path: Path) -> int:
    return stat.S_IMODE(path.stat().st_mode)


def test_the_final_file_and_folder_have_the_umask_mode(tmp_path: Path) -> None:
    umask = os.umask(0o022)
    try:
        with atomic_path(tmp_path / "f.txt") as tmp:
            tmp.write_text("x")
        with atomic_dir(tmp_path / "d") as tmp:
            (tmp / "a.txt").write_text("x")
        (tmp_path / "plain").mkdir()
    finally:
        os.umask(umask)
    assert _mode(tmp_path / "f.txt") == 0o644
    assert _mode(tmp_path / "d") == _mode(tmp_path / "plain") == 0o755


def test_a_failed_folder_write_keeps_the_previous_folder_and_leaves_nothing_beside(tmp_path: Path) -> None:
    target = tmp_path / "d"
    with atomic_dir(target) as tmp:
        (tmp / "a.txt").write_text("old")
    with pytest.raises(RuntimeError, match="interrupted"), atomic_dir(target) as tmp:
        (tmp / "a.txt").write_text("new")
        raise RuntimeError("interrupted")
    assert (target / "a.txt").read_text() == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["d"]
    with atomic_dir(target) as tmp:
        (tmp / "b.txt").write_text("new")
    assert sorted(p.name for p in target.iterdir()) == ["b.txt"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["d"]


def test_the_next_write_removes_temporaries_of_killed_writers_only(tmp_path: Path) -> None:
    import os
    import subprocess
    import sys

    from seaspline.io.atomic import _host_tag, atomic_dir, atomic_path

    dead = subprocess.run(
        [sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True
    )
    dead_pid = int(dead.stdout)
    target = tmp_path / "result"
    host = _host_tag()
    stale_dir = tmp_path / f".result.{dead_pid}-{host}-abc.tmp"
    stale_dir.mkdir()
    (stale_dir / "commands.csv").write_text("half")
    stale_old = tmp_path / f".result.{dead_pid}-{host}-def.old"
    stale_old.mkdir()
    live_dir = tmp_path / f".result.{os.getppid()}-{host}-ghi.tmp"  # a live writer's (the parent's)
    other_host = tmp_path / f".result.{dead_pid}-00000000-jkl.tmp"  # another machine's writer
    other_host.mkdir()
    live_dir.mkdir()
    unnamed = tmp_path / ".result.xyz.tmp"  # no process id: not ours to judge
    unnamed.mkdir()
    with atomic_dir(target) as tmp:
        (tmp / "a").write_text("x")
    assert not stale_dir.exists() and not stale_old.exists()
    assert live_dir.exists() and unnamed.exists() and other_host.exists()
    assert (target / "a").read_text() == "x"
    stale_file = tmp_path / f".map.tif.{dead_pid}-{host}-q.tmp.tif"
    stale_file.write_text("half")
    with atomic_path(tmp_path / "map.tif", suffix=".tif") as t:
        t.write_text("tif")
    assert not stale_file.exists() and (tmp_path / "map.tif").read_text() == "tif"
