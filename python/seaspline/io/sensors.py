"""The dive folder's sensor store (docs/formats.md "Sensor store"): range sensors beside the
DVL of ``samples.csv``, each listed in ``dive.json`` ``sensors`` with its geometry, noise model
and provenance, its pings in an array file of the folder (``sensors/<id>.npz``).

A ping of a sensor is a ray set (:class:`RaySet`): the time, the transducer's position in the
dive's world frame (ENU metres in ``dive.json`` ``crs``), one unit direction (world ENU) and
one range per ray, and each ray's one-sigma range noise. A sounding the sonar's processing
ray-traced through a sound-velocity profile is stored as the straight chord from the origin to
it (direction = unit(sounding - origin), range = |sounding - origin|), so that origin +
range x direction is the sounding.

Reading validates every value and names the file and the offending value
(:class:`~seaspline.errors.SensorFormatError`); the arrays are read only when a sensor's
pings are first asked for (:attr:`Sensor.data`). A dive folder without ``sensors`` has none."""

from __future__ import annotations

import json
import math
import os
import re
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from seaspline.errors import SensorFormatError
from seaspline.io.atomic import atomic_path

F64 = NDArray[np.float64]
#: The ``format`` entry of a sensor's array file.
FORMAT = "seaspline-sensor/1"
#: The kinds of sensor a store may hold.
KINDS = ("multibeam",)
#: A sensor id: what a file name and a JSON key can carry safely.
ID_PATTERN = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$")
#: How far a direction's length may be from 1 (float32 storage gives ~1e-7).
UNIT_TOLERANCE = 1e-6
#: The arrays of a sensor file, each with its shape's names.
ARRAYS = {
    "t_s": ("n",),
    "origin_m": ("n", "3"),
    "directions": ("n", "k", "3"),
    "ranges_m": ("n", "k"),
    "sigma_m": ("n", "k"),
}


@dataclass(frozen=True)
class SensorNoise:
    """A sensor's one-sigma noise model: a range error of ``range_m`` plus ``range_frac`` of
    the range, and a pointing error of ``angle_deg`` (across the ray: r x angle in radians)."""

    range_m: float = 0.05
    range_frac: float = 0.002
    angle_deg: float = 0.1

    def sigma_m(self, ranges_m: F64) -> F64:
        """Each ray's one-sigma range noise, m: the three terms added in quadrature,
        sqrt(range_m^2 + (range_frac r)^2 + (r angle_rad)^2); NaN where the range is NaN."""
        r = np.asarray(ranges_m, dtype=float)
        angle = math.radians(self.angle_deg)
        return np.asarray(np.sqrt(self.range_m**2 + (self.range_frac * r) ** 2 + (r * angle) ** 2))


@dataclass(frozen=True)
class SensorMeta:
    """One entry of ``dive.json`` ``sensors``."""

    #: Unique in the dive; names the array file by default (``sensors/<id>.npz``).
    id: str
    #: One of :data:`KINDS`.
    kind: str
    #: The array file, relative to the dive folder (POSIX separators).
    file: str
    #: The transducer's lever arm [forward, starboard, down] from the navigated point, m.
    lever_arm_body_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    #: The transducer's mounting roll, pitch, yaw relative to the body axes, deg.
    mount_rpy_deg: tuple[float, float, float] = (0.0, 0.0, 0.0)
    noise: SensorNoise = field(default_factory=SensorNoise)
    #: Provenance (original file name, sha256, reader, sound speed, ...): kept as written.
    source: Mapping[str, Any] = field(default_factory=dict, hash=False)

    def as_json(self) -> dict[str, Any]:
        """The ``dive.json`` entry."""
        return {
            "id": self.id,
            "kind": self.kind,
            "file": self.file,
            "lever_arm_body_m": list(self.lever_arm_body_m),
            "mount_rpy_deg": list(self.mount_rpy_deg),
            "noise": {
                "range_m": self.noise.range_m,
                "range_frac": self.noise.range_frac,
                "angle_deg": self.noise.angle_deg,
            },
            "source": dict(self.source),
        }


class RaySet(NamedTuple):
    """One ping of a range sensor: k rays from one origin at one time."""

    #: Time, s (the clock of ``samples.csv``).
    t_s: float
    #: The transducer's position (3,), ENU metres in the dive's CRS frame.
    origin_m: F64
    #: Unit ray directions (k, 3), world ENU (NaN rows for padding).
    directions: F64
    #: Ranges along the rays (k,), m; NaN where a beam has no sounding.
    ranges_m: F64
    #: One-sigma range noise per ray (k,), m.
    sigma_m: F64
    sensor_id: str

    def points_m(self) -> F64:
        """The soundings (k, 3): origin + range x direction (NaN where the range is NaN)."""
        return np.asarray(self.origin_m[None, :] + self.ranges_m[:, None] * self.directions)


