"""DriveReader and the PointCloud2 decoder on bags written with plain rosbags (paper III-A)."""

from __future__ import annotations

import os
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest
from rosbags.rosbag1 import Writer as Writer1
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Writer2
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from lidar2xodr.errors import BagError
from lidar2xodr.io.bag import DriveReader, decode_pointcloud2
from lidar2xodr.io.bag.typestore import DefaultTypesError
from lidar2xodr.io.bag_writer import BagWriter
from lidar2xodr.model import LidarFrame, Transform

T0_NS = 1_650_000_000_123_456_789
F32, U8, U16, U32 = 7, 2, 4, 6


# --------------------------------------------------------------------------- helpers
class _Bag:
    """A tiny message factory over a rosbags type store (independent of BagWriter)."""

    def __init__(self, ros1: bool) -> None:
        self.ros1 = ros1
        self.store = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
        if ros1:  # the ROS 1 store has no tf2_msgs
            self.store.register(
                get_types_from_msg(
                    "geometry_msgs/TransformStamped[] transforms", "tf2_msgs/msg/TFMessage"
                )
            )

    def t(self, name: str) -> Any:
        return self.store.types[name]

    def header(self, time_ns: int, frame: str) -> Any:
        stamp = self.t("builtin_interfaces/msg/Time")(sec=time_ns // 10**9, nanosec=time_ns % 10**9)
        if self.ros1:
            return self.t("std_msgs/msg/Header")(seq=0, stamp=stamp, frame_id=frame)
        return self.t("std_msgs/msg/Header")(stamp=stamp, frame_id=frame)

    def fix(self, time_ns: int, lat: float, lon: float, status: int = 0) -> Any:
        return self.t("sensor_msgs/msg/NavSatFix")(
            header=self.header(time_ns, "gps"),
            status=self.t("sensor_msgs/msg/NavSatStatus")(status=status, service=1),
            latitude=lat,
            longitude=lon,
            altitude=250.0,
            position_covariance=np.zeros(9),
            position_covariance_type=0,
        )

    def tf(self, time_ns: int, parent: str, child: str, xyz: list[float], xyzw: list[float]) -> Any:
        v = self.t("geometry_msgs/msg/Vector3")(x=xyz[0], y=xyz[1], z=xyz[2])
        q = self.t("geometry_msgs/msg/Quaternion")(x=xyzw[0], y=xyzw[1], z=xyzw[2], w=xyzw[3])
        return self.t("geometry_msgs/msg/TransformStamped")(
            header=self.header(time_ns, parent),
            child_frame_id=child,
            transform=self.t("geometry_msgs/msg/Transform")(translation=v, rotation=q),
        )

    def serialize(self, msg: Any, msgtype: str) -> Any:
        if self.ros1:
            return self.store.serialize_ros1(msg, msgtype)
        return self.store.serialize_cdr(msg, msgtype)


def _odd_cloud(bag: _Bag, stamp_ns: int) -> tuple[Any, np.ndarray]:
    """Big-endian, 2 rows with row padding, fields z, x, y, reflectivity u8, time f32 s."""
    width, height, step, row_step = 3, 2, 20, 64
    dtype = np.dtype(
        {
            "names": ["z", "x", "y", "reflectivity", "time"],
            "formats": [">f4", ">f4", ">f4", "u1", ">f4"],
            "offsets": [0, 4, 8, 13, 16],
            "itemsize": step,
        }
    )
    pts = np.zeros(width * height, dtype)
    pts["x"] = np.arange(6) + 0.5
    pts["y"] = -np.arange(6)
    pts["z"] = 0.25
    pts["x"][4] = np.nan  # one non-finite point, dropped and counted
    pts["reflectivity"] = np.arange(6) * 40
    pts["time"] = np.arange(6) * 0.01  # seconds after the stamp
    rows = np.zeros((height, row_step), np.uint8)
    raw = np.frombuffer(pts.tobytes(), np.uint8).reshape(height, width * step)
    rows[:, : width * step] = raw
    fields = [
        bag.t("sensor_msgs/msg/PointField")(name=n, offset=o, datatype=d, count=1)
        for n, o, d in [
            ("z", 0, F32),
            ("x", 4, F32),
            ("y", 8, F32),
            ("reflectivity", 13, U8),
            ("time", 16, F32),
        ]
    ]
    msg = bag.t("sensor_msgs/msg/PointCloud2")(
        header=bag.header(stamp_ns, "livox_frame"),
        height=height,
        width=width,
        fields=fields,
        is_bigendian=True,
        point_step=step,
        row_step=row_step,
        data=rows.reshape(-1),
        is_dense=False,
    )
    return msg, pts


ROOF = ([0.2, 0.0, 1.6], [0.0, 0.0, 0.0, 1.0])
LIVOX = ([1.0, 0.0, 0.1], [0.0, np.sin(np.radians(5) / 2), 0.0, np.cos(np.radians(5) / 2)])


def _write_foreign_ros2(
    path: Path, storage: StoragePlugin, *, with_imu: bool = False
) -> np.ndarray:
    bag = _Bag(ros1=False)
    with Writer2(path, version=9, storage_plugin=storage) as w:
        c_tf = w.add_connection("/tf_static", "tf2_msgs/msg/TFMessage", typestore=bag.store)
        c_pc = w.add_connection(
            "/sensors/lidar/points", "sensor_msgs/msg/PointCloud2", typestore=bag.store
        )
        c_fix = w.add_connection("/ins/fix", "sensor_msgs/msg/NavSatFix", typestore=bag.store)
        tfs = [
            bag.tf(T0_NS, "base_link", "roof", *ROOF),
            bag.tf(T0_NS, "roof", "livox_frame", *LIVOX),
        ]
        w.write(
            c_tf,
            T0_NS,
            bag.serialize(
                bag.t("tf2_msgs/msg/TFMessage")(transforms=tfs), "tf2_msgs/msg/TFMessage"
            ),
        )
        pts = None
        for k in range(4):
            t_ns = T0_NS + k * 100_000_000
            msg, pts = _odd_cloud(bag, t_ns)
            w.write(c_pc, t_ns, bag.serialize(msg, "sensor_msgs/msg/PointCloud2"))
            status = -1 if k == 2 else 0
            fix = bag.fix(t_ns, 48.0, 9.0 + k * 1e-5, status)
            w.write(c_fix, t_ns, bag.serialize(fix, "sensor_msgs/msg/NavSatFix"))
    assert pts is not None
    return pts


# --------------------------------------------------------------------------- foreign bags
@pytest.mark.parametrize("storage", [StoragePlugin.SQLITE3, StoragePlugin.MCAP])
def test_foreign_ros2_bag(tmp_path: Path, storage: StoragePlugin) -> None:
    path = tmp_path / "foreign"
    pts = _write_foreign_ros2(path, storage)
    with DriveReader([path]) as reader:
        assert reader.selection.lidar == "/sensors/lidar/points"
        assert reader.selection.fix == "/ins/fix"
        assert reader.pose_source() == "navsatfix"
        frames = list(reader.iter_lidar_frames())
        assert len(frames) == 4
        frame = frames[1]
        keep = np.isfinite(pts["x"])
        np.testing.assert_array_equal(frame.xyz_sensor_m[:, 0], pts["x"][keep])
        np.testing.assert_array_equal(frame.xyz_sensor_m[:, 1], pts["y"][keep])
        np.testing.assert_array_equal(frame.xyz_sensor_m[:, 2], pts["z"][keep])
        np.testing.assert_array_equal(frame.intensity, pts["reflectivity"][keep])
        expected_ns = frame.stamp_ns + np.rint(pts["time"][keep].astype(np.float64) * 1e9).astype(
            np.int64
        )
        np.testing.assert_array_equal(frame.time_ns, expected_ns)
        assert frame.dropped_nonfinite == 1 and frame.has_point_time
        assert reader.lidar_fields() == ("z", "x", "y", "reflectivity", "time")
        traj = reader.read_trajectory()
        assert len(traj) == 3  # the NO_FIX message is dropped
        assert traj.frame_id == "gps"
        assert np.isnan(traj.position_sigma_m).all()
        np.testing.assert_allclose(traj.orientation_xyzw[:, 3], 1.0, atol=1e-3)  # heading east
        ext = reader.extrinsic()
    expected = Transform("base_link", "roof", *map(np.array, ROOF)) @ Transform(
        "roof", "livox_frame", *map(np.array, LIVOX)
    )
    assert (ext.parent, ext.child) == ("base_link", "livox_frame")
    np.testing.assert_allclose(ext.matrix(), expected.matrix(), atol=1e-12)
    np.testing.assert_allclose(ext.translation_m, [1.2, 0.0, 1.7], atol=1e-12)


def test_foreign_ros1_bag_with_custom_msg(tmp_path: Path) -> None:
    """livox_ros_driver (v1) CustomMsg, definition only inside the bag; t-less PointCloud2."""
    bag = _Bag(ros1=True)
    point_def = (
        "uint32 offset_time\nfloat32 x\nfloat32 y\nfloat32 z\n"
        "uint8 reflectivity\nuint8 tag\nuint8 line\n"
    )
    msg_def = (
        "std_msgs/Header header\nuint64 timebase\nuint32 point_num\nuint8 lidar_id\n"
        "uint8[3] rsvd\nCustomPoint[] points\n"
    )
    bag.store.register(get_types_from_msg(point_def, "livox_ros_driver/msg/CustomPoint"))
    bag.store.register(get_types_from_msg(msg_def, "livox_ros_driver/msg/CustomMsg"))
    path = tmp_path / "old.bag"
    offsets = [0, 1_000, 99_999_000]
    with Writer1(path) as w:
        c_l = w.add_connection(
            "/livox/lidar", "livox_ros_driver/msg/CustomMsg", typestore=bag.store
        )
        c_f = w.add_connection("/fix", "sensor_msgs/msg/NavSatFix", typestore=bag.store)
        c_tf = w.add_connection(
            "/tf_static", "tf2_msgs/msg/TFMessage", typestore=bag.store, latching=1
        )
        tfm = bag.t("tf2_msgs/msg/TFMessage")(
            transforms=[bag.tf(T0_NS, "base_link", "livox_frame", *LIVOX)]
        )
        w.write(c_tf, T0_NS, bag.serialize(tfm, "tf2_msgs/msg/TFMessage"))
        points = [
            bag.t("livox_ros_driver/msg/CustomPoint")(
                offset_time=o, x=1.0 + k, y=2.0, z=-1.5, reflectivity=200, tag=0, line=k
            )
            for k, o in enumerate(offsets)
        ]
        msg = bag.t("livox_ros_driver/msg/CustomMsg")(
            header=bag.header(T0_NS, "livox_frame"),
            timebase=T0_NS,
            point_num=3,
            lidar_id=0,
            rsvd=np.zeros(3, np.uint8),
            points=points,
        )
        w.write(c_l, T0_NS, bag.serialize(msg, "livox_ros_driver/msg/CustomMsg"))
        w.write(c_f, T0_NS, bag.serialize(bag.fix(T0_NS, 48.0, 9.0), "sensor_msgs/msg/NavSatFix"))
    with DriveReader([path]) as reader:
        (frame,) = reader.iter_lidar_frames()
        assert reader.lidar_fields()[0] == "offset_time"
        ext = reader.extrinsic()
    np.testing.assert_array_equal(frame.time_ns, T0_NS + np.array(offsets))
    np.testing.assert_array_equal(frame.xyz_sensor_m[:, 0], [1.0, 2.0, 3.0])
    np.testing.assert_array_equal(frame.intensity, [200, 200, 200])
    np.testing.assert_allclose(ext.rotation_xyzw, LIVOX[1])


def test_several_ros1_bags_stream_in_time_order(tmp_path: Path) -> None:
    paths = []
    for part in range(2):
        path = tmp_path / f"part{part}.bag"
        with BagWriter(path, storage="ros1") as w:
            for k in range(3):
                t_ns = T0_NS + (part * 3 + k) * 100_000_000
                frame = LidarFrame(
                    t_ns,
                    np.ones((2, 3), np.float32),
                    np.ones(2, np.float32),
                    np.full(2, t_ns),
                    "base_link",
                    False,
                )
                w.write_lidar(frame)
                w.write_fix(t_ns, 48.0, 9.0 + (part * 3 + k) * 1e-5, 0.0, 0.1)
        paths.append(path)
    with DriveReader(paths[::-1]) as reader:
        stamps = [f.stamp_ns for f in reader.iter_lidar_frames()]
        some = [
            f.stamp_ns for f in reader.iter_lidar_frames(T0_NS + 200_000_000, T0_NS + 400_000_000)
        ]
        ext = reader.extrinsic()  # the LiDAR frame is base_link itself
        assert (ext.parent, ext.child) == ("base_link", "base_link")
        np.testing.assert_array_equal(ext.matrix(), np.eye(4))
        assert len(reader.read_trajectory()) == 6
    assert stamps == sorted(stamps) and len(stamps) == 6
    assert some == [T0_NS + 200_000_000, T0_NS + 300_000_000]


# --------------------------------------------------------------------------- decoder
def _cloud(fields: list[tuple[str, int, int]], step: int, n: int, data: bytes | None = None) -> Any:
    return SimpleNamespace(
        header=SimpleNamespace(stamp=SimpleNamespace(sec=1, nanosec=0)),
        fields=[SimpleNamespace(name=a, offset=b, datatype=c, count=1) for a, b, c in fields],
        width=n,
        height=1,
        point_step=step,
        row_step=step * n,
        is_bigendian=False,
        data=np.frombuffer(data if data is not None else bytes(step * n), np.uint8),
    )


def test_decode_relative_t_and_velodyne_ring() -> None:
    dtype = np.dtype(
        {
            "names": ["x", "y", "z", "intensity", "ring", "t"],
            "formats": ["<f4", "<f4", "<f4", "<f4", "<u2", "<u4"],
            "offsets": [0, 4, 8, 16, 20, 24],
            "itemsize": 32,
        }
    )
    pts = np.zeros(4, dtype)
    pts["x"], pts["intensity"], pts["t"] = [1, 2, 3, np.inf], [5, 6, 7, 8], [0, 10, 20, 30]
    msg = _cloud(
        [
            ("x", 0, F32),
            ("y", 4, F32),
            ("z", 8, F32),
            ("intensity", 16, F32),
            ("ring", 20, U16),
            ("t", 24, U32),
        ],
        32,
        4,
        pts.tobytes(),
    )
    xyz, intensity, time_ns, has_time, dropped, _ = decode_pointcloud2(msg, where="b /c")
    np.testing.assert_array_equal(xyz[:, 0], [1, 2, 3])
    np.testing.assert_array_equal(intensity, [5, 6, 7])
    np.testing.assert_array_equal(time_ns, 10**9 + np.array([0, 10, 20]))
    assert has_time and dropped == 1


def test_decode_without_time_uses_stamp() -> None:
    msg = _cloud([("x", 0, F32), ("y", 4, F32), ("z", 8, F32), ("intensity", 12, F32)], 16, 3)
    _, _, time_ns, has_time, dropped, _ = decode_pointcloud2(msg, where="b /c")
    np.testing.assert_array_equal(time_ns, [10**9] * 3)
    assert not has_time and dropped == 0


def test_decode_missing_fields_named() -> None:
    msg = _cloud([("x", 0, F32), ("rgb", 4, F32)], 8, 2)
    with pytest.raises(
        BagError,
        match=r"b /c: unsupported PointCloud2 layout, missing field\(s\) y, z, intensity "
        r"\(has x, rgb\)",
    ):
        decode_pointcloud2(msg, where="b /c")


def test_decode_unknown_datatype() -> None:
    msg = _cloud([("x", 0, 9), ("y", 4, F32), ("z", 8, F32), ("intensity", 12, F32)], 16, 1)
    with pytest.raises(BagError, match="unsupported PointCloud2 datatype 9 of field 'x'"):
        decode_pointcloud2(msg, where="b /c")


def test_decode_field_outside_point_step() -> None:
    msg = _cloud([("x", 0, F32), ("y", 4, F32), ("z", 8, F32), ("intensity", 12, F32)], 12, 1)
    with pytest.raises(BagError, match="fields do not fit point_step 12"):
        decode_pointcloud2(msg, where="b /c")


def test_decode_short_data() -> None:
    msg = _cloud(
        [("x", 0, F32), ("y", 4, F32), ("z", 8, F32), ("intensity", 12, F32)], 16, 4, bytes(16)
    )
    with pytest.raises(BagError, match="PointCloud2 data has 16 bytes, expected 64"):
        decode_pointcloud2(msg, where="b /c")


# --------------------------------------------------------------------------- selection and errors
def _simple(
    tmp_path: Path, *, lidar: bool = True, fix: bool = True, odom: bool = False, tf: bool = True
) -> Path:
    path = tmp_path / "simple"
    with BagWriter(path) as w:
        if tf:
            w.write_tf_static(
                [Transform("base_link", "livox_frame", np.zeros(3), np.array([0, 0, 0, 1.0]))],
                T0_NS,
            )
        for k in range(2):
            t_ns = T0_NS + k * 10**8
            if lidar:
                w.write_lidar(
                    LidarFrame(
                        t_ns,
                        np.ones((1, 3), np.float32),
                        np.ones(1, np.float32),
                        np.full(1, t_ns),
                        "livox_frame",
                        False,
                    )
                )
            if fix:
                w.write_fix(t_ns, 48.0, 9.0, 0.0, 0.1)
            if odom:
                w.write_odometry(t_ns, np.array([100.0 * k, 0.0, 1.0]), np.array([0, 0, 0, 1.0]))
    return path


def test_override_topic_missing(tmp_path: Path) -> None:
    path = _simple(tmp_path)
    with pytest.raises(
        BagError, match=r"simple: topic /velodyne_points not found; topics: /gnss/fix"
    ):
        DriveReader([path], lidar_topic="/velodyne_points")


def test_override_topic_wrong_type(tmp_path: Path) -> None:
    path = _simple(tmp_path)
    with pytest.raises(
        BagError,
        match=r"topic /gnss/fix has type sensor_msgs/msg/NavSatFix, "
        r"expected sensor_msgs/msg/PointCloud2",
    ):
        DriveReader([path], lidar_topic="/gnss/fix")


def test_no_lidar(tmp_path: Path) -> None:
    path = _simple(tmp_path, lidar=False)
    with pytest.raises(
        BagError, match=r"simple: no LiDAR topic \(sensor_msgs/PointCloud2 or Livox CustomMsg\)"
    ):
        DriveReader([path])
    with DriveReader([path], require_lidar=False) as reader:
        with pytest.raises(BagError, match="simple: no LiDAR topic"):
            list(reader.iter_lidar_frames())
        with pytest.raises(BagError, match="simple: no LiDAR topic"):
            reader.lidar_frame_id()


def test_no_gnss(tmp_path: Path) -> None:
    path = _simple(tmp_path, fix=False)
    expected = r"simple: no GNSS \(sensor_msgs/NavSatFix\), NovAtel INSPVA or odometry topic"
    with pytest.raises(BagError, match=expected):
        DriveReader([path])


def test_odometry_needs_origin(tmp_path: Path) -> None:
    path = _simple(tmp_path, fix=False, odom=True)
    with pytest.raises(
        BagError,
        match=r"odometry /odom is in a map frame of unknown geodetic origin.*--odom-origin",
    ):
        DriveReader([path])
    with DriveReader([path], odom_origin=(48.0, 9.0, 300.0)) as reader:
        traj = reader.read_trajectory()
    assert traj.source == "odometry"
    assert traj.lat_deg[0] == pytest.approx(48.0) and traj.alt_m[0] == pytest.approx(301.0)
    assert traj.lon_deg[1] - 9.0 == pytest.approx(
        100.0 / (111_320 * np.cos(np.radians(48.0))), rel=5e-3
    )


def test_extrinsic_missing(tmp_path: Path) -> None:
    path = _simple(tmp_path, tf=False)
    with (
        DriveReader([path]) as reader,
        pytest.raises(
            BagError,
            match=r"simple: no transform base_link <- livox_frame on /tf_static "
            r"\(static transforms: none\) and no --extrinsic",
        ),
    ):
        reader.extrinsic()


def test_extrinsic_from_calib(tmp_path: Path) -> None:
    path = _simple(tmp_path, tf=True)
    calib = tmp_path / "calib.yaml"
    calib.write_text(
        "parent: base_link\nchild: livox_frame\ntranslation: [1, 2, 3]\nrpy_deg: [0, 0, 90]\n"
    )
    with DriveReader([path], calib=calib) as reader:
        ext = reader.extrinsic()
    np.testing.assert_allclose(ext.translation_m, [1, 2, 3])
    np.testing.assert_allclose(ext.apply(np.array([[1.0, 0, 0]])), [[1, 3, 3]], atol=1e-12)


def test_missing_path(tmp_path: Path) -> None:
    with pytest.raises(BagError, match=r"nothere\.bag: no such file or folder"):
        DriveReader([tmp_path / "nothere.bag"])


def test_no_path() -> None:
    with pytest.raises(BagError, match="no bag given"):
        DriveReader([])


def test_not_a_bag(tmp_path: Path) -> None:
    junk = tmp_path / "junk.bag"
    junk.write_text("hello")
    with pytest.raises(BagError, match=r"junk\.bag: not a readable bag"):
        DriveReader([junk])
    text = tmp_path / "notes.txt"
    text.write_text("hello")
    with pytest.raises(BagError, match=r"notes\.txt: not a bag"):
        DriveReader([text])
    with pytest.raises(BagError, match=r"without metadata\.yaml"):
        DriveReader([tmp_path])


def test_mixed_and_twice_given_bags(tmp_path: Path) -> None:
    a = _simple(tmp_path)
    b = tmp_path / "x.bag"
    b.write_text("")
    with pytest.raises(BagError, match="cannot mix ROS 1"):
        DriveReader([a, b])
    with pytest.raises(BagError, match="a bag is given twice"):
        DriveReader([a, a])


@pytest.mark.parametrize("storage", ["sqlite3", "mcap", "ros1"])
def test_truncated_bag(tmp_path: Path, storage: str) -> None:
    path = tmp_path / ("cut.bag" if storage == "ros1" else "cut")
    with BagWriter(path, storage=storage) as w:  # type: ignore[arg-type]
        for k in range(20):
            t_ns = T0_NS + k * 10**8
            w.write_lidar(
                LidarFrame(
                    t_ns,
                    np.ones((500, 3), np.float32),
                    np.ones(500, np.float32),
                    np.full(500, t_ns),
                    "l",
                    False,
                )
            )
            w.write_fix(t_ns, 48.0, 9.0, 0.0, 0.1)
    data = (
        path
        if storage == "ros1"
        else next(p for p in path.iterdir() if p.suffix in (".db3", ".mcap"))
    )
    os.truncate(data, data.stat().st_size // 2)
    with (
        pytest.raises(BagError, match=rf"{path.name}: (not a readable bag|cannot read)"),
        DriveReader([path]) as reader,
    ):
        list(reader.iter_lidar_frames())


def test_a_bug_in_our_code_is_not_reported_as_an_unreadable_bag(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Issue 19 item 7: only format errors become "not a readable bag"; ours stay bugs."""
    path = _without_definitions(tmp_path / "drive")

    def broken(*, ros1: bool) -> Any:
        raise KeyError("a bug of ours")

    monkeypatch.setattr("lidar2xodr.io.bag.typestore.make_typestore", broken)
    with pytest.raises(DefaultTypesError) as raised:
        DriveReader([path], require_lidar=False)
    assert isinstance(raised.value.__cause__, KeyError)


def _without_definitions(path: Path) -> Path:
    """A ROS 2 sqlite3 bag of three fixes without message definitions, as bags older than
    Iron are."""
    import sqlite3

    with BagWriter(path) as w:
        for k in range(3):
            w.write_fix(T0_NS + k * 10**8, 48.0, 9.0 + k * 1e-5, 0.0, 0.1)
    with sqlite3.connect(next(path.glob("*.db3"))) as db:
        db.execute("DELETE FROM message_definitions")
    return path


def test_a_bag_without_definitions_is_read_with_the_bundled_ones(tmp_path: Path) -> None:
    path = _without_definitions(tmp_path / "drive")
    with DriveReader([path], require_lidar=False) as reader:
        trajectory = reader.read_trajectory()
    np.testing.assert_allclose(trajectory.lon_deg, [9.0, 9.00001, 9.00002])


def test_a_bag_with_its_definitions_is_read_without_the_default_store(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Issue 18: the default store (0.14 s to build) only for a bag without definitions."""
    path = tmp_path / "drive"
    with BagWriter(path) as w:
        w.write_fix(T0_NS, 48.0, 9.0, 0.0, 0.1)

    def unused(*, ros1: bool) -> Any:
        raise AssertionError("the default store was built")

    monkeypatch.setattr("lidar2xodr.io.bag.typestore.make_typestore", unused)
    with DriveReader([path], require_lidar=False) as reader:
        assert len(reader.read_trajectory()) == 1
