"""The outcome-rule checker itself: each way to break the rule is flagged."""

from __future__ import annotations

import sys
import time
from pathlib import Path

from seaspline.errors import DiveFormatError
from seaspline.reliability import cli_check
from seaspline.reliability.outcome import check_call


def test_a_reader_raising_key_error_is_a_crash() -> None:
    def reader() -> None:
        raise KeyError("t_s")

    got = check_call(reader, ("samples.csv",))
    assert got.kind == "crash" and "KeyError" in got.detail


def test_a_clear_error_naming_the_file_passes_and_one_without_it_does_not() -> None:
    def good() -> None:
        raise DiveFormatError("d/samples.csv", "not a number: 'x'", line=3, column="t_s")

    def anonymous() -> None:
        raise DiveFormatError("", "not a number")

    def two_lines() -> None:
        raise DiveFormatError("d/samples.csv", "bad\nworse")

    assert check_call(good, ("samples.csv",)).kind == "error"
    assert check_call(anonymous, ("samples.csv",)).kind == "violation"
    assert check_call(two_lines, ("samples.csv",)).kind == "violation"


def test_a_reader_that_does_not_return_is_a_hang() -> None:
    finished: list[bool] = []

    def stuck() -> None:
        time.sleep(5.0)
        finished.append(True)

    got = check_call(stuck, (), timeout_s=0.2)
    # A hang, and interrupted (not judged after it returned by itself): it never finished.
    assert got.kind == "hang" and not finished


def _fake_cli(tmp_path: Path, script: str) -> list[str]:
    path = tmp_path / "fake.py"
    path.write_text(script)
    return [sys.executable, str(path)]


def test_the_cli_checker_flags_tracebacks_partial_output_hangs_and_extra_lines(tmp_path: Path) -> None:
    out = tmp_path / "result"
    cases = {
        "crash": "import sys; raise KeyError('x')",
        "violation": (
            f"import sys, os; os.mkdir({str(out)!r}); print('e in.csv', file=sys.stderr); sys.exit(2)"
        ),
        "hang": "import time; time.sleep(30)",
    }
    for kind, script in cases.items():
        cli_check.SEASPLINE[:] = _fake_cli(tmp_path, script)
        try:
            got = cli_check.check_cli([], out, ("in.csv",), timeout_s=1.0)
        finally:
            cli_check.SEASPLINE[:] = [sys.executable, "-m", "seaspline.cli"]
        assert got.kind == kind, (kind, got)
        if out.exists():
            out.rmdir()
    cli_check.SEASPLINE[:] = _fake_cli(
        tmp_path, "import sys; print('a\\nb in.csv', file=sys.stderr); sys.exit(2)"
    )
    try:
        assert cli_check.check_cli([], out, ("in.csv",)).kind == "violation"
    finally:
        cli_check.SEASPLINE[:] = [sys.executable, "-m", "seaspline.cli"]
