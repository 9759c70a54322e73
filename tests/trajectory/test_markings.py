"""LiDAR-aided poses (issue 17 item 2) on a small simulated Livox drive of a curving road:
the paint seen by consecutive windows, placed with the true poses, lines up to a couple of
centimetres; a lateral error the INS cannot see (a smooth bump of the poses) is taken out
in part by the markings; a drive without episode never reads its LiDAR."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from lidar2xodr.config import TrajectoryConfig
from lidar2xodr.geo import yaw_of
from lidar2xodr.io.bag import DriveReader
from lidar2xodr.model import LidarFrame, PoseEpisode, PoseSeries, Transform
from lidar2xodr.simulation.scenarios import get_scenario
from lidar2xodr.simulation.simulate import simulate
from lidar2xodr.trajectory import LidarSource, estimate_trajectory
from lidar2xodr.trajectory import _with_markings as with_markings
from lidar2xodr.trajectory.markings import RoadFrame, marking_windows, window_shifts

PAINT = 0.25 * 150.0  # III-C step 6: 25 % diffuse reflectance, Livox convention
BUMP = (4.0, 22.0)  # s after the start: where the planted lateral error lies


@pytest.fixture(scope="module")
def drive(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("markings") / "sim"
    simulate(get_scenario("curvy", length_km=0.7), out)
    return out


@pytest.fixture(scope="module")
def recorded(drive: Path) -> tuple[list[LidarFrame], Transform, PoseSeries]:
    """The drive's LiDAR frames, extrinsic and true base_link poses (map frame)."""
    with DriveReader([drive / "drive"]) as reader:
        frames = list(reader.iter_lidar_frames())
        extrinsic = reader.extrinsic()
    truth = np.load(drive / "ground_truth.npz")
    poses = PoseSeries(truth["gnss_time_ns"], truth["ego_position_m"], truth["ego_rotation_xyzw"])
    return frames, extrinsic, poses


def _params() -> TrajectoryConfig:
    return TrajectoryConfig(lidar_markings=True)


def _lateral(poses: PoseSeries, position_m: np.ndarray) -> np.ndarray:
    """Lateral offset (m, left positive) of ``position_m`` from the true ``poses``."""
    yaw = yaw_of(poses.rotation_xyzw)
    d = position_m - poses.position_m
    return np.asarray(-d[:, 0] * np.sin(yaw) + d[:, 1] * np.cos(yaw))


def test_windows_placed_with_true_poses_line_up(
    recorded: tuple[list[LidarFrame], Transform, PoseSeries],
) -> None:
    from lidar2xodr.trajectory import _marking_params

    frames, extrinsic, poses = recorded
    params = _marking_params(_params(), PAINT)
    windows = marking_windows(frames, extrinsic, poses, params)
    assert len(windows) > 50
    shifts = window_shifts(windows, poses, RoadFrame(poses.position_m), params)
    assert len(shifts) > 0.8 * len(windows)  # nearly every window against its next
    found = np.array([s.shift_m for s in shifts])
    # measured 0.009-0.02 m spread, a few mm of mean: what shift_sigma_m stands for
    assert np.sqrt(np.mean(found**2)) < 0.03
    assert abs(float(np.mean(found))) < 0.01


def test_a_lateral_bump_the_ins_cannot_see_is_taken_out(
    recorded: tuple[list[LidarFrame], Transform, PoseSeries],
) -> None:
    frames, extrinsic, truth = recorded
    elapsed_s = (truth.time_ns - truth.time_ns[0]) / 1e9
    inside = (elapsed_s >= BUMP[0]) & (elapsed_s <= BUMP[1])
    u = np.clip((elapsed_s - BUMP[0]) / (BUMP[1] - BUMP[0]), 0.0, 1.0)
    bump_m = 0.25 * np.sin(np.pi * u) ** 2  # a drift of the INS: 0.015 m/s² at most
    yaw = yaw_of(truth.rotation_xyzw)
    left = np.column_stack([-np.sin(yaw), np.cos(yaw), np.zeros_like(yaw)])
    bumped = replace(truth, position_m=truth.position_m + bump_m[:, None] * left)
    first, last = np.flatnonzero(inside)[[0, -1]]
    episode = PoseEpisode(
        "drive",
        "degraded",
        int(truth.time_ns[first]),
        int(truth.time_ns[last]),
        200.0,
        0.5,
        0,
        corrected=True,
        estimated_sigma_m=0.3,
    )
    source = LidarSource(lambda a, b: (f for f in frames if a <= f.stamp_ns < b), extrinsic, PAINT)
    fixed, [done] = with_markings(
        bumped, (episode,), lambda t: np.full(len(t), 0.01), source, _params()
    )
    before = np.abs(_lateral(truth, bumped.position_m))[inside]
    after = np.abs(_lateral(truth, fixed.position_m))[inside]
    assert done.lidar_shifts > 20
    assert before.max() == pytest.approx(0.25, abs=0.01)
    # measured: max 0.25 -> 0.20 m, RMS 0.153 -> 0.121 m: the markings see the error the
    # INS cannot, and their own slow bias keeps part of it
    assert after.max() < 0.9 * before.max()
    assert np.sqrt(np.mean(after**2)) < 0.9 * np.sqrt(np.mean(before**2))


def test_a_drive_without_episode_never_reads_its_lidar(
    recorded: tuple[list[LidarFrame], Transform, PoseSeries],
) -> None:
    _, extrinsic, truth = recorded

    def frames(start_ns: int, end_ns: int) -> list[LidarFrame]:
        raise AssertionError("read")

    n = len(truth)
    estimate = estimate_trajectory(
        truth,
        np.full(n, 0.02),
        np.full(n, 2),
        bag="drive",
        params=_params(),
        lidar=LidarSource(frames, extrinsic, PAINT),
    )
    assert estimate.episodes == ()
    assert estimate.poses.position_m.tobytes() == truth.position_m.tobytes()
