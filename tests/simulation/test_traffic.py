"""Traffic: gaps kept (to each other and to the ego), lane changes, object list in view."""

from __future__ import annotations

import numpy as np
import pytest

from lidar2xodr.errors import InputError
from lidar2xodr.simulation.drive import DriveParams, EgoTruth, simulate_ego
from lidar2xodr.simulation.lidar import LidarParams, extrinsic, in_field_of_view
from lidar2xodr.simulation.traffic import (
    EGO_CENTRE_AHEAD_M,
    EGO_LENGTH_M,
    EGO_WIDTH_M,
    TrafficParams,
    TrafficTruth,
    objects_in_view,
    simulate_traffic,
)
from tests.simulation.test_drive import StubRoad


def _busy(seed: int = 1) -> tuple[StubRoad, EgoTruth, TrafficTruth]:
    road = StubRoad(length_m=2500.0, curvature=1 / 1500)
    drive = DriveParams(start_lane=2, lane_changes=((800.0, 1), (1600.0, 3)))
    rng = np.random.default_rng(seed)
    ego = simulate_ego(road, drive, rng)
    params = TrafficParams(vehicles_per_km=12.0, lane_change_prob=0.5)
    return road, ego, simulate_traffic(road, ego, params, rng)


def _min_gaps(ego: EgoTruth, traffic: TrafficTruth) -> tuple[float, float]:
    """Smallest bumper gap between laterally overlapping vehicles / to the ego (active)."""
    ego_s, ego_t = ego.st_at(traffic.time_ns)
    ego_s = ego_s + EGO_CENTRE_AHEAD_M
    s = np.array([v.s_m for v in traffic.vehicles])
    t = np.array([v.t_m for v in traffic.vehicles])
    length = np.array([v.size_m[0] for v in traffic.vehicles])[:, None]
    width = np.array([v.size_m[1] for v in traffic.vehicles])[:, None]
    active = np.array([v.active for v in traffic.vehicles])
    overlap = np.abs(t - ego_t) < (width + EGO_WIDTH_M) / 2
    gap_ego = np.abs(s - ego_s) - (length + EGO_LENGTH_M) / 2
    to_ego = float(np.min(np.where(overlap & active, gap_ego, np.inf)))
    between = np.inf
    for i in range(s.shape[0]):
        for j in range(i + 1, s.shape[0]):
            lat = np.abs(t[i] - t[j]) < (width[i] + width[j]) / 2
            gap = np.abs(s[i] - s[j]) - (length[i] + length[j]) / 2
            both = active[i] & active[j] & lat
            if both.any():
                between = min(between, float(gap[both].min()))
    return to_ego, between


def test_traffic_keeps_gaps() -> None:
    _, ego, traffic = _busy()
    assert len(traffic.vehicles) == 30
    to_ego, between = _min_gaps(ego, traffic)
    # the last-resort clamp works on the leader found before the step: ~1 m of slack
    assert to_ego >= 5.0 - 1.0
    assert between >= 5.0 - 1.0
    kinds = {v.class_name for v in traffic.vehicles}
    assert kinds == {"car", "truck"}
    trucks = [v for v in traffic.vehicles if v.class_name == "truck"]
    assert all(12.0 <= v.size_m[0] <= 16.5 for v in trucks)


def test_some_vehicles_change_lanes_smoothly() -> None:
    road, _, traffic = _busy(2)
    changed = 0
    for veh in traffic.vehicles:
        lanes_t = [road.lane_centre_t(veh.s_m, k) for k in (1, 2, 3)]
        off = np.min(np.abs(np.array(lanes_t) - veh.t_m), axis=0)
        if np.ptp(veh.t_m[veh.active]) > 3.0 if veh.active.any() else False:
            changed += 1
            rate = np.abs(np.diff(veh.t_m)) * 10
            assert rate.max() < 3.75 / 5 * 2  # 5 s S-curve
        assert np.all(off[veh.active] <= 3.75 / 2 + 1e-9)
    assert changed >= 2


def test_object_list_only_in_field_of_view() -> None:
    _, ego, traffic = _busy()
    lidar = LidarParams()
    sensor = extrinsic(lidar).inverse()
    reported = outside = 0
    for k in range(0, traffic.time_ns.size, 20):
        time_ns = int(traffic.time_ns[k])
        objects = objects_in_view(traffic, ego, time_ns, lidar)
        ids = [o.track_id for o in objects]
        assert len(ids) == len(set(ids))
        for obj in objects:
            in_sensor = sensor.apply(obj.position_m[None, :])
            assert in_field_of_view(lidar, in_sensor)[0]
            assert np.linalg.norm(in_sensor) <= 100.0
            assert obj.time_ns == time_ns
        reported += len(objects)
        pos, rot = ego.pose_at(np.array([time_ns]))
        for veh in traffic.vehicles:
            if not veh.active[k]:
                continue
            base = rot[0].T @ (veh.position_m[k] - pos[0])
            if base[0] < -10 and veh.track_id in ids:
                outside += 1
    assert reported > 10
    assert outside == 0


def test_object_pose_in_base_link() -> None:
    _, ego, traffic = _busy(3)
    time_ns = int(traffic.time_ns[50])
    objects = objects_in_view(traffic, ego, time_ns, LidarParams(), range_m=1000.0)
    assert objects
    pos, rot = ego.pose_at(np.array([time_ns]))
    ego_yaw = float(np.arctan2(rot[0, 1, 0], rot[0, 0, 0]))
    for obj in objects:
        veh = next(v for v in traffic.vehicles if v.track_id == obj.track_id)
        centre = pos[0] + rot[0] @ obj.position_m
        assert centre[:2] == pytest.approx(veh.position_m[50, :2], abs=1e-6)
        relative = np.angle(np.exp(1j * (veh.yaw_rad[50] - ego_yaw)))
        assert obj.yaw_rad == pytest.approx(relative, abs=1e-3)
        speed = np.linalg.norm(veh.velocity_mps[50])
        assert obj.velocity_mps @ [np.cos(obj.yaw_rad), np.sin(obj.yaw_rad), 0] == pytest.approx(
            speed, rel=0.01
        )


def test_invalid_traffic_parameters() -> None:
    road = StubRoad()
    ego = simulate_ego(road, DriveParams(), np.random.default_rng(0))
    with pytest.raises(InputError, match=r"traffic parameters invalid: speed \(130, 80\)"):
        simulate_traffic(
            road, ego, TrafficParams(speed_kmh_range=(130, 80)), np.random.default_rng(0)
        )
