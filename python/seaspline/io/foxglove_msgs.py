"""The Foxglove messages and channels seaspline publishes, shared by the MCAP export
(:mod:`seaspline.io.mcap_export`) and the live WebSocket server
(:mod:`seaspline.live.foxglove_live`), so a file and a live session show the same topics,
schemas and frames (docs/ros.md).

Every builder takes times in integer nanoseconds (``t_ns``) and positions in world ENU
metres; quaternions are ``(x, y, z, w)`` (REP-103: the vehicle's FLU body in ENU).
``foxglove`` is imported inside the functions: importing this module stays cheap.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from seaspline.frames import matrix_to_quaternion, quaternion_to_matrix
from seaspline.frames import ros_quaternion_from_attitude as ros_q
from seaspline.io import ros_msgs as rm

F64 = NDArray[np.float64]

#: Foxglove channels (topic -> schema).
FOXGLOVE_CHANNELS = {
    "/map": "foxglove.SceneUpdate",
    "/vehicle/pose": "foxglove.PoseInFrame",
    "/tf": "foxglove.FrameTransform",
    "/command/arrows": "foxglove.SceneUpdate",
    "/dvl/beams": "foxglove.SceneUpdate",
    "/command": "seaspline.Command (JSON)",
}
#: A range sensor's soundings (dive.json ``sensors``; written only for a dive that has one):
#: ``foxglove.PointCloud``, one message per ping.
SOUNDINGS_TOPIC = "/sensors/{sensor_id}/soundings"
SOUNDINGS_SCHEMA = "foxglove.PointCloud"
#: The fields of a soundings cloud: float32 x, y, z (m, from the cloud's pose: the ping's
#: transducer, so that float32 keeps sub-millimetre precision whatever the CRS's false
#: easting), range and its one-sigma (m), and the beam's index in the ping (uint16).
SOUNDINGS_FIELDS = (("x", 0), ("y", 4), ("z", 8), ("range_m", 12), ("sigma_m", 16), ("beam", 20))
SOUNDINGS_STRIDE = 24
#: ROS 2 channels (topic -> message type), ``cdr`` with ``ros2msg`` schemas.
ROS2_CHANNELS = {
    "/ros/vehicle/pose": rm.POSE_STAMPED,
    "/ros/command/camera_axis": rm.VECTOR3_STAMPED,
    "/ros/dvl": rm.DVL_MARINE,
}
#: The JSON schema of the plottable ``/command`` channel (the live server adds ``sent`` and
#: ``reason``: :data:`LIVE_COMMAND_SCHEMA`).
COMMAND_SCHEMA: dict[str, Any] = {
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
#: ``/command`` as ``seaspline live --foxglove`` publishes it: also whether the command was
#: sent to the vehicle and the gate's reason when not.
LIVE_COMMAND_SCHEMA: dict[str, Any] = {
    **COMMAND_SCHEMA,
    "properties": {
        **COMMAND_SCHEMA["properties"],
        "sent": {"type": "boolean", "description": "sent to the vehicle"},
        "reason": {"type": "string", "description": "why not sent ('' when sent)"},
    },
}
#: At most this many mesh vertices along a side.
MESH_MAX_SIDE = 150
#: The identity orientation, (x, y, z, w).
IDENTITY_Q = np.array([0.0, 0.0, 0.0, 1.0])


@dataclass
class Channels:
    """The open channels of one ``foxglove.Context`` (a file or a server)."""

    map: Any
    pose: Any
    tf: Any
    arrows: Any
    beams: Any
    command: Any
    #: Topic -> raw ``cdr`` channel.
    ros: dict[str, Any]
    #: The ``rosbags`` type store the ROS 2 messages are serialised with.
    store: Any


def open_channels(ctx: Any, command_schema: dict[str, Any] | None = None) -> Channels:
    """Every channel of :data:`FOXGLOVE_CHANNELS` and :data:`ROS2_CHANNELS` on the
    ``foxglove.Context`` ``ctx``; ``/command`` with ``command_schema`` (default
    :data:`COMMAND_SCHEMA`)."""
    import foxglove
    from foxglove.channels import FrameTransformChannel, PoseInFrameChannel, SceneUpdateChannel

    store = rm.typestore()
    return Channels(
        map=SceneUpdateChannel("/map", context=ctx),
        pose=PoseInFrameChannel("/vehicle/pose", context=ctx),
        tf=FrameTransformChannel("/tf", context=ctx),
        arrows=SceneUpdateChannel("/command/arrows", context=ctx),
        beams=SceneUpdateChannel("/dvl/beams", context=ctx),
        command=foxglove.Channel("/command", schema=command_schema or COMMAND_SCHEMA, context=ctx),
        ros={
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
        },
        store=store,
    )


def stamp(t_ns: int) -> Any:
    """``foxglove.Timestamp`` of ``t_ns`` (ns)."""
    from foxglove import messages as fm

    return fm.Timestamp(sec=int(t_ns // 1_000_000_000), nsec=int(t_ns % 1_000_000_000))


def quat(q: ArrayLike) -> Any:
    """``foxglove.Quaternion`` of ``q`` (4,) ``(x, y, z, w)``."""
    from foxglove import messages as fm

    a = np.asarray(q, dtype=float)
    return fm.Quaternion(x=float(a[0]), y=float(a[1]), z=float(a[2]), w=float(a[3]))


def vec(v: ArrayLike) -> Any:
    """``foxglove.Vector3`` of ``v`` (3,)."""
    from foxglove import messages as fm

    a = np.asarray(v, dtype=float)
    return fm.Vector3(x=float(a[0]), y=float(a[1]), z=float(a[2]))


def point(v: ArrayLike) -> Any:
    """``foxglove.Point3`` of ``v`` (3,), m."""
    from foxglove import messages as fm

    a = np.asarray(v, dtype=float)
    return fm.Point3(x=float(a[0]), y=float(a[1]), z=float(a[2]))


def along(v: ArrayLike) -> F64:
    """A quaternion (4,) turning +x onto the unit vector ``v`` (3,) (for arrows)."""
    a = np.asarray(v, dtype=float)
    h = float(np.degrees(np.arctan2(a[0], a[1])))
    p = float(np.degrees(np.arcsin(np.clip(a[2], -1.0, 1.0))))
    return np.asarray(ros_q([h], [p], [0.0])[0], dtype=float)


def pose_in_frame(t_ns: int, position_m: ArrayLike, q_vehicle: ArrayLike) -> Any:
    """``/vehicle/pose``: the vehicle at ``position_m`` (3,) ENU with orientation ``q_vehicle``."""
    from foxglove import messages as fm

    return fm.PoseInFrame(
        timestamp=stamp(t_ns),
        frame_id="world",
        pose=fm.Pose(position=vec(position_m), orientation=quat(q_vehicle)),
    )


def vehicle_transform(t_ns: int, position_m: ArrayLike, q_vehicle: ArrayLike) -> Any:
    """``/tf`` ``world`` -> ``vehicle``."""
    from foxglove import messages as fm

    return fm.FrameTransform(
        timestamp=stamp(t_ns),
        parent_frame_id="world",
        child_frame_id="vehicle",
        translation=vec(position_m),
        rotation=quat(q_vehicle),
    )


def camera_quaternion(heading_deg: float, tilt_deg: float) -> F64:
    """The ``camera`` frame's orientation (4,) in ``world``: heading = the command's, pitch =
    minus its tilt (deg), roll 0."""
    return np.asarray(ros_q([heading_deg], [-tilt_deg], [0.0])[0], dtype=float)


def camera_transform(t_ns: int, q_vehicle: ArrayLike, q_camera: ArrayLike) -> Any:
    """``/tf`` ``vehicle`` -> ``camera``: R_vehicle^T R_camera, as a quaternion."""
    from foxglove import messages as fm

    rel = quaternion_to_matrix(np.asarray(q_vehicle))[0].T @ quaternion_to_matrix(np.asarray(q_camera))[0]
    return fm.FrameTransform(
        timestamp=stamp(t_ns),
        parent_frame_id="vehicle",
        child_frame_id="camera",
        translation=vec(np.zeros(3)),
        rotation=quat(matrix_to_quaternion(rel)[0]),
    )


def command_arrows(t_ns: int, position_m: ArrayLike, axis: ArrayLike, normal: ArrayLike | None) -> Any:
    """``/command/arrows``: the commanded camera axis (3,) (yellow, 2 m) and, when finite, the
    terrain normal (3,) (green, 1.5 m), from the vehicle at ``position_m`` (3,), m."""
    from foxglove import messages as fm

    p = np.asarray(position_m, dtype=float)
    arrows = [
        fm.ArrowPrimitive(
            pose=fm.Pose(position=vec(p), orientation=quat(along(axis))),
            shaft_length=2.0,
            shaft_diameter=0.05,
            head_length=0.3,
            head_diameter=0.15,
            color=fm.Color(r=1.0, g=0.8, b=0.0, a=1.0),
        )
    ]
    if normal is not None and np.isfinite(np.asarray(normal, dtype=float)).all():
        arrows.append(
            fm.ArrowPrimitive(
                pose=fm.Pose(position=vec(p), orientation=quat(along(normal))),
                shaft_length=1.5,
                shaft_diameter=0.05,
                head_length=0.3,
                head_diameter=0.15,
                color=fm.Color(r=0.0, g=1.0, b=0.4, a=1.0),
            )
        )
    return fm.SceneUpdate(
        entities=[fm.SceneEntity(timestamp=stamp(t_ns), frame_id="world", id="command", arrows=arrows)]
    )


def beam_lines(t_ns: int, dvl_position_m: ArrayLike, ranges_m: ArrayLike, directions: ArrayLike) -> Any:
    """``/dvl/beams``: a line list from the DVL at ``dvl_position_m`` (3,) to each finite
    hit ``ranges_m`` (k,), m, along the world ``directions`` (k, 3)."""
    from foxglove import messages as fm

    p = np.asarray(dvl_position_m, dtype=float)
    r = np.asarray(ranges_m, dtype=float)
    d = np.asarray(directions, dtype=float)
    pts = []
    for k in np.flatnonzero(np.isfinite(r)):
        pts += [point(p), point(p + r[k] * d[k])]
    line = fm.LinePrimitive(
        type=fm.LinePrimitiveLineType.LineList,
        thickness=0.03,
        points=pts,
        color=fm.Color(r=0.2, g=0.6, b=1.0, a=1.0),
    )
    return fm.SceneUpdate(
        entities=[fm.SceneEntity(timestamp=stamp(t_ns), frame_id="world", id="beams", lines=[line])]
    )


def soundings_topic(sensor_id: str) -> str:
    """The topic of a range sensor's soundings (:data:`SOUNDINGS_TOPIC`)."""
    return SOUNDINGS_TOPIC.format(sensor_id=sensor_id)


