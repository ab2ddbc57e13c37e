"""The command line under the outcome rule: run ``seaspline ...`` as a subprocess (bounded)
and check exit status 0 or 2, exactly one line on stderr for 2, no traceback, and no output
folder left behind by a failed command."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from seaspline.reliability.outcome import Outcome

#: The command line, as the ``seaspline`` console script runs it.
SEASPLINE = [sys.executable, "-m", "seaspline.cli"]


def check_cli(argv: list[str], out: Path, names: tuple[str, ...], timeout_s: float = 60.0) -> Outcome:
    """Run ``seaspline argv`` (writing ``out``) and judge it by the outcome rule."""
    try:
        proc = subprocess.run(
            [*SEASPLINE, *argv], capture_output=True, text=True, timeout=timeout_s, check=False
        )
    except subprocess.TimeoutExpired:
        return Outcome("hang", f"no exit after {timeout_s} s: seaspline {' '.join(argv)}")
    err = proc.stderr.strip()
    if "Traceback" in err:
        return Outcome("crash", f"exit {proc.returncode}, traceback:\n{err}")
    if proc.returncode == 0:
        return Outcome("ok", "")
    if proc.returncode != 2:
        return Outcome("crash", f"exit {proc.returncode}: {err}")
    lines = [ln for ln in err.splitlines() if ln.strip()]
    if len(lines) != 1:
        return Outcome("violation", f"{len(lines)} lines on stderr: {err!r:.500}")
    if names and not any(n in lines[0] for n in names):
        return Outcome("violation", f"does not name the file {names[0]!r}: {lines[0]}")
    if out.exists():
        return Outcome("violation", f"exit 2 but left {out}: {lines[0]}")
    return Outcome("error", lines[0])
