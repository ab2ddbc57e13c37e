"""ROS message types for rosbag import and MCAP export: a ``rosbags`` type store with the
custom definitions shipped in ``seaspline/io/msgs`` (upstream sources in its README.md), and
the names of the types seaspline reads and writes."""

from __future__ import annotations

import math
from collections.abc import Sequence
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

MSG_DIR = Path(__file__).with_name("msgs")
#: A vector argument of the builders: a sequence or an array of floats.
Vec = Sequence[float] | NDArray[np.float64]

#: DVL message types, in the order auto-detection prefers them.
DVL_MARINE = "marine_acoustic_msgs/msg/Dvl"
DVL_WATERLINKED_ROS1 = "waterlinked_a50_ros_driver/msg/DVL"
DVL_JSON = "std_msgs/msg/String"
DVL_TYPES = (DVL_MARINE, DVL_WATERLINKED_ROS1, DVL_JSON)
#: Navigation (position and orientation) message types.
ODOMETRY = "nav_msgs/msg/Odometry"
POSE_STAMPED = "geometry_msgs/msg/PoseStamped"
POSE_COV_STAMPED = "geometry_msgs/msg/PoseWithCovarianceStamped"
NAV_TYPES = (ODOMETRY, POSE_COV_STAMPED, POSE_STAMPED)
#: Attitude-only message type.
IMU = "sensor_msgs/msg/Imu"
VECTOR3_STAMPED = "geometry_msgs/msg/Vector3Stamped"

#: The shipped definitions: type name -> file under :data:`MSG_DIR`.
CUSTOM_MSGS = {
    DVL_MARINE: "marine_acoustic_msgs/msg/Dvl.msg",
    "waterlinked_a50_ros_driver/msg/DVLBeam": "waterlinked_a50_ros_driver/msg/DVLBeam.msg",
    DVL_WATERLINKED_ROS1: "waterlinked_a50_ros_driver/msg/DVL.msg",
}


def msg_text(msgtype: str) -> str:
    """The shipped ``.msg`` text of a custom type (e.g. :data:`DVL_MARINE`)."""
    return (MSG_DIR / CUSTOM_MSGS[msgtype]).read_text(encoding="utf-8")


@cache
def typestore(ros1: bool = False) -> Typestore:
    """A type store with the standard ROS types (ROS 2 Humble, or ROS 1 Noetic with
    ``ros1``) and the shipped custom ones registered."""
    store = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    for name in CUSTOM_MSGS:
        store.register(get_types_from_msg(msg_text(name), name))
    return store


# --- Message builders (ROS 2 types; used by the MCAP export and the tests' bags) ----------


def _t(store: Typestore, name: str) -> Any:
    return store.types[name]


