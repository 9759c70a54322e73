"""Column-wise decoding of NavSatFix and Imu (issue 18 item 1): the same numbers as rosbags'
message-by-message deserialisation, in ROS 1 and CDR of both byte orders, for every
alignment of the fields after the frame id; blocks it cannot read in one layout are refused
(and the reader deserialises them instead)."""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from lidar2xodr.io.bag import DriveReader
from lidar2xodr.io.bag.ins import FixColumns, ImuColumns, same_columns
from lidar2xodr.io.bag.packed import IMU_FIELDS, NAVSATFIX_FIELDS, header_block
from lidar2xodr.io.bag.typestore import IMU, NAVSATFIX, make_typestore
from lidar2xodr.io.bag_writer import BagWriter
from lidar2xodr.model import LidarFrame

T0_NS = 1_700_000_000_000_000_000
FORMATS = ["ros1", "cdr_le", "cdr_be"]


def _store(fmt: str) -> Any:
    return make_typestore(ros1=fmt == "ros1")


def _header(store: Any, k: int, frame_id: str) -> Any:
    stamp = store.types["builtin_interfaces/msg/Time"](sec=1_700_000_000 + k, nanosec=7 * k)
    header = store.types["std_msgs/msg/Header"]
    if "seq" in header.__dataclass_fields__:  # ROS 1
        return header(seq=k, stamp=stamp, frame_id=frame_id)
    return header(stamp=stamp, frame_id=frame_id)


def _fix(store: Any, k: int, frame_id: str) -> Any:
    status = store.types["sensor_msgs/msg/NavSatStatus"](status=k % 3 - 1, service=k % 5)
    return store.types[NAVSATFIX](
        header=_header(store, k, frame_id),
        status=status,
        latitude=48.0 + k * 1e-7,
        longitude=9.0 - k * 3e-7,
        altitude=300.0 + k / 7,
        position_covariance=np.arange(9, dtype=np.float64) * (k + 1) * 1e-4,
        position_covariance_type=k % 4,
    )


def _imu(store: Any, k: int, frame_id: str) -> Any:
    vector = store.types["geometry_msgs/msg/Vector3"]
    cov = np.full(9, -1.0 if k % 7 == 0 else 0.01 * k)
    return store.types[IMU](
        header=_header(store, k, frame_id),
        orientation=store.types["geometry_msgs/msg/Quaternion"](x=0.1 * k, y=0.0, z=0.5, w=0.8),
        orientation_covariance=cov,
        angular_velocity=vector(x=0.0, y=0.1, z=k * 1e-3),
        angular_velocity_covariance=np.zeros(9),
        linear_acceleration=vector(x=k * 0.01, y=-0.2, z=9.81),
        linear_acceleration_covariance=np.zeros(9),
    )


def _serialise(store: Any, fmt: str, msg: Any, msgtype: str) -> bytes:
    if fmt == "ros1":
        return bytes(store.serialize_ros1(msg, msgtype))
    return bytes(store.serialize_cdr(msg, msgtype, little_endian=fmt == "cdr_le"))


def _deserialise(store: Any, fmt: str, raw: bytes, msgtype: str) -> Any:
    if fmt == "ros1":
        return store.deserialize_ros1(raw, msgtype)
    return store.deserialize_cdr(raw, msgtype)


KINDS = {
    "fix": (NAVSATFIX, NAVSATFIX_FIELDS, _fix, FixColumns),
    "imu": (IMU, IMU_FIELDS, _imu, ImuColumns),
}


@pytest.mark.parametrize("fmt", FORMATS)
@pytest.mark.parametrize("frame_id", ["", "g", "gn", "gnss", "gnss_ant", "gnss_antenna1"])
@pytest.mark.parametrize("which", list(KINDS))
def test_a_block_decodes_as_rosbags_deserialises_it(fmt: str, frame_id: str, which: str) -> None:
    """Frame ids of 0 to 13 characters move the fields through every CDR alignment."""
    msgtype, fields, make, kind = KINDS[which]
    store = _store(fmt)
    raws = [_serialise(store, fmt, make(store, k, frame_id), msgtype) for k in range(11)]
    block = header_block(raws, fields, ros1=fmt == "ros1")
    assert block is not None
    bag_ns = np.arange(11, dtype=np.int64)
    messages = [(msgtype, k, _deserialise(store, fmt, r, msgtype)) for k, r in enumerate(raws)]
    assert same_columns(kind.of_block(block, bag_ns), kind.of(messages))
    assert block.frame_id == frame_id


