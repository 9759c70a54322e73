"""Message definitions: the rosbags type stores plus the types lidar2xodr ships in ``msg/``.

Also the names of the message types the reader knows and the header stamp conversion
shared by every message reader.

A bag usually carries the definitions of its types (ROS 1 connection headers, ROS 2 MCAP
schemas, sqlite3 bags of Iron and later); the bundled ones are used when it does not (older
ROS 2 sqlite3 bags). To read another vendor's message: copy its ``.msg`` files (and those it
refers to) into ``msg/`` with the vendor's licence, add them to :data:`BUNDLED_MSGS`, name the
type in :mod:`.topics` ``ROLE_TYPES`` for its role, and convert the message in the role's
reader (:mod:`.ins` for poses, as :func:`~lidar2xodr.io.bag.ins.read_inspva` does for NovAtel).
"""

from __future__ import annotations

import functools
from importlib import resources
from typing import TYPE_CHECKING, Any

from rosbags.typesys import Stores, get_types_from_msg, get_typestore

if TYPE_CHECKING:
    from rosbags.typesys.store import Typestore

#: Message types bundled in ``io/bag/msg`` (name -> file); the Livox drivers share one layout.
BUNDLED_MSGS: dict[str, str] = {
    "livox_ros_driver2/msg/CustomMsg": "CustomMsg.msg",
    "livox_ros_driver2/msg/CustomPoint": "CustomPoint.msg",
    "livox_ros_driver/msg/CustomMsg": "CustomMsg.msg",
    "livox_ros_driver/msg/CustomPoint": "CustomPoint.msg",
    "livox_interfaces/msg/CustomMsg": "CustomMsg.msg",
    "livox_interfaces/msg/CustomPoint": "CustomPoint.msg",
    "vision_msgs/msg/Detection3DArray": "Detection3DArray.msg",
    "vision_msgs/msg/Detection3D": "Detection3D.msg",
    "vision_msgs/msg/BoundingBox3D": "BoundingBox3D.msg",
    "vision_msgs/msg/ObjectHypothesisWithPose": "ObjectHypothesisWithPose.msg",
    "vision_msgs/msg/ObjectHypothesis": "ObjectHypothesis.msg",
    "tf2_msgs/msg/TFMessage": "TFMessage.msg",
    # novatel_oem7_driver (MIT, msg/LICENSE.novatel_oem7_msgs)
    "novatel_oem7_msgs/msg/INSPVA": "INSPVA.msg",
    "novatel_oem7_msgs/msg/INSPVAX": "INSPVAX.msg",
    "novatel_oem7_msgs/msg/Oem7Header": "Oem7Header.msg",
    "novatel_oem7_msgs/msg/InertialSolutionStatus": "InertialSolutionStatus.msg",
    "novatel_oem7_msgs/msg/PositionOrVelocityType": "PositionOrVelocityType.msg",
    "novatel_oem7_msgs/msg/INSExtendedSolutionStatus": "INSExtendedSolutionStatus.msg",
}

POINTCLOUD2 = "sensor_msgs/msg/PointCloud2"
#: Livox CustomMsg of livox_ros_driver2, livox_ros_driver (ROS 1) and livox_ros2_driver
CUSTOM_MSGS = (
    "livox_ros_driver2/msg/CustomMsg",
    "livox_ros_driver/msg/CustomMsg",
    "livox_interfaces/msg/CustomMsg",
)
NAVSATFIX = "sensor_msgs/msg/NavSatFix"
IMU = "sensor_msgs/msg/Imu"
ODOMETRY = "nav_msgs/msg/Odometry"
DETECTIONS = "vision_msgs/msg/Detection3DArray"
TFMESSAGE = "tf2_msgs/msg/TFMessage"
INSPVA = "novatel_oem7_msgs/msg/INSPVA"
INSPVAX = "novatel_oem7_msgs/msg/INSPVAX"


def bundled_msg_text(msgtype: str) -> str:
    """The ``.msg`` text lidar2xodr ships for ``msgtype`` (see :data:`BUNDLED_MSGS`)."""
    name = BUNDLED_MSGS[msgtype]
    return (resources.files("lidar2xodr.io.bag") / "msg" / name).read_text(encoding="utf-8")


def make_typestore(*, ros1: bool) -> Typestore:
    """ROS 1 Noetic or ROS 2 Humble type store plus the bundled Livox, vision_msgs, tf2 and
    NovAtel types.

    Types the store already has (tf2_msgs in Humble) are kept as they are.
    """
    store = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    store.register(dict(_bundled_types(ros1)))
    return store


class DefaultTypes:
    """The store a bag without message definitions is read with (older ROS 2 sqlite3
    bags): :func:`make_typestore`, built the first time rosbags asks for its types.

    rosbags' ``AnyReader`` reads its ``default_typestore`` only for such a bag (a bag that
    carries its definitions gets a store of them alone), and only its ``fielddefs``.
    Building the ROS 2 store imports rosbags' store modules of five distributions and
    parses the bundled ``.msg`` files: 0.14 s of the first bag opened (issue 18), for
    nothing when the bag has its definitions, as those of ROS 1, MCAP and Iron+ have.
    """

    def __init__(self, *, ros1: bool) -> None:
        self.ros1 = ros1

    @functools.cached_property
    def fielddefs(self) -> Any:
        try:
            return make_typestore(ros1=self.ros1).fielddefs
        except Exception as err:  # raised inside rosbags' open: not to pass for a bad bag's
            raise DefaultTypesError("building the default message types failed") from err


class DefaultTypesError(RuntimeError):
    """Building the bundled message types failed: a bug of ours, not a bad bag."""


@functools.cache
def _bundled_types(ros1: bool) -> tuple[tuple[str, Any], ...]:
    """The bundled types the store of ``ros1`` lacks, parsed once per process: every bag
    opened builds a store, and parsing the ``.msg`` files is most of it (0.13 s)."""
    store = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    types: dict[str, Any] = {}
    for msgtype in BUNDLED_MSGS:
        if msgtype not in store.fielddefs:
            types.update(get_types_from_msg(bundled_msg_text(msgtype), msgtype))
    return tuple(types.items())


def stamp_ns(stamp: Any) -> int:
    """``builtin_interfaces/Time`` (or ROS 1 ``time``) as integer ns since the epoch."""
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)
