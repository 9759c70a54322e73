"""Read a test drive from ROS bags: LiDAR frames, GNSS/INS trajectory, extrinsic, objects.

The input of the whole method (paper III-A): a Livox LiDAR and a GNSS/INS recorded as ROS 1
or ROS 2 (sqlite3 or MCAP) bags. Everything streams through :class:`rosbags.highlevel.AnyReader`
in time order; no reader keeps more than one message (plus the small pose topics) in memory.
Times are integer nanoseconds since the Unix epoch.
"""

from __future__ import annotations

import contextlib
import logging
import math
import sqlite3
import struct
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from types import TracebackType
from typing import TYPE_CHECKING, Any, Self

import numpy as np
from numpy.typing import NDArray
from rosbags.highlevel import AnyReader, AnyReaderError
from rosbags.rosbag1 import ReaderError as Reader1Error
from rosbags.rosbag2 import ReaderError as Reader2Error
from rosbags.serde import SerdeError
from rosbags.typesys import Stores, TypesysError, get_types_from_msg, get_typestore

from lidar2xodr.errors import BagError
from lidar2xodr.io.calib import read_calib
from lidar2xodr.model import DetectedObject, FloatArray, IntArray, LidarFrame, Trajectory, Transform

if TYPE_CHECKING:
    from rosbags.typesys.store import Typestore

#: what rosbags, sqlite3 and the MCAP/zstd readers raise on unreadable or corrupt bags
_ROSBAGS_ERRORS: tuple[type[BaseException], ...] = (
    AnyReaderError,
    Reader1Error,
    Reader2Error,
    SerdeError,
    TypesysError,
    sqlite3.Error,
    struct.error,
    OSError,
    EOFError,
    KeyError,
    IndexError,
    ValueError,
    AssertionError,
)

#: Message types bundled in ``io/msg`` (name -> file); both Livox drivers share one layout.
BUNDLED_MSGS: dict[str, str] = {
    "livox_ros_driver2/msg/CustomMsg": "CustomMsg.msg",
    "livox_ros_driver2/msg/CustomPoint": "CustomPoint.msg",
    "livox_ros_driver/msg/CustomMsg": "CustomMsg.msg",
    "livox_ros_driver/msg/CustomPoint": "CustomPoint.msg",
    "vision_msgs/msg/Detection3DArray": "Detection3DArray.msg",
    "vision_msgs/msg/Detection3D": "Detection3D.msg",
    "vision_msgs/msg/BoundingBox3D": "BoundingBox3D.msg",
    "vision_msgs/msg/ObjectHypothesisWithPose": "ObjectHypothesisWithPose.msg",
    "vision_msgs/msg/ObjectHypothesis": "ObjectHypothesis.msg",
    "tf2_msgs/msg/TFMessage": "TFMessage.msg",
}


def bundled_msg_text(msgtype: str) -> str:
    """The ``.msg`` text lidar2xodr ships for ``msgtype`` (see :data:`BUNDLED_MSGS`)."""
    name = BUNDLED_MSGS[msgtype]
    return (resources.files("lidar2xodr.io") / "msg" / name).read_text(encoding="utf-8")


def make_typestore(*, ros1: bool) -> Typestore:
    """ROS 1 Noetic or ROS 2 Humble type store plus the bundled Livox/vision_msgs/tf2 types.

    Types the store already has (tf2_msgs in Humble) are kept as they are.
    """
    store = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    for msgtype in BUNDLED_MSGS:
        if msgtype not in store.fielddefs:
            store.register(get_types_from_msg(bundled_msg_text(msgtype), msgtype))
    return store


log = logging.getLogger(__name__)

POINTCLOUD2 = "sensor_msgs/msg/PointCloud2"
CUSTOM_MSGS = ("livox_ros_driver2/msg/CustomMsg", "livox_ros_driver/msg/CustomMsg")
NAVSATFIX = "sensor_msgs/msg/NavSatFix"
IMU = "sensor_msgs/msg/Imu"
ODOMETRY = "nav_msgs/msg/Odometry"
DETECTIONS = "vision_msgs/msg/Detection3DArray"
TFMESSAGE = "tf2_msgs/msg/TFMessage"
BASE_FRAME = "base_link"

_ROLE_TYPES: dict[str, tuple[str, ...]] = {
    "lidar": (POINTCLOUD2, *CUSTOM_MSGS),
    "fix": (NAVSATFIX,),
    "imu": (IMU,),
    "odometry": (ODOMETRY,),
    "objects": (DETECTIONS,),
}

