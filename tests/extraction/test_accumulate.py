"""Step 1: per-point de-skew and the segment frame (paper III-C)."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from lidar2xodr.config import ExtractionConfig
from lidar2xodr.extraction.accumulate import accumulate, interpolate_poses
from lidar2xodr.model import PoseSeries, Transform

PARAMS = ExtractionConfig()
GRID = {"grid_ns": PARAMS.deskew_grid_ns, "grid_min_points": PARAMS.deskew_grid_min_points}


def _turning_poses() -> PoseSeries:
    """Constant speed and yaw rate: exact under linear position only along a straight."""
    t_s = np.arange(0.0, 2.0 + 1e-9, 0.01)
    yaw = 0.3 + 0.2 * t_s
    pos = np.stack([1000.0 + 30.0 * t_s, -200.0 + 0.0 * t_s, 50.0 + 0.1 * t_s], axis=1)
    quat = Rotation.from_euler("z", yaw[:, None]).as_quat()
    return PoseSeries((t_s * 1e9).astype(np.int64) + 10**18, pos, quat)


def test_slerp_is_exact_for_constant_yaw_rate() -> None:
    poses = _turning_poses()
    times = poses.time_ns[0] + np.array([5_000_000, 123_456_789, 1_999_000_000])
    _, quat = interpolate_poses(
        time_ns=times,
        pose_time_ns=poses.time_ns,
        position_m=poses.position_m,
        rotation_xyzw=poses.rotation_xyzw,
    )
    yaw = Rotation.from_quat(quat).as_euler("zyx")[:, 0]
    expected = 0.3 + 0.2 * (times - poses.time_ns[0]) / 1e9
    np.testing.assert_allclose(yaw, expected, atol=1e-9)


def test_a_fixed_map_point_stays_fixed_in_the_segment_frame() -> None:
    poses = _turning_poses()
    rng = np.random.default_rng(0)
    times = np.sort(rng.integers(poses.time_ns[0], poses.time_ns[-1], 500))
    extrinsic = Transform(
        "base_link", "livox", np.array([1.5, 0.1, 1.6]), Rotation.from_euler("y", 0.07).as_quat()
    )
    origin = Transform("map", "segment", poses.position_m[0], poses.rotation_xyzw[0])
    target_map = np.array([1030.0, -190.0, 49.0])
    t_s = (times - poses.time_ns[0]) / 1e9
    base_rot = Rotation.from_euler("z", (0.3 + 0.2 * t_s)[:, None])
    base_pos = np.stack([1000.0 + 30.0 * t_s, -200.0 + 0.0 * t_s, 50.0 + 0.1 * t_s], axis=1)
    sensor_rot = base_rot * Rotation.from_quat(extrinsic.rotation_xyzw)
    sensor_pos = base_pos + base_rot.apply(extrinsic.translation_m)
    xyz_sensor = sensor_rot.inv().apply(target_map - sensor_pos).astype(np.float32)
    out = accumulate(
        xyz_sensor_m=xyz_sensor,
        time_ns=times,
        poses=poses,
        extrinsic=extrinsic,
        origin=origin,
        **GRID,
    )
    expected = origin.inverse().apply(target_map[None, :])[0]
    np.testing.assert_allclose(out, np.broadcast_to(expected, out.shape), atol=2e-5)
    without_deskew = accumulate(
        xyz_sensor_m=xyz_sensor,
        time_ns=np.full_like(times, times[0]),
        poses=poses,
        extrinsic=extrinsic,
        origin=origin,
        **GRID,
    )
    assert np.abs(without_deskew - expected).max() > 1.0  # the de-skew matters


def test_fast_grid_path_equals_the_exact_slerp() -> None:
    """Above 10 000 points accumulate() slerps on a 1 ms grid; compare with per-point slerp."""
    from lidar2xodr.extraction.accumulate import poses_in_frame, rotate, rotate_points
    from lidar2xodr.model import quat_to_matrix

    poses = _turning_poses()
    rng = np.random.default_rng(5)
    n = 30_000
    times = np.sort(rng.integers(poses.time_ns[0], poses.time_ns[-1], n))
    xyz = rng.uniform(-40, 40, (n, 3)).astype(np.float32)
    extrinsic = Transform("base_link", "livox", np.array([1.5, 0.0, 1.6]), np.array([0, 0, 0, 1.0]))
    origin = Transform("map", "segment", poses.position_m[0], poses.rotation_xyzw[0])
    fast = accumulate(
        xyz_sensor_m=xyz, time_ns=times, poses=poses, extrinsic=extrinsic, origin=origin, **GRID
    )
    position, rotation = poses_in_frame(poses=poses, frame=origin.inverse())
    pos, quat = interpolate_poses(
        time_ns=times, pose_time_ns=poses.time_ns, position_m=position, rotation_xyzw=rotation
    )
    base = rotate_points(xyz.astype(np.float64), quat_to_matrix(extrinsic.rotation_xyzw))
    exact = rotate(quat, base + extrinsic.translation_m) + pos
    np.testing.assert_allclose(fast, exact, atol=1e-5)


def test_grid_path_is_exact_with_jittery_poses() -> None:
    """INS poses jitter: the grid has a node at every pose, so no blend cuts a corner."""
    from lidar2xodr.extraction.accumulate import poses_in_frame, rotate, rotate_points
    from lidar2xodr.model import quat_to_matrix

    smooth = _turning_poses()
    rng = np.random.default_rng(7)
    jitter_pos = smooth.position_m + rng.normal(0.0, 0.02, smooth.position_m.shape)
    jitter_rot = Rotation.from_rotvec(
        rng.normal(0.0, 0.001, (len(smooth), 3))
    ) * Rotation.from_quat(smooth.rotation_xyzw)
    stamps = smooth.time_ns + rng.integers(-300_000, 300_000, len(smooth))  # off the 1 ms grid
    poses = PoseSeries(stamps, jitter_pos, jitter_rot.as_quat())
    n = 30_000
    times = np.sort(rng.integers(poses.time_ns[0] - 10**7, poses.time_ns[-1] + 10**7, n))
    xyz = rng.uniform(-60, 60, (n, 3)).astype(np.float32)
    extrinsic = Transform(
        "base_link", "livox", np.array([1.5, 0.1, 1.6]), Rotation.from_euler("y", 0.07).as_quat()
    )
    origin = Transform("map", "segment", poses.position_m[0], poses.rotation_xyzw[0])
    fast = accumulate(
        xyz_sensor_m=xyz, time_ns=times, poses=poses, extrinsic=extrinsic, origin=origin, **GRID
    )
    position, rotation = poses_in_frame(poses=poses, frame=origin.inverse())
    pos, quat = interpolate_poses(
        time_ns=times, pose_time_ns=poses.time_ns, position_m=position, rotation_xyzw=rotation
    )
    base = rotate_points(xyz.astype(np.float64), quat_to_matrix(extrinsic.rotation_xyzw))
    exact = rotate(quat, base + extrinsic.translation_m) + pos
    np.testing.assert_allclose(fast, exact, atol=1e-5)  # a 1 ms grid alone: 1 cm off


def test_node_index_equals_searchsorted() -> None:
    from lidar2xodr.extraction.accumulate import _grid_transforms, _node_index

    rng = np.random.default_rng(8)
    extrinsic = Transform("base_link", "livox", np.zeros(3), np.array([0, 0, 0, 1.0]))
    for spacing_ns in (10_000_000, 2_500_000, 700_000):  # the last: several poses per cell
        count = 300
        stamps = 10**18 + np.cumsum(rng.integers(spacing_ns // 2, spacing_ns * 3 // 2, count))
        poses = _turning_poses()
        quat = np.resize(poses.rotation_xyzw, (count, 4))
        times = np.sort(rng.integers(stamps[0] - 10**6, stamps[-1] + 10**6, 20_000))
        times = np.concatenate([times, stamps, stamps + 1, stamps - 1])
        grid = _grid_transforms(
            times,
            pose_time_ns=stamps,
            position_m=np.zeros((count, 3)),
            rotation_xyzw=quat,
            extrinsic=extrinsic,
            grid_ns=PARAMS.deskew_grid_ns,
        )
        clipped = np.clip(times, grid.nodes_ns[0], grid.nodes_ns[-1])
        last = grid.span_ns.shape[0] - 1  # the end time belongs to the last interval
        expected = np.minimum(np.searchsorted(grid.nodes_ns, clipped, side="right") - 1, last)
        np.testing.assert_array_equal(np.minimum(_node_index(clipped, grid), last), expected)


def test_time_sorted_runs_equal_the_gather_for_any_order() -> None:
    """Sorted points take the node entries by runs, others by index: bit-identical points."""
    poses = _turning_poses()
    rng = np.random.default_rng(9)
    n = 30_000
    times = np.sort(rng.integers(poses.time_ns[0] - 10**7, poses.time_ns[-1] + 10**7, n))
    xyz = rng.uniform(-60, 60, (n, 3)).astype(np.float32)
    extrinsic = Transform("base_link", "livox", np.array([1.5, 0.1, 1.6]), np.array([0, 0, 0, 1.0]))
    origin = Transform("map", "segment", poses.position_m[0], poses.rotation_xyzw[0])
    in_order = accumulate(
        xyz_sensor_m=xyz, time_ns=times, poses=poses, extrinsic=extrinsic, origin=origin, **GRID
    )
    perm = rng.permutation(n)
    shuffled = accumulate(
        xyz_sensor_m=xyz[perm],
        time_ns=times[perm],
        poses=poses,
        extrinsic=extrinsic,
        origin=origin,
        **GRID,
    )
    np.testing.assert_array_equal(shuffled, in_order[perm])
