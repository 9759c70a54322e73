"""The Livox-like LiDAR: scan pattern, ray casting, de-skew truth, occlusion, dropout."""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np
import pytest
from numpy.typing import NDArray

from lidar2xodr.errors import InputError
from lidar2xodr.model import FloatArray, IntArray
from lidar2xodr.simulation.drive import DriveParams, EgoTruth, simulate_ego
from lidar2xodr.simulation.lidar import (
    LidarParams,
    cast_ground,
    extrinsic,
    frame_stamps,
    in_field_of_view,
    mount_transforms,
    return_probability,
    scan_directions,
    simulate_frame,
)
from lidar2xodr.simulation.traffic import TrafficTruth, VehicleTruth
from tests.simulation.test_drive import StubRail, StubRoad

NO_NOISE = LidarParams(range_sigma_m=0.0)
ALL_RETURN = replace(NO_NOISE, range_10pct_m=1e6, base_dropout=0.0)


def _coverage(dirs: FloatArray, cell_deg: float, half_fov_deg: float) -> float:
    """Share of angular cells inside the circular FoV hit by at least one ray."""
    polar = np.degrees(np.arctan2(np.hypot(dirs[:, 1], dirs[:, 2]), dirs[:, 0]))
    azim = np.arctan2(dirs[:, 2], dirs[:, 1])
    u, v = polar * np.cos(azim), polar * np.sin(azim)
    edges = np.arange(-half_fov_deg, half_fov_deg + cell_deg, cell_deg)
    hist, _, _ = np.histogram2d(u, v, bins=[edges, edges])
    centres = (edges[:-1] + edges[1:]) / 2
    inside = np.hypot(*np.meshgrid(centres, centres, indexing="ij")) < half_fov_deg - cell_deg
    return float(np.mean(hist[inside] > 0))


def test_rosette_covers_fov_and_does_not_repeat() -> None:
    params = LidarParams()
    t_frame = np.arange(10_000) / 100_000
    dirs, laser = scan_directions(params, t_frame)
    assert np.all(laser == 0)
    assert np.allclose(np.linalg.norm(dirs, axis=1), 1)
    polar = np.degrees(np.arccos(dirs[:, 0]))
    assert polar.max() <= 35.2 + 1e-9
    assert polar.max() > 35.0
    assert np.all(in_field_of_view(params, dirs))
    one = _coverage(dirs, 1.0, 35.2)
    long_dirs, _ = scan_directions(params, np.arange(100_000) / 100_000)
    many = _coverage(long_dirs, 1.0, 35.2)
    assert many > 0.97
    assert many > one + 0.2
    second, _ = scan_directions(params, t_frame + 0.1)
    assert np.max(np.abs(second - dirs)) > 0.1  # the next frame scans elsewhere


def test_horizon_pattern_fills_rectangle() -> None:
    params = LidarParams(sensor="horizon")
    dirs, laser = scan_directions(params, np.repeat(np.arange(40_000) / 40_000, 6))
    assert set(np.unique(laser)) == set(range(6))
    az = np.degrees(np.arctan2(dirs[:, 1], dirs[:, 0]))
    el = np.degrees(np.arcsin(dirs[:, 2]))
    assert np.abs(az).max() <= 81.7 / 2 + 1e-9
    assert np.abs(el).max() <= 25.1 / 2 + 1e-9
    hist, _, _ = np.histogram2d(az, el, bins=[40, 12], range=[[-40, 40], [-12, 12]])
    assert np.mean(hist > 0) > 0.97


def test_unknown_sensor_is_an_error() -> None:
    with pytest.raises(InputError, match="unknown LiDAR sensor 'vlp16'"):
        scan_directions(LidarParams(sensor="vlp16"), np.zeros(3))  # type: ignore[arg-type]


def test_extrinsic_chain() -> None:
    roof, sensor = mount_transforms(LidarParams())
    assert (roof.parent, roof.child, sensor.parent, sensor.child) == (
        "base_link",
        "roof_link",
        "roof_link",
        "livox_frame",
    )
    full = extrinsic(LidarParams())
    assert np.allclose(full.translation_m, [1.6, 0.0, 1.7])
    forward = full.apply(np.array([[1.0, 0.0, 0.0]])) - full.translation_m
    assert np.degrees(np.arcsin(-forward[0, 2])) == pytest.approx(12.0)