# sensor_msgs/PointField datatype -> numpy type code
_POINTFIELD_TYPES = {1: "i1", 2: "u1", 3: "i2", 4: "u2", 5: "i4", 6: "u4", 7: "f4", 8: "f8"}
#: per-point time fields in order of preference: name -> kind (see decode_pointcloud2)
_TIME_FIELDS = ("timestamp", "t", "offset_time", "time")
_INTENSITY_FIELDS = ("intensity", "reflectivity")


@dataclass(frozen=True, slots=True)
class TopicInfo:
    """One topic of the drive: ``count`` messages, ``rate_hz`` mean over the bag duration."""

    name: str
    msgtype: str
    count: int
    rate_hz: float


@dataclass(frozen=True, slots=True)
class TopicSelection:
    """The topic used for each role (None: the bag has none)."""

    lidar: str | None
    fix: str | None
    imu: str | None
    odometry: str | None
    objects: str | None


# --------------------------------------------------------------------------- point decoding
def decode_pointcloud2(
    msg: Any, *, where: str
) -> tuple[NDArray[np.float32], NDArray[np.float32], IntArray, bool, int]:
    """Points of a ``sensor_msgs/PointCloud2`` through one structured numpy view of ``data``.

    The dtype is built from ``fields`` (name, offset, datatype), ``point_step`` and
    ``is_bigendian``, so any layout decodes; rows are cut to ``width * point_step`` when
    ``row_step`` carries padding. Required fields: x, y, z and ``intensity`` (or
    ``reflectivity``). Per-point time, first found of:

    - ``timestamp``: float64 absolute time, ns since the epoch (livox_ros_driver2);
    - ``t`` / ``offset_time``: integer ns after the header stamp (Ouster, Livox drivers);
    - ``time``: float seconds after the header stamp (Velodyne); an integer ``time`` is ns.

    Returns xyz (N, 3) float32 sensor frame, intensity (N,) float32, absolute time (N,) int64
    ns (the header stamp when no time field), whether a time field exists, and how many
    points with NaN/inf coordinates or intensity were dropped. ``where`` names the bag and
    topic in errors.
    """
    stamp_ns = _stamp_ns(msg.header.stamp)
    fields = {f.name: f for f in msg.fields}
    intensity_name = next((n for n in _INTENSITY_FIELDS if n in fields), None)
    missing = [n for n in ("x", "y", "z") if n not in fields]
    if intensity_name is None:
        missing.append("intensity")
    if missing:
        msg_ = (
            f"{where}: unsupported PointCloud2 layout, missing field(s) {', '.join(missing)} "
            f"(has {', '.join(fields) or 'none'})"
        )
        raise BagError(msg_)
    time_name = next((n for n in _TIME_FIELDS if n in fields), None)
    wanted = ["x", "y", "z", intensity_name] + ([time_name] if time_name else [])
    cloud = _structured_view(msg, [fields[n] for n in wanted], where=where)
    n = cloud.shape[0]
    xyz = np.empty((n, 3), dtype=np.float32)
    xyz[:, 0], xyz[:, 1], xyz[:, 2] = cloud["x"], cloud["y"], cloud["z"]
    intensity = cloud[intensity_name].astype(np.float32)
    time_ns = _point_times_ns(cloud, time_name, fields, stamp_ns, n)
    return _drop_nonfinite(xyz, intensity, time_ns, has_point_time=time_name is not None)


def _structured_view(msg: Any, fields: list[Any], *, where: str) -> NDArray[Any]:
    width, height, step = int(msg.width), int(msg.height), int(msg.point_step)
    endian = ">" if msg.is_bigendian else "<"
    formats = []
    for f in fields:
        code = _POINTFIELD_TYPES.get(int(f.datatype))
        if code is None:
            msg_ = f"{where}: unsupported PointCloud2 datatype {f.datatype} of field {f.name!r}"
            raise BagError(msg_)
        formats.append(endian + code)
    try:
        dtype = np.dtype(
            {
                "names": [f.name for f in fields],
                "formats": formats,
                "offsets": [int(f.offset) for f in fields],
                "itemsize": step,
            }
        )
    except ValueError as err:
        msg_ = f"{where}: PointCloud2 fields do not fit point_step {step} ({err})"
        raise BagError(msg_) from err
    data = np.asarray(msg.data, dtype=np.uint8)
    row_bytes = width * step
    row_step = int(msg.row_step) or row_bytes
    if data.size < (height - 1) * row_step + row_bytes if height else False:
        msg_ = f"{where}: PointCloud2 data has {data.size} bytes, expected {height * row_step}"
        raise BagError(msg_)
    if height > 1 and row_step != row_bytes:
        rows = data[: height * row_step].reshape(height, row_step)[:, :row_bytes]
        data = np.ascontiguousarray(rows).reshape(-1)
    return np.frombuffer(data.data, dtype=dtype, count=width * height)


