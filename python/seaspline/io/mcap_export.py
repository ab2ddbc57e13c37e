"""A result (and its dive) as one MCAP file for Foxglove and ``ros2 bag play``, written with
``foxglove-sdk`` (Foxglove schemas, protobuf) plus ROS 2 channels (``cdr``, ``ros2msg``
schemas from the ``rosbags`` type store). Channels, frames and schemas: docs/ros.md.

Frames: ``world`` (ENU, m), ``vehicle`` (REP-103 FLU ``base_link``: x forward, y left, z up)
and ``camera`` (x along the commanded camera axis, y left of it, z up, i.e. the attitude
heading = command heading, pitch = -command tilt, roll 0). Times: the dive's ``t_s`` plus
dive.json ``source.t0_unix_s`` (imported bags) or 0.

Survey images (``images.csv`` and ``images/*.png`` in the result folder, as a ``seaspline
survey`` controller folder has them) go to ``/camera/image`` as ``foxglove.CompressedImage``.

The map is the result's final ``map.zarr`` (a result keeps no earlier snapshot), published
once at the first sample's time as a triangle mesh coloured by its one-sigma height.
"""

from __future__ import annotations

import csv
import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from seaspline.errors import DiveFormatError, McapExportError
from seaspline.frames import (
    beam_directions_world,
    beam_vectors_body,
    camera_axis,
    lever_arm_world,
    matrix_to_quaternion,
    quaternion_to_matrix,
)
from seaspline.frames import ros_quaternion_from_attitude as ros_q
from seaspline.io import ros_msgs as rm
from seaspline.io.atomic import atomic_path
from seaspline.io.dive import Dive, read_dive

F64 = NDArray[np.float64]

#: Foxglove channels (topic -> schema) and ROS 2 channels (topic -> type) written.
FOXGLOVE_CHANNELS = {
    "/map": "foxglove.SceneUpdate",
    "/vehicle/pose": "foxglove.PoseInFrame",
    "/tf": "foxglove.FrameTransform",
    "/command/arrows": "foxglove.SceneUpdate",
    "/dvl/beams": "foxglove.SceneUpdate",
    "/command": "seaspline.Command (JSON)",
}
#: Written when the result folder has survey images (``images.csv`` + ``images/img_NNNN.png``,
#: the layout of a ``seaspline survey`` controller folder).
IMAGE_CHANNEL = "/camera/image"
ROS2_CHANNELS = {
    "/ros/vehicle/pose": rm.POSE_STAMPED,
    "/ros/command/camera_axis": rm.VECTOR3_STAMPED,
    "/ros/dvl": rm.DVL_MARINE,
}
#: The JSON schema of the plottable ``/command`` channel.
COMMAND_SCHEMA = {
    "type": "object",
    "title": "seaspline.Command",
    "properties": {
        "t_s": {"type": "number", "description": "dive time, s"},
        "heading_deg": {"type": "number", "description": "commanded compass heading, deg"},
        "tilt_deg": {"type": "number", "description": "commanded camera depression, deg"},
        "heading_sigma_deg": {"type": "number"},
        "tilt_sigma_deg": {"type": "number"},
        "valid": {"type": "boolean"},
    },
}
#: At most this many mesh vertices along a side.
MESH_MAX_SIDE = 150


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
        with open(path, newline="", encoding="utf-8") as f:
            rows = list(csv.reader(f))
    except FileNotFoundError:
        raise McapExportError(f"{path}: missing (is this a result folder of `seaspline run`?)") from None
    header, body = rows[0], rows[1:]
    return {h: np.array([float(r[i]) if r[i] else np.nan for r in body]) for i, h in enumerate(header)}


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
    e0, e1 = float(np.min(east_m)) - margin_m, float(np.max(east_m)) + margin_m
    n0, n1 = float(np.min(north_m)) - margin_m, float(np.max(north_m)) + margin_m
    # A tenth of the lattice spacing (the surface is smooth between control points), capped.
    step = max(m.spacing_m / 10.0, (e1 - e0) / (MESH_MAX_SIDE - 1), (n1 - n0) / (MESH_MAX_SIDE - 1))
    ee, nn = np.meshgrid(np.arange(e0, e1 + step / 2, step), np.arange(n0, n1 + step / 2, step))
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


