"""An ArduSub dataflash log (``.BIN``) as the time series that calibrate
:mod:`seaspline.live.ardusub_vertical`: the mode changes, the down rangefinder, the vertical
control's CTUN, the position controller's down axis (PSCD) and terrain offset (PSOT), the
``RFTarget`` NAMED_VALUE_FLOAT (NVF) and the PARM values. Read with pymavlink's dataflash
reader; times are s from the log's ``TimeUS`` (the autopilot's boot), heights m up.

Field meanings are ArduSub's (``ArduSub/Log.cpp``, ``AC_PosControl`` and ``AP_RangeFinder``
log structures in ``ArduPilot/ardupilot``): CTUN ``DAlt`` the position target, ``Alt`` the
inertial (EKF) altitude, ``BAlt`` the barometer's, ``DSAlt`` SURFTRAK's rangefinder target,
``SAlt`` the rangefinder's (unfiltered) range, ``TAlt`` ``rangefinder_terrain_offset`` (the
inertial altitude less the 0.25 Hz filtered range), ``DCRt`` / ``CRt`` the target and the
measured climb rate in cm/s. PSCD and PSOT are positive down (m, m/s, m/s^2). The field names
are checked against the log's FMT records: a log whose CTUN lacks one is refused, not guessed.
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "ARDUSUB_MODES",
    "ControlTuning",
    "DataflashLog",
    "ModeChanges",
    "NamedFloats",
    "PositionDown",
    "Rangefinder",
    "TerrainOffset",
    "mode_segments",
    "read_dataflash",
    "summary",
]

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]

#: ArduSub's mode numbers (``ArduSub/mode.h``, ``Mode::Number``).
ARDUSUB_MODES: dict[int, str] = {
    0: "STABILIZE",
    1: "ACRO",
    2: "ALT_HOLD",
    3: "AUTO",
    4: "GUIDED",
    7: "CIRCLE",
    9: "SURFACE",
    16: "POSHOLD",
    19: "MANUAL",
    20: "MOTOR_DETECT",
    21: "SURFTRAK",
}

#: The fields each record must have in the log's FMT (a different build may rename them).
_NEEDED: dict[str, tuple[str, ...]] = {
    "MODE": ("TimeUS", "ModeNum"),
    "RFND": ("TimeUS", "Instance", "Dist", "Stat", "Orient"),
    "CTUN": ("TimeUS", "DAlt", "Alt", "BAlt", "DSAlt", "SAlt", "TAlt", "DCRt", "CRt"),
    "NVF": ("TimeUS", "Name", "Value"),
    "PSCD": ("TimeUS", "DPD", "TPD", "PD", "DVD", "TVD", "VD", "DAD", "TAD", "AD"),
    "PSOT": ("TimeUS", "TPOT", "POT", "TVOT", "VOT", "TAOT", "AOT"),
    "PARM": ("TimeUS", "Name", "Value"),
    "MSG": ("TimeUS", "Message"),
}


class ModeChanges(NamedTuple):
    """MODE records: when each mode was entered (s) and its number (:data:`ARDUSUB_MODES`)."""

    t_s: F64
    mode: I64


class Rangefinder(NamedTuple):
    """RFND records: distance (m), ``RangeFinder::Status`` (4 = Good), MAV_SENSOR_ORIENTATION
    (25 = PITCH_270, down) and instance."""

    t_s: F64
    distance_m: F64
    status: I64
    orientation: I64
    instance: I64


class ControlTuning(NamedTuple):
    """CTUN records (module docstring): altitudes m up, climb rates m/s up."""

    t_s: F64
    target_alt_m: F64
    alt_m: F64
    baro_alt_m: F64
    range_target_m: F64
    range_m: F64
    terrain_m: F64
    target_climb_m_s: F64
    climb_m_s: F64


class NamedFloats(NamedTuple):
    """NVF records of one name (e.g. ``RFTarget``)."""

    t_s: F64
    value: F64


class PositionDown(NamedTuple):
    """PSCD records, positive down: the desired (before the terrain offset), target and
    estimated position (m), velocity (m/s) and acceleration (m/s^2)."""

    t_s: F64
    desired_m: F64
    target_m: F64
    pos_m: F64
    desired_vel_m_s: F64
    target_vel_m_s: F64
    vel_m_s: F64
    desired_acc_m_s2: F64
    target_acc_m_s2: F64
    acc_m_s2: F64


class TerrainOffset(NamedTuple):
    """PSOT records, positive down: AC_PosControl's terrain offset target and the shaped offset
    (m), their velocities (m/s) and accelerations (m/s^2)."""

    t_s: F64
    target_m: F64
    offset_m: F64
    target_vel_m_s: F64
    vel_m_s: F64
    target_acc_m_s2: F64
    acc_m_s2: F64


class DataflashLog(NamedTuple):
    """What :func:`read_dataflash` read. ``params`` is each PARM's last value, ``counts`` every
    record type's count (all types, not only those read), ``texts`` the MSG records."""

    path: Path
    modes: ModeChanges
    rangefinder: Rangefinder
    ctun: ControlTuning
    rf_target: NamedFloats
    pscd: PositionDown | None
    psot: TerrainOffset | None
    params: dict[str, float]
    counts: dict[str, int]
    texts: list[tuple[float, str]]