@pytest.mark.parametrize(("grade", "crossfall"), [(0.0, 0.0), (0.04, -0.025)])
def test_ray_cast_hits_plane_analytically(grade: float, crossfall: float) -> None:
    road = StubRoad(grade=grade, crossfall=crossfall)
    rng = np.random.default_rng(0)
    n = 2000
    origin = np.column_stack([np.full(n, 50.0), np.full(n, -2.0), np.full(n, 4.0)])
    origin[:, 2] += grade * 50 - crossfall * 2
    dirs = rng.normal(size=(n, 3))
    dirs[:, 2] = -np.abs(dirs[:, 2]) - 0.05
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    up = np.tile([0.0, 0.0, 1.0], (n, 1))  # a wrong start plane on the tilted road
    hits = cast_ground(
        road,
        replace(NO_NOISE, max_range_m=1000.0),
        rng,
        origin=origin,
        dirs=dirs,
        plane_point=origin - [0, 0, 4.0],
        plane_normal=up,
    )
    expected = (grade * origin[:, 0] + crossfall * origin[:, 1] - origin[:, 2]) / (
        dirs[:, 2] - grade * dirs[:, 0] - crossfall * dirs[:, 1]
    )
    near = (expected > 0) & (expected < 500)
    assert near.mean() > 0.9
    assert np.all(np.isfinite(hits.range_m[near]))
    assert np.max(np.abs(hits.range_m[near] - expected[near])) < 1e-3
    normal = road.surface_normal(np.zeros(1), np.zeros(1))[0]
    assert np.allclose(hits.cos_incidence[near], -(dirs[near] @ normal), atol=1e-6)


def _drive(road: StubRoad, lane: int = 2) -> EgoTruth:
    return simulate_ego(road, DriveParams(start_lane=lane), np.random.default_rng(7))


def _to_map(
    ego: EgoTruth, params: LidarParams, frame_pts: NDArray[Any], time_ns: IntArray
) -> FloatArray:
    pos, rot = ego.pose_at(time_ns)
    mount = extrinsic(params)
    in_base = mount.apply(frame_pts.astype(np.float64))
    return np.asarray(pos + np.einsum("nij,nj->ni", rot, in_base), dtype=np.float64)


def test_points_at_their_own_time_lie_on_the_surface() -> None:
    road = StubRoad(
        curvature=1 / 500, grade=0.02, crossfall=-0.025, sag_per_m=1 / 2000, twist_per_m=1e-4
    )
    ego = _drive(road)
    stamp = int(frame_stamps(ego, NO_NOISE)[20])
    frame, rays = simulate_frame(
        road, ego, None, NO_NOISE, np.random.default_rng(1), stamp_ns=stamp
    )
    assert rays == 10_000
    assert frame.has_point_time and frame.stamp_ns == stamp
    assert frame.time_ns.min() >= stamp and frame.time_ns.max() < stamp + 100_000_000
    assert len(frame) > 3000
    xyz = _to_map(ego, NO_NOISE, frame.xyz_sensor_m, frame.time_ns)
    s, t = road.to_st(xyz[:, 0], xyz[:, 1])
    # float32 sensor coordinates: ~10 µm at 100 m
    assert np.max(np.abs(xyz[:, 2] - road.surface_z(s, t))) < 1e-3
    skewed = _to_map(ego, NO_NOISE, frame.xyz_sensor_m, np.full(len(frame), stamp))
    # with the frame-start pose every point is displaced by the distance driven since then
    shift = np.linalg.norm(xyz - skewed, axis=1)
    driven = np.interp(frame.time_ns, ego.time_ns, ego.speed_mps) * (frame.time_ns - stamp) * 1e-9
    late = driven > 0.5
    assert np.median(shift[late] / driven[late]) == pytest.approx(1.0, abs=0.03)
    assert shift.max() > 2.0


def test_range_noise_has_sigma() -> None:
    road = StubRoad()
    ego = _drive(road)
    stamp = int(frame_stamps(ego, NO_NOISE)[5])
    clean, _ = simulate_frame(road, ego, None, ALL_RETURN, np.random.default_rng(3), stamp_ns=stamp)
    noisy_params = replace(ALL_RETURN, range_sigma_m=0.02)
    noisy, _ = simulate_frame(
        road, ego, None, noisy_params, np.random.default_rng(3), stamp_ns=stamp
    )
    assert len(clean) == len(noisy)
    diff = np.linalg.norm(noisy.xyz_sensor_m, axis=1) - np.linalg.norm(clean.xyz_sensor_m, axis=1)
    assert np.std(diff) == pytest.approx(0.02, rel=0.1)