def soundings_cloud(
    t_ns: int, origin_m: ArrayLike, directions: ArrayLike, ranges_m: ArrayLike, sigma_m: ArrayLike
) -> Any:
    """``/sensors/<id>/soundings``: one ping's soundings, origin + range x direction, as a
    ``foxglove.PointCloud`` in ``world`` whose pose is the transducer at ``origin_m`` (3,)
    (float64) and whose points are float32 offsets from it (:data:`SOUNDINGS_FIELDS`); the
    beams with a finite range of ``ranges_m`` (k,) along ``directions`` (k, 3), in beam order."""
    from foxglove import messages as fm

    o = np.asarray(origin_m, dtype=float)
    r = np.asarray(ranges_m, dtype=float)
    d = np.asarray(directions, dtype=float)
    sig = np.asarray(sigma_m, dtype=float)
    keep = np.flatnonzero(np.isfinite(r))
    rec = np.zeros(
        len(keep),
        dtype=np.dtype(
            {
                "names": [name for name, _ in SOUNDINGS_FIELDS],
                "formats": ["<f4"] * 5 + ["<u2"],
                "offsets": [off for _, off in SOUNDINGS_FIELDS],
                "itemsize": SOUNDINGS_STRIDE,
            }
        ),
    )
    offset = r[keep, None] * d[keep]
    rec["x"], rec["y"], rec["z"] = offset[:, 0], offset[:, 1], offset[:, 2]
    rec["range_m"], rec["sigma_m"], rec["beam"] = r[keep], sig[keep], keep
    f32, u16 = fm.PackedElementFieldNumericType.Float32, fm.PackedElementFieldNumericType.Uint16
    return fm.PointCloud(
        timestamp=stamp(t_ns),
        frame_id="world",
        pose=fm.Pose(position=vec(o), orientation=quat(IDENTITY_Q)),
        point_stride=SOUNDINGS_STRIDE,
        fields=[
            fm.PackedElementField(name=name, offset=off, type=u16 if name == "beam" else f32)
            for name, off in SOUNDINGS_FIELDS
        ],
        data=rec.tobytes(),
    )


