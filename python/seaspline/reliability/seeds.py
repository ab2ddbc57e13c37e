"""Small valid inputs, one per target, written into a folder: the seeds that the fuzzer damages."""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import numpy as np

from seaspline.errors import SharedDataNotFoundError

PD0_SEED_BYTES = 16384
#: The third-party recordings the pd0 and rosbag seeds copy, relative to the shared data folder.
PD0_RECORDING = "pd0/RDI_withBT.000"
ROSBAG_RECORDING = "waterlinked/dvl_fast_rectangle.bag"
XTF_RECORDING = "multibeam/r2sonic2026_sfbay_0009.xtf"
GSF_RECORDING = "multibeam/em302_ex1811_0059.gsf"
#: The XTF seed: the file header and its first 64 KiB of packets (27 BTH0 pings with their
#: navigation and attitude, and a cut one).
XTF_SEED_BYTES = 65536
#: The GSF seed ends after this many swath pings (its first ping record starts at byte
#: 2,073,568, after 73,695 attitude records and the SVP).
GSF_SEED_PINGS = 3


def shared_data() -> Path:
    """The shared data folder: ``$SEASPLINE_DATA``, else ``shared/data`` beside a source checkout
    (this file's ``python/seaspline/reliability`` inside the clone; an installed package has none,
    so set the variable, as tests/conftest.py does)."""
    env = os.environ.get("SEASPLINE_DATA")
    if env:
        return Path(env)
    return Path(__file__).resolve().parents[4] / "shared" / "data"


def shared_recording(relative: str) -> Path:
    """``relative`` inside :func:`shared_data`; :class:`SharedDataNotFoundError` naming the path
    and the variable when it is not there."""
    path = shared_data() / relative
    if not path.is_file():
        raise SharedDataNotFoundError(
            f"{path}: the shared recording {relative} is not there (set SEASPLINE_DATA to the folder "
            "holding pd0/ and waterlinked/)"
        )
    return path


def dive(folder: Path, n_samples: int = 30) -> Path:
    """A 30-sample dive folder (dive.json + samples.csv) over flat ground 4 m below."""
    from seaspline.io.dive import DiveMeta, Samples, write_dive

    rng = np.random.default_rng(0)
    t_s = np.arange(n_samples, dtype=np.float64) * 0.2
    s = Samples(
        t_s,
        0.5 * t_s,
        rng.normal(size=n_samples) * 0.01,
        np.full(n_samples, -50.0),
        np.full(n_samples, 90.0),
        np.zeros(n_samples),
        np.zeros(n_samples),
        np.full((n_samples, 4), 4.0 / np.cos(np.radians(30.0))),
        altitude_m=np.full(n_samples, 4.0),
    )
    meta = DiveMeta(site="fuzz", rate_hz=5.0, crs="EPSG:32610")
    return write_dive(folder / "dive", meta, s)


def dem(folder: Path, suffix: str) -> Path:
    """A 12 x 10 sloping DEM around the seed dive (``suffix`` ".tif" or ".asc")."""
    from seaspline.io.dem import Dem, write_dem

    east_m = np.arange(-20.0, 40.0, 5.0)
    north_m = np.arange(25.0, -25.0, -5.0)
    up_m = -54.0 + 0.01 * east_m[None, :] + 0.0 * north_m[:, None]
    path = folder / f"dem{suffix}"
    write_dem(Dem(east_m, north_m, up_m, "EPSG:32610"), path)
    return path


def filter_file(folder: Path) -> Path:
    """A saved 5 x 5 cubic spline filter."""
    from seaspline._core import SplineSurface, SplineTerrainFilter
    from seaspline.io.filter_file import save_filter

    knots = np.array([0, 0, 0, 0, 0.5, 1, 1, 1, 1], dtype=float) * 40.0
    g = np.array([0.0, 6.67, 20.0, 33.3, 40.0])
    cp = np.stack([*np.meshgrid(g, g, indexing="ij"), np.full((5, 5), -54.0)], axis=-1)
    path = folder / "filter.npz"
    save_filter(SplineTerrainFilter(SplineSurface(knots, knots, cp, degree=3)), path)
    return path


