"""The Water Linked DVL-A50 / A125 TCP JSON protocol (port 16171, one JSON object per line):
parsing its reports and its beam geometry (docs/live.md "Water Linked DVL").

Reports (protocol versions ``json_v1`` to ``json_v3.x``; Water Linked's
``docs/dvl/dvl-json-protocol.md`` in the ``waterlinked/docs`` repository):

- ``velocity`` (``velocity_water`` when water tracking; ``json_v1`` firmware sends it without a
  ``type``, known by :data:`JSON_V1_VELOCITY_KEYS`): ``vx vy vz`` m/s in the DVL frame
  (X forward, Y right, Z down), ``fom``, ``altitude`` m, ``velocity_valid``, ``status`` and
  ``transducers[4]`` with ``id``, ``velocity``, ``distance`` (the slant range along the beam,
  m; -1 when the echo was not decoded), ``rssi``, ``nsd``, ``beam_valid``; from ``json_v2``
  also ``covariance`` (3 x 3) and the times ``time_of_validity`` / ``time_of_transmission``
  (Unix microseconds), which stay None in ``json_v1``.
- ``position_local`` (dead reckoning): ``ts`` (Unix s), ``x y z`` m (z down), ``std`` m,
  ``roll pitch yaw`` deg, ``status``.
- ``response`` to a command (``get_config`` and the others): ``response_to``, ``success``,
  ``error_message``, ``result``.

Beam geometry (:data:`A50_BEAMS`, in transducer id order): 22.5 deg from the DVL's Z axis at
azimuths 135, 225, 315 and 45 deg from X toward Y for ids 0-3. Water Linked's documentation
shows the numbering only as a drawing; the numbers were fitted to the real A50 recordings in
``shared/data/waterlinked`` (each transducer's velocity regressed on the DVL's velocity over
2059 reports: tilts 21.9-23.3 deg, azimuths 133.9, -136.1, -42.8, 46.3 deg), which agree with
the azimuths of the ROS 2 driver ``Robotic-Decision-Making-Lab/waterlinked_dvl`` (commit
e054d9c, ``waterlinked_dvl_driver.cpp``) but not with its unit vectors, which put the beams
22.5 deg from the horizontal (docs/decisions/21-water-linked-beam-geometry.md).
"""

from __future__ import annotations

import json
import math
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from seaspline.errors import WaterLinkedFormatError
from seaspline.io.dive import Beam

F64 = NDArray[np.float64]

DEFAULT_PORT = 16171
#: The A50's beams in transducer id order, in the DVL frame (azimuth from forward toward
#: starboard, tilt from down): the body frame of :mod:`seaspline.frames` when the DVL is
#: mounted with X forward and no ``mounting_rotation_offset``.
A50_BEAMS: tuple[Beam, ...] = tuple(Beam(az, 22.5) for az in (135.0, 225.0, 315.0, 45.0))
#: Versions this parser has been checked against (others parse if their fields do).
KNOWN_FORMATS = ("json_v1", "json_v2", "json_v3", "json_v3.1", "json_v3.2")


#: The fields by which a report without a ``type`` is known as a json_v1 velocity report.
JSON_V1_VELOCITY_KEYS = frozenset({"vx", "vy", "vz", "altitude", "velocity_valid", "transducers"})


class VelocityReport(NamedTuple):
    """One velocity-and-transducer report. Ranges and beam arrays are (4,) in transducer id
    order; a range is NaN where the beam is not valid or its distance is -1."""

    vx_m_s: float
    vy_m_s: float
    vz_m_s: float
    fom_m_s: float
    altitude_m: float
    velocity_valid: bool
    status: int
    ranges_m: F64
    beam_valid: NDArray[np.bool_]
    beam_velocity_m_s: F64
    rssi_dbm: F64
    nsd_dbm: F64
    #: 3 x 3, (m/s)^2; None before json_v2.
    covariance: F64 | None
    #: Unix microseconds; None before json_v2 (and often wrong: the A50's clock may be unset).
    time_of_validity_us: int | None
    time_of_transmission_us: int | None
    #: Milliseconds since the previous velocity report.
    time_ms: float
    format: str
    water_track: bool

    @property
    def valid_beams(self) -> int:
        """Beams with a range."""
        return int(np.isfinite(self.ranges_m).sum())


