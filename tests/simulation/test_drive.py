"""Ego motion and drive recording (issue 3, "Drive"), against a small analytic stand-in road.

``StubRoad`` (used by the other sensor tests too) is a straight or constant-curvature road
whose surface is z = grade · s + sag · s² / 2 + (crossfall + twist · s) · t: on a straight
road without sag and twist an exact tilted plane.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from rosbags.highlevel import AnyReader

from lidar2xodr.errors import InputError
from lidar2xodr.geo import LocalFrame
from lidar2xodr.io.bag.typestore import make_typestore
from lidar2xodr.model import FloatArray, IntArray, quat_to_matrix
from lidar2xodr.simulation.drive import DriveParams, simulate_ego, write_drive
from lidar2xodr.simulation.gnss import GnssParams
from lidar2xodr.simulation.lidar import LidarParams
from lidar2xodr.simulation.traffic import TrafficParams, simulate_traffic


@dataclass(frozen=True)
class StubRail:
    t_m: float
    height_m: float
    s_start_m: float
    s_end_m: float


class StubRoad:
    """Analytic road with the SimRoad method names (tests only)."""

    def __init__(
        self,
        *,
        length_m: float = 600.0,
        lanes: int = 3,
        lane_width_m: float = 3.75,
        curvature: float = 0.0,
        grade: float = 0.0,
        crossfall: float = 0.0,
        sag_per_m: float = 0.0,
        twist_per_m: float = 0.0,
        rails: tuple[StubRail, ...] = (),
    ) -> None:
        self.frame = LocalFrame(48.8, 9.2)
        self.length_m = length_m
        self.lanes = lanes
        self.width = lane_width_m
        self.k = curvature
        self.grade = grade
        self.crossfall = crossfall
        self.sag = sag_per_m
        self.twist = twist_per_m
        self.rails = rails

    def reference(self, s_m: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        s = np.asarray(s_m, dtype=np.float64)
        if self.k == 0:
            return s.copy(), np.zeros_like(s), self.surface_z(s, np.zeros_like(s)), np.zeros_like(s)
        hdg = self.k * s
        return (
            np.sin(hdg) / self.k,
            (1 - np.cos(hdg)) / self.k,
            self.surface_z(s, np.zeros_like(s)),
            hdg,
        )

    def lane_count(self, s_m: FloatArray) -> IntArray:
        return np.full(np.shape(s_m), self.lanes, dtype=np.int64)

    def lane_centre_t(self, s_m: FloatArray, lane: int) -> FloatArray:
        value = -(lane - 1) * self.width if 1 <= lane <= self.lanes else np.nan
        return np.full(np.shape(s_m), value)

    def from_st(self, s_m: FloatArray, t_m: FloatArray) -> FloatArray:
        s = np.asarray(s_m, dtype=np.float64).ravel()
        t = np.broadcast_to(np.asarray(t_m, dtype=np.float64), s.shape)
        x, y, _, hdg = self.reference(s)
        return np.column_stack([x - np.sin(hdg) * t, y + np.cos(hdg) * t, self.surface_z(s, t)])

    def to_st(self, x_m: FloatArray, y_m: FloatArray) -> tuple[FloatArray, FloatArray]:
        x = np.asarray(x_m, dtype=np.float64)
        y = np.asarray(y_m, dtype=np.float64)
        if self.k == 0:
            return x.copy(), y.copy()
        radius = 1 / self.k
        angle = np.arctan2(x, radius - y)
        return angle * radius, radius - np.hypot(x, y - radius)

    def surface_z(self, s_m: FloatArray, t_m: FloatArray) -> FloatArray:
        s = np.asarray(s_m, dtype=np.float64)
        t = np.asarray(t_m, dtype=np.float64)
        return np.asarray(
            self.grade * s + self.sag * s**2 / 2 + (self.crossfall + self.twist * s) * t
        )

    def surface_normal(self, s_m: FloatArray, t_m: FloatArray) -> FloatArray:
        s = np.asarray(s_m, dtype=np.float64).ravel()
        t = np.broadcast_to(np.asarray(t_m, dtype=np.float64), s.shape)
        hdg = self.reference(s)[3]
        stretch = 1 / (1 - self.k * t)
        tangent = np.column_stack([np.cos(hdg), np.sin(hdg)])
        left = np.column_stack([-np.sin(hdg), np.cos(hdg)])
        slope = self.grade + self.sag * s + self.twist * t
        fall = self.crossfall + self.twist * s
        grad = (slope * stretch)[:, None] * tangent + fall[:, None] * left
        normal = np.column_stack([-grad, np.ones(s.size)])
        return np.asarray(normal / np.linalg.norm(normal, axis=1, keepdims=True))

    def ground_reflectivity(
        self,
        s_m: FloatArray,  # noqa: ARG002  (the SimRoad signature)
        t_m: FloatArray,
        rng: np.random.Generator,
    ) -> FloatArray:
        t = np.asarray(t_m, dtype=np.float64)
        borders = self.width / 2 - self.width * np.arange(self.lanes + 1)
        on_line = np.min(np.abs(t[:, None] - borders[None, :]), axis=1) < 0.075
        return np.where(on_line, 60.0, 10.0) + rng.uniform(-3, 3, t.size)

    def guardrails(self) -> tuple[StubRail, ...]:
        return self.rails


def heading_of(rotation_xyzw: FloatArray) -> FloatArray:
    rot = quat_to_matrix(rotation_xyzw)
    return np.arctan2(rot[:, 1, 0], rot[:, 0, 0])


# --------------------------------------------------------------------------- ego
@pytest.mark.parametrize("curvature", [0.0, 1 / 400])
def test_ego_stays_on_lane_centre_and_surface(curvature: float) -> None:
    road = StubRoad(curvature=curvature, grade=0.03, crossfall=-0.025)
    ego = simulate_ego(road, DriveParams(start_lane=2), np.random.default_rng(1))
    s, t = road.to_st(ego.position_m[:, 0], ego.position_m[:, 1])
    assert np.max(np.abs(t - road.lane_centre_t(s, 2))) < 0.01
    assert np.max(np.abs(ego.position_m[:, 2] - road.surface_z(s, t))) < 1e-6
    assert np.all(np.diff(ego.time_ns) == 10_000_000)
    rot = quat_to_matrix(ego.rotation_xyzw)
    # z axis = surface normal (pitch of the grade, roll of the crossfall)
    normal = road.surface_normal(s, t)
    assert np.max(np.abs(np.sum(rot[:, :, 2] * normal, axis=1) - 1)) < 1e-9
    assert np.allclose(rot[:, 2, 0], 0.03 / np.hypot(1, 0.03), atol=1e-3)
    assert np.allclose(rot[:, 2, 1], -0.025 / np.hypot(1, 0.025), atol=1e-3)
    # heading follows the road
    hdg = road.reference(s)[3]
    err = np.angle(np.exp(1j * (heading_of(ego.rotation_xyzw) - hdg)))
    assert np.max(np.abs(err)) < 1e-3


def test_speed_within_range_and_smooth() -> None:
    road = StubRoad(length_m=3000.0)
    ego = simulate_ego(road, DriveParams(), np.random.default_rng(4))
    assert ego.speed_mps.min() >= 80 / 3.6 - 1e-9
    assert ego.speed_mps.max() <= 140 / 3.6 + 1e-9
    accel = np.diff(ego.speed_mps) * 100
    assert np.max(np.abs(accel)) <= 1.5 + 1e-6
    step = np.linalg.norm(np.diff(ego.position_m, axis=0), axis=1) * 100
    assert np.allclose(step[1:], ego.speed_mps[1:-1], rtol=0.02)


def test_lane_change_ends_in_target_lane() -> None:
    road = StubRoad(length_m=800.0, curvature=1 / 600)
    params = DriveParams(start_lane=1, lane_changes=((200.0, 2), (500.0, 3)))
    ego = simulate_ego(road, params, np.random.default_rng(2))
    s, t = road.to_st(ego.position_m[:, 0], ego.position_m[:, 1])
    assert np.max(np.abs(t[s < 200] - 0.0)) < 0.01
    between = (s > 350) & (s < 500)
    assert np.max(np.abs(t[between] + 3.75)) < 0.01
    assert np.max(np.abs(t[s > 650] + 7.5)) < 0.01
    dt_ds = np.gradient(t) / np.gradient(s)
    assert np.max(np.abs(dt_ds)) < 3.75 / 150 * 2  # smooth S-curve, no jump


def test_missing_lane_is_an_error() -> None:
    road = StubRoad(lanes=2)
    with pytest.raises(InputError, match=r"ego lane 3 does not exist at s = 300\.0 m"):
        simulate_ego(road, DriveParams(lane_changes=((300.0, 3),)), np.random.default_rng(0))
    with pytest.raises(InputError, match="drive speed range"):
        simulate_ego(road, DriveParams(speed_kmh_range=(100, 80)), np.random.default_rng(0))
    with pytest.raises(InputError, match="too short"):
        simulate_ego(StubRoad(length_m=40.0), DriveParams(), np.random.default_rng(0))


def test_pose_interpolation() -> None:
    road = StubRoad(curvature=1 / 300)
    ego = simulate_ego(road, DriveParams(), np.random.default_rng(3))
    mid = (ego.time_ns[10:20] + ego.time_ns[11:21]) // 2
    pos, rot = ego.pose_at(mid)
    assert np.allclose(pos, (ego.position_m[10:20] + ego.position_m[11:21]) / 2)
    assert np.allclose(np.einsum("nij,nik->njk", rot, rot), np.eye(3), atol=1e-12)


# --------------------------------------------------------------------------- recording
def test_write_drive_reads_back_with_rosbags(tmp_path: Path) -> None:
    road = StubRoad(length_m=140.0, rails=(StubRail(4.0, 0.75, 0.0, 140.0),))
    rng = np.random.default_rng(5)
    ego = simulate_ego(road, DriveParams(start_s_m=10.0, end_margin_m=60.0), rng)
    traffic = simulate_traffic(road, ego, TrafficParams(vehicles_per_km=20.0), rng)
    seen: list[float] = []
    stats = write_drive(
        road,
        ego,
        traffic,
        gnss=GnssParams(),
        lidar=LidarParams(),
        rng=rng,
        bag_path=tmp_path / "drive",
        progress=seen.append,
    )
    assert stats.frames >= 6
    assert stats.rays == stats.frames * 10_000
    assert 0 < stats.points < stats.rays
    assert seen[-1] == pytest.approx(1.0)
    counts: dict[str, int] = {}
    times: list[int] = []
    points = 0
    store = make_typestore(ros1=False)
    with AnyReader([tmp_path / "drive"], default_typestore=store) as reader:
        for conn, stamp, raw in reader.messages():
            counts[conn.topic] = counts.get(conn.topic, 0) + 1
            times.append(stamp)
            msg: Any = reader.deserialize(raw, conn.msgtype)
            if conn.msgtype == "sensor_msgs/msg/PointCloud2":
                names = [f.name for f in msg.fields]
                assert names == ["x", "y", "z", "intensity", "tag", "line", "timestamp"]
                assert msg.point_step == 26
                assert msg.header.frame_id == "livox_frame"
                points += msg.width
            if conn.topic == "/tf_static":
                chain = [(tf.header.frame_id, tf.child_frame_id) for tf in msg.transforms]
                assert chain == [("base_link", "roof_link"), ("roof_link", "livox_frame")]
    assert points == stats.points
    assert counts["/livox/lidar"] == stats.frames
    assert counts["/perception/objects"] == stats.frames
    assert counts["/gnss/fix"] == counts["/imu/data"] == len(ego)
    assert times == sorted(times)


def test_write_drive_rejects_unknown_storage(tmp_path: Path) -> None:
    road = StubRoad(length_m=100.0)
    rng = np.random.default_rng(0)
    ego = simulate_ego(road, DriveParams(), rng)
    traffic = simulate_traffic(road, ego, TrafficParams(vehicles_per_km=0.0), rng)
    with pytest.raises(InputError, match="unknown bag storage 'zip'"):
        write_drive(
            road,
            ego,
            traffic,
            gnss=GnssParams(),
            lidar=LidarParams(),
            rng=rng,
            bag_path=tmp_path / "x",
            storage="zip",
        )
