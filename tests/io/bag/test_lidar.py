"""LiDAR decoding of every Livox driver's messages (issue 15 item 1): CustomMsg of
livox_ros_driver, livox_ros_driver2, livox_interfaces and any type with its fields, read
from the message bytes; Livox tag noise; PointCloud2 without per-point time."""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
import pytest
from rosbags.highlevel import AnyReader
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Writer2
from rosbags.typesys import get_types_from_msg

from lidar2xodr.config import SegmentationConfig
from lidar2xodr.errors import BagError
from lidar2xodr.io.bag import DriveReader, decode_custom_msg
from lidar2xodr.io.bag.lidar import is_custom_msg, noise_mask
from lidar2xodr.io.bag.typestore import bundled_msg_text, make_typestore
from lidar2xodr.io.bag_writer import BagWriter
from lidar2xodr.model import LidarFrame, Transform

T0_NS = 1_700_000_000_000_000_000
PERIOD_NS = 100_000_000
#: tags: normal, spatial high / moderate / low, intensity high / moderate / reserved, return 1
TAGS = np.array([0, 1, 2, 3, 4, 8, 12, 16], dtype=np.uint8)


def _frame(stamp_ns: int, n: int, seed: int) -> LidarFrame:
    rng = np.random.default_rng(seed)
    xyz = rng.uniform(-30, 30, (n, 3)).astype(np.float32)
    intensity = rng.integers(0, 255, n).astype(np.float32)
    time_ns = stamp_ns + np.sort(rng.integers(0, PERIOD_NS, n)) // 256 * 256
    return LidarFrame(stamp_ns, xyz, intensity, time_ns.astype(np.int64), "livox_frame", True)


def _write(
    path: Path,
    storage: str,
    *,
    lidar_format: str = "custom_msg",
    package: str = "livox_ros_driver2",
    n: int = 40,
    tags: np.ndarray | None = None,
) -> list[LidarFrame]:
    frames = [_frame(T0_NS + k * PERIOD_NS, n + k, seed=k) for k in range(3)]
    with BagWriter(
        path,
        storage=storage,  # type: ignore[arg-type]
        lidar_format=lidar_format,  # type: ignore[arg-type]
        custom_package=package,  # type: ignore[arg-type]
    ) as w:
        w.write_tf_static(
            [
                Transform(
                    "base_link", "livox_frame", np.array([1.5, 0, 1.9]), np.array([0, 0, 0, 1.0])
                )
            ],
            T0_NS,
        )
        for k, frame in enumerate(frames):
            w.write_fix(frame.stamp_ns, 48.0 + k * 1e-5, 9.0, 300.0, 0.05)
            w.write_lidar(frame, None if tags is None else np.resize(tags, len(frame)))
    return frames


def _path(tmp_path: Path, storage: str) -> Path:
    return tmp_path / ("drive.bag" if storage == "ros1" else "drive")


@pytest.mark.parametrize(
    ("storage", "package"),
    [
        ("ros1", "livox_ros_driver"),
        ("ros1", "livox_ros_driver2"),
        ("sqlite3", "livox_ros_driver2"),
        ("mcap", "livox_interfaces"),
        ("sqlite3", "livox_interfaces"),
    ],
)
def test_custom_msg_of_every_driver(tmp_path: Path, storage: str, package: str) -> None:
    path = _path(tmp_path, storage)
    frames = _write(path, storage, package=package)
    with DriveReader([path]) as reader:
        assert reader.selection.lidar == "/livox/lidar"
        assert reader.lidar_frame_id() == "livox_frame"
        assert reader.lidar_fields()[:4] == ("offset_time", "x", "y", "z")
        got = list(reader.iter_lidar_frames())
    assert len(got) == len(frames)
    for a, b in zip(frames, got, strict=True):
        assert (b.stamp_ns, b.frame_id, b.has_point_time) == (a.stamp_ns, "livox_frame", True)
        np.testing.assert_array_equal(b.xyz_sensor_m, a.xyz_sensor_m)
        np.testing.assert_array_equal(b.intensity, a.intensity)
        np.testing.assert_array_equal(b.time_ns, a.time_ns)