def _point_times_ns(
    cloud: NDArray[Any], name: str | None, fields: dict[str, Any], stamp_ns: int, n: int
) -> IntArray:
    if name is None:
        return np.full(n, stamp_ns, dtype=np.int64)
    raw = cloud[name]
    if name == "timestamp":
        return np.rint(raw.astype(np.float64)).astype(np.int64)
    is_float = int(fields[name].datatype) in (7, 8)
    if name == "time" and is_float:
        return stamp_ns + np.rint(raw.astype(np.float64) * 1e9).astype(np.int64)
    return stamp_ns + raw.astype(np.int64)


def _drop_nonfinite(
    xyz: NDArray[np.float32],
    intensity: NDArray[np.float32],
    time_ns: IntArray,
    *,
    has_point_time: bool,
) -> tuple[NDArray[np.float32], NDArray[np.float32], IntArray, bool, int]:
    finite = np.isfinite(xyz).all(axis=1) & np.isfinite(intensity)
    dropped = int(finite.size - np.count_nonzero(finite))
    if dropped:
        return xyz[finite], intensity[finite], time_ns[finite], has_point_time, dropped
    return xyz, intensity, time_ns, has_point_time, 0


def decode_custom_msg(
    msg: Any,
) -> tuple[NDArray[np.float32], NDArray[np.float32], IntArray, bool, int]:
    """Points of a Livox ``CustomMsg``: time = ``timebase`` + ``offset_time`` (ns).

    Same return values as :func:`decode_pointcloud2`; ``reflectivity`` becomes intensity.
    """
    points = msg.points
    n = len(points)
    xyz = np.array([(p.x, p.y, p.z) for p in points], dtype=np.float32).reshape(n, 3)
    intensity = np.array([p.reflectivity for p in points], dtype=np.float32)
    offsets = np.array([p.offset_time for p in points], dtype=np.int64)
    return _drop_nonfinite(xyz, intensity, int(msg.timebase) + offsets, has_point_time=True)


def _stamp_ns(stamp: Any) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