def test_intensity_follows_ground_reflectivity() -> None:
    road = StubRoad()
    ego = _drive(road, lane=1)
    stamp = int(frame_stamps(ego, NO_NOISE)[5])
    frame, _ = simulate_frame(road, ego, None, ALL_RETURN, np.random.default_rng(3), stamp_ns=stamp)
    xyz = _to_map(ego, NO_NOISE, frame.xyz_sensor_m, frame.time_ns)
    _, t = road.to_st(xyz[:, 0], xyz[:, 1])
    on_line = np.abs(t + 1.875) < 0.06
    assert on_line.sum() > 20
    assert np.all(frame.intensity[on_line] > 50)
    borders = 1.875 - 3.75 * np.arange(4)
    asphalt = np.min(np.abs(t[:, None] - borders), axis=1) > 0.1
    assert np.all(frame.intensity[asphalt] < 20)


def _parked_truck(ego: EgoTruth, road: StubRoad, ahead_m: float) -> TrafficTruth:
    """A truck driving at ego speed ``ahead_m`` in front of the ego, same lane."""
    time_ns = ego.time_ns[::10]
    s = ego.s_m[::10] + ahead_m
    t = ego.t_m[::10]
    pos = road.from_st(s, t)
    veh = VehicleTruth(
        track_id="veh000",
        class_name="truck",
        size_m=np.array([12.0, 2.55, 3.8]),
        body_reflectivity=30.0,
        s_m=s,
        t_m=t,
        position_m=pos,
        yaw_rad=np.zeros(s.size),
        velocity_mps=np.zeros((s.size, 3)),
        active=np.ones(s.size, dtype=bool),
    )
    return TrafficTruth(time_ns, (veh,))


def test_vehicle_box_occludes_the_road() -> None:
    road = StubRoad(length_m=800.0)
    ego = _drive(road)
    traffic = _parked_truck(ego, road, ahead_m=25.0)
    stamp = int(frame_stamps(ego, NO_NOISE)[30])
    free, _ = simulate_frame(road, ego, None, ALL_RETURN, np.random.default_rng(2), stamp_ns=stamp)
    occ, _ = simulate_frame(
        road, ego, traffic, ALL_RETURN, np.random.default_rng(2), stamp_ns=stamp
    )
    truck_s = float(np.interp(stamp, ego.time_ns, ego.s_m)) + 25.0
    for frame, expect_hidden in ((free, False), (occ, True)):
        xyz = _to_map(ego, NO_NOISE, frame.xyz_sensor_m, frame.time_ns)
        s, t = road.to_st(xyz[:, 0], xyz[:, 1])
        ground = np.abs(xyz[:, 2] - road.surface_z(s, t)) < 0.01
        shadow = ground & (s > truck_s + 8) & (s < truck_s + 40) & (np.abs(t + 3.75) < 0.8)
        assert (shadow.sum() == 0) == expect_hidden
    rear_intensity = []
    for k in range(30, 35):
        stamp = int(frame_stamps(ego, NO_NOISE)[k])
        truck_s = float(np.interp(stamp, ego.time_ns, ego.s_m)) + 25.0
        occ, _ = simulate_frame(
            road, ego, traffic, ALL_RETURN, np.random.default_rng(k), stamp_ns=stamp
        )
        xyz = _to_map(ego, NO_NOISE, occ.xyz_sensor_m, occ.time_ns)
        s, _ = road.to_st(xyz[:, 0], xyz[:, 1])
        rear_intensity.append(occ.intensity[np.abs(s - (truck_s - 6.0)) < 0.3])
    rear = np.concatenate(rear_intensity)
    assert rear.size > 150
    assert np.any(rear > 150)  # number plate / lights are retro-reflective
    assert np.median(rear) < 60


