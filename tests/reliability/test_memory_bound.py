"""The memory bound of every fuzz case: the harness measures each reader call's and each
command's peak RSS and judges a case beyond :data:`RSS_BOUND_MB` as a ``memory`` failure."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest
from tests.reliability.fuzz_helpers import short_fuzz
from tests.shared_data import recording_or_skip

from seaspline.errors import DiveFormatError
from seaspline.reliability import cli_check
from seaspline.reliability.case_process import run_reader_case
from seaspline.reliability.fuzz import _judge_memory
from seaspline.reliability.memory import RSS_BOUND_MB
from seaspline.reliability.targets import TARGETS


def _touch_mb(mb: int) -> bytearray:
    block = bytearray(mb * 1024 * 1024)
    for i in range(0, len(block), 4096):  # bytearray(n) is calloc'd: touch every page
        block[i] = 1
    return block


def grows_past_the_bound(path: Path, out: Path) -> object:
    """A reader that keeps 1.3 GB while it reads, then fails cleanly."""
    held = _touch_mb(int(1.3 * RSS_BOUND_MB))
    raise DiveFormatError(str(path), f"held {len(held)} bytes")


def grows_a_little(path: Path, out: Path) -> object:
    return len(_touch_mb(100))


def runs_away(path: Path, out: Path) -> object:
    """A reader with no bound at all: the case's address-space cap stops it."""
    held = []
    while True:
        held.append(_touch_mb(256))


@pytest.mark.slow
def test_a_reader_over_the_bound_is_a_memory_failure_and_one_under_it_is_not(tmp_path: Path) -> None:
    f = tmp_path / "in.csv"
    f.write_text("x\n")
    (tmp_path / "s").mkdir()
    big = _judge_memory(run_reader_case(grows_past_the_bound, f, tmp_path / "s", ("in.csv",)))
    assert big.kind == "memory" and 1.25 * RSS_BOUND_MB < big.peak_rss_mb < 1.5 * RSS_BOUND_MB, big
    small = _judge_memory(run_reader_case(grows_a_little, f, tmp_path / "s", ("in.csv",)))
    assert small.kind == "ok" and 95.0 < small.peak_rss_mb < 200.0, small
    away = run_reader_case(runs_away, f, tmp_path / "s", ("in.csv",))
    assert away.kind == "memory" and "MemoryError" in away.detail, away


def test_a_command_over_the_bound_is_a_memory_failure(tmp_path: Path) -> None:
    script = tmp_path / "fat.py"
    script.write_text(
        "import sys\n"
        f"b = bytearray({int(1.2 * RSS_BOUND_MB)} * 1024 * 1024)\n"
        "for i in range(0, len(b), 4096): b[i] = 1\n"
        "print('in.csv: no', file=sys.stderr); sys.exit(2)\n"
    )
    saved = list(cli_check.SEASPLINE)
    cli_check.SEASPLINE[:] = [sys.executable, str(script)]
    try:
        got = cli_check.check_cli([], tmp_path / "r", ("in.csv",))
    finally:
        cli_check.SEASPLINE[:] = saved
    assert got.kind == "memory" and got.peak_rss_mb > 1.2 * RSS_BOUND_MB, got


def test_the_fuzz_summary_gives_each_targets_largest_peak(tmp_path: Path) -> None:
    recording = TARGETS["pd0"].recording
    assert recording is not None
    recording_or_skip(recording)  # the PD0 seed is a shared recording (a fresh clone has none)
    t = short_fuzz(tmp_path, "pd0", 6, cli_every=6)
    assert t.failures == 0
    summary = json.loads((tmp_path / "summary.json").read_text())["pd0"]
    assert 0.0 < summary["reader_peak_rss_mb"] < RSS_BOUND_MB
    assert 20.0 < summary["cli_peak_rss_mb"] < RSS_BOUND_MB
