"""One reader case in a process of its own, its peak memory measured and capped.

Each case is forked from a fork server that has imported the readers and run none of them (no
zarr event loop, no GDAL state to inherit), so a fork costs milliseconds and a case cannot leave
anything behind for the next. The child resets its peak RSS to its current RSS
(``/proc/self/clear_refs``, 5), caps its address space at its size plus
:data:`~seaspline.reliability.memory.CASE_ADDRESS_SPACE_MB` (a reader that would take the machine
fails fast instead: ``MemoryError`` in Python, an aborted allocation in Rust), runs the call
under the outcome rule and reports the outcome and its peak RSS growth (``VmHWM`` at the end less
``VmRSS`` at the start). A child that dies without a report is judged from its exit signal and
its stderr: Rust's ``memory allocation of N bytes failed`` is ``memory``, anything else a crash.
"""

from __future__ import annotations

import multiprocessing
import os
import resource
import signal
from collections.abc import Callable
from multiprocessing.connection import Connection
from pathlib import Path
from typing import Any

from seaspline.reliability.memory import CASE_ADDRESS_SPACE_MB, reset_peak_rss, status_kb
from seaspline.reliability.outcome import Outcome, check_call

#: What the fork server imports once: the readers' modules and the libraries they import lazily
#: (else every case would import them again).
PRELOAD = [
    "seaspline.reliability.targets",
    "seaspline.io.dive",
    "seaspline.io.dem",
    "seaspline.io.map_store",
    "seaspline.io.filter_file",
    "seaspline.io.rosbag_import",
    "seaspline.io.waterlinked",
    "seaspline.io.multibeam",
    "seaspline.io.xtf_multibeam",
    "seaspline.io.gsf_multibeam",
    "pyxtf.xtf_ctypes",
    "gsfpy",
    "pyproj",
    "seaspline._core",
    "rasterio",
    "rasterio.errors",
    "rasterio.transform",
    "rasterio.warp",
    "rasterio.windows",
    "rosbags.highlevel",
    "rosbags.rosbag1",
    "rosbags.rosbag2",
    "rosbags.serde",
    "rosbags.serde.primitives",
    "rosbags.typesys.stores.ros2_humble",
    "rosbags.usertypes",
    "encodings.cp437",
]

_CTX: Any = None


def _context() -> Any:
    global _CTX
    if _CTX is None:
        _CTX = multiprocessing.get_context("forkserver")
        _CTX.set_forkserver_preload(PRELOAD)
    return _CTX


def _child(
    conn: Connection,
    read: Callable[[Path, Path], object],
    damaged: str,
    scratch: str,
    names: tuple[str, ...],
    timeout_s: float,
    stderr_path: str,
) -> None:
    fd = os.open(stderr_path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
    os.dup2(fd, 2)
    os.close(fd)
    start_kb = reset_peak_rss()
    cap = int((status_kb("VmSize") / 1024.0 + CASE_ADDRESS_SPACE_MB) * 1024**2)
    resource.setrlimit(resource.RLIMIT_AS, (cap, resource.getrlimit(resource.RLIMIT_AS)[1]))
    got = check_call(lambda: read(Path(damaged), Path(scratch)), names, timeout_s)
    growth_mb = (status_kb("VmHWM") - start_kb) / 1024.0
    conn.send((got.kind, got.detail, growth_mb))
    conn.close()


def run_reader_case(
    read: Callable[[Path, Path], object],
    damaged: Path,
    scratch: Path,
    names: tuple[str, ...],
    timeout_s: float = 10.0,
) -> Outcome:
    """``read(damaged, scratch)`` in a forked process under the outcome rule: its outcome, with
    ``peak_rss_mb`` the call's peak RSS growth (MB). ``read`` must pickle (a module-level
    function: a target's reader)."""
    ctx = _context()
    stderr_path = scratch.parent / "reader-stderr.txt"
    recv, send = ctx.Pipe(duplex=False)
    proc = ctx.Process(
        target=_child,
        args=(send, read, str(damaged), str(scratch), names, timeout_s, str(stderr_path)),
    )
    proc.start()
    send.close()
    try:
        # The child's own alarm ends a slow call; this one ends a child stuck outside Python.
        if recv.poll(timeout_s + 20.0):
            kind, detail, growth_mb = recv.recv()
            proc.join(10.0)
            return Outcome(kind, detail, float(growth_mb))
    except EOFError:  # died before reporting
        pass
    finally:
        recv.close()
    if proc.is_alive():
        proc.kill()
        proc.join()
        return Outcome("hang", f"reader process gave no result after {timeout_s + 20.0} s")
    proc.join()
    err = stderr_path.read_text(errors="replace").strip() if stderr_path.exists() else ""
    code = proc.exitcode if proc.exitcode is not None else 0
    how = f"signal {signal.Signals(-code).name}" if code < 0 else f"exit {code}"
    if "memory allocation of" in err or "MemoryError" in err:
        return Outcome("memory", f"reader process died at the address-space cap ({how}): {err[-300:]}")
    return Outcome("crash", f"reader process died ({how}): {err[-2000:]}")