def header(store: Typestore, t_ns: int, frame_id: str) -> Any:
    """A ``std_msgs/msg/Header`` stamped ``t_ns`` (Unix ns)."""
    stamp = _t(store, "builtin_interfaces/msg/Time")(
        sec=int(t_ns // 1_000_000_000), nanosec=int(t_ns % 1_000_000_000)
    )
    return _t(store, "std_msgs/msg/Header")(stamp=stamp, frame_id=frame_id)


def vector3(store: Typestore, v: Vec) -> Any:
    """A ``geometry_msgs/msg/Vector3``."""
    return _t(store, "geometry_msgs/msg/Vector3")(x=float(v[0]), y=float(v[1]), z=float(v[2]))


def pose(store: Typestore, position_enu_m: Vec, q_xyzw: Vec) -> Any:
    """A ``geometry_msgs/msg/Pose`` (REP-103: ENU position, FLU-body orientation)."""
    p = _t(store, "geometry_msgs/msg/Point")(
        x=float(position_enu_m[0]), y=float(position_enu_m[1]), z=float(position_enu_m[2])
    )
    q = _t(store, "geometry_msgs/msg/Quaternion")(
        x=float(q_xyzw[0]), y=float(q_xyzw[1]), z=float(q_xyzw[2]), w=float(q_xyzw[3])
    )
    return _t(store, "geometry_msgs/msg/Pose")(position=p, orientation=q)


def pose_stamped(store: Typestore, t_ns: int, frame_id: str, position_enu_m: Vec, q_xyzw: Vec) -> Any:
    """A ``geometry_msgs/msg/PoseStamped``."""
    return _t(store, POSE_STAMPED)(
        header=header(store, t_ns, frame_id), pose=pose(store, position_enu_m, q_xyzw)
    )


def pose_with_covariance_stamped(
    store: Typestore, t_ns: int, frame_id: str, position_enu_m: Vec, q_xyzw: Vec
) -> Any:
    """A ``geometry_msgs/msg/PoseWithCovarianceStamped`` (covariance zero)."""
    pwc = _t(store, "geometry_msgs/msg/PoseWithCovariance")(
        pose=pose(store, position_enu_m, q_xyzw), covariance=np.zeros(36)
    )
    return _t(store, POSE_COV_STAMPED)(header=header(store, t_ns, frame_id), pose=pwc)


def odometry(
    store: Typestore,
    t_ns: int,
    frame_id: str,
    child_frame_id: str,
    position_enu_m: Vec,
    q_xyzw: Vec,
) -> Any:
    """A ``nav_msgs/msg/Odometry`` with the pose set (covariances and twist zero)."""
    pwc = _t(store, "geometry_msgs/msg/PoseWithCovariance")(
        pose=pose(store, position_enu_m, q_xyzw), covariance=np.zeros(36)
    )
    twist = _t(store, "geometry_msgs/msg/Twist")(
        linear=vector3(store, (0, 0, 0)), angular=vector3(store, (0, 0, 0))
    )
    twc = _t(store, "geometry_msgs/msg/TwistWithCovariance")(twist=twist, covariance=np.zeros(36))
    return _t(store, ODOMETRY)(
        header=header(store, t_ns, frame_id), child_frame_id=child_frame_id, pose=pwc, twist=twc
    )


def imu(store: Typestore, t_ns: int, frame_id: str, q_xyzw: Vec | None) -> Any:
    """A ``sensor_msgs/msg/Imu`` with the orientation (None: marked absent, covariance[0] = -1)."""
    cov = np.zeros(9)
    if q_xyzw is None:
        q_xyzw, cov[0] = (0.0, 0.0, 0.0, 1.0), -1.0
    q = _t(store, "geometry_msgs/msg/Quaternion")(
        x=float(q_xyzw[0]), y=float(q_xyzw[1]), z=float(q_xyzw[2]), w=float(q_xyzw[3])
    )
    zero = vector3(store, (0, 0, 0))
    return _t(store, IMU)(
        header=header(store, t_ns, frame_id),
        orientation=q,
        orientation_covariance=cov,
        angular_velocity=zero,
        angular_velocity_covariance=np.zeros(9),
        linear_acceleration=zero,
        linear_acceleration_covariance=np.zeros(9),
    )


def vector3_stamped(store: Typestore, t_ns: int, frame_id: str, v: Vec) -> Any:
    """A ``geometry_msgs/msg/Vector3Stamped``."""
    return _t(store, VECTOR3_STAMPED)(header=header(store, t_ns, frame_id), vector=vector3(store, v))


def dvl(
    store: Typestore,
    t_ns: int,
    frame_id: str,
    ranges_m: Vec,
    beam_unit_vec: NDArray[np.float64],
    velocity_m_s: Vec = (math.nan, math.nan, math.nan),
    altitude_m: float = math.nan,
) -> Any:
    """A ``marine_acoustic_msgs/msg/Dvl``: ranges (k,), m, NaN = no range (written as -1 with
    ``beam_ranges_valid`` true, as Water Linked's ROS 2 driver does); unit vectors (k, 3) in the
    DVL frame; velocity (3,), m/s, NaN = not valid (``num_good_beams`` then counts only ranges).
    The message holds exactly 4 beams: a DVL of 3 has its fourth written as no range along a zero
    vector; more than 4 is a ValueError (the caller leaves the message out)."""
    r = np.asarray(ranges_m, dtype=float)
    u = np.asarray(beam_unit_vec, dtype=float).reshape(-1, 3)
    if len(r) > 4 or len(u) != len(r):
        raise ValueError(f"marine_acoustic_msgs/Dvl holds 4 beams, got {len(r)} ranges and {len(u)} vectors")
    r = np.concatenate([r, np.full(4 - len(r), np.nan)])
    u = np.concatenate([u, np.zeros((4 - len(u), 3))])
    good = np.isfinite(r)
    v = np.asarray(velocity_m_s, dtype=float)
    return _t(store, DVL_MARINE)(
        header=header(store, t_ns, frame_id),
        velocity_mode=1,
        dvl_type=0,
        velocity=vector3(store, np.nan_to_num(v, nan=0.0)),
        velocity_covar=np.full(9, -1.0),
        altitude=float(altitude_m) if math.isfinite(altitude_m) else -1.0,
        course_gnd=0.0,
        speed_gnd=0.0,
        num_good_beams=int(good.sum()) if np.isfinite(v).all() else min(int(good.sum()), 2),
        sound_speed=1500.0,
        beam_ranges_valid=True,
        beam_velocities_valid=bool(np.isfinite(v).all()),
        beam_unit_vec=[vector3(store, row) for row in u],
        range=np.where(good, r, -1.0),
        range_covar=np.full(4, -1.0, dtype=np.float32),
        beam_quality=np.zeros(4, dtype=np.float32),
        beam_velocity=np.zeros(4, dtype=np.float32),
        beam_velocity_covar=np.full(4, -1.0, dtype=np.float32),
    )