class DeadReckoningReport(NamedTuple):
    """The DVL's own dead reckoning (``position_local``): metres, z down; degrees."""

    ts_s: float
    x_m: float
    y_m: float
    z_m: float
    std_m: float
    roll_deg: float
    pitch_deg: float
    yaw_deg: float
    status: int
    format: str


class CommandResponse(NamedTuple):
    """The reply to a command (``get_config`` returns the settings in ``result``)."""

    response_to: str
    success: bool
    error_message: str
    result: Any
    format: str


Report = VelocityReport | DeadReckoningReport | CommandResponse


def _num(obj: dict[str, Any], key: str, default: float | None = None) -> float:
    v = obj.get(key, default)
    if isinstance(v, bool) or not isinstance(v, int | float):
        if v is None and default is None:
            raise WaterLinkedFormatError(f"missing field {key!r}")
        raise WaterLinkedFormatError(f"field {key!r} is not a number: {v!r}")
    return float(v)


def _int(obj: dict[str, Any], key: str, default: float | None = None) -> int:
    v = _num(obj, key, default)
    if not math.isfinite(v):
        raise WaterLinkedFormatError(f"field {key!r} is not an integer: {v!r}")
    return int(v)


def _opt_int(obj: dict[str, Any], key: str) -> int | None:
    v = obj.get(key)
    if v is None:
        return None
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        raise WaterLinkedFormatError(f"field {key!r} is not a number: {v!r}")
    return int(v)


def _velocity(obj: dict[str, Any], kind: str) -> VelocityReport:
    transducers = obj.get("transducers")
    if not isinstance(transducers, list) or len(transducers) != 4:
        raise WaterLinkedFormatError(f"'transducers' must be a list of 4, got {transducers!r:.80}")
    ranges = np.full(4, np.nan)
    valid = np.zeros(4, dtype=bool)
    vel, rssi, nsd = np.full(4, np.nan), np.full(4, np.nan), np.full(4, np.nan)
    for t in transducers:
        if not isinstance(t, dict):
            raise WaterLinkedFormatError(f"a transducer is not an object: {t!r:.80}")
        tid = t.get("id")
        if not isinstance(tid, int) or isinstance(tid, bool) or not 0 <= tid <= 3:
            raise WaterLinkedFormatError(f"transducer id must be 0-3, got {tid!r}")
        ok = t.get("beam_valid")
        if not isinstance(ok, bool):
            raise WaterLinkedFormatError(f"transducer {tid}: 'beam_valid' must be true/false, got {ok!r}")
        distance = _num(t, "distance")
        valid[tid] = ok
        vel[tid], rssi[tid], nsd[tid] = (
            _num(t, "velocity"),
            _num(t, "rssi", math.nan),
            _num(t, "nsd", math.nan),
        )
        if ok and distance > 0 and math.isfinite(distance):
            ranges[tid] = distance
    cov = obj.get("covariance")
    covariance = None
    if cov is not None:
        try:
            covariance = np.asarray(cov, dtype=float)
        except (ValueError, TypeError):
            raise WaterLinkedFormatError(f"'covariance' must be 3 x 3 numbers, got {cov!r:.80}") from None
        if covariance.shape != (3, 3):
            raise WaterLinkedFormatError(f"'covariance' must be 3 x 3, got shape {covariance.shape}")
    vv = obj.get("velocity_valid")
    if not isinstance(vv, bool):
        raise WaterLinkedFormatError(f"'velocity_valid' must be true/false, got {vv!r}")
    return VelocityReport(
        vx_m_s=_num(obj, "vx"),
        vy_m_s=_num(obj, "vy"),
        vz_m_s=_num(obj, "vz"),
        fom_m_s=_num(obj, "fom"),
        altitude_m=_num(obj, "altitude"),
        velocity_valid=vv,
        status=_int(obj, "status", 0),
        ranges_m=ranges,
        beam_valid=valid,
        beam_velocity_m_s=vel,
        rssi_dbm=rssi,
        nsd_dbm=nsd,
        covariance=covariance,
        time_of_validity_us=_opt_int(obj, "time_of_validity"),
        time_of_transmission_us=_opt_int(obj, "time_of_transmission"),
        time_ms=_num(obj, "time", math.nan),
        format=str(obj.get("format", "json_v1")),
        water_track=kind == "velocity_water",
    )


