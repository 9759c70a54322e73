"""INS/GNSS topic choice (issue 15 item 2): orientation only from Imu topics that carry it,
chosen by validity then rate, and explained by ``inspect``."""

from __future__ import annotations

import json
import logging
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from lidar2xodr.cli import main
from lidar2xodr.errors import BagError
from lidar2xodr.io.bag import DriveReader
from lidar2xodr.io.bag_writer import BagWriter
from lidar2xodr.model import LidarFrame, Transform
from lidar2xodr.pipeline.inputs import BagOptions, read_poses

T0_NS = 1_700_000_000_000_000_000
NO_ORIENTATION = "no orientation (orientation_covariance[0] = -1)"
TOPICS = {"lidar": None, "fix": None, "imu": None, "odom": None}


def _yaw_quat(yaw: float) -> np.ndarray:
    return np.array([0.0, 0.0, np.sin(yaw / 2), np.cos(yaw / 2)])


def _drive(
    path: Path,
    *,
    ins_hz: float | None = 50.0,
    livox_imu: bool = True,
    extra: tuple[str, float, str] | None = None,
    outage_s: tuple[float, float] | None = None,
) -> Path:
    """2 s drive east; INS on /imu/data (yaw 0.3 rad) at ``ins_hz``, the Livox built-in IMU
    on /livox/imu at 200 Hz without orientation; ``extra`` = (topic, Hz, "valid"/"zero");
    no fix inside ``outage_s`` (start, end after the first message)."""
    storage = "ros1" if path.suffix == ".bag" else "sqlite3"
    with BagWriter(path, storage=storage) as w:
        w.write_tf_static(
            [Transform("base_link", "livox_frame", np.zeros(3), np.array([0, 0, 0, 1.0]))], T0_NS
        )
        for k in range(401):  # 5 ms steps
            t_ns = T0_NS + k * 5_000_000
            if livox_imu:
                w.write_imu(t_ns, None, frame_id="livox_frame", topic="/livox/imu")
            if ins_hz is not None and k % round(200 / ins_hz) == 0:
                w.write_imu(t_ns, _yaw_quat(0.3))
            if extra is not None and k % round(200 / extra[1]) == 0:
                q = _yaw_quat(-0.5) if extra[2] == "valid" else np.zeros(4)
                w.write_imu(t_ns, q, topic=extra[0])
            in_outage = outage_s is not None and outage_s[0] <= k * 0.005 < outage_s[1]
            if k % 20 == 0 and not in_outage:
                w.write_fix(t_ns, 48.0, 9.0 + k * 1e-6, 300.0, 0.02)
                xyz = np.ones((5, 3), np.float32)
                times = np.full(5, t_ns, np.int64)
                w.write_lidar(
                    LidarFrame(t_ns, xyz, np.ones(5, np.float32), times, "livox_frame", True)
                )
    return path


def test_the_livox_built_in_imu_is_not_the_ins(tmp_path: Path) -> None:
    """The bug of issue 15: /livox/imu has 4x the messages of /imu/data but no orientation."""
    bag = _drive(tmp_path / "drive.bag")
    with DriveReader([bag]) as reader:
        assert reader.selection.imu == "/imu/data"
        choice = reader.choices["imu"]
        assert choice.reason == "valid, highest rate (50.0 Hz)"
        assert choice.rejected == (("/livox/imu", NO_ORIENTATION),)
        trajectory = reader.read_trajectory()
    assert trajectory.source == "navsatfix+imu"
    np.testing.assert_allclose(trajectory.orientation_xyzw, [_yaw_quat(0.3)] * 21, atol=1e-12)


def test_the_imu_samples_inside_an_outage_are_kept_at_their_own_times(tmp_path: Path) -> None:
    """Issue 17: no fix from 0.5 s to 1.5 s (the last before at 0.4 s, the first after at
    1.5 s): the INS's 50 Hz samples strictly between them reach the trajectory."""
    bag = _drive(tmp_path / "drive.bag", outage_s=(0.5, 1.5))
    with DriveReader([bag]) as reader:
        assert reader.read_trajectory().outage_imu is None
        trajectory = reader.read_trajectory(outage_gap_s=0.5)
        assert reader.read_trajectory(outage_gap_s=1.5).outage_imu is None
    imu = trajectory.outage_imu
    assert imu is not None and len(trajectory) == 11
    expected_ns = T0_NS + np.arange(84, 300, 4, dtype=np.int64) * 5_000_000
    assert np.array_equal(imu.time_ns, expected_ns)
    np.testing.assert_allclose(imu.orientation_xyzw, [_yaw_quat(0.3)] * 54, atol=1e-12)
    assert imu.acceleration_mps2.shape == (54, 3)
    options = BagOptions(outage_gap_s=0.5)
    poses = read_poses(
        [_drive(tmp_path / "drive2", outage_s=(0.5, 1.5))], TOPICS, None, options=options
    )
    assert poses.trajectory.outage_imu is not None and len(poses.trajectory.outage_imu) == 54


def test_build_reads_the_ins_orientation(tmp_path: Path) -> None:
    """``build`` reads poses through pipeline.inputs.read_poses: no more 'no valid orientation'."""
    poses = read_poses([_drive(tmp_path / "drive")], TOPICS, None)
    assert poses.trajectory.source == "navsatfix+imu"
    np.testing.assert_allclose(poses.trajectory.orientation_xyzw[0], _yaw_quat(0.3), atol=1e-12)


