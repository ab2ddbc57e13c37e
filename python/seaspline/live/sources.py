"""The live inputs as the command line names them (``--dvl``), parsed once with errors that
say what was expected:

- ``waterlinked:HOST[:PORT]`` (default port 16171);
- ``pd0:tcp:HOST:PORT``, ``pd0:serial:DEVICE:BAUD``, ``pd0:file:PATH`` (a file replayed at
  its own pace);

and the navigation (``--nav``): ``mavlink``, ``dvl``, or ``usbl:udp:[HOST:]PORT`` (listen)
/ ``usbl:tcp:HOST:PORT`` (connect) for NMEA GGA.
"""

from __future__ import annotations

from typing import Literal, NamedTuple

from seaspline.errors import LiveConfigError
from seaspline.io.waterlinked import DEFAULT_PORT

DvlKind = Literal["waterlinked", "pd0-tcp", "pd0-serial", "pd0-file"]


class DvlSource(NamedTuple):
    """Where the DVL's data come from."""

    kind: DvlKind
    host: str = ""
    port: int = 0
    device: str = ""
    baud: int = 0
    path: str = ""


def _port(text: str, spec: str) -> int:
    try:
        port = int(text)
    except ValueError:
        raise LiveConfigError(f"{spec!r}: port {text!r} is not a number") from None
    if not 0 < port < 65536:
        raise LiveConfigError(f"{spec!r}: port {port} is not in 1-65535")
    return port


def parse_dvl_source(spec: str) -> DvlSource:
    """``spec`` as a :class:`DvlSource`; :class:`LiveConfigError` names what is wrong."""
    usage = "waterlinked:HOST[:PORT], pd0:tcp:HOST:PORT, pd0:serial:DEVICE:BAUD or pd0:file:PATH"
    kind, _, rest = spec.partition(":")
    if kind == "waterlinked":
        host, _, port = rest.partition(":")
        if not host:
            raise LiveConfigError(f"--dvl {spec!r}: no host; expected {usage}")
        return DvlSource("waterlinked", host=host, port=_port(port, spec) if port else DEFAULT_PORT)
    if kind == "pd0":
        how, _, where = rest.partition(":")
        if how == "tcp":
            host, _, port = where.rpartition(":")
            if not host or not port:
                raise LiveConfigError(f"--dvl {spec!r}: expected pd0:tcp:HOST:PORT")
            return DvlSource("pd0-tcp", host=host, port=_port(port, spec))
        if how == "serial":
            device, _, baud = where.rpartition(":")
            if not device or not baud.isdigit() or int(baud) <= 0:
                raise LiveConfigError(
                    f"--dvl {spec!r}: expected pd0:serial:DEVICE:BAUD (e.g. /dev/ttyUSB0:115200)"
                )
            return DvlSource("pd0-serial", device=device, baud=int(baud))
        if how == "file":
            if not where:
                raise LiveConfigError(f"--dvl {spec!r}: expected pd0:file:PATH")
            return DvlSource("pd0-file", path=where)
    raise LiveConfigError(f"--dvl {spec!r}: expected {usage}")


class NavInput(NamedTuple):
    """Where position comes from: ``mavlink``, ``dvl`` or ``usbl`` (with its transport)."""

    kind: Literal["mavlink", "dvl", "usbl"]
    transport: str = ""
    host: str = ""
    port: int = 0


def parse_nav_source(spec: str) -> NavInput:
    """``--nav`` as a :class:`NavInput`; :class:`LiveConfigError` names what is wrong."""
    usage = "mavlink, dvl, usbl:udp:[HOST:]PORT or usbl:tcp:HOST:PORT"
    if spec in ("mavlink", "dvl"):
        return NavInput(spec)  # type: ignore[arg-type]
    kind, _, rest = spec.partition(":")
    if kind == "usbl":
        transport, _, where = rest.partition(":")
        host, _, port = where.rpartition(":")
        if transport == "udp" and port:
            return NavInput("usbl", "udp", host or "0.0.0.0", _port(port, spec))
        if transport == "tcp" and host and port:
            return NavInput("usbl", "tcp", host, _port(port, spec))
    raise LiveConfigError(f"--nav {spec!r}: expected {usage}")
