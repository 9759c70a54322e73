"""BagWriter round trips through DriveReader and through plain rosbags (STYLE.md 10)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from rosbags.highlevel import AnyReader

from lidar2xodr.errors import BagError
from lidar2xodr.io.bag import DriveReader
from lidar2xodr.io.bag_writer import LIVOX_POINT_STEP, BagWriter
from lidar2xodr.model import DetectedObject, LidarFrame, Transform

T0_NS = 1_700_000_000_000_000_000  # a multiple of 256: exact in float64


def _frame(stamp_ns: int, n: int = 50, seed: int = 0) -> LidarFrame:
    rng = np.random.default_rng(seed)
    xyz = rng.uniform(-30, 30, (n, 3)).astype(np.float32)
    intensity = rng.integers(0, 255, n).astype(np.float32)
    time_ns = stamp_ns + np.sort(rng.integers(0, 100_000_000, n)) // 256 * 256
    return LidarFrame(stamp_ns, xyz, intensity, time_ns.astype(np.int64), "livox_frame", True)


def _write_drive(
    path: Path, storage: str, lidar_format: str, big_endian: bool = False
) -> list[LidarFrame]:
    frames = [_frame(T0_NS + k * 100_000_000, seed=k) for k in range(3)]
    with BagWriter(path, storage=storage, lidar_format=lidar_format, big_endian=big_endian) as w:  # type: ignore[arg-type]
        w.write_tf_static(
            [
                Transform(
                    "base_link", "livox_frame", np.array([1.5, 0.0, 1.9]), np.array([0, 0, 0, 1.0])
                )
            ],
            T0_NS,
        )
        for k, frame in enumerate(frames):
            t_ns = frame.stamp_ns
            w.write_fix(t_ns, 48.0 + k * 1e-5, 9.0, 300.0 + k, 0.05)
            w.write_imu(t_ns, np.array([0.0, 0.0, np.sin(0.1 * k), np.cos(0.1 * k)]))
            w.write_lidar(frame)
            w.write_objects(
                t_ns,
                [
                    DetectedObject(
                        t_ns,
                        f"id{k}",
                        np.array([10.0, 2.0, 0.5]),
                        0.25,
                        np.array([4.5, 1.8, 1.5]),
                        np.full(3, np.nan),
                        "truck",
                    )
                ],
            )
            w.write_odometry(t_ns, np.array([k, 0.0, 0.0]), np.array([0, 0, 0, 1.0]))
    return frames


def _bag_path(tmp_path: Path, storage: str) -> Path:
    return tmp_path / ("drive.bag" if storage == "ros1" else "drive")


@pytest.mark.parametrize("storage", ["sqlite3", "mcap", "ros1"])
@pytest.mark.parametrize(
    ("lidar_format", "big_endian"),
    [
        ("livox_pointcloud2", False),
        ("generic_pointcloud2", False),
        ("generic_pointcloud2", True),
        ("custom_msg", False),
    ],
)
def test_round_trip(tmp_path: Path, storage: str, lidar_format: str, big_endian: bool) -> None:
    path = _bag_path(tmp_path, storage)
    frames = _write_drive(path, storage, lidar_format, big_endian)
    with DriveReader([path]) as reader:
        got = list(reader.iter_lidar_frames())
        assert len(got) == len(frames)
        for a, b in zip(frames, got, strict=True):
            assert b.stamp_ns == a.stamp_ns
            assert b.frame_id == "livox_frame"
            np.testing.assert_array_equal(b.xyz_sensor_m, a.xyz_sensor_m)
            np.testing.assert_array_equal(b.intensity, a.intensity)
            np.testing.assert_array_equal(b.time_ns, a.time_ns)
            assert b.has_point_time
        traj = reader.read_trajectory()
        np.testing.assert_array_equal(traj.time_ns, [f.stamp_ns for f in frames])
        np.testing.assert_array_equal(traj.lat_deg, 48.0 + np.arange(3) * 1e-5)
        np.testing.assert_allclose(traj.position_sigma_m, 0.05)
        np.testing.assert_allclose(
            traj.orientation_xyzw[2], [0, 0, np.sin(0.2), np.cos(0.2)], atol=1e-12
        )
        ext = reader.extrinsic()
        np.testing.assert_allclose(ext.translation_m, [1.5, 0.0, 1.9])
        objects = list(reader.iter_objects())
        assert [o[1][0].track_id for o in objects] == ["id0", "id1", "id2"]
        assert objects[0][1][0].class_name == "truck"
        assert objects[0][1][0].yaw_rad == pytest.approx(0.25)
        np.testing.assert_allclose(objects[0][1][0].size_m, [4.5, 1.8, 1.5])


def test_livox_layout_is_driver2s(tmp_path: Path) -> None:
    """Checked with plain rosbags, not with our reader."""
    path = tmp_path / "drive"
    _write_drive(path, "sqlite3", "livox_pointcloud2")
    with AnyReader([path]) as reader:
        conn = next(c for c in reader.connections if c.topic == "/livox/lidar")
        _, _, raw = next(reader.messages(connections=[conn]))
        msg = reader.deserialize(raw, conn.msgtype)
    layout = [(f.name, f.offset, f.datatype) for f in msg.fields]  # type: ignore[attr-defined]
    assert layout == [
        ("x", 0, 7),
        ("y", 4, 7),
        ("z", 8, 7),
        ("intensity", 12, 7),
        ("tag", 16, 2),
        ("line", 17, 2),
        ("timestamp", 18, 8),
    ]
    assert msg.point_step == LIVOX_POINT_STEP == 26  # type: ignore[attr-defined]
    assert msg.height == 1 and msg.is_dense and not msg.is_bigendian  # type: ignore[attr-defined]


def test_tf_static_is_transient_local(tmp_path: Path) -> None:
    path = tmp_path / "drive"
    _write_drive(path, "mcap", "livox_pointcloud2")
    with AnyReader([path]) as reader:
        conn = next(c for c in reader.connections if c.topic == "/tf_static")
        qos = conn.ext.offered_qos_profiles  # type: ignore[union-attr]
    assert [q.durability.name for q in qos] == ["TRANSIENT_LOCAL"]


def test_custom_msg_definition_stored_in_bag(tmp_path: Path) -> None:
    path = tmp_path / "drive.bag"
    _write_drive(path, "ros1", "custom_msg")
    with AnyReader([path]) as reader:  # no default typestore: definitions come from the bag
        conn = next(c for c in reader.connections if c.topic == "/livox/lidar")
        assert conn.msgtype == "livox_ros_driver2/msg/CustomMsg"
        assert "offset_time" in conn.msgdef.data


def test_existing_path_refused(tmp_path: Path) -> None:
    path = tmp_path / "drive"
    path.mkdir()
    with pytest.raises(BagError, match=r"drive: exists already"), BagWriter(path):
        pass


def test_big_endian_needs_generic(tmp_path: Path) -> None:
    with pytest.raises(BagError, match="big_endian is only supported"):
        BagWriter(tmp_path / "x", big_endian=True)


def test_unknown_storage(tmp_path: Path) -> None:
    with pytest.raises(BagError, match="unknown bag storage 'zip'"):
        BagWriter(tmp_path / "x", storage="zip")  # type: ignore[arg-type]


def test_unknown_lidar_format(tmp_path: Path) -> None:
    with pytest.raises(BagError, match="unknown LiDAR format 'pcd'"):
        BagWriter(tmp_path / "x", lidar_format="pcd")  # type: ignore[arg-type]


def test_relative_time_out_of_range(tmp_path: Path) -> None:
    frame = _frame(T0_NS)
    bad = LidarFrame(T0_NS, frame.xyz_sensor_m, frame.intensity, frame.time_ns - 10**9, "l", True)
    with (
        BagWriter(tmp_path / "x", lidar_format="generic_pointcloud2") as w,
        pytest.raises(BagError, match="do not fit u32 ns"),
    ):
        w.write_lidar(bad)


def test_write_outside_with(tmp_path: Path) -> None:
    writer = BagWriter(tmp_path / "x")
    with pytest.raises(BagError, match="outside its 'with' block"):
        writer.write_fix(T0_NS, 48.0, 9.0, 0.0, 0.1)
