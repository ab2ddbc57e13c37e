"""The Water Linked DVL as a stream of reports: :class:`WaterLinkedReader` connects (and
reconnects), sends ``get_config`` on every connection and keeps the reply, and yields each
velocity and dead-reckoning report with its monotonic receive time. A line that is not a
report is counted (``bad_lines``, with the last error) and skipped, never fatal. The DVL's
settings are never changed."""

from __future__ import annotations

import logging
import socket
from collections.abc import Callable, Iterator
from typing import Any, NamedTuple

from seaspline.live.lines import TcpLineReader
from seaspline.live.waterlinked import (
    DEFAULT_PORT,
    CommandResponse,
    DeadReckoningReport,
    VelocityReport,
    WaterLinkedFormatError,
    command_line,
    parse_report,
)

log = logging.getLogger(__name__)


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
        self.bad_lines = 0
        self.last_error = ""
        #: The reply to the last ``get_config`` (its ``result``), None until one arrives.
        self.config: Any = None

    def _on_connect(self, sock: socket.socket) -> None:
        try:
            sock.sendall(command_line("get_config"))
        except OSError as exc:
            log.warning("could not send get_config: %s", exc)

    def reports(self, stop: Callable[[], bool] = lambda: False) -> Iterator[Received]:
        """Velocity and dead-reckoning reports until ``stop()`` is true."""
        for t, line in self.lines.lines(stop):
            if self.raw is not None:
                self.raw(t, line)
            try:
                report = parse_report(line)
            except WaterLinkedFormatError as exc:
                self.bad_lines += 1
                self.last_error = str(exc)
                continue
            if isinstance(report, CommandResponse):
                if report.response_to == "get_config":
                    self.config = report.result
                    log.info("DVL configuration: %s", report.result)
                continue
            yield Received(t, report)

    def close(self) -> None:
        """Close the connection."""
        self.lines.close()