def test_valid_imus_by_rate_and_invalid_ones_named(tmp_path: Path) -> None:
    bag = _drive(tmp_path / "drive", ins_hz=20.0, extra=("/imu/fast", 100.0, "valid"))
    with DriveReader([bag]) as reader:
        choice = reader.choices["imu"]
        assert choice.topic == "/imu/fast"
        assert choice.rejected == (
            ("/livox/imu", NO_ORIENTATION),
            ("/imu/data", "lower rate (20.0 Hz)"),
        )
        np.testing.assert_allclose(
            reader.read_trajectory().orientation_xyzw[3], _yaw_quat(-0.5), atol=1e-12
        )
    bag = _drive(tmp_path / "zero", extra=("/imu/zero", 100.0, "zero"))
    with DriveReader([bag]) as reader:
        assert reader.selection.imu == "/imu/data"
        assert ("/imu/zero", "no orientation (zero or non-finite quaternion)") in (
            reader.choices["imu"].rejected
        )


def test_no_imu_with_orientation_falls_back_to_the_track(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    bag = _drive(tmp_path / "drive", ins_hz=None)
    with caplog.at_level(logging.WARNING), DriveReader([bag]) as reader:
        assert reader.selection.imu is None
        assert reader.pose_source() == "navsatfix"
        yaw = reader.read_trajectory().orientation_xyzw
    np.testing.assert_allclose(yaw, [[0, 0, 0, 1.0]] * 21, atol=1e-9)  # east: yaw 0
    assert f"{bag}: no IMU topic with orientation (/livox/imu: {NO_ORIENTATION})" in caplog.text


def test_an_imu_topic_given_without_orientation_is_an_error(tmp_path: Path) -> None:
    bag = _drive(tmp_path / "drive")
    with DriveReader([bag], imu_topic="/livox/imu") as reader:
        assert reader.choices["imu"].reason == "given on the command line"
        with pytest.raises(BagError, match=r"drive: IMU topic /livox/imu has no valid orientation"):
            reader.read_trajectory()


def test_inspect_says_which_topic_and_why(tmp_path: Path) -> None:
    bag = _drive(tmp_path / "drive", extra=("/imu/slow", 10.0, "valid"))
    result = CliRunner().invoke(main, ["inspect", "--json", str(bag)])
    assert result.exit_code == 0, result.output
    choices = json.loads(result.stdout)["choices"]
    assert choices["imu"] == {
        "topic": "/imu/data",
        "reason": "valid, highest rate (50.0 Hz)",
        "rejected": [
            {"topic": "/livox/imu", "reason": NO_ORIENTATION},
            {"topic": "/imu/slow", "reason": "lower rate (10.0 Hz)"},
        ],
    }
    assert choices["lidar"]["topic"] == "/livox/lidar"
    assert choices["fix"]["reason"] == "most messages (21)"
    result = CliRunner().invoke(main, ["inspect", str(bag)])
    assert result.exit_code == 0, result.output
    line = next(x for x in result.stdout.splitlines() if x.startswith("imu topic"))
    assert line.split(None, 2)[2] == (
        f"/imu/data (valid, highest rate (50.0 Hz)); rejected /livox/imu ({NO_ORIENTATION}), "
        "/imu/slow (lower rate (10.0 Hz))"
    )


def _fix_message(stamp_ns: int, lat: float, status: int) -> object:
    from types import SimpleNamespace as Ns

    stamp = Ns(sec=stamp_ns // 1_000_000_000, nanosec=stamp_ns % 1_000_000_000)
    return Ns(
        header=Ns(stamp=stamp, frame_id="gnss"),
        status=Ns(status=status),
        latitude=lat,
        longitude=9.0,
        altitude=300.0,
        position_covariance=[0.0004] * 9,
        position_covariance_type=2,
    )


def test_fixes_over_several_blocks_come_out_sorted_and_whole() -> None:
    """The rows are gathered in blocks (issue 18: a drive's rows as Python objects made the
    peak of reading grow with the drive); across blocks nothing is lost or reordered wrong."""
    from lidar2xodr.io.bag.ins import _BLOCK_ROWS, FixColumns, Rows, valid_fixes

    rng = np.random.default_rng(0)
    n = 2 * _BLOCK_ROWS + 17
    stamps = T0_NS + rng.permutation(n).astype(np.int64) * 10_000_000
    lats = 48.0 + rng.uniform(0, 1e-3, n)
    status = rng.choice([-1, 0, 2], n)
    messages = [
        ("m", 0, _fix_message(int(t), float(la), int(s)))
        for t, la, s in zip(stamps, lats, status, strict=True)
    ]
    fixes = valid_fixes(FixColumns.of(messages), where="test")
    time_ns, lat, _, _, sigma, frame, got_status = fixes
    valid = status >= 0
    order = np.argsort(stamps[valid], kind="stable")
    np.testing.assert_array_equal(time_ns, stamps[valid][order])
    np.testing.assert_array_equal(lat, lats[valid][order])
    np.testing.assert_array_equal(got_status, status[valid][order])
    np.testing.assert_allclose(sigma, 0.02)
    assert frame == "gnss"
    rows = Rows(np.float64, 2)
    for k in range(n):
        rows.append((k, -k))
    assert len(rows) == n
    np.testing.assert_array_equal(rows.array(), np.column_stack([np.arange(n), -np.arange(n)]))
    assert Rows(np.int64).array().shape == (0,)