def _col(rows: list[dict[str, Any]], name: str, scale: float = 1.0) -> F64:
    return np.array([r[name] for r in rows], dtype=np.float64) * scale


def _icol(rows: list[dict[str, Any]], name: str) -> I64:
    return np.array([r[name] for r in rows], dtype=np.int64)


def _times(rows: list[dict[str, Any]]) -> F64:
    return _col(rows, "TimeUS", 1e-6)


def read_dataflash(path: str | Path, rf_target_name: str = "RFTarget") -> DataflashLog:
    """Read the records of the module docstring from an ArduSub ``.BIN``.

    Parameters
    ----------
    path : str or Path
        The dataflash log.
    rf_target_name : str
        The NVF name of the rangefinder target.

    Returns
    -------
    DataflashLog

    Raises
    ------
    ValueError
        If a record the calibration needs (MODE, RFND, CTUN) is missing, or a record's FMT
        lacks a field this reader uses.
    """
    from pymavlink import mavutil

    path = Path(path)
    conn = mavutil.mavlink_connection(str(path))
    formats: dict[str, list[str]] = {}
    counts: dict[str, int] = {}
    rows: dict[str, list[dict[str, Any]]] = {k: [] for k in _NEEDED}
    try:
        while True:
            msg = conn.recv_match()
            if msg is None:
                break
            kind = msg.get_type()
            counts[kind] = counts.get(kind, 0) + 1
            if kind == "FMT":
                formats[msg.Name] = str(msg.Columns).split(",")
            elif kind in rows:
                rows[kind].append(msg.to_dict())
    finally:
        conn.close()
    for kind, fields in _NEEDED.items():
        if not rows[kind]:
            continue
        missing = [f for f in fields if f not in formats.get(kind, fields)]
        if missing:
            raise ValueError(f"{path}: {kind} has no field {', '.join(missing)} (FMT: {formats[kind]})")
    for kind in ("MODE", "RFND", "CTUN"):
        if not rows[kind]:
            raise ValueError(f"{path}: no {kind} records")

    m, r, c = rows["MODE"], rows["RFND"], rows["CTUN"]
    nvf = [row for row in rows["NVF"] if row["Name"] == rf_target_name]
    pscd, psot = rows["PSCD"], rows["PSOT"]
    params: dict[str, float] = {}
    for row in rows["PARM"]:
        params[str(row["Name"])] = float(row["Value"])
    return DataflashLog(
        path=path,
        modes=ModeChanges(_times(m), _icol(m, "ModeNum")),
        rangefinder=Rangefinder(
            _times(r), _col(r, "Dist"), _icol(r, "Stat"), _icol(r, "Orient"), _icol(r, "Instance")
        ),
        ctun=ControlTuning(
            _times(c),
            _col(c, "DAlt"),
            _col(c, "Alt"),
            _col(c, "BAlt"),
            _col(c, "DSAlt"),
            _col(c, "SAlt"),
            _col(c, "TAlt"),
            _col(c, "DCRt", 0.01),
            _col(c, "CRt", 0.01),
        ),
        rf_target=NamedFloats(_times(nvf), _col(nvf, "Value")),
        pscd=PositionDown(_times(pscd), *(_col(pscd, f) for f in _NEEDED["PSCD"][1:])) if pscd else None,
        psot=TerrainOffset(_times(psot), *(_col(psot, f) for f in _NEEDED["PSOT"][1:])) if psot else None,
        params=params,
        counts=counts,
        texts=[(row["TimeUS"] * 1e-6, str(row["Message"])) for row in rows["MSG"]],
    )