@dataclass(frozen=True)
class SensorData:
    """A sensor's pings as arrays: n pings padded to k rays (see :data:`ARRAYS`)."""

    sensor_id: str
    t_s: F64
    origin_m: F64
    directions: F64
    ranges_m: F64
    sigma_m: F64

    def __len__(self) -> int:
        return len(self.t_s)

    def ping(self, i: int) -> RaySet:
        """Ping ``i`` as a :class:`RaySet` (its rays with a range only, in beam order)."""
        keep = np.isfinite(self.ranges_m[i])
        return RaySet(
            float(self.t_s[i]),
            self.origin_m[i],
            self.directions[i][keep],
            self.ranges_m[i][keep],
            self.sigma_m[i][keep],
            self.sensor_id,
        )

    def __iter__(self) -> Iterator[RaySet]:
        return (self.ping(i) for i in range(len(self)))

    def points_m(self) -> F64:
        """Every sounding (n, k, 3): origin + range x direction, NaN where there is none."""
        return np.asarray(self.origin_m[:, None, :] + self.ranges_m[..., None] * self.directions)


@dataclass
class Sensor:
    """A sensor of a dive folder: its ``dive.json`` entry and, read on first use, its pings."""

    meta: SensorMeta
    path: Path
    _data: SensorData | None = field(default=None, repr=False)

    @property
    def data(self) -> SensorData:
        """The pings (read and validated from :attr:`path` on first use)."""
        if self._data is None:
            self._data = read_sensor_file(self.path, self.meta.id)
        return self._data


def _number(value: Any, where: Path, key: str, minimum: float | None = None) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise SensorFormatError(where, f"{key} must be a finite number, got {value!r}")
    if minimum is not None and value < minimum:
        raise SensorFormatError(where, f"{key} must be >= {minimum:g}, got {value!r}")
    return float(value)


def _triple(value: Any, where: Path, key: str) -> tuple[float, float, float]:
    if not isinstance(value, list) or len(value) != 3:
        raise SensorFormatError(where, f"{key} must be a list of 3 numbers, got {value!r}")
    a, b, c = (_number(v, where, f"{key}[{i}]") for i, v in enumerate(value))
    return (a, b, c)


def parse_sensor_meta(raw: Any, where: Path, index: int) -> SensorMeta:
    """One ``sensors`` entry of ``dive.json`` (``where``) validated."""
    key = f"sensors[{index}]"
    if not isinstance(raw, dict):
        raise SensorFormatError(where, f"{key} must be an object, got {raw!r}")
    sid = raw.get("id")
    if not isinstance(sid, str) or not ID_PATTERN.match(sid):
        raise SensorFormatError(where, f"{key}.id must match {ID_PATTERN.pattern}, got {sid!r}")
    kind = raw.get("kind")
    if kind not in KINDS:
        raise SensorFormatError(where, f"{key}.kind must be one of {', '.join(KINDS)}, got {kind!r}")
    file = raw.get("file", f"sensors/{sid}.npz")
    if not isinstance(file, str) or not file or file.startswith("/") or ".." in Path(file).parts:
        raise SensorFormatError(where, f"{key}.file must be a path inside the dive folder, got {file!r}")
    noise_raw = raw.get("noise", {})
    if not isinstance(noise_raw, dict):
        raise SensorFormatError(where, f"{key}.noise must be an object, got {noise_raw!r}")
    unknown = set(noise_raw) - set(SensorNoise.__dataclass_fields__)
    if unknown:
        raise SensorFormatError(where, f"{key}.noise has unknown keys {sorted(unknown)}")
    noise = SensorNoise(**{k: _number(v, where, f"{key}.noise.{k}", 0.0) for k, v in noise_raw.items()})
    source = raw.get("source", {})
    if not isinstance(source, dict):
        raise SensorFormatError(where, f"{key}.source must be an object, got {source!r}")
    return SensorMeta(
        id=sid,
        kind=kind,
        file=file,
        lever_arm_body_m=_triple(
            raw.get("lever_arm_body_m", [0.0, 0.0, 0.0]), where, f"{key}.lever_arm_body_m"
        ),
        mount_rpy_deg=_triple(raw.get("mount_rpy_deg", [0.0, 0.0, 0.0]), where, f"{key}.mount_rpy_deg"),
        noise=noise,
        source=source,
    )


