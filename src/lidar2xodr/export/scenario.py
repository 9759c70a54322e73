"""The recorded traffic as OpenSCENARIO on our map (paper IV, "OpenSCENARIO").

Ego poses come from the GNSS/INS, objects from the series sensors' object list in the vehicle
frame. Both are moved into the map frame with the same local transverse Mercator as the map
(:func:`lidar2xodr.geo.trajectory_to_map`), so that vehicles land in the right lane.
"""

from __future__ import annotations

import re
from collections import defaultdict
from collections.abc import Iterable, Sequence

import numpy as np

from lidar2xodr.geo import LocalFrame, interpolate_poses, trajectory_to_map, yaw_of
from lidar2xodr.model import DetectedObject, PoseSeries, Trajectory, quat_to_matrix
from lidar2xodr.model.openscenario import EntityTrack, Scenario

_NS_PER_S = 1e9


def ego_track(
    poses: PoseSeries,
    *,
    t0_ns: int,
    size_m: tuple[float, float, float],
    rear_axle_to_centre_m: float,
    step_s: float,
) -> EntityTrack:
    """The ego's track, resampled every ``step_s`` (base_link = rear axle on the ground)."""
    times_ns = _resample_times(poses.time_ns, step_s)
    position, rotation = interpolate_poses(poses, times_ns)
    return EntityTrack(
        name="ego",
        category="car",
        size_m=size_m,
        time_s=(times_ns - t0_ns) / _NS_PER_S,
        xyz_m=position,
        heading_rad=np.unwrap(yaw_of(rotation)),
        centre_x_m=rear_axle_to_centre_m,
    )


def object_tracks(
    samples: Iterable[tuple[int, Sequence[DetectedObject]]],
    poses: PoseSeries,
    *,
    t0_ns: int,
    min_track_s: float,
) -> list[EntityTrack]:
    """One track per object id, in the map frame; tracks shorter than ``min_track_s`` dropped.

    An object's box centre (base_link) is moved into the map with the ego pose interpolated
    to the object's time; its height is put on the ground (box centre minus half height).
    """
    by_id: dict[str, list[DetectedObject]] = defaultdict(list)
    for _, objects in samples:
        for obj in objects:
            by_id[obj.track_id].append(obj)
    tracks = []
    for track_id in sorted(by_id, key=_natural_key):
        observations = sorted(by_id[track_id], key=lambda o: o.time_ns)
        times = np.array([o.time_ns for o in observations], dtype=np.int64)
        if (times[-1] - times[0]) / _NS_PER_S < min_track_s:
            continue
        tracks.append(_object_track(track_id, observations, times, poses, t0_ns))
    return tracks


def _object_track(
    track_id: str,
    observations: Sequence[DetectedObject],
    times_ns: np.ndarray,
    poses: PoseSeries,
    t0_ns: int,
) -> EntityTrack:
    ego_pos, ego_rot = interpolate_poses(poses, times_ns)
    local = np.array([o.position_m for o in observations], dtype=np.float64)
    size = np.median(np.array([o.size_m for o in observations]), axis=0)
    local[:, 2] -= size[2] / 2
    world = np.einsum("nij,nj->ni", quat_to_matrix(ego_rot), local) + ego_pos
    heading = yaw_of(ego_rot) + np.array([o.yaw_rad for o in observations])
    keep = np.concatenate([[True], np.diff(times_ns) > 0])
    return EntityTrack(
        name=f"obj_{_safe(track_id)}",
        category=_category(observations[0].class_name),
        size_m=(float(size[0]), float(size[1]), float(size[2])),
        time_s=(times_ns[keep] - t0_ns) / _NS_PER_S,
        xyz_m=world[keep],
        heading_rad=np.unwrap(heading[keep]),
    )


def build_scenario(
    trajectory: Trajectory,
    objects: Iterable[tuple[int, Sequence[DetectedObject]]],
    *,
    frame: LocalFrame,
    xodr_relpath: str,
    min_track_s: float = 2.0,
    ego_size_m: tuple[float, float, float] = (4.9, 2.0, 1.7),
    rear_axle_to_centre_m: float = 1.45,
    ego_step_s: float = 0.1,
    date: str = "2024-01-01T00:00:00",
) -> Scenario:
    """Ego and every tracked object as timed trajectories on the map ``xodr_relpath``."""
    poses = trajectory_to_map(trajectory, frame)
    t0_ns = int(poses.time_ns[0])
    ego = ego_track(
        poses,
        t0_ns=t0_ns,
        size_m=ego_size_m,
        rear_axle_to_centre_m=rear_axle_to_centre_m,
        step_s=ego_step_s,
    )
    others = object_tracks(objects, poses, t0_ns=t0_ns, min_track_s=min_track_s)
    return Scenario(xodr_path=xodr_relpath, tracks=(ego, *others), date=date)


def _resample_times(time_ns: np.ndarray, step_s: float) -> np.ndarray:
    step_ns = round(step_s * _NS_PER_S)
    return np.arange(int(time_ns[0]), int(time_ns[-1]) + 1, step_ns, dtype=np.int64)


def _category(class_name: str) -> str:
    name = class_name.lower()
    return name if name in ("car", "truck", "bus", "van") else "car"


def _safe(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9_]", "_", text)


def _natural_key(text: str) -> tuple[int, str]:
    return (int(text), "") if text.isdigit() else (1 << 62, text)