# --------------------------------------------------------------------------- reader
class DriveReader:
    """Streaming reader of one drive recorded in one or more bags (paper III-A input).

    ``paths``: one ROS 2 bag folder (sqlite3 or MCAP) or ROS 1 ``.bag`` files. Topics are
    auto-detected by message type (the one with most messages wins); ``*_topic`` overrides
    win and must exist. ``calib``: YAML of :mod:`lidar2xodr.io.calib`, used when given.
    ``odom_origin``: (lat_deg, lon_deg, alt_m) of the odometry frame origin; only then is
    ``nav_msgs/Odometry`` accepted as pose source (without NavSatFix): its frame is taken
    as the local transverse Mercator (scale 1) at that origin, x east, y north, z up —
    the ENU tangent plane to millimetres over a few km.

    The bags are opened in ``__init__`` (so ``topics``, ``selection``, ``start_ns``,
    ``end_ns`` are available) and closed by ``close()`` / the ``with`` block.
    """

    def __init__(
        self,
        paths: Sequence[Path],
        *,
        lidar_topic: str | None = None,
        fix_topic: str | None = None,
        imu_topic: str | None = None,
        odom_topic: str | None = None,
        objects_topic: str | None = None,
        calib: Path | None = None,
        require_lidar: bool = True,
        require_pose: bool = True,
        odom_origin: tuple[float, float, float] | None = None,
    ) -> None:
        self.paths = tuple(Path(p) for p in paths)
        self.name = ", ".join(str(p) for p in self.paths) or "<no bag>"
        self.calib = calib
        self.odom_origin = odom_origin
        self._reader: AnyReader | None = _open_any_reader(self.paths, self.name)
        try:
            self._setup(
                {
                    "lidar": lidar_topic,
                    "fix": fix_topic,
                    "imu": imu_topic,
                    "odometry": odom_topic,
                    "objects": objects_topic,
                },
                require_lidar=require_lidar,
                require_pose=require_pose,
            )
        except BaseException:
            self.close()
            raise

    def _setup(
        self, overrides: dict[str, str | None], *, require_lidar: bool, require_pose: bool
    ) -> None:
        reader = self._reader
        assert reader is not None
        self.start_ns = int(reader.start_time) if reader.message_count else 0
        self.end_ns = int(reader.end_time) if reader.message_count else 0
        duration_s = max(self.end_ns - self.start_ns, 1) / 1e9
        self.topics = tuple(
            TopicInfo(
                name, info.msgtype or "", int(info.msgcount), _rate(info.msgcount, duration_s)
            )
            for name, info in sorted(reader.topics.items())
        )
        chosen = {role: self._pick(role, overrides[role]) for role in _ROLE_TYPES}
        self.selection = TopicSelection(**chosen)
        if require_lidar and self.selection.lidar is None:
            kinds = "sensor_msgs/PointCloud2 or Livox CustomMsg"
            msg = f"{self.name}: no LiDAR topic ({kinds}); {self._listing()}"
            raise BagError(msg)
        if require_pose:
            self.pose_source()

    def _listing(self) -> str:
        return "topics: " + (", ".join(f"{t.name} [{t.msgtype}]" for t in self.topics) or "none")

    def _pick(self, role: str, override: str | None) -> str | None:
        types = _ROLE_TYPES[role]
        if override is not None:
            info = next((t for t in self.topics if t.name == override), None)
            if info is None:
                msg = f"{self.name}: topic {override} not found; {self._listing()}"
                raise BagError(msg)
            if info.msgtype not in types:
                expected = " or ".join(types)
                msg = f"{self.name}: topic {override} has type {info.msgtype}, expected {expected}"
                raise BagError(msg)
            return override
        candidates = [t for t in self.topics if t.msgtype in types and t.count > 0]
        if not candidates:
            return None
        best = max(candidates, key=lambda t: t.count)
        if len(candidates) > 1:
            log.info("%s: %d %s topics, using %s", self.name, len(candidates), role, best.name)
        return best.name

    def pose_source(self) -> str:
        """``"navsatfix+imu"``, ``"navsatfix"`` (heading from the track) or ``"odometry"``."""
        sel = self.selection
        if sel.fix is not None:
            return "navsatfix+imu" if sel.imu is not None else "navsatfix"
        if sel.odometry is not None and self.odom_origin is not None:
            return "odometry"
        if sel.odometry is not None:
            msg = (
                f"{self.name}: no GNSS (sensor_msgs/NavSatFix) topic; odometry {sel.odometry} "
                "is in a map frame of unknown geodetic origin, give it with "
                "--odom-origin LAT,LON,ALT"
            )
            raise BagError(msg)
        msg = f"{self.name}: no GNSS (sensor_msgs/NavSatFix) or odometry topic; {self._listing()}"
        raise BagError(msg)

    # ------------------------------------------------------------------ context manager
    def __enter__(self) -> Self:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    def close(self) -> None:
        """Close the bags (idempotent)."""
        reader, self._reader = self._reader, None
        if reader is not None:
            with contextlib.suppress(*_ROSBAGS_ERRORS):
                reader.close()

    # ------------------------------------------------------------------ streaming
    def _messages(
        self, topic: str, start_ns: int | None = None, end_ns: int | None = None
    ) -> Iterator[tuple[str, int, Any]]:
        """(msgtype, bag time ns, message) of ``topic`` in time order; errors as BagError."""
        if self._reader is None:
            msg = f"{self.name}: reader is closed"
            raise BagError(msg)
        reader = self._reader
        conns = [c for c in reader.connections if c.topic == topic]
        if not conns:
            return
        try:
            for conn, time_ns, raw in reader.messages(
                connections=conns, start=start_ns, stop=end_ns
            ):
                yield conn.msgtype, int(time_ns), reader.deserialize(raw, conn.msgtype)
        except BagError:
            raise
        except _ROSBAGS_ERRORS as err:
            msg = f"{self.name}: cannot read {topic}: {err}"
            raise BagError(msg) from err

    def iter_lidar_frames(
        self, start_ns: int | None = None, end_ns: int | None = None
    ) -> Iterator[LidarFrame]:
        """LiDAR frames in time order (bag time in [start_ns, end_ns)), one message at a time."""
        topic = self.selection.lidar
        if topic is None:
            msg = f"{self.name}: no LiDAR topic; {self._listing()}"
            raise BagError(msg)
        where = f"{self.name} {topic}"
        for msgtype, _, msg in self._messages(topic, start_ns, end_ns):
            if msgtype == POINTCLOUD2:
                xyz, intensity, time_ns, has_time, dropped = decode_pointcloud2(msg, where=where)
            else:
                xyz, intensity, time_ns, has_time, dropped = decode_custom_msg(msg)
            if dropped:
                log.debug("%s: dropped %d non-finite points", where, dropped)
            yield LidarFrame(
                _stamp_ns(msg.header.stamp),
                xyz,
                intensity,
                time_ns,
                str(msg.header.frame_id),
                has_time,
                dropped,
            )

    def lidar_frame_id(self) -> str:
        """``header.frame_id`` of the first LiDAR message."""
        topic = self.selection.lidar
        if topic is None:
            msg = f"{self.name}: no LiDAR topic; {self._listing()}"
            raise BagError(msg)
        for _, _, msg in self._messages(topic):
            return str(msg.header.frame_id)
        msg = f"{self.name}: LiDAR topic {topic} has no messages"
        raise BagError(msg)

    def lidar_fields(self) -> tuple[str, ...]:
        """Point field names of the first LiDAR message (PointCloud2 fields or CustomPoint)."""
        topic = self.selection.lidar
        if topic is None:
            return ()
        for msgtype, _, msg in self._messages(topic):
            if msgtype == POINTCLOUD2:
                return tuple(str(f.name) for f in msg.fields)
            return ("offset_time", "x", "y", "z", "reflectivity", "tag", "line")
        return ()

    # ------------------------------------------------------------------ poses
    def read_trajectory(self) -> Trajectory:
        """GNSS/INS poses of base_link, sorted by time (header stamps).

        NavSatFix gives position (fixes with status NO_FIX or non-finite values are dropped),
        the IMU orientation (ENU, REP-103) is slerped to the fix times (held at the ends);
        without an IMU the heading follows the GNSS track. ``position_sigma_m`` is the mean of
        the east and north standard deviations of the covariance (NaN if unknown). Odometry
        (with ``odom_origin``) is converted as described in the class docstring.
        """
        source = self.pose_source()
        if source == "odometry":
            return self._odometry_trajectory()
        return self._fix_trajectory(with_imu=source == "navsatfix+imu")

    def _fix_trajectory(self, *, with_imu: bool) -> Trajectory:
        assert self.selection.fix is not None
        rows: list[tuple[int, float, float, float, float]] = []
        frame_id = BASE_FRAME
        for _, bag_ns, msg in self._messages(self.selection.fix):
            values = (msg.latitude, msg.longitude, msg.altitude)
            if int(msg.status.status) < 0 or not all(math.isfinite(v) for v in values):
                continue
            cov = msg.position_covariance
            sigma = math.sqrt(max(cov[0], 0.0)) / 2 + math.sqrt(max(cov[4], 0.0)) / 2
            if int(msg.position_covariance_type) == 0:
                sigma = math.nan
            rows.append((_stamp_ns(msg.header.stamp) or bag_ns, *values, sigma))
            frame_id = str(msg.header.frame_id) or frame_id
        if not rows:
            msg_ = f"{self.name}: GNSS topic {self.selection.fix} has no valid fix"
            raise BagError(msg_)
        rows.sort(key=lambda r: r[0])
        time_ns = np.array([r[0] for r in rows], dtype=np.int64)
        table = np.array([r[1:] for r in rows], dtype=np.float64)
        lat, lon, alt, sigma_m = (table[:, i].copy() for i in range(4))
        orientation = self._imu_orientation(time_ns) if with_imu else _track_orientation(lat, lon)
        source = "navsatfix+imu" if with_imu else "navsatfix"
        return Trajectory(time_ns, lat, lon, alt, orientation, sigma_m, frame_id, source)

    def _imu_orientation(self, at_ns: IntArray) -> FloatArray:
        from scipy.spatial.transform import Rotation, Slerp

        assert self.selection.imu is not None
        times: list[int] = []
        quats: list[tuple[float, float, float, float]] = []
        for _, bag_ns, msg in self._messages(self.selection.imu):
            q = msg.orientation
            quat = (float(q.x), float(q.y), float(q.z), float(q.w))
            if all(math.isfinite(v) for v in quat) and any(quat):
                times.append(_stamp_ns(msg.header.stamp) or bag_ns)
                quats.append(quat)
        if not times:
            msg_ = f"{self.name}: IMU topic {self.selection.imu} has no valid orientation"
            raise BagError(msg_)
        order = np.argsort(np.array(times), kind="stable")
        t_ns = np.array(times, dtype=np.int64)[order]
        t_ns, unique = np.unique(t_ns, return_index=True)
        q_arr = np.array(quats)[order][unique]
        if t_ns.size == 1:
            return np.repeat(q_arr / np.linalg.norm(q_arr), at_ns.size, axis=0)
        rel_s = (t_ns - t_ns[0]) / 1e9
        at_s = np.clip((at_ns - t_ns[0]) / 1e9, 0.0, rel_s[-1])
        out: FloatArray = Slerp(rel_s, Rotation.from_quat(q_arr))(at_s).as_quat()
        # keep the sign convention of the samples (w >= 0 where the input had it)
        return out

    def _odometry_trajectory(self) -> Trajectory:
        from lidar2xodr.geo import LocalFrame

        assert self.selection.odometry is not None and self.odom_origin is not None
        rows = []
        for _, bag_ns, msg in self._messages(self.selection.odometry):
            p, q = msg.pose.pose.position, msg.pose.pose.orientation
            rows.append((_stamp_ns(msg.header.stamp) or bag_ns, p.x, p.y, p.z, q.x, q.y, q.z, q.w))
        if not rows:
            msg_ = f"{self.name}: odometry topic {self.selection.odometry} has no messages"
            raise BagError(msg_)
        rows.sort(key=lambda r: r[0])
        arr = np.array([r[1:] for r in rows], dtype=np.float64)
        lat0, lon0, alt0 = self.odom_origin
        lat, lon = LocalFrame(lat0, lon0).to_latlon(arr[:, 0], arr[:, 1])
        quat = arr[:, 3:7] / np.linalg.norm(arr[:, 3:7], axis=1, keepdims=True)
        time_ns = np.array([r[0] for r in rows], dtype=np.int64)
        sigma = np.full(time_ns.size, np.nan)
        return Trajectory(time_ns, lat, lon, alt0 + arr[:, 2], quat, sigma, BASE_FRAME, "odometry")

    # ------------------------------------------------------------------ extrinsic
    def extrinsic(self) -> Transform:
        """base_link <- LiDAR frame: the ``--calib`` YAML if given, else ``/tf_static``.

        Static transforms are chained through intermediate frames (e.g. base_link -> roof ->
        livox_frame), also across branches of the tf tree via their common ancestor.
        """
        lidar_frame = self.lidar_frame_id()
        if self.calib is not None:
            calib = read_calib(self.calib)
            if calib.child != lidar_frame:
                log.warning(
                    "%s: calibration child %s differs from LiDAR frame %s",
                    self.calib,
                    calib.child,
                    lidar_frame,
                )
            return calib
        if lidar_frame == BASE_FRAME:
            return Transform.identity()
        edges = self._static_transforms()
        chain = _chain(edges, BASE_FRAME, lidar_frame)
        if chain is None:
            known = ", ".join(f"{t.parent}->{t.child}" for t in edges.values()) or "none"
            msg = (
                f"{self.name}: no transform {BASE_FRAME} <- {lidar_frame} on /tf_static "
                f"(static transforms: {known}) and no --calib file given"
            )
            raise BagError(msg)
        return chain

    def _static_transforms(self) -> dict[str, Transform]:
        """child frame -> Transform(parent <- child) from every tf_static message."""
        edges: dict[str, Transform] = {}
        tf_topics = [t.name for t in self.topics if t.msgtype == TFMESSAGE and "static" in t.name]
        for topic in tf_topics:
            for _, _, msg in self._messages(topic):
                for tf in msg.transforms:
                    tr, rot = tf.transform.translation, tf.transform.rotation
                    edges[str(tf.child_frame_id).lstrip("/")] = Transform(
                        str(tf.header.frame_id).lstrip("/"),
                        str(tf.child_frame_id).lstrip("/"),
                        np.array([tr.x, tr.y, tr.z], dtype=np.float64),
                        np.array([rot.x, rot.y, rot.z, rot.w], dtype=np.float64),
                    )
        return edges

    # ------------------------------------------------------------------ objects
    def iter_objects(self) -> Iterator[tuple[int, list[DetectedObject]]]:
        """(header time ns, objects in the message frame) of ``vision_msgs/Detection3DArray``.

        Yaw from the box orientation, size = (length, width, height), class from the first
        hypothesis; the message has no velocity, so ``velocity_mps`` is NaN.
        """
        topic = self.selection.objects
        if topic is None:
            return
        for _, bag_ns, msg in self._messages(topic):
            time_ns = _stamp_ns(msg.header.stamp) or bag_ns
            yield time_ns, [_detected_object(time_ns, det) for det in msg.detections]


