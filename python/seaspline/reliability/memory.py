"""Memory bounds. Every fuzz case: a reader call may grow its process's RSS by at most
:data:`RSS_BOUND_MB`, and a command's own peak RSS is at most :data:`RSS_BOUND_MB` (beyond: a
failure of kind ``memory``; :mod:`seaspline.reliability.case_process`, :mod:`.cli_check`).
And a 2 GB sparse garbage file (made with ``truncate``, no disk used) must be
rejected without being read whole. Each reader runs in a subprocess that reports its peak
RSS (``VmHWM`` of ``/proc/self/status``; ``resource.getrusage`` where there is no /proc: it
counts the parent's size at fork, an upper bound)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import NamedTuple

from seaspline.reliability.seeds import dive

#: The bound of every fuzz case (MB): a reader call's peak RSS growth, a command's peak RSS.
RSS_BOUND_MB = 1024.0
#: A reader case's address space may grow by this much (MB) before allocations fail: well past
#: the bound (threads reserve address space they never touch), short of taking the machine.
CASE_ADDRESS_SPACE_MB = 3072.0
#: A command's address-space cap (MB): its imports alone reserve about 1 GB of it.
CLI_ADDRESS_SPACE_MB = 4096.0

BIG_BYTES = 2 * 1024**3
RSS_LIMIT_MB = 500.0
#: The address-space cap of the probe process (MB): imports need about 1 GB of it.
ADDRESS_SPACE_MB = 1800.0

_PROBE = """
import json, resource, sys
from pathlib import Path
kind, path = sys.argv[1], Path(sys.argv[2])
# A reader that does read the file whole fails fast (MemoryError) instead of taking the machine.
cap = int(float(sys.argv[3]) * 1024**2)
resource.setrlimit(resource.RLIMIT_AS, (cap, cap))
try:
    if kind == "dive":
        from seaspline.io.dive import read_dive; read_dive(path)
    elif kind == "dem":
        from seaspline.io.dem import read_dem; read_dem(path)
    elif kind == "filter":
        from seaspline.io.filter_file import load_filter; load_filter(path)
    elif kind == "pd0":
        from seaspline.io.pd0 import import_pd0; import_pd0(path, path.parent / "pd0-out")
    elif kind == "rosbag":
        from seaspline.io.rosbag_import import import_rosbag
        import_rosbag(path, path.parent / "bag-out", assume_heading_deg=0.0)
    result = "ok"
except BaseException as exc:
    result = f"{type(exc).__name__}: {exc}"
# VmHWM is this program's own peak (ru_maxrss would include the parent's size at fork).
hwm = [ln for ln in open("/proc/self/status") if ln.startswith("VmHWM:")]
kb = float(hwm[0].split()[1]) if hwm else resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
peak_mb = kb / 1024.0
print(json.dumps({"result": result, "peak_rss_mb": peak_mb}))
"""


def status_kb(field: str) -> float:
    """A ``kB`` field of ``/proc/self/status`` (``VmRSS``, ``VmHWM``, ``VmSize``); 0 without /proc."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith(field + ":"):
                    return float(line.split()[1])
    except OSError:
        pass
    return 0.0


def reset_peak_rss() -> float:
    """Reset this process's peak RSS (``VmHWM``) to its current RSS (writing 5 to
    ``/proc/self/clear_refs``, Linux 4.0+) and return that RSS, kB. Where the reset is not
    allowed the peak stays the older one, so a growth measured from here is an upper bound."""
    try:
        with open("/proc/self/clear_refs", "w") as f:
            f.write("5")
    except OSError:
        pass
    return status_kb("VmRSS")


class BigFileResult(NamedTuple):
    """One reader on a 2 GB sparse file."""

    kind: str
    result: str
    peak_rss_mb: float
    seconds_limit_hit: bool


def sparse_file(path: Path, head: bytes = b"", size_bytes: int = BIG_BYTES) -> Path:
    """``head`` followed by zeros up to ``size_bytes`` (a sparse file: nothing is written)."""
    with open(path, "wb") as f:
        f.write(head)
        f.truncate(size_bytes)
    return path


def big_inputs(folder: Path) -> dict[str, Path]:
    """The 2 GB inputs: samples.csv (a valid header, then NULs), dem.tif, filter.npz, PD0, bag."""
    d = dive(folder)
    header = (d / "samples.csv").read_bytes().split(b"\n", 1)[0] + b"\n"
    sparse_file(d / "samples.csv", header)
    return {
        "dive": d,
        "dem": sparse_file(folder / "big.tif", b"II*\x00"),
        "filter": sparse_file(folder / "big.npz", b"PK\x03\x04"),
        "pd0": sparse_file(folder / "big.pd0", b"\x7f\x7f"),
        "rosbag": sparse_file(folder / "big.bag", b"#ROSBAG V2.0\n"),
    }


def check_big(kind: str, path: Path, timeout_s: float = 60.0) -> BigFileResult:
    """Run the ``kind`` reader on ``path`` in a subprocess; its result and peak RSS."""
    try:
        proc = subprocess.run(
            [sys.executable, "-c", _PROBE, kind, str(path), str(ADDRESS_SPACE_MB)],
            capture_output=True,
            text=True,
            timeout=timeout_s,
            check=False,
        )
    except subprocess.TimeoutExpired:
        return BigFileResult(kind, f"no result after {timeout_s} s", float("nan"), True)
    try:
        got = json.loads(proc.stdout.strip().splitlines()[-1])
    except (IndexError, json.JSONDecodeError):
        return BigFileResult(
            kind, f"exit {proc.returncode}: {proc.stderr.strip()[-300:]}", float("nan"), False
        )
    return BigFileResult(kind, str(got["result"]), float(got["peak_rss_mb"]), False)