def test_guardrail_is_hit_as_a_vertical_strip() -> None:
    road = StubRoad(rails=(StubRail(t_m=3.0, height_m=0.75, s_start_m=0.0, s_end_m=600.0),))
    ego = _drive(road, lane=1)
    stamp = int(frame_stamps(ego, NO_NOISE)[10])
    frame, _ = simulate_frame(road, ego, None, ALL_RETURN, np.random.default_rng(4), stamp_ns=stamp)
    xyz = _to_map(ego, NO_NOISE, frame.xyz_sensor_m, frame.time_ns)
    s, t = road.to_st(xyz[:, 0], xyz[:, 1])
    rail = np.abs(t - 3.0) < 1e-3
    assert rail.sum() > 20
    height = xyz[rail, 2] - road.surface_z(s[rail], t[rail])
    assert height.min() >= 0.75 - 0.35 - 1e-6 and height.max() <= 0.75 + 1e-6
    assert np.all((frame.intensity[rail] >= 40) & (frame.intensity[rail] <= 80))


def test_dropout_grows_with_range_and_incidence() -> None:
    params = LidarParams()
    r = np.array([5.0, 20.0, 40.0, 80.0])
    head_on = return_probability(np.full(4, 15.0), np.ones(4), r, params)
    grazing = return_probability(np.full(4, 15.0), np.full(4, 0.05), r, params)
    assert np.all(np.diff(head_on) <= 0) and np.all(grazing <= head_on)
    assert head_on[0] == pytest.approx(0.99, abs=1e-3)
    assert return_probability(np.array([15.0]), np.ones(1), np.array([90.0]), params)[
        0
    ] == pytest.approx(0.5 * 0.99)
    bright = return_probability(np.array([200.0]), np.full(1, 0.05), np.array([80.0]), params)
    assert bright[0] > 0.9


def test_dropout_statistics_in_a_frame() -> None:
    road = StubRoad()
    ego = _drive(road)
    stamps = frame_stamps(ego, NO_NOISE)[10:14]
    kept = expected = 0.0
    for stamp in stamps:
        full, _ = simulate_frame(
            road, ego, None, ALL_RETURN, np.random.default_rng(int(stamp) % 97), stamp_ns=int(stamp)
        )
        part, _ = simulate_frame(
            road, ego, None, NO_NOISE, np.random.default_rng(int(stamp) % 97), stamp_ns=int(stamp)
        )
        xyz = _to_map(ego, NO_NOISE, full.xyz_sensor_m, full.time_ns)
        rng_m = np.linalg.norm(full.xyz_sensor_m, axis=1).astype(np.float64)
        origin = _to_map(ego, NO_NOISE, np.zeros_like(full.xyz_sensor_m), full.time_ns)
        cos_inc = (origin[:, 2] - xyz[:, 2]) / rng_m
        prob = return_probability(full.intensity.astype(np.float64), cos_inc, rng_m, NO_NOISE)
        far = rng_m > 15
        kept += float(np.sum(np.linalg.norm(part.xyz_sensor_m, axis=1) > 15))
        expected += float(prob[far].sum())
        assert len(part) < len(full)
    assert kept == pytest.approx(expected, rel=0.05)


def test_horizon_frame() -> None:
    road = StubRoad()
    ego = _drive(road)
    params = replace(NO_NOISE, sensor="horizon")
    stamp = int(frame_stamps(ego, params)[3])
    frame, rays = simulate_frame(road, ego, None, params, np.random.default_rng(0), stamp_ns=stamp)
    assert rays == 24_000
    assert len(frame) > 10_000
    assert np.all(in_field_of_view(params, frame.xyz_sensor_m.astype(np.float64) * 0.999))
    # six lasers fire together: a firing time occurs up to six times (upper lasers of the
    # pitched-down sensor look over the horizon and return nothing)
    _, counts = np.unique(frame.time_ns, return_counts=True)
    assert counts.max() <= 6
    assert np.median(counts) >= 3


def test_vehicle_faces_plate_body_and_dark_underbody() -> None:
    from lidar2xodr.simulation.lidar import _box_hits

    # a 4.5 x 1.8 x 1.5 m car 10 m ahead (box from the road up), rays at three heights
    heights = np.array([0.10, 0.375, 1.20])
    origin = np.stack([np.zeros(3), np.zeros(3), heights], axis=1)
    dirs = np.tile([1.0, 0.0, 0.0], (3, 1))
    centre = np.tile([10.0, 0.0, 0.75], (3, 1))
    size = np.array([4.5, 1.8, 1.5])
    lam, refl, _ = _box_hits(centre, np.zeros(3), size, origin, dirs)
    assert np.allclose(lam, 7.75)
    # tyre / underbody dark (never a marking), number plate retro-reflective, body colour
    assert refl.tolist() == [6.0, 220.0, -1.0]
