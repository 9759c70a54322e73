"""Point reduction in base_link: above the sensor dropped, lateral crop (III-C 2-3)."""

from __future__ import annotations

import numpy as np

from lidar2xodr.model import LidarFrame, Transform
from lidar2xodr.segmentation.reduce import reduce_frame


def frame(xyz: list[list[float]]) -> LidarFrame:
    points = np.array(xyz, dtype=np.float32)
    n = len(points)
    return LidarFrame(7, points, np.arange(n, dtype=np.float32), 7 + np.arange(n), "lidar", True)


def test_points_above_the_sensor_and_beyond_the_road_width_are_dropped() -> None:
    extrinsic = Transform("base_link", "lidar", np.array([1.0, 0.0, 2.0]), np.array([0, 0, 0, 1.0]))
    points = [
        [10.0, 0.0, -2.0],  # road: kept
        [10.0, 0.0, 0.1],  # 2.1 m above base_link, above the sensor: dropped
        [10.0, 0.0, 0.0],  # exactly at sensor height: kept
        [10.0, 10.9, -2.0],  # inside 10 + 1 m: kept
        [10.0, -11.1, -2.0],  # outside on the right: dropped
        [10.0, 11.1, -2.0],  # outside on the left: dropped
    ]
    out = reduce_frame(
        frame(points),
        extrinsic=extrinsic,
        max_road_width_m=10.0,
        drop_above_sensor_m=0.0,
        lateral_margin_m=1.0,
    )
    np.testing.assert_array_equal(out.intensity, [0.0, 2.0, 3.0])
    np.testing.assert_array_equal(out.time_ns, [7, 9, 10])
    assert out.xyz_sensor_m.dtype == np.float32
    np.testing.assert_array_equal(out.xyz_sensor_m[0], [10.0, 0.0, -2.0])


def test_reduction_uses_the_extrinsic_rotation() -> None:
    """A sensor turned 90 degrees left: its x axis is base_link's y (lateral)."""
    half = np.radians(90.0) / 2
    extrinsic = Transform(
        "base_link",
        "lidar",
        np.array([0.0, 0.0, 1.5]),
        np.array([0, 0, np.sin(half), np.cos(half)]),
    )
    out = reduce_frame(
        frame([[5.0, 0.0, -1.5], [12.0, 0.0, -1.5], [0.0, 30.0, -1.5], [5.0, 0.0, 0.5]]),
        extrinsic=extrinsic,
        max_road_width_m=8.0,
        drop_above_sensor_m=0.25,
        lateral_margin_m=1.0,
    )
    # sensor x = 12 -> y_base 12 > 9: dropped; sensor y = 30 -> x_base -30: kept (no crop
    # along the road); z_sensor 0.5 -> 2.0 m, above 1.5 + 0.25: dropped
    np.testing.assert_array_equal(out.intensity, [0.0, 2.0])
