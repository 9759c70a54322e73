"""Topics of a drive and the choice of one topic per role (LiDAR, GNSS, IMU, odometry, objects)."""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass

from lidar2xodr.errors import BagError
from lidar2xodr.io.bag.typestore import (
    CUSTOM_MSGS,
    DETECTIONS,
    IMU,
    NAVSATFIX,
    ODOMETRY,
    POINTCLOUD2,
)

log = logging.getLogger(__name__)

ROLE_TYPES: dict[str, tuple[str, ...]] = {
    "lidar": (POINTCLOUD2, *CUSTOM_MSGS),
    "fix": (NAVSATFIX,),
    "imu": (IMU,),
    "odometry": (ODOMETRY,),
    "objects": (DETECTIONS,),
}


@dataclass(frozen=True, slots=True)
class TopicInfo:
    """One topic of the drive: ``count`` messages, ``rate_hz`` mean over the bag duration."""

    name: str
    msgtype: str
    count: int
    rate_hz: float


@dataclass(frozen=True, slots=True)
class TopicSelection:
    """The topic used for each role (None: the bag has none)."""

    lidar: str | None
    fix: str | None
    imu: str | None
    odometry: str | None
    objects: str | None


def rate_hz(count: int, duration_s: float) -> float:
    """Mean message rate of ``count`` messages over ``duration_s``."""
    return float(max(count - 1, 0) / duration_s) if count > 1 else 0.0


def listing(topics: Sequence[TopicInfo]) -> str:
    """``topics: /a [type], ...`` for error messages."""
    return "topics: " + (", ".join(f"{t.name} [{t.msgtype}]" for t in topics) or "none")


def pick_topic(
    topics: Sequence[TopicInfo],
    role: str,
    override: str | None,
    *,
    types: tuple[str, ...],
    where: str,
) -> str | None:
    """The topic of ``role``: ``override`` (must exist, with one of ``types``), else the
    topic of ``types`` with most messages; None when there is none."""
    if override is not None:
        info = next((t for t in topics if t.name == override), None)
        if info is None:
            msg = f"{where}: topic {override} not found; {listing(topics)}"
            raise BagError(msg)
        if info.msgtype not in types:
            expected = " or ".join(types)
            msg = f"{where}: topic {override} has type {info.msgtype}, expected {expected}"
            raise BagError(msg)
        return override
    candidates = [t for t in topics if t.msgtype in types and t.count > 0]
    if not candidates:
        return None
    best = max(candidates, key=lambda t: t.count)
    if len(candidates) > 1:
        log.info("%s: %d %s topics, using %s", where, len(candidates), role, best.name)
    return best.name