def map_store(folder: Path) -> Path:
    """A saved map (map.zarr) after a few pings."""
    from seaspline._core import SplineTerrainMap
    from seaspline.io.map_store import save_map

    m = SplineTerrainMap(10.0, (0.0, 0.0), 8, plane_point=[0.0, 0.0, -54.0])
    dirs = np.array([[0.35, 0.35, -0.87], [-0.35, 0.35, -0.87], [0.35, -0.35, -0.87], [-0.35, -0.35, -0.87]])
    for k in range(10):
        m.predict(0.2)
        m.update(np.array([0.5 * k, 0.0, -50.0]), dirs, np.full(4, 4.6))
    return save_map(m, folder / "map.zarr")


def waterlinked_lines(folder: Path) -> Path:
    """Three Water Linked JSON lines: a velocity report, a dead-reckoning report, a response."""
    transducers = [
        {"id": i, "velocity": 0.01 * i, "distance": 4.5, "rssi": -40.0, "nsd": -90.0, "beam_valid": True}
        for i in range(4)
    ]
    lines = [
        {
            "type": "velocity", "format": "json_v3.1", "vx": 0.5, "vy": 0.0, "vz": 0.01, "fom": 0.002,
            "altitude": 4.2, "velocity_valid": True, "status": 0, "time": 66.7, "transducers": transducers,
            "covariance": [[1e-5, 0, 0], [0, 1e-5, 0], [0, 0, 1e-5]],
            "time_of_validity": 1700000000000000, "time_of_transmission": 1700000000050000,
        },
        {
            "type": "position_local", "format": "json_v3.1", "ts": 1700000000.1, "x": 1.0, "y": 2.0,
            "z": 3.0, "std": 0.1, "roll": 0.5, "pitch": -0.5, "yaw": 90.0, "status": 0,
        },
        {"type": "response", "format": "json_v3.1", "response_to": "get_config", "success": True,
         "error_message": "", "result": {"speed_of_sound": 1475}},
    ]  # fmt: skip
    path = folder / "waterlinked.jsonl"
    path.write_text("".join(json.dumps(x) + "\n" for x in lines))
    return path


def pd0(folder: Path) -> Path:
    """The first 16 KiB of the shared RDI PD0 recording (whole ensembles and a cut one)."""
    path = folder / "seed.pd0"
    path.write_bytes(shared_recording(PD0_RECORDING).read_bytes()[:PD0_SEED_BYTES])
    return path


def rosbag(folder: Path) -> Path:
    """A copy of the shared Water Linked A50 bag ``dvl_fast_rectangle.bag`` (ROS 1)."""
    path = folder / "seed.bag"
    shutil.copyfile(shared_recording(ROSBAG_RECORDING), path)
    return path


def xtf(folder: Path) -> Path:
    """The first 64 KiB of the shared R2Sonic XTF log (whole packets and a cut ping)."""
    path = folder / "seed.xtf"
    path.write_bytes(shared_recording(XTF_RECORDING).read_bytes()[:XTF_SEED_BYTES])
    return path


def gsf_first_ping(data: bytes) -> int:
    """The byte offset of the first swath ping record of a GSF file's ``data`` (its framing:
    big-endian u32 size, u32 id with the checksum flag in bit 31); len(data) when none."""
    import struct

    off = 0
    while off + 8 <= len(data):
        size, raw_id = struct.unpack_from(">II", data, off)
        if raw_id & 0x3FFFFF == 2:
            return off
        off += (12 if raw_id & 0x80000000 else 8) + size
    return len(data)


def gsf(folder: Path) -> Path:
    """The shared EM302 GSF log up to the end of its third swath ping (2.16 MB: the header,
    processing parameters, attitude and SVP records, and three 28 kB pings)."""
    import struct

    data = shared_recording(GSF_RECORDING).read_bytes()
    off, pings = gsf_first_ping(data), 0
    while off + 8 <= len(data) and pings < GSF_SEED_PINGS:
        size, raw_id = struct.unpack_from(">II", data, off)
        pings += raw_id & 0x3FFFFF == 2
        off += (12 if raw_id & 0x80000000 else 8) + size
    path = folder / "seed.gsf"
    path.write_bytes(data[:off])
    return path
