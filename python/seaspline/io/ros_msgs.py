"""ROS message types for rosbag import and MCAP export: a ``rosbags`` type store with the
custom definitions shipped in ``seaspline/io/msgs`` (upstream sources in its README.md), and
the names of the types seaspline reads and writes."""

from __future__ import annotations

from functools import cache
from pathlib import Path

from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

MSG_DIR = Path(__file__).with_name("msgs")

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
