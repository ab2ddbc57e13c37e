"""The kill harness the crash-safety tests share: run a writer, SIGKILL it at a random moment,
judge what it left at its output path, and count the outcomes.

``SEASPLINE_KILLS`` sets how many kills each kill test makes (default 10, the short version
CI runs; ``SEASPLINE_KILLS=50`` for the full count). Each test prints its tally (``pytest -s``
or ``-rP`` shows it): ``old`` the previous complete output was left, ``new`` the new complete
one, ``prefix`` a valid prefix (recordings), ``finished`` the writer had exited before its
kill, ``lost`` anything else (must be 0); ``mid-write`` how many kills landed while a
temporary file or folder of the writer's existed beside the output (the new one being
written, or the replaced one being removed: a kill leaves it behind), and ``litter`` the
temporary entries left beside the output after all the kills.
"""

from __future__ import annotations

import hashlib
import os
import resource
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

DEFAULT_KILLS = 10
SEASPLINE = [sys.executable, "-m", "seaspline.cli"]


def simulated_dive(out: Path) -> Path:
    """The writers' shared input: ``seaspline simulate`` of 120 s of soquel-4 (seed 3) at ``out``."""
    argv = [
        *SEASPLINE,
        "simulate",
        "--site",
        "soquel-4",
        "--duration-s",
        "120",
        "--seed",
        "3",
        "--out",
        str(out),
    ]
    subprocess.run(argv, check=True, capture_output=True)
    return out


def kill_count() -> int:
    """The number of kills per test: ``$SEASPLINE_KILLS``, default :data:`DEFAULT_KILLS`."""
    raw = os.environ.get("SEASPLINE_KILLS", "").strip()
    if not raw:
        return DEFAULT_KILLS
    if not (raw.isdigit() and int(raw) >= 1):
        raise ValueError(f"SEASPLINE_KILLS must be a positive integer, got {raw!r}")
    return int(raw)


@dataclass
class KillTally:
    """What the kills of one writer left."""

    writer: str
    kills: int = 0
    old: int = 0
    new: int = 0
    prefix: int = 0
    finished: int = 0
    mid_write: int = 0
    litter: int = 0
    #: One description per kill that left neither the old nor the new complete output.
    lost: list[str] = field(default_factory=list)

    def line(self) -> str:
        """The tally as one line."""
        return (
            f"kills {self.writer}: {self.kills} kills, old {self.old}, new {self.new}, "
            f"prefix {self.prefix}, finished before the kill {self.finished}, lost {len(self.lost)}; "
            f"mid-write {self.mid_write}, litter {self.litter}"
        )


def digest(path: Path) -> dict[str, str]:
    """SHA-256 of every file at ``path`` by relative name ("" for ``path`` itself when it is a
    file); empty when nothing is there."""
    if path.is_file():
        return {"": hashlib.sha256(path.read_bytes()).hexdigest()}
    if not path.is_dir():
        return {}
    return {
        str(p.relative_to(path)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(path.rglob("*"))
        if p.is_file()
    }


def differences(got: dict[str, str], want: dict[str, str]) -> str:
    """How digest ``got`` differs from ``want``, briefly."""
    missing = sorted(set(want) - set(got))
    extra = sorted(set(got) - set(want))
    changed = sorted(k for k in set(got) & set(want) if got[k] != want[k])
    return f"missing {missing[:4]}, extra {extra[:4]}, changed {changed[:4]}"


def exactly_one_of(refs: Sequence[dict[str, str]]) -> Callable[[Path], int]:
    """An ``identify`` for :func:`alternate_and_kill`: which of the reference digests ``refs``
    the output is byte for byte (an AssertionError naming the differences otherwise)."""

    def identify(path: Path) -> int:
        got = digest(path)
        for i, ref in enumerate(refs):
            if got == ref:
                return i
        raise AssertionError(
            f"{path} is none of the complete outputs: "
            + "; ".join(f"vs {i}: {differences(got, ref)}" for i, ref in enumerate(refs))
        )

    return identify


def litter(target: Path) -> list[Path]:
    """Temporary entries the atomic writers left beside ``target`` (``.NAME.*``)."""
    return sorted(target.parent.glob(f".{target.name}.*"))


def _state(target: Path) -> tuple[object, ...]:
    """What a writer changes at ``target``: the names beside it and in it, and its stat."""
    inside = sorted(os.listdir(target)) if target.is_dir() else []
    try:
        st = target.stat()
        stat: tuple[int, int, int] | None = (st.st_ino, st.st_size, st.st_mtime_ns)
    except FileNotFoundError:
        stat = None
    return (sorted(os.listdir(target.parent)), inside, stat)


@dataclass
class Run:
    """One run of a writer under :func:`run_and_kill`."""

    killed: bool
    #: Seconds from the start to the first and to the last change seen at the target (None:
    #: none seen).
    first_change_s: float | None
    last_change_s: float | None


def run_and_kill(argv: list[str], target: Path, delay_s: float | None, timeout_s: float = 600.0) -> Run:
    """Run ``argv``, polling ``target`` every 2 ms for changes (entries made or removed beside
    or in it, its replacement); SIGKILL it ``delay_s`` seconds after the first change, or let
    it finish when ``delay_s`` is None. A run that exits by itself must succeed."""
    seen = _state(target)
    with tempfile.TemporaryFile() as err:
        t0 = time.monotonic()
        proc = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=err)
        first: float | None = None
        last: float | None = None
        while True:
            running = proc.poll() is None
            now = time.monotonic() - t0
            state = _state(target)
            if state != seen:
                seen, last = state, now
                first = now if first is None else first
            if not running:
                break
            if first is not None and delay_s is not None and now >= first + delay_s:
                proc.send_signal(signal.SIGKILL)
                proc.wait(timeout=30)
                return Run(True, first, last)
            if now > timeout_s:
                proc.kill()
                raise AssertionError(f"{argv} ran past {timeout_s} s")
            time.sleep(0.002)
        err.seek(0)
        assert proc.returncode == 0, err.read().decode()
    return Run(False, first, last)