def _detected_object(time_ns: int, det: Any) -> DetectedObject:
    pose = det.bbox.center
    q = pose.orientation
    yaw = math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))
    class_name = "unknown"
    if det.results:
        first = det.results[0]
        hyp = getattr(first, "hypothesis", first)
        class_name = str(getattr(hyp, "class_id", getattr(hyp, "id", "unknown")))
    size = det.bbox.size
    return DetectedObject(
        time_ns,
        str(getattr(det, "id", "")),
        np.array([pose.position.x, pose.position.y, pose.position.z], dtype=np.float64),
        float(yaw),
        np.array([size.x, size.y, size.z], dtype=np.float64),
        np.full(3, np.nan),
        class_name,
    )


def _chain(edges: dict[str, Transform], target: str, source: str) -> Transform | None:
    """target <- source through the tf tree ``edges`` (child -> parent transform)."""

    def to_root(frame: str) -> list[Transform]:
        path: list[Transform] = []
        seen = {frame}
        while frame in edges:
            tf = edges[frame]
            path.append(tf)
            frame = tf.parent
            if frame in seen:
                break
            seen.add(frame)
        return path

    def compose(path: list[Transform], start: str) -> dict[str, Transform]:
        """frame -> Transform(frame <- start) for every ancestor of start."""
        out = {start: Transform.identity(start, start)}
        current = out[start]
        for tf in path:
            current = tf @ current
            out[tf.parent] = current
        return out

    up_source = compose(to_root(source), source)
    up_target = compose(to_root(target), target)
    common = next((f for f in up_source if f in up_target), None)
    if common is None:
        return None
    result = up_target[common].inverse() @ up_source[common]
    return Transform(target, source, result.translation_m, result.rotation_xyzw)


