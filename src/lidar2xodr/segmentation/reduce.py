"""Point reduction while the bag is read (paper III-C, steps 2 and 3).

Both tests are made in base_link (REP-103: x forward, y left, z up), reached through the
extrinsic (base_link <- sensor):

- points higher than the sensor mounting height plus ``drop_above_sensor_m`` are dropped
  (bridges, signs, trees: never road markings);
- points farther to the side than the maximum road width plus ``lateral_margin_m`` are
  dropped. The ego lane is unknown yet, so the full road width is kept on *both* sides.

Kept points stay in the sensor frame with their own times, so extraction can de-skew them.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from lidar2xodr.model import LidarFrame, Transform, quat_to_matrix

BoolArray = NDArray[np.bool_]


def height_mask(
    xyz_sensor_m: NDArray[np.float32], *, extrinsic: Transform, drop_above_sensor_m: float
) -> tuple[BoolArray, NDArray[np.float32]]:
    """Points not above the sensor, and the lateral coordinate ``y_base`` of every point.

    ``xyz_sensor_m``: (N, 3) sensor frame. Returns the (N,) keep mask and (N,) y in base_link.
    """
    rot = quat_to_matrix(extrinsic.rotation_xyzw).astype(np.float32)
    shift = extrinsic.translation_m.astype(np.float32)
    yz_base = xyz_sensor_m @ rot[1:].T + shift[1:]
    keep = yz_base[:, 1] <= np.float32(extrinsic.translation_m[2] + drop_above_sensor_m)
    return keep, yz_base[:, 0]


def lateral_mask(
    y_base_m: NDArray[np.float32], *, max_road_width_m: float, lateral_margin_m: float
) -> BoolArray:
    """Points within the maximum road width (plus margin) on either side of the ego."""
    return np.abs(y_base_m) <= np.float32(max_road_width_m + lateral_margin_m)


def reduce_frame(
    frame: LidarFrame,
    *,
    extrinsic: Transform,
    max_road_width_m: float,
    drop_above_sensor_m: float,
    lateral_margin_m: float,
) -> LidarFrame:
    """The frame without the points above the sensor and beyond the lateral crop."""
    keep, y_base = height_mask(
        frame.xyz_sensor_m, extrinsic=extrinsic, drop_above_sensor_m=drop_above_sensor_m
    )
    keep &= lateral_mask(
        y_base, max_road_width_m=max_road_width_m, lateral_margin_m=lateral_margin_m
    )
    return LidarFrame(
        frame.stamp_ns,
        frame.xyz_sensor_m[keep],
        frame.intensity[keep],
        frame.time_ns[keep],
        frame.frame_id,
        frame.has_point_time,
        frame.dropped_nonfinite,
    )