def mode_segments(log: DataflashLog, mode: int | None = None) -> list[tuple[int, float, float]]:
    """The log's mode segments as (mode number, start s, end s): each MODE record to the next,
    the last to the log's last CTUN (the time before the first MODE record is not a segment:
    its mode is not in the log). ``mode`` keeps only that mode's."""
    ends: Iterable[float] = [*log.modes.t_s[1:].tolist(), float(log.ctun.t_s[-1])]
    out = [
        (int(n), float(t0), float(t1)) for n, t0, t1 in zip(log.modes.mode, log.modes.t_s, ends, strict=True)
    ]
    return [s for s in out if mode is None or s[0] == mode]


def _rate_hz(t_s: F64) -> float:
    return float((t_s.size - 1) / (t_s[-1] - t_s[0])) if t_s.size > 1 else float("nan")


def summary(log: DataflashLog) -> str:
    """A few lines: the span, the modes with their times, each series' count, rate and range."""
    c, r = log.ctun, log.rangefinder
    lines = [f"{log.path.name}: {c.t_s[0]:.3f}-{c.t_s[-1]:.3f} s ({c.t_s[-1] - c.t_s[0]:.1f} s)"]
    for n, t0, t1 in mode_segments(log):
        lines.append(f"  {ARDUSUB_MODES.get(n, str(n)):>9} {t0:8.3f}-{t1:8.3f} s ({t1 - t0:5.1f} s)")
    good = r.status == 4
    lines.append(
        f"  RFND {r.t_s.size} at {_rate_hz(r.t_s):.1f} Hz, "
        f"{r.distance_m.min():.2f}-{r.distance_m.max():.2f} m, {int(good.sum())} Good, "
        f"orientations {sorted(set(r.orientation.tolist()))}"
    )
    lines.append(
        f"  CTUN {c.t_s.size} at {_rate_hz(c.t_s):.1f} Hz, Alt {c.alt_m.min():.2f}..{c.alt_m.max():.2f} m, "
        f"climb {c.climb_m_s.min():.2f}..{c.climb_m_s.max():.2f} m/s"
    )
    if log.rf_target.t_s.size:
        t = log.rf_target
        lines.append(
            f"  NVF RFTarget {t.t_s.size} at {_rate_hz(t.t_s):.1f} Hz from {t.t_s[0]:.3f} s, "
            f"{t.value.min():.2f}..{t.value.max():.2f} m"
        )
    for name, rec in (("PSCD", log.pscd), ("PSOT", log.psot)):
        if rec is not None:
            lines.append(f"  {name} {rec.t_s.size} at {_rate_hz(rec.t_s):.1f} Hz from {rec.t_s[0]:.3f} s")
    lines.append(f"  PARM {len(log.params)} names: {', '.join(sorted(log.params))}")
    lines.extend(f"  MSG {t:.3f} {text}" for t, text in log.texts)
    return "\n".join(lines)
