import numpy as np
import pytest

from lidar2xodr.geo import LocalFrame


def test_round_trip_and_true_length() -> None:
    frame = LocalFrame(48.78, 9.18)
    lat = np.array([48.78, 48.80, 48.75])
    lon = np.array([9.18, 9.25, 9.10])
    x, y = frame.to_xy(lat, lon)
    lat2, lon2 = frame.to_latlon(x, y)
    assert np.allclose(lat2, lat, atol=1e-10) and np.allclose(lon2, lon, atol=1e-10)
    # scale factor 1: a 6 km east-west line near the centre keeps its geodesic length
    from pyproj import Geod

    x, y = frame.to_xy([48.78, 48.78], [9.14, 9.22])
    _, _, geodesic_m = Geod(ellps="WGS84").inv(9.14, 48.78, 9.22, 48.78)
    assert abs(np.hypot(x[1] - x[0], y[1] - y[0]) - geodesic_m) < 0.01


def test_grid_yaw_offset_sign_east_of_centre() -> None:
    frame = LocalFrame(48.78, 9.18)
    # east of the central meridian (north hemisphere) true north leans towards the meridian:
    # in the grid it points slightly east of grid north... measured, not assumed:
    lat, lon = 48.78, 9.28
    x0, y0 = frame.to_xy(lat, lon)
    x1, y1 = frame.to_xy(lat + 0.01, lon)
    expected = np.arctan2(y1 - y0, x1 - x0) - np.pi / 2
    assert frame.grid_yaw_offset_rad(lat, lon) == pytest.approx(expected, abs=1e-6)
    assert frame.grid_yaw_offset_rad(48.78, 9.18) == pytest.approx(0.0, abs=1e-9)
    assert abs(frame.grid_yaw_offset_rad(lat, lon)) > 1e-4


def test_proj_string_round_trip() -> None:
    frame = LocalFrame.around([48.1, 48.3], [9.0, 9.4])
    assert LocalFrame.from_proj_string(frame.proj_string) == frame
    assert "+k=1" in frame.proj_string and "+type=crs" not in frame.proj_string


def test_trajectory_to_map_turns_heading_by_convergence() -> None:
    from lidar2xodr.geo import map_to_enu_orientation, trajectory_to_map, yaw_of
    from lidar2xodr.model import Trajectory

    frame = LocalFrame(48.78, 9.18)
    north_enu = np.array([[0.0, 0.0, np.sin(np.pi / 4), np.cos(np.pi / 4)]])  # yaw 90 deg
    traj = Trajectory(
        np.array([0]),
        np.array([48.78]),
        np.array([9.30]),
        np.array([300.0]),
        north_enu,
        np.array([0.02]),
    )
    poses = trajectory_to_map(traj, frame)
    # driving true north: in the grid the heading is the grid direction of true north
    x0, y0 = frame.to_xy(48.78, 9.30)
    x1, y1 = frame.to_xy(48.781, 9.30)
    assert yaw_of(poses.rotation_xyzw)[0] == pytest.approx(np.arctan2(y1 - y0, x1 - x0), abs=1e-6)
    assert poses.position_m[0, 2] == 300.0
    back = map_to_enu_orientation(poses.rotation_xyzw, 48.78, 9.30, frame)
    assert np.allclose(np.abs(np.sum(back * north_enu, axis=-1)), 1.0)


def test_interpolate_poses_linear_and_slerp() -> None:
    from lidar2xodr.geo import interpolate_poses, yaw_of
    from lidar2xodr.model import PoseSeries

    yaws = np.array([0.0, 0.4])
    rot = np.stack([np.zeros(2), np.zeros(2), np.sin(yaws / 2), np.cos(yaws / 2)], -1)
    poses = PoseSeries(np.array([0, 10_000_000]), np.array([[0.0, 0, 0], [0.3, 0.1, 0.0]]), rot)
    pos, q = interpolate_poses(poses, np.array([-5, 2_500_000, 10_000_000, 20_000_000]))
    assert np.allclose(pos[1], [0.075, 0.025, 0.0])
    assert np.allclose(pos[0], [0, 0, 0]) and np.allclose(pos[3], [0.3, 0.1, 0.0])
    assert np.allclose(yaw_of(q), [0.0, 0.1, 0.4, 0.4])
