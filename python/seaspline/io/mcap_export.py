"""A result (and its dive) as one MCAP file for Foxglove and ``ros2 bag play``, written with
``foxglove-sdk`` (Foxglove schemas, protobuf) plus ROS 2 channels (``cdr``, ``ros2msg``
schemas from the ``rosbags`` type store). Channels, frames and schemas: docs/ros.md.

Frames: ``world`` (ENU, m), ``vehicle`` (REP-103 FLU ``base_link``: x forward, y left, z up)
and ``camera`` (x along the commanded camera axis, y left of it, z up, i.e. the attitude
heading = command heading, pitch = -command tilt, roll 0). Times: the dive's ``t_s`` plus
dive.json ``source.t0_unix_s`` (imported bags) or 0.

Survey images (``images.csv`` and ``images/*.png`` in the result folder, as a ``seaspline
survey`` controller folder has them) go to ``/camera/image`` as ``foxglove.CompressedImage``.

A dive's range sensors (dive.json ``sensors``: a multibeam) go to ``/sensors/<id>/soundings`` as
``foxglove.PointCloud``, one message per ping at the ping's time (the samples' clock, the same
offset): the soundings origin + range x direction in ``world``, as float32 offsets from the
cloud's pose, the transducer (:func:`seaspline.io.foxglove_msgs.soundings_cloud`). One per
ping rather than one per second keeps each ping's own time and origin (a ping is one
transducer position; Foxglove's 3-D panel accumulates them with its decay time), at about
100 bytes of message overhead on a 128-beam ping's 3 kB. A DVL-only dive gets no such channel.

The map is published as a triangle mesh coloured by its one-sigma height: every snapshot of
the result's ``map_history.npz`` (the unbounded map every 15 s of the dive, on a grid of at
most 40 x 40 over the track) at its time, then the final ``map.zarr`` at the last sample's
time (a result without a history: the final map once, at the first sample's time).
"""

from __future__ import annotations

import json
import logging
import os
import re
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from seaspline.errors import DiveFormatError, McapExportError, SensorFormatError
from seaspline.frames import camera_axis
from seaspline.frames import ros_quaternion_from_attitude as ros_q
from seaspline.io import foxglove_msgs as fx
from seaspline.io.atomic import atomic_path
from seaspline.io.dive import Dive, read_columns, read_dive
from seaspline.io.foxglove_msgs import COMMAND_SCHEMA, FOXGLOVE_CHANNELS, MESH_MAX_SIDE, ROS2_CHANNELS
from seaspline.io.sensors import SensorData

F64 = NDArray[np.float64]
#: The channel tables and the mesh's size live in :mod:`seaspline.io.foxglove_msgs` (shared
#: with ``seaspline live --foxglove``); re-exported here.
__all__ = [
    "COMMAND_SCHEMA",
    "FOXGLOVE_CHANNELS",
    "IMAGE_CHANNEL",
    "MESH_MAX_SIDE",
    "ROS2_CHANNELS",
    "McapSummary",
    "dive_sensors",
    "export_mcap",
    "map_mesh",
    "survey_images",
]

#: Written when the result folder has survey images (``images.csv`` + ``images/img_NNNN.png``,
#: the layout of a ``seaspline survey`` controller folder).
IMAGE_CHANNEL = "/camera/image"


@dataclass(frozen=True)
class McapSummary:
    """What was written: message count per topic."""

    path: Path
    counts: dict[str, int]

    def line(self) -> str:
        total = sum(self.counts.values())
        return (
            f"{self.path}: {total} messages on {len(self.counts)} channels ("
            + ", ".join(f"{t} {n}" for t, n in self.counts.items())
            + ")"
        )


def _read_csv(path: Path) -> dict[str, F64]:
    try:
        return read_columns(path)
    except FileNotFoundError:
        raise McapExportError(f"{path}: missing (is this a result folder of `seaspline run`?)") from None


def _dive_of(result: Path, dive: Path | None) -> Dive:
    if dive is None:
        try:
            dive = Path(json.loads((result / "run.json").read_text())["dive"])
        except (OSError, KeyError, ValueError) as exc:
            raise McapExportError(f"{result}/run.json does not name the dive ({exc}); give --dive") from None
    try:
        return read_dive(dive)
    except DiveFormatError as exc:
        raise McapExportError(f"the dive of {result}: {exc}") from None


def map_mesh(result: Path, east_m: F64, north_m: F64, margin_m: float = 5.0) -> tuple[F64, F64, F64, F64]:
    """The final map on a grid over the track's box plus ``margin_m``: east, north (a, b)
    vertex coordinates, m, and the map's height and one-sigma there (a, b), m (NaN off the map)."""
    from seaspline.io.map_store import load_map

    store = result / "map.zarr"
    if not store.exists():
        raise McapExportError(
            f"{result}: no map.zarr (was it run with --dense? the export needs the unbounded map)"
        )
    m = load_map(store)
    ee, nn = fx.mesh_grid(m.spacing_m, east_m, north_m, margin_m)
    z, sigma = m.height(ee.ravel(), nn.ravel())
    return (
        ee,
        nn,
        np.asarray(z, dtype=float).reshape(ee.shape),
        np.asarray(sigma, dtype=float).reshape(ee.shape),
    )


