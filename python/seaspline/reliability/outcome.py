"""The outcome rule: a damaged input gives either a valid result or a clear one-line
:class:`~seaspline.errors.SeasplineError` (or ``OSError``) naming the file; never another
exception, a hang, a traceback, a partial output or a peak memory beyond the bound
(:data:`seaspline.reliability.memory.RSS_BOUND_MB`)."""

from __future__ import annotations

import math
import signal
import traceback
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from types import FrameType
from typing import Literal, NamedTuple

from seaspline.errors import CaseTimeoutError, SeasplineError

#: ``ok`` a valid result; ``error`` a clear error; the rest break the rule (``memory``: beyond the
#: memory bound, or out of memory at the case's address-space cap).
Kind = Literal["ok", "error", "crash", "hang", "violation", "memory"]
FAILURES: tuple[Kind, ...] = ("crash", "hang", "violation", "memory")


class Outcome(NamedTuple):
    """What one case did."""

    kind: Kind
    detail: str
    #: The case's peak RSS (a reader call: its growth; a command: the process's), MB; NaN
    #: when not measured (an in-process call).
    peak_rss_mb: float = math.nan


@contextmanager
def time_limit(seconds: float) -> Iterator[None]:
    """Raise :class:`CaseTimeoutError` in the main thread after ``seconds`` (SIGALRM)."""

    def _alarm(signum: int, frame: FrameType | None) -> None:
        raise CaseTimeoutError(f"no result after {seconds} s")

    previous = signal.signal(signal.SIGALRM, _alarm)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0.0)
        signal.signal(signal.SIGALRM, previous)


def judge_error(exc: BaseException, names: tuple[str, ...]) -> Outcome:
    """An exception raised by a reader, judged: a one-line project (or file-system) error whose
    message contains one of ``names`` (the file; empty: no file to name) is ``error``."""
    if isinstance(exc, CaseTimeoutError):
        return Outcome("hang", str(exc))
    if isinstance(exc, MemoryError):  # the case's address-space cap, or a huge allocation
        return Outcome("memory", f"MemoryError: {exc}")
    text = str(exc)
    if not isinstance(exc, SeasplineError | OSError):
        tb = "".join(traceback.format_exception(exc))
        return Outcome("crash", f"{type(exc).__name__}: {text}\n{tb}")
    if "\n" in text.strip() or not text.strip():
        return Outcome("violation", f"not one line: {type(exc).__name__}: {text!r}")
    if names and not any(n in text for n in names):
        return Outcome("violation", f"does not name the file {names[0]!r}: {text}")
    return Outcome("error", f"{type(exc).__name__}: {text}")


def check_call(call: Callable[[], object], names: tuple[str, ...], timeout_s: float = 10.0) -> Outcome:
    """Run ``call`` in-process within ``timeout_s`` and judge it by the outcome rule."""
    try:
        with time_limit(timeout_s):
            call()
    except (KeyboardInterrupt, SystemExit):
        raise
    except BaseException as exc:  # a Rust panic is a BaseException
        return judge_error(exc, names)
    return Outcome("ok", "")