def num(v: float) -> float | None:
    """``v`` for JSON: None where not finite."""
    return float(v) if np.isfinite(v) else None


def command_json(
    t_s: float,
    heading_deg: float,
    tilt_deg: float,
    heading_sigma_deg: float,
    tilt_sigma_deg: float,
    valid: bool,
) -> dict[str, Any]:
    """``/command``'s message (:data:`COMMAND_SCHEMA`); non-finite numbers as null."""
    return {
        "t_s": float(t_s),
        "heading_deg": num(heading_deg),
        "tilt_deg": num(tilt_deg),
        "heading_sigma_deg": num(heading_sigma_deg),
        "tilt_sigma_deg": num(tilt_sigma_deg),
        "valid": bool(valid),
    }


def sigma_colour(sigma: F64) -> F64:
    """RGBA (n, 4): blue at the smallest sigma to red at the largest."""
    lo, hi = float(np.nanmin(sigma)), float(np.nanmax(sigma))
    f = np.clip((sigma - lo) / (hi - lo), 0.0, 1.0) if hi > lo else np.zeros_like(sigma)
    return np.column_stack([f, 0.2 * np.ones_like(f), 1.0 - f, np.ones_like(f)])


def mesh_grid(
    spacing_m: float,
    east_m: ArrayLike,
    north_m: ArrayLike,
    margin_m: float = 5.0,
    max_side: int = MESH_MAX_SIDE,
) -> tuple[F64, F64]:
    """The mesh's vertex grid over the box of ``east_m``, ``north_m`` (n,) plus ``margin_m``:
    east, north (a, b), m, a tenth of the lattice ``spacing_m`` apart (the surface is smooth
    between control points), at most ``max_side`` a side."""
    e, n = np.asarray(east_m, dtype=float), np.asarray(north_m, dtype=float)
    e0, e1 = float(np.min(e)) - margin_m, float(np.max(e)) + margin_m
    n0, n1 = float(np.min(n)) - margin_m, float(np.max(n)) + margin_m
    step = max(spacing_m / 10.0, (e1 - e0) / (max_side - 1), (n1 - n0) / (max_side - 1))
    ee, nn = np.meshgrid(np.arange(e0, e1 + step / 2, step), np.arange(n0, n1 + step / 2, step))
    return ee, nn