def sensors_from_meta(dive_dir: str | os.PathLike[str], raw: Any) -> list[Sensor]:
    """The sensors of ``dive.json``'s ``sensors`` value ``raw`` (None: no sensors) of the dive
    folder ``dive_dir``; the arrays are not read."""
    d = Path(dive_dir)
    where = d / "dive.json"
    if raw is None:
        return []
    if not isinstance(raw, list):
        raise SensorFormatError(where, f"sensors must be a list, got {raw!r}")
    metas = [parse_sensor_meta(r, where, i) for i, r in enumerate(raw)]
    seen: set[str] = set()
    files: set[str] = set()
    for m in metas:
        if m.id in seen:
            raise SensorFormatError(where, f"sensors: id {m.id!r} appears twice")
        if m.file in files:
            raise SensorFormatError(where, f"sensors: file {m.file!r} appears twice")
        seen.add(m.id)
        files.add(m.file)
    return [Sensor(m, d / m.file) for m in metas]


def read_sensors(dive_dir: str | os.PathLike[str]) -> list[Sensor]:
    """The sensors of a dive folder (``dive.json`` ``sensors``; [] without it), validated; each
    sensor's pings are read on first use of :attr:`Sensor.data`."""
    from seaspline.io.dive import read_meta

    meta = read_meta(Path(dive_dir) / "dive.json")
    return sensors_from_meta(dive_dir, meta.extra.get("sensors"))


def _bad_index(mask: NDArray[np.bool_]) -> str:
    """The first True element of ``mask`` as ``[i, j]``."""
    idx = np.unravel_index(int(np.argmax(mask)), mask.shape)
    return "[" + ", ".join(str(int(i)) for i in idx) + "]"


def validate_arrays(where: Path, arrays: Mapping[str, Any]) -> dict[str, F64]:
    """The five arrays of a sensor file checked (shapes, finiteness, unit directions, positive
    ranges and sigmas, non-decreasing times) and returned as float64; the first problem is a
    :class:`SensorFormatError` naming ``where`` and the value."""
    out: dict[str, F64] = {}
    for name, dims in ARRAYS.items():
        if name not in arrays:
            raise SensorFormatError(where, f"missing array {name!r} (has {', '.join(sorted(arrays))})")
        a = np.asarray(arrays[name])
        if a.dtype.kind not in "fiu":
            raise SensorFormatError(where, f"{name} must hold numbers, got dtype {a.dtype}")
        if a.ndim != len(dims):
            raise SensorFormatError(where, f"{name} must be ({', '.join(dims)}), got shape {a.shape}")
        out[name] = np.asarray(a, dtype=np.float64)
    n = len(out["t_s"])
    k = out["ranges_m"].shape[1]
    want = {"t_s": (n,), "origin_m": (n, 3), "directions": (n, k, 3), "ranges_m": (n, k), "sigma_m": (n, k)}
    for name, shape in want.items():
        if out[name].shape != shape:
            raise SensorFormatError(
                where, f"{name} has shape {out[name].shape}, expected {shape} for {n} pings of {k} rays"
            )
    t, origin, dirs, ranges, sigma = (out[k_] for k_ in ARRAYS)
    if not np.all(np.isfinite(t)):
        i = int(np.argmax(~np.isfinite(t)))
        raise SensorFormatError(where, f"t_s[{i}] is {t[i]}; times must be finite")
    if n > 1 and np.any(np.diff(t) < 0):
        i = int(np.argmax(np.diff(t) < 0)) + 1
        raise SensorFormatError(
            where, f"t_s[{i}] = {float(t[i])!r} is before t_s[{i - 1}] = {float(t[i - 1])!r}"
        )
    if not np.all(np.isfinite(origin)):
        bad = ~np.isfinite(origin)
        raise SensorFormatError(
            where, f"origin_m{_bad_index(bad)} is {origin[bad][0]}; an origin must be finite"
        )
    has = ~np.isnan(ranges)
    bad_r = has & ~(np.isfinite(ranges) & (ranges > 0))
    if bad_r.any():
        raise SensorFormatError(
            where,
            f"ranges_m{_bad_index(bad_r)} is {ranges[bad_r][0]}; a range must be > 0 and finite, or NaN",
        )
    norm = np.linalg.norm(dirs, axis=-1)
    bad_d = has & ~(np.abs(norm - 1.0) <= UNIT_TOLERANCE)
    if bad_d.any():
        raise SensorFormatError(
            where,
            f"directions{_bad_index(bad_d)} has length {float(norm[bad_d][0]):.9g}; "
            f"a ray's direction must be a unit vector (within {UNIT_TOLERANCE:g})",
        )
    bad_s = has & ~(np.isfinite(sigma) & (sigma > 0))
    if bad_s.any():
        raise SensorFormatError(
            where, f"sigma_m{_bad_index(bad_s)} is {sigma[bad_s][0]}; a ray's sigma must be > 0 and finite"
        )
    return out