def survey_images(result: Path) -> list[tuple[float, Path]]:
    """(t_s, PNG path) of each survey image of ``result`` (``images.csv`` rows in order with
    ``images/*.png`` sorted by name); empty when there are none."""
    table = result / "images.csv"
    if not table.exists():
        return []
    t_s = _read_csv(table).get("t_s")
    files = sorted((result / "images").glob("*.png"))
    if t_s is None or len(t_s) != len(files):
        raise McapExportError(
            f"{table}: {0 if t_s is None else len(t_s)} rows with t_s for {len(files)} images "
            f"in {result / 'images'}"
        )
    return [(float(t), f) for t, f in zip(t_s, files, strict=True)]


def dive_sensors(dive: Dive, result: Path) -> list[SensorData]:
    """The pings of each range sensor of ``dive`` (read and checked now, before the file is
    opened); a damaged sensor store is one :class:`McapExportError` line."""
    try:
        return [sensor.data for sensor in dive.sensors]
    except SensorFormatError as exc:
        raise McapExportError(f"the dive of {result}: {exc}") from None


#: foxglove-sdk reports a message it could not write to the MCAP file (a full disk) only as a
#: warning of this logger; the log call itself returns.
_SINK_LOGGER = "foxglove.log_sink_set"
_OS_ERROR = re.compile(r"Os \{ code: (\d+)")


class _WriteFailures(logging.Filter):
    """Keeps (and silences) foxglove-sdk's warnings that a message could not be written."""

    def __init__(self, out: Path) -> None:
        super().__init__()
        self.out = out
        self.messages: list[str] = []

    def filter(self, record: logging.LogRecord) -> bool:
        message = record.getMessage()
        if message.startswith("error logging message"):
            self.messages.append(message)
            return False
        return True

    def error(self, fallback: str = "") -> OSError:
        """The failed write as an OSError: the operating system's error when foxglove-sdk
        names one (``Os { code: 28, ...``), else its message."""
        failure = self.messages[0] if self.messages else fallback
        match = _OS_ERROR.search(failure)
        if match:
            code = int(match.group(1))
            return OSError(code, os.strerror(code), str(self.out))
        return OSError(f"{self.out}: cannot write the MCAP file ({failure})")

    def check(self) -> None:
        """Raise :meth:`error` if any message was not written."""
        if self.messages:
            raise self.error()


@contextmanager
def _write_failures(out: Path) -> Iterator[_WriteFailures]:
    """Collect foxglove-sdk's write failures while writing ``out``; its FoxgloveError (from
    ``close()`` after a failed write) becomes :meth:`_WriteFailures.error`."""
    failures = _WriteFailures(out)
    sink_log = logging.getLogger(_SINK_LOGGER)
    sink_log.addFilter(failures)
    try:
        yield failures
    except RuntimeError as exc:
        if not (failures.messages or "MCAP error" in str(exc)):
            raise
        raise failures.error(str(exc)) from exc
    finally:
        sink_log.removeFilter(failures)