def test_custom_msg_is_decoded_from_bytes_not_deserialised(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """No rosbags message objects (one Python object per point) for CustomMsg."""
    path = _path(tmp_path, "mcap")
    frames = _write(path, "mcap")

    def refuse(self: AnyReader, rawdata: bytes, typ: str) -> object:
        raise AssertionError(f"deserialised {typ}")

    monkeypatch.setattr(AnyReader, "deserialize", refuse)
    with DriveReader([path], require_pose=False) as reader:
        got = list(reader.iter_lidar_frames())
    assert sum(len(f) for f in got) == sum(len(f) for f in frames)


def _foreign_custom_bag(path: Path, msgtype: str, point_def: str) -> None:
    """A ROS 2 MCAP bag of a CustomMsg-like type of another package, definition in the bag."""
    store = make_typestore(ros1=False)
    pkg = msgtype.split("/", maxsplit=1)[0]
    msg_def = bundled_msg_text("livox_ros_driver2/msg/CustomMsg")
    store.register(get_types_from_msg(point_def, f"{pkg}/msg/CustomPoint"))
    store.register(get_types_from_msg(msg_def, msgtype))
    t = store.types
    point = t[f"{pkg}/msg/CustomPoint"]
    fields = [f for f, _ in store.fielddefs[f"{pkg}/msg/CustomPoint"][1]]
    values = {"offset_time": 500, "x": 1.0, "y": 2.0, "z": 3.0, "reflectivity": 9, "tag": 0}
    points = [point(**{f: values.get(f, k) for f in fields}) for k in range(4)]
    stamp = t["builtin_interfaces/msg/Time"](sec=T0_NS // 10**9, nanosec=0)
    msg = t[msgtype](
        header=t["std_msgs/msg/Header"](stamp=stamp, frame_id="livox_frame"),
        timebase=T0_NS,
        point_num=4,
        lidar_id=0,
        rsvd=np.zeros(3, np.uint8),
        points=points,
    )
    with Writer2(path, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        conn = w.add_connection("/lidar_front", msgtype, typestore=store)
        w.write(conn, T0_NS, store.serialize_cdr(msg, msgtype))


def test_any_type_with_the_custom_msg_fields_is_lidar(tmp_path: Path) -> None:
    point_def = bundled_msg_text("livox_ros_driver2/msg/CustomPoint")
    _foreign_custom_bag(tmp_path / "bag", "my_rig/msg/LivoxScan", point_def)
    with DriveReader([tmp_path / "bag"], require_pose=False) as reader:
        assert reader.selection.lidar == "/lidar_front"
        (frame,) = reader.iter_lidar_frames()
    np.testing.assert_array_equal(frame.xyz_sensor_m, [[1, 2, 3]] * 4)
    np.testing.assert_array_equal(frame.time_ns, [T0_NS + 500] * 4)


def test_a_type_with_other_point_fields_is_not_lidar(tmp_path: Path) -> None:
    point_def = "uint32 offset_time\nfloat32 x\nfloat32 y\nfloat32 z\nfloat32 reflectivity\n"
    _foreign_custom_bag(tmp_path / "bag", "my_rig/msg/OtherScan", point_def)
    with pytest.raises(BagError, match=r"bag: no LiDAR topic .*/lidar_front \[my_rig/msg/Other"):
        DriveReader([tmp_path / "bag"], require_pose=False)


def test_custom_msg_definition_check() -> None:
    store = make_typestore(ros1=True)
    assert all(
        is_custom_msg(store.fielddefs, f"{p}/msg/CustomMsg")
        for p in ("livox_ros_driver", "livox_ros_driver2", "livox_interfaces")
    )
    assert not is_custom_msg(store.fielddefs, "sensor_msgs/msg/PointCloud2")
    assert not is_custom_msg(store.fielddefs, "not/msg/Known")


@pytest.mark.parametrize("ros1", [True, False])
def test_truncated_custom_msg(ros1: bool) -> None:
    store = make_typestore(ros1=ros1)
    t = store.types
    stamp = t["builtin_interfaces/msg/Time"](sec=1, nanosec=0)
    header = t["std_msgs/msg/Header"]
    point = t["livox_ros_driver2/msg/CustomPoint"](
        offset_time=0, x=1.0, y=2.0, z=3.0, reflectivity=1, tag=0, line=0
    )
    msg = t["livox_ros_driver2/msg/CustomMsg"](
        header=header(seq=0, stamp=stamp, frame_id="f")
        if ros1
        else header(stamp=stamp, frame_id="f"),
        timebase=0,
        point_num=3,
        lidar_id=0,
        rsvd=np.zeros(3, np.uint8),
        points=[point] * 3,
    )
    typ = "livox_ros_driver2/msg/CustomMsg"
    raw = store.serialize_ros1(msg, typ) if ros1 else store.serialize_cdr(msg, typ)
    assert len(decode_custom_msg(raw, ros1=ros1, where="b /l").points.xyz) == 3
    with pytest.raises(BagError, match=r"^b /l: truncated CustomMsg: 3 points need"):
        decode_custom_msg(raw[:-10], ros1=ros1, where="b /l")
    with pytest.raises(BagError, match=r"^b /l: truncated CustomMsg \(6 bytes\)"):
        decode_custom_msg(raw[:6], ros1=ros1, where="b /l")


# --------------------------------------------------------------------------- Livox noise tags
def test_noise_levels_follow_the_livox_tag_bits() -> None:
    dropped = {
        level: TAGS[noise_mask(TAGS, level)].tolist()  # type: ignore[arg-type]
        for level in ("off", "high", "moderate", "low")
    }
    assert dropped == {
        "off": [],
        "high": [1, 4],
        "moderate": [1, 2, 4, 8],
        "low": [1, 2, 3, 4, 8],  # intensity 11 is reserved, the return number no noise
    }
    assert SegmentationConfig().livox_noise == "moderate"


@pytest.mark.parametrize(
    ("storage", "lidar_format"),
    [("ros1", "custom_msg"), ("mcap", "custom_msg"), ("sqlite3", "livox_pointcloud2")],
)
def test_noise_points_dropped_while_reading(
    tmp_path: Path, storage: str, lidar_format: str
) -> None:
    path = _path(tmp_path, storage)
    frames = _write(path, storage, lidar_format=lidar_format, n=16, tags=TAGS)
    with DriveReader([path], lidar_noise="moderate") as reader:
        got = list(reader.iter_lidar_frames())
    with DriveReader([path]) as reader:
        kept_all = list(reader.iter_lidar_frames())
    for a, b, c in zip(frames, got, kept_all, strict=True):
        noisy = np.isin(np.resize(TAGS, len(a)), [1, 2, 4, 8])
        np.testing.assert_array_equal(b.xyz_sensor_m, a.xyz_sensor_m[~noisy])
        np.testing.assert_array_equal(b.time_ns, a.time_ns[~noisy])
        assert b.dropped_noise == np.count_nonzero(noisy) > 0
        assert len(c) == len(a) and c.dropped_noise == 0


# --------------------------------------------------------------------------- PointCloud2 w/o time
def test_pointcloud2_without_time_gets_times_from_point_order(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    """livox_ros_driver (v1) PointCloud2: times spread over the frame period, with a warning."""
    path = _path(tmp_path, "ros1")
    frames = _write(path, "ros1", lidar_format="livox_v1_pointcloud2", n=10)
    with caplog.at_level(logging.WARNING), DriveReader([path]) as reader:
        got = list(reader.iter_lidar_frames())
    warnings = [r.getMessage() for r in caplog.records if r.levelno == logging.WARNING]
    assert warnings == [
        f"{path} /livox/lidar: PointCloud2 without per-point time; point times estimated "
        "from the point order over the frame period (100.0 ms)"
    ]
    for a, b in zip(frames, got, strict=True):
        n = len(a)
        assert not b.has_point_time
        np.testing.assert_array_equal(b.xyz_sensor_m, a.xyz_sensor_m)
        np.testing.assert_array_equal(b.time_ns, a.stamp_ns + np.arange(n) * PERIOD_NS // n)


def test_non_finite_and_noise_points_are_counted_apart() -> None:
    """A non-finite point counts as non-finite whatever its tag; noise counts only finite
    points (the all-finite frame takes a shortcut that must give the same)."""
    from lidar2xodr.io.bag.lidar import _keep_valid

    xyz = np.arange(18, dtype=np.float32).reshape(6, 3)
    intensity = np.ones(6, np.float32)
    time_ns = np.arange(6, dtype=np.int64)
    tags = np.array([0, 1, 0, 1, 0, 0], np.uint8)  # 1: spatial noise, high confidence
    clean = _keep_valid(xyz, intensity, time_ns, tags, "high", has_point_time=True)
    assert (clean.dropped_nonfinite, clean.dropped_noise) == (0, 2)
    np.testing.assert_array_equal(clean.time_ns, [0, 2, 4, 5])
    xyz[1, 2], intensity[4] = np.nan, np.inf
    points = _keep_valid(xyz, intensity, time_ns, tags, "high", has_point_time=True)
    assert (points.dropped_nonfinite, points.dropped_noise) == (2, 1)
    np.testing.assert_array_equal(points.time_ns, [0, 2, 5])
    off = _keep_valid(xyz, intensity, time_ns, tags, "off", has_point_time=True)
    assert (off.dropped_nonfinite, off.dropped_noise) == (2, 0)
    np.testing.assert_array_equal(off.time_ns, [0, 2, 3, 5])