@pytest.mark.parametrize("fmt", FORMATS)
def test_blocks_of_more_than_one_layout_are_refused(fmt: str) -> None:
    """Another frame id (of the same length, or not), another byte order, a cut message or
    a CDR encapsulation with other alignment rules: not one layout."""
    store = _store(fmt)
    ros1 = fmt == "ros1"
    raws = [_serialise(store, fmt, _fix(store, k, "gnss"), NAVSATFIX) for k in range(4)]
    assert header_block(raws, NAVSATFIX_FIELDS, ros1=ros1) is not None
    for other in ("gnsz", "gnss2"):
        odd = _serialise(store, fmt, _fix(store, 9, other), NAVSATFIX)
        assert header_block([*raws, odd], NAVSATFIX_FIELDS, ros1=ros1) is None
    assert header_block([r[:-9] for r in raws], NAVSATFIX_FIELDS, ros1=ros1) is None
    assert header_block([], NAVSATFIX_FIELDS, ros1=ros1) is None
    if not ros1:
        other_order = "cdr_be" if fmt == "cdr_le" else "cdr_le"
        flipped = _serialise(store, other_order, _fix(store, 9, "gnss"), NAVSATFIX)
        assert header_block([*raws, flipped], NAVSATFIX_FIELDS, ros1=False) is None
        xcdr2 = [b"\x00\x07" + r[2:] for r in raws]
        assert header_block(xcdr2, NAVSATFIX_FIELDS, ros1=False) is None


def _bag(path: Path, frames: list[str]) -> Path:
    """A 4 s drive, fixes at 10 Hz and IMU at 100 Hz; the k-th fix names ``frames[k % n]``."""
    storage = "ros1" if path.suffix == ".bag" else "sqlite3"
    path.parent.mkdir(parents=True)
    with BagWriter(path, storage=storage) as w:
        for k in range(401):
            t_ns = T0_NS + k * 10_000_000
            w.write_imu(t_ns, np.array([0.0, 0.0, np.sin(k / 800), np.cos(k / 800)]))
            if k % 10 == 0:
                frame = frames[(k // 10) % len(frames)]
                w.write_fix(t_ns, 48.0, 9.0 + k * 1e-6, 300.0, 0.02, frame_id=frame)
            if k % 10 == 5:
                xyz = np.ones((5, 3), np.float32)
                times = np.full(5, t_ns, np.int64)
                frame = LidarFrame(t_ns, xyz, np.ones(5, np.float32), times, "base_link", True)
                w.write_lidar(frame)
    return path


@pytest.mark.parametrize("name", ["drive.bag", "drive"])
def test_the_reader_deserialises_the_blocks_it_cannot_decode(
    tmp_path: Path, name: str, monkeypatch: pytest.MonkeyPatch, caplog: pytest.LogCaptureFixture
) -> None:
    """Fixes that alternate between two frame ids read as rosbags reads them; so do blocks
    whose decoded first message disagrees with rosbags (here: a layout that is wrong)."""
    from lidar2xodr.io.bag import ins

    mixed = _bag(tmp_path / "a" / name, ["base_link", "gnss"])
    with DriveReader([mixed]) as r:
        fast = r.read_trajectory()
        fix = r.selection.fix
        assert fix is not None
        slow = FixColumns.of(r._messages(fix))
    time_ns, lat, lon, _, _, frame, _ = ins.valid_fixes(slow, where="test")
    np.testing.assert_array_equal(fast.time_ns, time_ns)
    np.testing.assert_array_equal(fast.lat_deg, lat)  # a misread layout moves the fields
    np.testing.assert_array_equal(fast.lon_deg, lon)
    assert fast.frame_id == frame == "base_link"  # the last of the 41 fixes names it

    plain = _bag(tmp_path / "b" / name, ["base_link"])
    with DriveReader([plain]) as r:
        right = r.read_trajectory()
    status, service, lat, lon, *rest = NAVSATFIX_FIELDS
    wrong = (status, service, lon, lat, *rest)  # latitude and longitude swapped
    monkeypatch.setitem(ins._PACKED, FixColumns, (NAVSATFIX, wrong))
    with caplog.at_level(logging.DEBUG, logger="lidar2xodr"), DriveReader([plain]) as r:
        again = r.read_trajectory()
    assert "decoded message by message" in caplog.text
    np.testing.assert_array_equal(again.lat_deg, right.lat_deg)
    np.testing.assert_array_equal(again.lon_deg, right.lon_deg)