def export_mcap(
    result: str | os.PathLike[str], out: str | os.PathLike[str], dive: str | os.PathLike[str] | None = None
) -> McapSummary:
    """Write ``out`` (MCAP) from the result folder ``result`` and its dive (run.json's, or
    ``dive``); atomically. Returns the message count per channel."""
    import foxglove
    from foxglove import messages as fm
    from foxglove.channels import CompressedImageChannel, PointCloudChannel

    res = Path(result)
    d = _dive_of(res, Path(dive) if dive is not None else None)
    cmd = _read_csv(res / "commands.csv")
    s = d.samples
    if len(cmd["t_s"]) != len(s) or not np.allclose(cmd["t_s"], s.t_s):
        raise McapExportError(
            f"{res}/commands.csv has {len(cmd['t_s'])} rows for {len(s)} samples: not this dive's result"
        )
    ee, nn, zz, sig = map_mesh(res, s.east_m, s.north_m)
    images = survey_images(res)
    sensors = dive_sensors(d, res)
    t0_s = (
        float(d.meta.extra.get("source", {}).get("t0_unix_s", 0.0))
        if isinstance(d.meta.extra.get("source"), dict)
        else 0.0
    )
    t_ns = np.round((t0_s + s.t_s) * 1e9).astype(np.int64)
    q_vehicle = ros_q(s.heading_deg, s.pitch_deg, s.roll_deg)
    valid = cmd["valid"] > 0
    q_camera = ros_q(
        np.where(valid, cmd["heading_deg"], 0.0), np.where(valid, -cmd["tilt_deg"], 0.0), np.zeros(len(s))
    )
    axis = camera_axis(np.where(valid, cmd["heading_deg"], 0.0), np.where(valid, cmd["tilt_deg"], 0.0))
    normal = np.column_stack([cmd["normal_east"], cmd["normal_north"], cmd["normal_up"]])
    beams_body, dvl_pos, dirs = d.beam_geometry()
    counts: dict[str, int] = {}

    def count(topic: str) -> None:
        counts[topic] = counts.get(topic, 0) + 1

    out_path = Path(out)
    with _write_failures(out_path) as failures, atomic_path(out_path, suffix=".mcap") as tmp:
        ctx = foxglove.Context()
        writer = foxglove.open_mcap(str(tmp), allow_overwrite=True, context=ctx)
        try:
            ch = fx.open_channels(ctx)
            history = res / "map_history.npz"
            if history.exists():
                with np.load(history) as h:
                    for k, t in enumerate(h["t_s"]):
                        th = round((t0_s + float(t)) * 1e9)
                        scene = fx.map_scene(
                            th,
                            h["east_m"],
                            h["north_m"],
                            h["up_m"][k].astype(float),
                            h["sigma_m"][k].astype(float),
                        )
                        ch.map.log(scene, log_time=th)
                        count("/map")
                t_final = int(t_ns[-1])
            else:
                t_final = int(t_ns[0])
            ch.map.log(fx.map_scene(t_final, ee, nn, zz, sig), log_time=t_final)
            count("/map")
            for i in range(len(s)):
                ti = int(t_ns[i])
                p = s.position_m[i]
                ch.pose.log(fx.pose_in_frame(ti, p, q_vehicle[i]), log_time=ti)
                count("/vehicle/pose")
                ch.tf.log(fx.vehicle_transform(ti, p, q_vehicle[i]), log_time=ti)
                count("/tf")
                if valid[i]:
                    ch.tf.log(fx.camera_transform(ti, q_vehicle[i], q_camera[i]), log_time=ti)
                    count("/tf")
                    ch.arrows.log(fx.command_arrows(ti, p, axis[i], normal[i]), log_time=ti)
                    count("/command/arrows")
                    ch.ros["/ros/command/camera_axis"].log(fx.ros_axis_cdr(ch, ti, axis[i]), log_time=ti)
                    count("/ros/command/camera_axis")
                ch.beams.log(fx.beam_lines(ti, dvl_pos[i], s.ranges_m[i], dirs[i]), log_time=ti)
                count("/dvl/beams")
                ch.command.log(
                    fx.command_json(
                        float(s.t_s[i]),
                        cmd["heading_deg"][i],
                        cmd["tilt_deg"][i],
                        cmd["heading_sigma_deg"][i],
                        cmd["tilt_sigma_deg"][i],
                        bool(valid[i]),
                    ),
                    log_time=ti,
                )
                count("/command")
                ch.ros["/ros/vehicle/pose"].log(fx.ros_pose_cdr(ch, ti, p, q_vehicle[i]), log_time=ti)
                count("/ros/vehicle/pose")
                if len(beams_body) <= 4:  # marine_acoustic_msgs/Dvl holds 4 beams
                    altitude = float(s.altitude_m[i]) if s.altitude_m is not None else np.nan
                    ch.ros["/ros/dvl"].log(
                        fx.ros_dvl_cdr(ch, ti, s.ranges_m[i], beams_body, altitude), log_time=ti
                    )
                    count("/ros/dvl")
            for data in sensors:
                topic = fx.soundings_topic(data.sensor_id)
                cloud_ch = PointCloudChannel(topic, context=ctx)
                ping_ns = np.round((t0_s + data.t_s) * 1e9).astype(np.int64)
                for j in range(len(data)):
                    tj = int(ping_ns[j])
                    cloud_ch.log(
                        fx.soundings_cloud(
                            tj, data.origin_m[j], data.directions[j], data.ranges_m[j], data.sigma_m[j]
                        ),
                        log_time=tj,
                    )
                    count(topic)
            if images:
                image_ch = CompressedImageChannel(IMAGE_CHANNEL, context=ctx)
                for t_img_s, png in images:
                    ti = round((t0_s + t_img_s) * 1e9)
                    image_ch.log(
                        fm.CompressedImage(
                            timestamp=fx.stamp(ti), frame_id="camera", data=png.read_bytes(), format="png"
                        ),
                        log_time=ti,
                    )
                    count(IMAGE_CHANNEL)
        finally:
            writer.close()
        failures.check()  # before the rename: a file missing messages never replaces ``out``
    return McapSummary(out_path, counts)
