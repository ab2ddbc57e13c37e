"""The command line under the outcome rule: run ``seaspline ...`` as a subprocess (bounded)
and check exit status 0 or 2, exactly one line on stderr for 2, no traceback, no output
folder left behind by a failed command, and a peak RSS within
:data:`~seaspline.reliability.memory.RSS_BOUND_MB`.

The command runs inside a small Python wrapper (:data:`_PEAK`) that caps its address space at
:data:`~seaspline.reliability.memory.CLI_ADDRESS_SPACE_MB` and, at exit, writes the process's own
``VmHWM`` to a file. (The parent's ``ru_maxrss`` of a child is no use here: Linux folds the
parent's own peak into it at the child's ``exec``.)"""

from __future__ import annotations

import math
import subprocess
import sys
import tempfile
from pathlib import Path

from seaspline.reliability.memory import CLI_ADDRESS_SPACE_MB, RSS_BOUND_MB
from seaspline.reliability.outcome import Outcome

#: The command line, as the ``seaspline`` console script runs it.
SEASPLINE = [sys.executable, "-m", "seaspline.cli"]

#: ``python -c _PEAK PEAK_FILE CAP_MB PYTHON (-m MODULE | SCRIPT) ARGS...``: runs the module or
#: script as ``python`` would (``__main__``, ``sys.argv``), under the cap, and records the peak.
_PEAK = """
import atexit, resource, runpy, sys
peak_file, cap_mb = sys.argv[1], float(sys.argv[2])
def _peak():
    hwm = [ln for ln in open("/proc/self/status") if ln.startswith("VmHWM:")]
    kb = float(hwm[0].split()[1]) if hwm else resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    with open(peak_file, "w") as f:
        f.write(str(kb / 1024.0))
atexit.register(_peak)
cap = int(cap_mb * 1024**2)
resource.setrlimit(resource.RLIMIT_AS, (cap, resource.getrlimit(resource.RLIMIT_AS)[1]))
cmd = sys.argv[4:]
if cmd[0] == "-m":
    sys.argv = [cmd[1], *cmd[2:]]
    runpy.run_module(cmd[1], run_name="__main__", alter_sys=True)
else:
    sys.argv = cmd
    runpy.run_path(cmd[0], run_name="__main__")
"""


def _wrapped(command: list[str], peak_file: Path, cap_mb: float) -> list[str]:
    """``command`` (``python -m MODULE ...`` or ``python SCRIPT ...``) inside the wrapper."""
    return [command[0], "-c", _PEAK, str(peak_file), str(cap_mb), *command]


def check_cli(
    argv: list[str],
    out: Path,
    names: tuple[str, ...],
    timeout_s: float = 60.0,
    address_space_mb: float = CLI_ADDRESS_SPACE_MB,
) -> Outcome:
    """Run ``seaspline argv`` (writing ``out``) with its address space capped at
    ``address_space_mb`` and judge it by the outcome rule; the outcome's ``peak_rss_mb`` is the
    command's peak RSS."""
    with tempfile.TemporaryDirectory(prefix="seaspline-peak-") as tmp:
        peak_file = Path(tmp) / "peak"
        try:
            proc = subprocess.run(
                _wrapped([*SEASPLINE, *argv], peak_file, address_space_mb),
                capture_output=True,
                text=True,
                timeout=timeout_s,
                check=False,
            )
        except subprocess.TimeoutExpired:
            return Outcome("hang", f"no exit after {timeout_s} s: seaspline {' '.join(argv)}")
        try:
            peak_mb = float(peak_file.read_text())
        except (OSError, ValueError):  # killed before its exit handlers ran
            peak_mb = math.nan
    got = _judge(proc, out, names)
    err = proc.stderr.strip()
    if "MemoryError" in err or "memory allocation of" in err:
        cap = f"out of memory at the {address_space_mb:.0f} MB address-space cap"
        return Outcome("memory", f"{cap}: {err[-300:]}", peak_mb)
    if peak_mb > RSS_BOUND_MB:
        what = f"peak RSS {peak_mb:.0f} MB > {RSS_BOUND_MB:.0f} MB ({got.kind})"
        return Outcome("memory", f"{what}: seaspline {' '.join(argv)}", peak_mb)
    return got._replace(peak_rss_mb=peak_mb)


def _judge(proc: subprocess.CompletedProcess[str], out: Path, names: tuple[str, ...]) -> Outcome:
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
