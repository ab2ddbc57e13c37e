"""Nothing lost in the map store (``map.zarr``): a process saving a map over and over to one
path, killed with SIGKILL at random moments, leaves a store that loads and equals exactly the
old map or the new one; a save that hits a full disk (a file-size limit) fails with one line
and leaves the previous map; a damaged store with many chunks fails with one line on stderr
and nothing more at exit (no asyncio "Task was destroyed but it is pending!").

Kills per test: ``SEASPLINE_KILLS`` (default 10; tests/reliability/kill_harness.py)."""

from __future__ import annotations

import shutil
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from tests.reliability.kill_harness import KillTally, kill_count, litter, run_disk_full
from tests.reliability.map_builders import same_snapshot, track_map

from seaspline.io.map_store import load_map, read_map_snapshot, save_map
from seaspline.reliability.cli_check import check_cli
from seaspline.reliability.seeds import dem, dive

#: Saves map argv[1] or argv[2] (alternately, starting with index argv[4]) to argv[3] until
#: killed, by both entry points, printing "saving I" before and "saved I" after each save.
SAVER = """
import sys
from seaspline import load_map, save_map

maps = [load_map(sys.argv[1]), load_map(sys.argv[2])]
target, i, k = sys.argv[3], int(sys.argv[4]), 0
while True:
    print(f"saving {i}", flush=True)
    if k % 2:
        maps[i].save(target)
    else:
        save_map(maps[i], target)
    print(f"saved {i}", flush=True)
    i, k = 1 - i, k + 1
"""

#: Saves map argv[1] to argv[2] once; an OSError is printed as one line, exit 2.
SAVE_ONCE = """
import sys
from seaspline import load_map, save_map

m = load_map(sys.argv[1])
try:
    save_map(m, sys.argv[2])
except OSError as exc:
    print(f"save_map: error: {exc}", file=sys.stderr)
    sys.exit(2)
"""

PINGS = 800  # about 100 tiles, 1700 files: a save takes about 0.5 s, replacing one 2-3 s


@pytest.fixture(scope="module")
def two_maps(tmp_path_factory: pytest.TempPathFactory) -> tuple[list[Path], list[dict[str, Any]]]:
    """Two distinguishable saved maps (tracks 40 m apart) and their snapshots."""
    root = tmp_path_factory.mktemp("maps")
    paths = [
        save_map(track_map(PINGS, north_m), root / f"ref-{i}.zarr") for i, north_m in enumerate((0.0, 40.0))
    ]
    snaps = [read_map_snapshot(p) for p in paths]
    assert not same_snapshot(snaps[0], snaps[1])
    assert len(snaps[0]["tile_keys"]) > 50
    return paths, snaps


def _which(path: Path, snaps: list[dict[str, Any]]) -> int:
    """Which of ``snaps`` the store at ``path`` is, exactly (and it loads as a map)."""
    got = read_map_snapshot(path)
    load_map(path)
    for i, snap in enumerate(snaps):
        if same_snapshot(got, snap):
            return i
    raise AssertionError(f"{path} equals neither map")


def _saver(refs: list[Path], target: Path, first: int) -> subprocess.Popen[str]:
    argv = [sys.executable, "-c", SAVER, str(refs[0]), str(refs[1]), str(target), str(first)]
    return subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)


def _first_line(proc: subprocess.Popen[str]) -> str:
    assert proc.stdout is not None
    line = proc.stdout.readline().strip()
    assert line, f"the saver exited ({proc.wait()}) before its first save"
    return line


@pytest.mark.slow
def test_map_saves_killed_at_random_moments_leave_the_old_or_the_new_map(
    two_maps: tuple[list[Path], list[dict[str, Any]]], tmp_path: Path
) -> None:
    refs, snaps = two_maps
    target = tmp_path / "map.zarr"
    shutil.copytree(refs[0], target)
    # How long one save over an existing map takes here (the second one, so both entry points ran).
    probe = _saver(refs, target, 1)
    assert _first_line(probe) == "saving 1"
    assert probe.stdout is not None
    assert probe.stdout.readline().strip() == "saved 1"
    t0 = time.monotonic()
    assert probe.stdout.readline().strip() == "saving 0"
    assert probe.stdout.readline().strip() == "saved 0"
    save_s = time.monotonic() - t0
    probe.kill()
    probe.wait()
    current = _which(target, snaps)
    assert current == 0
    tally = KillTally("map save")
    rng = np.random.default_rng(18)
    for _ in range(kill_count()):
        proc = _saver(refs, target, 1 - current)
        assert _first_line(proc) == f"saving {1 - current}"
        n_litter = len(litter(target))
        time.sleep(float(rng.uniform(0.0, 1.5 * save_s)))
        proc.kill()
        rest, _ = proc.communicate(timeout=30)
        tally.mid_write += len(litter(target)) > n_litter
        lines = [f"saving {1 - current}", *rest.splitlines()]
        done = [int(line.split()[1]) for line in lines if line.startswith("saved")]
        if lines[-1].startswith("saving"):  # killed mid-save: the map before it, or the one it wrote
            old, new = (done[-1] if done else current), int(lines[-1].split()[1])
        else:  # killed between saves: the one just saved
            old, new = None, done[-1]
        tally.kills += 1
        try:
            got = _which(target, snaps)
        except Exception as exc:  # neither map, however it shows
            tally.lost.append(f"{type(exc).__name__}: {exc}")
            save_map(load_map(refs[0]), target)
            current = 0
            continue
        if got == new:
            tally.new += 1
        elif got == old:
            tally.old += 1
        else:
            tally.lost.append(f"after {lines[-2:]} the target holds map {got}")
        current = got
    tally.litter = len(litter(target))
    print(tally.line(), f"(one save {save_s:.2f} s)")
    assert not tally.lost, tally.lost
    assert tally.old > 0  # kills did land mid-save


def test_a_full_disk_fails_a_map_save_with_one_line_and_keeps_the_previous_map(
    two_maps: tuple[list[Path], list[dict[str, Any]]], tmp_path: Path
) -> None:
    refs, snaps = two_maps
    target = tmp_path / "map.zarr"
    shutil.copytree(refs[0], target)
    # The window's covariance chunk is about 116 kB: it cannot be written.
    proc = run_disk_full([sys.executable, "-c", SAVE_ONCE, str(refs[1]), str(target)], 50_000)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.splitlines()
    print(f"disk full, map save: exit {proc.returncode}: {lines}")
    assert len(lines) == 1, proc.stderr[:3000]
    assert "File too large" in lines[0] or "No space" in lines[0], lines[0]
    assert _which(target, snaps) == 0
    assert not litter(target)


def test_a_damaged_store_with_many_chunks_fails_with_one_line_and_nothing_at_exit(
    two_maps: tuple[list[Path], list[dict[str, Any]]], tmp_path: Path
) -> None:
    refs, _ = two_maps
    damaged = tmp_path / "map.zarr"
    shutil.copytree(refs[0], damaged)
    # The first of about 100 tile chunks: the others are still being decoded when it fails.
    chunk = sorted((damaged / "tiles" / "mean" / "c").rglob("*"))
    first = next(p for p in chunk if p.is_file())
    first.write_bytes(first.read_bytes()[:7] + b"garbage" + first.read_bytes()[20:])
    out = tmp_path / "result"
    argv = [
        "run",
        str(dive(tmp_path)),
        "--dem",
        str(dem(tmp_path, ".tif")),
        "--map",
        str(damaged),
        "--out",
        str(out),
    ]
    got = check_cli(argv, out, ("map.zarr",))
    assert got.kind == "error", got.detail
    assert "damaged map store" in got.detail
