"""Object lists: ``vision_msgs/Detection3DArray`` detections as :class:`DetectedObject`."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from lidar2xodr.model import DetectedObject


def detected_object(time_ns: int, det: Any) -> DetectedObject:
    """One detection at ``time_ns`` in the message frame; velocity unknown (NaN)."""
    pose = det.bbox.center
    q = pose.orientation
    yaw = math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))
    class_name = "unknown"
    if det.results:
        first = det.results[0]
        hyp = getattr(first, "hypothesis", first)
        class_name = str(getattr(hyp, "class_id", getattr(hyp, "id", "unknown")))
    size = det.bbox.size
    return DetectedObject(
        time_ns,
        str(getattr(det, "id", "")),
        np.array([pose.position.x, pose.position.y, pose.position.z], dtype=np.float64),
        float(yaw),
        np.array([size.x, size.y, size.z], dtype=np.float64),
        np.full(3, np.nan),
        class_name,
    )
