"""The kill harness can fail: a file written in place and killed mid-write is caught as lost,
and the same writer through ``atomic_path`` is not."""

from __future__ import annotations

import sys
from collections.abc import Callable
from pathlib import Path

import pytest
from tests.reliability.kill_harness import alternate_and_kill, digest, exactly_one_of, kill_count

# Writes 50 chunks of 10 kB of one letter to argv[1], 10 ms apart (0.5 s in all).
WRITER = """
import sys, time
from contextlib import nullcontext
from pathlib import Path

target, letter, atomic = Path(sys.argv[1]), sys.argv[2].encode(), sys.argv[3] == "atomic"
if atomic:
    from seaspline.io.atomic import atomic_path
    place = atomic_path(target)
else:
    place = nullcontext(target)
with place as path, open(path, "wb") as f:
    for _ in range(50):
        f.write(letter * 10_000)
        f.flush()
        time.sleep(0.01)
"""


def _commands(mode: str) -> list[Callable[[Path], list[str]]]:
    def command(letter: str) -> Callable[[Path], list[str]]:
        return lambda path: [sys.executable, "-c", WRITER, str(path), letter, mode]

    return [command("a"), command("b")]


@pytest.mark.parametrize("mode", ["in-place", "atomic"])
def test_a_write_in_place_is_caught_and_an_atomic_one_is_not(tmp_path: Path, mode: str) -> None:
    refs = []
    for letter in "ab":
        ref = tmp_path / f"ref-{letter}"
        ref.write_bytes(letter.encode() * 500_000)
        refs.append(digest(ref))
    target = tmp_path / "out.bin"
    target.write_bytes((tmp_path / "ref-a").read_bytes())
    tally = alternate_and_kill(mode, _commands(mode), target, exactly_one_of(refs), kills=8, seed=3)
    print(tally.line())
    assert tally.kills == 8
    if mode == "in-place":
        assert tally.lost, tally.line()
        assert "none of the complete outputs" in tally.lost[0]
    else:
        assert not tally.lost, tally.lost
        assert tally.old + tally.new + tally.finished == 8


def test_the_kill_count_comes_from_seaspline_kills(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("SEASPLINE_KILLS", raising=False)
    assert kill_count() == 10
    monkeypatch.setenv("SEASPLINE_KILLS", "50")
    assert kill_count() == 50
    for bad in ("0", "-3", "ten"):
        monkeypatch.setenv("SEASPLINE_KILLS", bad)
        with pytest.raises(ValueError, match="SEASPLINE_KILLS"):
            kill_count()