def map_scene(t_ns: int, ee: F64, nn: F64, zz: F64, sigma: F64) -> Any:
    """``/map``: the triangle mesh of heights ``zz`` (a, b), m, at ``ee``, ``nn`` (a, b), m,
    coloured by the one-sigma height ``sigma`` (a, b), m; vertices row-major over (north, east),
    two triangles per cell whose four heights are finite."""
    from foxglove import messages as fm

    ok = np.isfinite(zz) & np.isfinite(sigma)
    verts = np.column_stack([ee.ravel(), nn.ravel(), np.where(ok, zz, 0.0).ravel()])
    colours = sigma_colour(np.where(ok, sigma, np.nan).ravel()) if ok.any() else np.zeros((verts.shape[0], 4))
    a, b = ee.shape
    idx = np.arange(a * b).reshape(a, b)
    cell = ok[:-1, :-1] & ok[1:, :-1] & ok[:-1, 1:] & ok[1:, 1:]
    i00, i01, i10, i11 = (idx[:-1, :-1][cell], idx[:-1, 1:][cell], idx[1:, :-1][cell], idx[1:, 1:][cell])
    tri = np.column_stack([i00, i01, i11, i00, i11, i10]).ravel()
    mesh = fm.TriangleListPrimitive(
        pose=fm.Pose(position=vec(np.zeros(3)), orientation=quat(IDENTITY_Q)),
        points=[fm.Point3(x=x, y=y, z=z) for x, y, z in verts.tolist()],
        colors=[fm.Color(r=r, g=g, b=bb, a=al) for r, g, bb, al in np.nan_to_num(colours).tolist()],
        indices=tri.tolist(),
    )
    return fm.SceneUpdate(
        entities=[fm.SceneEntity(timestamp=stamp(t_ns), frame_id="world", id="map", triangles=[mesh])]
    )


def ros_pose_cdr(ch: Channels, t_ns: int, position_m: ArrayLike, q_vehicle: ArrayLike) -> bytes:
    """``/ros/vehicle/pose``'s ``cdr`` bytes."""
    ps = rm.pose_stamped(ch.store, t_ns, "world", np.asarray(position_m), np.asarray(q_vehicle))
    return bytes(ch.store.serialize_cdr(ps, rm.POSE_STAMPED))


def ros_axis_cdr(ch: Channels, t_ns: int, axis: ArrayLike) -> bytes:
    """``/ros/command/camera_axis``'s ``cdr`` bytes: the unit vector (3,) ENU."""
    v = rm.vector3_stamped(ch.store, t_ns, "world", np.asarray(axis))
    return bytes(ch.store.serialize_cdr(v, rm.VECTOR3_STAMPED))


def ros_dvl_cdr(
    ch: Channels, t_ns: int, ranges_m: ArrayLike, beams_body: ArrayLike, altitude_m: float
) -> bytes:
    """``/ros/dvl``'s ``cdr`` bytes; the DVL frame is FRD (x forward, y starboard, z down): the
    body beams (k, 3) as they are."""
    dv = rm.dvl(ch.store, t_ns, "dvl", np.asarray(ranges_m), np.asarray(beams_body), altitude_m=altitude_m)
    return bytes(ch.store.serialize_cdr(dv, rm.DVL_MARINE))