def _track_orientation(lat_deg: FloatArray, lon_deg: FloatArray) -> FloatArray:
    """Yaw-only ENU quaternions from the GNSS track (used when there is no IMU)."""
    east = (
        np.gradient(np.radians(lon_deg)) * np.cos(np.radians(lat_deg))
        if lat_deg.size > 1
        else np.zeros(1)
    )
    north = np.gradient(np.radians(lat_deg)) if lat_deg.size > 1 else np.zeros(1)
    yaw = np.arctan2(north, east)
    return np.stack(
        [np.zeros_like(yaw), np.zeros_like(yaw), np.sin(yaw / 2), np.cos(yaw / 2)], axis=1
    )


def _rate(count: int, duration_s: float) -> float:
    return float(max(count - 1, 0) / duration_s) if count > 1 else 0.0


def _open_any_reader(paths: tuple[Path, ...], name: str) -> AnyReader:
    """Open the bags; every failure becomes ``BagError("<path>: ...")``."""
    from rosbags.highlevel import AnyReader

    if not paths:
        msg = "no bag given"
        raise BagError(msg)
    for path in paths:
        if not path.exists():
            msg = f"{path}: no such file or folder"
            raise BagError(msg)
    ros1 = [p.suffix == ".bag" for p in paths]
    if any(ros1) and not all(ros1):
        msg = f"{name}: cannot mix ROS 1 .bag files and ROS 2 bags"
        raise BagError(msg)
    if not ros1[0] and len(paths) > 1:
        msg = f"{name}: give one ROS 2 bag folder at a time"
        raise BagError(msg)
    path = paths[0]
    if not ros1[0] and path.is_file():
        msg = f"{path}: not a bag (give a ROS 2 bag folder with metadata.yaml or a ROS 1 .bag file)"
        raise BagError(msg)
    if path.is_dir() and not (path / "metadata.yaml").exists():
        msg = f"{path}: not a bag (ROS 2 bag folder without metadata.yaml)"
        raise BagError(msg)
    try:
        reader = AnyReader(list(paths), default_typestore=make_typestore(ros1=ros1[0]))
        reader.open()
    except BagError:
        raise
    except _ROSBAGS_ERRORS as err:
        msg = f"{name}: not a readable bag ({_short(err)})"
        raise BagError(msg) from err
    return reader


