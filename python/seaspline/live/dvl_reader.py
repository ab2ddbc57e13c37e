"""The Water Linked DVL as a stream of reports: :class:`WaterLinkedReader` connects (and
reconnects), sends ``get_config`` on every connection and keeps the reply, and yields each
velocity and dead-reckoning report with its monotonic receive time. A line that is not a
report is counted by reason (:class:`LineCounts`) and skipped, never fatal; when the lines
arriving are all unusable for :data:`SILENT_UNUSABLE_S` (or :data:`SILENT_UNUSABLE_LINES` of
them), the first kind is named once in a warning, so a DVL whose protocol is not understood
never reads as a quiet "0 pings". The DVL's settings are never changed."""

from __future__ import annotations

import logging
import socket
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Any, NamedTuple

from seaspline.errors import WaterLinkedFormatError
from seaspline.io.waterlinked import (
    DEFAULT_PORT,
    CommandResponse,
    DeadReckoningReport,
    VelocityReport,
    command_line,
    parse_report,
)
from seaspline.live.lines import TcpLineReader

log = logging.getLogger(__name__)

#: Unusable lines arriving this long (s) with no report since the first of them are named.
SILENT_UNUSABLE_S = 1.0
#: ... or this many of them, whichever comes first.
SILENT_UNUSABLE_LINES = 5


def unusable_reason(exc: WaterLinkedFormatError) -> str:
    """The kind of an unusable line: the parser's message up to its first detail."""
    text = str(exc)
    for sep in (" (", ": "):
        if sep in text:
            text = text.split(sep, 1)[0]
    return text[:80]


@dataclass
class LineCounts:
    """What the DVL sent: lines read, lines parsed (reports and replies to commands), and the
    unusable lines by reason."""

    read: int = 0
    parsed: int = 0
    unusable: dict[str, int] = field(default_factory=dict)
    #: The last unusable line's whole message.
    last_error: str = ""

    def line(self) -> str:
        """One line for the live summary."""
        out = f"DVL: {self.read} lines read, {self.parsed} parsed (reports and replies)"
        if self.unusable:
            parts = ", ".join(
                f"{n} {reason}" for reason, n in sorted(self.unusable.items(), key=lambda kv: -kv[1])
            )
            out += f", {sum(self.unusable.values())} unusable ({parts}; the last: {self.last_error:.160})"
        return out


class Received(NamedTuple):
    """A report and when it arrived (``time.monotonic()``, s)."""

    t_receive_s: float
    report: VelocityReport | DeadReckoningReport


class WaterLinkedReader:
    """Reports from a Water Linked DVL-A50 / A125 at ``host:port`` (default 16171)."""

    def __init__(
        self,
        host: str,
        port: int = DEFAULT_PORT,
        raw: Callable[[float, bytes], None] | None = None,
        **tcp: Any,
    ) -> None:
        self.lines = TcpLineReader(host, port, on_connect=self._on_connect, **tcp)
        #: Called with every line as received (the recording's raw stream).
        self.raw = raw
        self.counts = LineCounts()
        #: The warning naming unusable lines was given (once a connection).
        self._silent_warned = False
        self._unusable_since: tuple[float, int] | None = None  # (first receive time, count)
        #: The reply to the last ``get_config`` (its ``result``), None until one arrives.
        self.config: Any = None

    def _on_connect(self, sock: socket.socket) -> None:
        self._silent_warned, self._unusable_since = False, None  # each connection is judged anew
        try:
            sock.sendall(command_line("get_config"))
        except OSError as exc:
            log.warning("could not send get_config: %s", exc)

    def reports(self, stop: Callable[[], bool] = lambda: False) -> Iterator[Received]:
        """Velocity and dead-reckoning reports until ``stop()`` is true."""
        for t, line in self.lines.lines(stop):
            if self.raw is not None:
                self.raw(t, line)
            c = self.counts
            c.read += 1
            try:
                report = parse_report(line)
            except WaterLinkedFormatError as exc:
                reason = unusable_reason(exc)
                c.unusable[reason] = c.unusable.get(reason, 0) + 1
                c.last_error = str(exc)
                self._note_unusable(t, reason)
                continue
            c.parsed += 1
            self._unusable_since = None
            if isinstance(report, CommandResponse):
                if report.response_to == "get_config":
                    self.config = report.result
                    log.info("DVL configuration: %s", report.result)
                continue
            yield Received(t, report)

    @property
    def bad_lines(self) -> int:
        """Lines that were not reports."""
        return sum(self.counts.unusable.values())

    @property
    def last_error(self) -> str:
        """The last unusable line's message."""
        return self.counts.last_error

    def _note_unusable(self, t: float, reason: str) -> None:
        first_t, n = self._unusable_since or (t, 0)
        self._unusable_since = (first_t, n + 1)
        if self._silent_warned:
            return
        if t - first_t >= SILENT_UNUSABLE_S or n + 1 >= SILENT_UNUSABLE_LINES:
            self._silent_warned = True
            log.warning(
                "the DVL sends lines seaspline cannot use: %d in a row, %s (the last: %.160s); "
                'check the DVL\'s protocol version (docs/live.md "Water Linked DVL")',
                n + 1,
                reason,
                self.counts.last_error,
            )

    def close(self) -> None:
        """Close the connection."""
        self.lines.close()