def alternate_and_kill(
    writer: str,
    commands: Sequence[Callable[[Path], list[str]]],
    target: Path,
    identify: Callable[[Path], int],
    kills: int,
    seed: int,
) -> KillTally:
    """Kill writers of ``target`` ``kills`` times at random moments and judge each time what is
    left.

    ``commands[i](path)`` writes complete output ``i`` (of two) to ``path``; ``identify(path)``
    says which complete output ``path`` holds (raising when it holds neither). ``target`` must
    hold a complete output to start with. Each round runs the command for the output *not*
    there, so every round is a change, and kills it at a moment uniform over its writing
    phase: from its first change at ``target`` (its first temporary entry beside or in it)
    on, for 120% of the time from the first to the last change (the old output's temporary
    name removed) that a first uninterrupted run took. A round that leaves neither output
    counts as lost, and the next round starts again from a complete output.
    """
    tally = KillTally(writer)
    rng = np.random.default_rng(seed)
    current = identify(target)
    probe = run_and_kill(commands[1 - current](target), target, None)
    assert probe.first_change_s is not None and probe.last_change_s is not None, (
        f"{writer}: {target} unchanged"
    )
    writing_s = max(probe.last_change_s - probe.first_change_s, 0.01)
    current = identify(target)
    for _ in range(kills):
        nxt = 1 - current
        n_litter = len(litter(target))
        killed = run_and_kill(commands[nxt](target), target, float(rng.uniform(0.0, 1.2 * writing_s))).killed
        tally.kills += 1
        tally.mid_write += len(litter(target)) > n_litter
        try:
            got = identify(target)
        except Exception as exc:  # neither output, however it shows
            tally.lost.append(f"{type(exc).__name__}: {exc}")
            # Start the next round from a complete output again.
            if target.is_dir():
                shutil.rmtree(target)
            else:
                target.unlink(missing_ok=True)
            run_and_kill(commands[nxt](target), target, None)
            current = identify(target)
            continue
        if not killed:
            assert got == nxt, f"{writer} finished but {target} is not its output"
            tally.finished += 1
        elif got == nxt:
            tally.new += 1
        else:
            tally.old += 1
        current = got
    tally.litter = len(litter(target))
    return tally


def limit_file_size(max_bytes: int) -> Callable[[], None]:
    """A ``preexec_fn`` for a disk that fills up: any file beyond ``max_bytes`` fails to grow
    (EFBIG, "File too large"; not the SIGXFSZ signal)."""

    def preexec() -> None:
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (max_bytes, max_bytes))

    return preexec


def run_disk_full(
    argv: list[str], max_bytes: int, timeout_s: float = 300.0
) -> subprocess.CompletedProcess[str]:
    """Run ``argv`` with files limited to ``max_bytes`` (see :func:`limit_file_size`)."""
    return subprocess.run(
        argv,
        preexec_fn=limit_file_size(max_bytes),
        capture_output=True,
        text=True,
        env={**os.environ, "PYTHONDONTWRITEBYTECODE": "1"},
        timeout=timeout_s,
    )


def error_lines(stderr: str, progress: Sequence[str] = ()) -> list[str]:
    """The non-blank lines of ``stderr`` less those of the progress bars labelled ``progress``."""
    return [line for line in stderr.splitlines() if line.strip() and not any(p in line for p in progress)]