def _short(err: BaseException) -> str:
    text = str(err).strip().splitlines()
    return text[0] if text else type(err).__name__


# --------------------------------------------------------------------------- inspect
def inspect_drive(
    paths: Sequence[Path],
    *,
    lidar_topic: str | None = None,
    fix_topic: str | None = None,
    imu_topic: str | None = None,
    calib: Path | None = None,
    osm: Path | None = None,
    osm_radius_m: float = 50.0,
    gap_factor: float = 2.0,
) -> dict[str, Any]:
    """Summary of a drive for ``lidar2xodr inspect`` (JSON-ready, units in the keys).

    Topics (type, count, rate), duration, driven distance, LiDAR points per frame and
    fields, per-point time, GNSS rate and gaps (intervals longer than ``gap_factor`` times
    the median), pose source, extrinsic, WGS84 bounding box; with ``osm`` the highway ways
    within ``osm_radius_m`` of the drive and their tags. Streams every LiDAR frame once.
    """
    with DriveReader(
        paths, lidar_topic=lidar_topic, fix_topic=fix_topic, imu_topic=imu_topic, calib=calib
    ) as reader:
        trajectory = reader.read_trajectory()
        report: dict[str, Any] = {
            "bags": [str(p) for p in reader.paths],
            "duration_s": (reader.end_ns - reader.start_ns) / 1e9,
            "start_ns": reader.start_ns,
            "end_ns": reader.end_ns,
            "topics": [
                {"name": t.name, "type": t.msgtype, "count": t.count, "rate_hz": t.rate_hz}
                for t in reader.topics
            ],
            "selection": {
                k: getattr(reader.selection, k) for k in TopicSelection.__dataclass_fields__
            },
            "pose_source": trajectory.source,
            "gnss": _gnss_summary(trajectory, gap_factor=gap_factor),
            "lidar": _lidar_summary(reader),
            "extrinsic": _extrinsic_summary(reader),
        }
    if osm is not None:
        report["osm"] = _osm_summary(osm, trajectory, radius_m=osm_radius_m)
    return report