def read_sensor_file(path: str | os.PathLike[str], sensor_id: str) -> SensorData:
    """A sensor's array file, validated (:func:`validate_arrays`)."""
    p = Path(path)
    try:
        with np.load(p, allow_pickle=False) as z:
            arrays = {name: z[name] for name in z.files}
    except FileNotFoundError:
        raise SensorFormatError(p, "missing (dive.json sensors lists it)") from None
    except (OSError, ValueError, EOFError) as exc:
        raise SensorFormatError(p, f"not a readable .npz ({exc})") from None
    except Exception as exc:  # zipfile.BadZipFile and zlib.error from a damaged archive
        raise SensorFormatError(p, f"not a readable .npz ({type(exc).__name__}: {exc})") from None
    fmt = arrays.pop("format", None)
    if fmt is None or str(fmt) != FORMAT:
        raise SensorFormatError(
            p, f"format is {None if fmt is None else str(fmt)!r}; this version reads {FORMAT!r}"
        )
    stored_id = arrays.pop("sensor_id", None)
    if stored_id is not None and str(stored_id) != sensor_id:
        raise SensorFormatError(
            p, f"holds sensor {str(stored_id)!r}, but dive.json lists it for {sensor_id!r}"
        )
    v = validate_arrays(p, arrays)
    return SensorData(sensor_id, v["t_s"], v["origin_m"], v["directions"], v["ranges_m"], v["sigma_m"])


def pad_pings(pings: Sequence[RaySet]) -> SensorData:
    """Ray sets of one sensor as arrays padded with NaN to the largest ping's ray count."""
    if not pings:
        raise ValueError("no pings")
    n, k = len(pings), max(len(p.ranges_m) for p in pings)
    dirs = np.full((n, k, 3), np.nan)
    ranges = np.full((n, k), np.nan)
    sigma = np.full((n, k), np.nan)
    for i, p in enumerate(pings):
        m = len(p.ranges_m)
        dirs[i, :m], ranges[i, :m], sigma[i, :m] = p.directions, p.ranges_m, p.sigma_m
    return SensorData(
        pings[0].sensor_id,
        np.array([p.t_s for p in pings], dtype=float),
        np.array([p.origin_m for p in pings], dtype=float),
        dirs,
        ranges,
        sigma,
    )


def write_sensor(dive_dir: str | os.PathLike[str], meta: SensorMeta, data: SensorData) -> Path:
    """Write a sensor's array file into the dive folder ``dive_dir`` atomically, after checking
    the arrays as :func:`read_sensor_file` would; returns its path. The caller lists ``meta`` in
    ``dive.json`` (:func:`add_sensor_entries`)."""
    path = Path(dive_dir) / meta.file
    if data.sensor_id != meta.id:
        raise SensorFormatError(path, f"data of sensor {data.sensor_id!r} written as {meta.id!r}")
    arrays = {name: getattr(data, name) for name in ARRAYS}
    v = validate_arrays(path, arrays)
    with atomic_path(path, suffix=".npz") as tmp:
        contents: dict[str, Any] = {"format": np.array(FORMAT), "sensor_id": np.array(meta.id), **v}
        np.savez_compressed(tmp, **contents)
    return path


def add_sensor_entries(dive_meta_extra: dict[str, Any], metas: Sequence[SensorMeta]) -> None:
    """Put ``metas`` into a :class:`~seaspline.io.dive.DiveMeta`'s ``extra`` as dive.json
    ``sensors`` (replacing an entry of the same id)."""
    current = [s for s in dive_meta_extra.get("sensors", []) if s.get("id") not in {m.id for m in metas}]
    dive_meta_extra["sensors"] = current + [m.as_json() for m in metas]
    json.dumps(dive_meta_extra["sensors"])  # the provenance must be JSON