def parse_report(line: str | bytes) -> Report:
    """One line of the protocol as a report.

    Raises
    ------
    WaterLinkedFormatError
        Not JSON, not an object, an unknown ``type`` or a missing or wrong-typed field; the
        message names it.
    """
    try:
        obj = json.loads(line)
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise WaterLinkedFormatError(f"not JSON: {exc}") from None
    if not isinstance(obj, dict):
        raise WaterLinkedFormatError(f"not a JSON object: {obj!r:.80}")
    kind = obj.get("type")
    fmt = str(obj.get("format", "json_v1"))
    if kind is None and obj.keys() >= JSON_V1_VELOCITY_KEYS:
        # Firmware speaking json_v1 sends its velocity reports without a "type" (and no
        # dead reckoning): a report carrying every velocity field is one.
        kind = "velocity"
    if kind in ("velocity", "velocity_water"):
        return _velocity(obj, kind)
    if kind == "position_local":
        return DeadReckoningReport(
            ts_s=_num(obj, "ts"),
            x_m=_num(obj, "x"),
            y_m=_num(obj, "y"),
            z_m=_num(obj, "z"),
            std_m=_num(obj, "std", math.nan),
            roll_deg=_num(obj, "roll"),
            pitch_deg=_num(obj, "pitch"),
            yaw_deg=_num(obj, "yaw"),
            status=_int(obj, "status", 0),
            format=fmt,
        )
    if kind == "response":
        return CommandResponse(
            response_to=str(obj.get("response_to", "")),
            success=bool(obj.get("success", False)),
            error_message=str(obj.get("error_message", "")),
            result=obj.get("result"),
            format=fmt,
        )
    if kind is None:
        keys = ", ".join(sorted(obj)[:8])
        raise WaterLinkedFormatError(
            f"no 'type' and not a json_v1 velocity report (it has {keys or 'no fields'}; a json_v1 "
            f"report has {', '.join(sorted(JSON_V1_VELOCITY_KEYS))})"
        )
    raise WaterLinkedFormatError(f"unknown report type {kind!r}")


def beam_directions_world(
    heading_deg: float, pitch_deg: float, roll_deg: float, mounting_rotation_offset_deg: float = 0.0
) -> F64:
    """World (ENU) unit vectors (4, 3) of the A50's beams in transducer id order, for the
    vehicle attitude given (degrees, :mod:`seaspline.frames` conventions) and the DVL's
    ``mounting_rotation_offset`` (its X rotated this far clockwise from the vehicle's bow)."""
    from seaspline.frames import beam_directions_world as to_world
    from seaspline.frames import beam_vectors_body

    az = [b.azimuth_deg + mounting_rotation_offset_deg for b in A50_BEAMS]
    body = beam_vectors_body(az, [b.tilt_deg for b in A50_BEAMS])
    return np.asarray(to_world(np.array([heading_deg]), np.array([pitch_deg]), np.array([roll_deg]), body)[0])


def command_line(command: str, **parameters: Any) -> bytes:
    """A command as the DVL takes it: ``{"command": ..., "parameters": {...}}`` and a newline
    (``get_config``, ``reset_dead_reckoning``, ...). seaspline sends only ``get_config``
    unless a flag asks for more."""
    obj: dict[str, Any] = {"command": command}
    if parameters:
        obj["parameters"] = parameters
    return (json.dumps(obj) + "\n").encode()