def _gnss_summary(trajectory: Trajectory, *, gap_factor: float) -> dict[str, Any]:
    from lidar2xodr.geo import LocalFrame

    frame = LocalFrame.around(trajectory.lat_deg, trajectory.lon_deg)
    x_m, y_m = frame.to_xy(trajectory.lat_deg, trajectory.lon_deg)
    dt_s = np.diff(trajectory.time_ns) / 1e9
    median_s = float(np.median(dt_s)) if dt_s.size else 0.0
    gaps = dt_s[dt_s > gap_factor * median_s] if median_s > 0 else dt_s[:0]
    return {
        "fixes": len(trajectory),
        "rate_hz": 1.0 / median_s if median_s > 0 else 0.0,
        "gaps": int(gaps.size),
        "max_gap_s": float(dt_s.max()) if dt_s.size else 0.0,
        "distance_m": float(np.hypot(np.diff(x_m), np.diff(y_m)).sum()),
        "bbox_deg": {
            "lat_min": float(trajectory.lat_deg.min()),
            "lat_max": float(trajectory.lat_deg.max()),
            "lon_min": float(trajectory.lon_deg.min()),
            "lon_max": float(trajectory.lon_deg.max()),
        },
        "frame_id": trajectory.frame_id,
    }


def _lidar_summary(reader: DriveReader) -> dict[str, Any]:
    counts: list[int] = []
    dropped = 0
    has_time = False
    frame_id = ""
    for frame in reader.iter_lidar_frames():
        counts.append(len(frame))
        dropped += frame.dropped_nonfinite
        has_time = has_time or frame.has_point_time
        frame_id = frame.frame_id
    arr = np.array(counts or [0])
    return {
        "topic": reader.selection.lidar,
        "frames": len(counts),
        "points": int(arr.sum()),
        "points_per_frame": {
            "min": int(arr.min()),
            "mean": float(arr.mean()),
            "max": int(arr.max()),
        },
        "fields": list(reader.lidar_fields()),
        "per_point_time": has_time,
        "dropped_nonfinite": dropped,
        "frame_id": frame_id,
    }


def _extrinsic_summary(reader: DriveReader) -> dict[str, Any]:
    from scipy.spatial.transform import Rotation

    try:
        tf = reader.extrinsic()
    except BagError as err:
        return {"found": False, "problem": str(err)}
    rpy = Rotation.from_quat(tf.rotation_xyzw).as_euler("xyz", degrees=True)
    return {
        "found": True,
        "source": "calib" if reader.calib is not None else "tf_static",
        "parent": tf.parent,
        "child": tf.child,
        "translation_m": [float(v) for v in tf.translation_m],
        "rpy_deg": [float(v) for v in rpy],
    }


def _osm_summary(path: Path, trajectory: Trajectory, *, radius_m: float) -> list[dict[str, Any]]:
    from shapely import LineString, Point, STRtree

    from lidar2xodr.geo import LocalFrame
    from lidar2xodr.io.osm import read_osm

    network = read_osm(path)
    frame = LocalFrame.around(trajectory.lat_deg, trajectory.lon_deg)
    x_m, y_m = frame.to_xy(trajectory.lat_deg, trajectory.lon_deg)
    drive = LineString(np.column_stack([x_m, y_m])) if x_m.size > 1 else Point(x_m[0], y_m[0])
    ways = [w for w in network.ways.values() if all(n in network.nodes for n in w.node_ids)]
    geoms = []
    for way in ways:
        lat = np.array([network.nodes[n][0] for n in way.node_ids])
        lon = np.array([network.nodes[n][1] for n in way.node_ids])
        wx, wy = frame.to_xy(lat, lon)
        geoms.append(LineString(np.column_stack([wx, wy])) if wx.size > 1 else Point(wx[0], wy[0]))
    if not geoms:
        return []
    hits = STRtree(geoms).query(drive, predicate="dwithin", distance=radius_m)
    return [{"id": ways[i].id, "tags": dict(ways[i].tags)} for i in sorted(set(hits.tolist()))]