def _sigma_colour(sigma: F64) -> F64:
    """RGBA (n, 4): blue at the smallest sigma to red at the largest."""
    lo, hi = float(np.nanmin(sigma)), float(np.nanmax(sigma))
    f = np.clip((sigma - lo) / (hi - lo), 0.0, 1.0) if hi > lo else np.zeros_like(sigma)
    return np.column_stack([f, 0.2 * np.ones_like(f), 1.0 - f, np.ones_like(f)])


def export_mcap(
    result: str | os.PathLike[str], out: str | os.PathLike[str], dive: str | os.PathLike[str] | None = None
) -> McapSummary:
    """Write ``out`` (MCAP) from the result folder ``result`` and its dive (run.json's, or
    ``dive``); atomically. Returns the message count per channel."""
    import foxglove
    from foxglove import messages as fm
    from foxglove.channels import (
        CompressedImageChannel,
        FrameTransformChannel,
        PoseInFrameChannel,
        SceneUpdateChannel,
    )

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
    t0_s = (
        float(d.meta.extra.get("source", {}).get("t0_unix_s", 0.0))
        if isinstance(d.meta.extra.get("source"), dict)
        else 0.0
    )
    t_ns = np.round((t0_s + s.t_s) * 1e9).astype(np.int64)
    store = rm.typestore()
    q_vehicle = ros_q(s.heading_deg, s.pitch_deg, s.roll_deg)
    valid = cmd["valid"] > 0
    q_camera = ros_q(
        np.where(valid, cmd["heading_deg"], 0.0), np.where(valid, -cmd["tilt_deg"], 0.0), np.zeros(len(s))
    )
    axis = camera_axis(np.where(valid, cmd["heading_deg"], 0.0), np.where(valid, cmd["tilt_deg"], 0.0))
    normal = np.column_stack([cmd["normal_east"], cmd["normal_north"], cmd["normal_up"]])
    beams_body = beam_vectors_body([b.azimuth_deg for b in d.meta.beams], [b.tilt_deg for b in d.meta.beams])
    dirs = beam_directions_world(s.heading_deg, s.pitch_deg, s.roll_deg, beams_body)
    dvl_pos = s.position_m + lever_arm_world(s.heading_deg, s.pitch_deg, s.roll_deg, d.meta.offset_body_m)
    counts: dict[str, int] = {}

    def count(topic: str) -> None:
        counts[topic] = counts.get(topic, 0) + 1

    def stamp(i: int) -> Any:
        return fm.Timestamp(sec=int(t_ns[i] // 1_000_000_000), nsec=int(t_ns[i] % 1_000_000_000))

    def quat(q: F64) -> Any:
        return fm.Quaternion(x=float(q[0]), y=float(q[1]), z=float(q[2]), w=float(q[3]))

    def vec(v: F64) -> Any:
        return fm.Vector3(x=float(v[0]), y=float(v[1]), z=float(v[2]))

    def point(v: F64) -> Any:
        return fm.Point3(x=float(v[0]), y=float(v[1]), z=float(v[2]))

    def along(v: F64) -> F64:
        """A quaternion turning +x onto the unit vector ``v`` (for arrows)."""
        h = float(np.degrees(np.arctan2(v[0], v[1])))
        p = float(np.degrees(np.arcsin(np.clip(v[2], -1.0, 1.0))))
        return np.asarray(ros_q([h], [p], [0.0])[0], dtype=float)

    out_path = Path(out)
    with atomic_path(out_path, suffix=".mcap") as tmp:
        ctx = foxglove.Context()
        writer = foxglove.open_mcap(str(tmp), allow_overwrite=True, context=ctx)
        try:
            map_ch = SceneUpdateChannel("/map", context=ctx)
            pose_ch = PoseInFrameChannel("/vehicle/pose", context=ctx)
            tf_ch = FrameTransformChannel("/tf", context=ctx)
            arrow_ch = SceneUpdateChannel("/command/arrows", context=ctx)
            beam_ch = SceneUpdateChannel("/dvl/beams", context=ctx)
            cmd_ch = foxglove.Channel("/command", schema=COMMAND_SCHEMA, context=ctx)
            ros_ch = {
                topic: foxglove.Channel(
                    topic,
                    schema=foxglove.Schema(
                        name=msgtype,
                        encoding="ros2msg",
                        data=store.generate_msgdef(msgtype, ros_version=2)[0].encode(),
                    ),
                    message_encoding="cdr",
                    context=ctx,
                )
                for topic, msgtype in ROS2_CHANNELS.items()
            }
            # The map: vertices row-major over (north, east), two triangles per cell with four heights.
            ok = np.isfinite(zz) & np.isfinite(sig)
            verts = np.column_stack([ee.ravel(), nn.ravel(), np.where(ok, zz, 0.0).ravel()])
            colours = _sigma_colour(np.where(ok, sig, np.nan).ravel())
            a, b = ee.shape
            idx = np.arange(a * b).reshape(a, b)
            cell = ok[:-1, :-1] & ok[1:, :-1] & ok[:-1, 1:] & ok[1:, 1:]
            i00, i01, i10, i11 = (
                idx[:-1, :-1][cell],
                idx[:-1, 1:][cell],
                idx[1:, :-1][cell],
                idx[1:, 1:][cell],
            )
            tri = np.column_stack([i00, i01, i11, i00, i11, i10]).ravel()
            mesh = fm.TriangleListPrimitive(
                pose=fm.Pose(position=vec(np.zeros(3)), orientation=quat(np.array([0.0, 0.0, 0.0, 1.0]))),
                points=[point(v) for v in verts],
                colors=[
                    fm.Color(r=float(c[0]), g=float(c[1]), b=float(c[2]), a=float(c[3]))
                    for c in np.nan_to_num(colours)
                ],
                indices=[int(k) for k in tri],
            )
            map_ch.log(
                fm.SceneUpdate(
                    entities=[
                        fm.SceneEntity(timestamp=stamp(0), frame_id="world", id="map", triangles=[mesh])
                    ]
                ),
                log_time=int(t_ns[0]),
            )
            count("/map")
            for i in range(len(s)):
                ti = int(t_ns[i])
                p = s.position_m[i]
                pose_ch.log(
                    fm.PoseInFrame(
                        timestamp=stamp(i),
                        frame_id="world",
                        pose=fm.Pose(position=vec(p), orientation=quat(q_vehicle[i])),
                    ),
                    log_time=ti,
                )
                count("/vehicle/pose")
                tf_ch.log(
                    fm.FrameTransform(
                        timestamp=stamp(i),
                        parent_frame_id="world",
                        child_frame_id="vehicle",
                        translation=vec(p),
                        rotation=quat(q_vehicle[i]),
                    ),
                    log_time=ti,
                )
                count("/tf")
                if valid[i]:
                    # vehicle -> camera: R_vehicle^T R_camera, as a quaternion.
                    rel = quaternion_to_matrix(q_vehicle[i])[0].T @ quaternion_to_matrix(q_camera[i])[0]
                    tf_ch.log(
                        fm.FrameTransform(
                            timestamp=stamp(i),
                            parent_frame_id="vehicle",
                            child_frame_id="camera",
                            translation=vec(np.zeros(3)),
                            rotation=quat(matrix_to_quaternion(rel)[0]),
                        ),
                        log_time=ti,
                    )
                    count("/tf")
                    arrows = [
                        fm.ArrowPrimitive(
                            pose=fm.Pose(position=vec(p), orientation=quat(along(axis[i]))),
                            shaft_length=2.0,
                            shaft_diameter=0.05,
                            head_length=0.3,
                            head_diameter=0.15,
                            color=fm.Color(r=1.0, g=0.8, b=0.0, a=1.0),
                        )
                    ]
                    if np.isfinite(normal[i]).all():
                        arrows.append(
                            fm.ArrowPrimitive(
                                pose=fm.Pose(position=vec(p), orientation=quat(along(normal[i]))),
                                shaft_length=1.5,
                                shaft_diameter=0.05,
                                head_length=0.3,
                                head_diameter=0.15,
                                color=fm.Color(r=0.0, g=1.0, b=0.4, a=1.0),
                            )
                        )
                    arrow_ch.log(
                        fm.SceneUpdate(
                            entities=[
                                fm.SceneEntity(
                                    timestamp=stamp(i), frame_id="world", id="command", arrows=arrows
                                )
                            ]
                        ),
                        log_time=ti,
                    )
                    count("/command/arrows")
                    v_cmd = rm.vector3_stamped(store, ti, "world", axis[i])
                    ros_ch["/ros/command/camera_axis"].log(
                        bytes(store.serialize_cdr(v_cmd, rm.VECTOR3_STAMPED)), log_time=ti
                    )
                    count("/ros/command/camera_axis")
                good = np.isfinite(s.ranges_m[i])
                pts = []
                for k in np.flatnonzero(good):
                    pts += [point(dvl_pos[i]), point(dvl_pos[i] + s.ranges_m[i, k] * dirs[i, k])]
                line = fm.LinePrimitive(
                    type=fm.LinePrimitiveLineType.LineList,
                    thickness=0.03,
                    points=pts,
                    color=fm.Color(r=0.2, g=0.6, b=1.0, a=1.0),
                )
                beam_ch.log(
                    fm.SceneUpdate(
                        entities=[
                            fm.SceneEntity(timestamp=stamp(i), frame_id="world", id="beams", lines=[line])
                        ]
                    ),
                    log_time=ti,
                )
                count("/dvl/beams")
                cmd_ch.log(
                    {
                        "t_s": float(s.t_s[i]),
                        "heading_deg": _num(cmd["heading_deg"][i]),
                        "tilt_deg": _num(cmd["tilt_deg"][i]),
                        "heading_sigma_deg": _num(cmd["heading_sigma_deg"][i]),
                        "tilt_sigma_deg": _num(cmd["tilt_sigma_deg"][i]),
                        "valid": bool(valid[i]),
                    },
                    log_time=ti,
                )
                count("/command")
                ps = rm.pose_stamped(store, ti, "world", p, q_vehicle[i])
                ros_ch["/ros/vehicle/pose"].log(bytes(store.serialize_cdr(ps, rm.POSE_STAMPED)), log_time=ti)
                count("/ros/vehicle/pose")
                # The DVL frame is FRD (x forward, y starboard, z down): the body beams as they are.
                dv = rm.dvl(
                    store,
                    ti,
                    "dvl",
                    s.ranges_m[i],
                    beams_body,
                    altitude_m=float(s.altitude_m[i]) if s.altitude_m is not None else np.nan,
                )
                ros_ch["/ros/dvl"].log(bytes(store.serialize_cdr(dv, rm.DVL_MARINE)), log_time=ti)
                count("/ros/dvl")
            if images:
                image_ch = CompressedImageChannel(IMAGE_CHANNEL, context=ctx)
                for t_img_s, png in images:
                    ti = round((t0_s + t_img_s) * 1e9)
                    image_ch.log(
                        fm.CompressedImage(
                            timestamp=fm.Timestamp(sec=ti // 1_000_000_000, nsec=ti % 1_000_000_000),
                            frame_id="camera",
                            data=png.read_bytes(),
                            format="png",
                        ),
                        log_time=ti,
                    )
                    count(IMAGE_CHANNEL)
        finally:
            writer.close()
    return McapSummary(out_path, counts)


def _num(v: float) -> float | None:
    return float(v) if np.isfinite(v) else None
