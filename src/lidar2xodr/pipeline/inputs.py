"""The drive's inputs as the conductor needs them: every bag's poses before its LiDAR, the
fingerprint that decides whether a workspace can be reused, and the LiDAR frames streamed
from the bag readers (:mod:`lidar2xodr.io.bag`)."""

from __future__ import annotations

import hashlib
import json
import logging
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from lidar2xodr.config import Config, LivoxNoise, dump_config
from lidar2xodr.errors import InputError, WorkspaceError
from lidar2xodr.geo import LocalFrame
from lidar2xodr.model import FloatArray, LidarFrame, Segment, Trajectory, Transform
from lidar2xodr.segmentation.records import segment_to_json
from lidar2xodr.segmentation.workspace import Workspace

if TYPE_CHECKING:
    from lidar2xodr.io.bag import DriveReader
    from lidar2xodr.io.osm import Corridor

log = logging.getLogger(__name__)

#: Topic role -> topic name given by the user (None: chosen by the reader).
Topics = Mapping[str, str | None]


@dataclass(frozen=True, slots=True)
class BagOptions:
    """How the bags are read: ``lidar_time_offset_s`` added to every LiDAR stamp; sensor
    ranges sticking out of the shared span by less than ``clock_tolerance_s`` are no partial
    overlap (:mod:`lidar2xodr.io.bag.clocks`); ``odom_origin`` (lat_deg, lon_deg, alt_m) of
    the nav_msgs/Odometry frame; ``base_frame``: the vehicle frame the sensors are resolved
    to (None: the root of ``/tf_static``; see :class:`~lidar2xodr.io.bag.DriveReader`); the
    IMU samples inside fix gaps longer than ``outage_gap_s`` are kept (issue 17; None: not)."""

    lidar_time_offset_s: float = 0.0
    clock_tolerance_s: float = 1.0
    odom_origin: tuple[float, float, float] | None = None
    base_frame: str | None = None
    outage_gap_s: float | None = None


@dataclass(frozen=True, slots=True)
class BagPoses:
    """One recording's cheap part, read before its LiDAR: poses (WGS84) and extrinsic.

    ``paths``: its bags (one, or the pieces of a split recording, in time order).
    ``span_ns``: (start, end) header time the LiDAR, GNSS and IMU all cover when their
    ranges overlap only in part (poses and frames outside are not used); None otherwise.
    """

    paths: tuple[Path, ...]
    name: str
    trajectory: Trajectory
    extrinsic: Transform
    span_ns: tuple[int, int] | None = None


def recordings(bags: Sequence[Path], *, gap_s: float) -> list[tuple[Path, ...]]:
    """The bags grouped into recordings: bags whose time ranges overlap or follow each
    other within ``gap_s`` (a split recording, or one bag per sensor) are one recording,
    read together and merged by time; given in any order. One bag is one recording.

    Two bags that each hold a whole drive (LiDAR and poses) and overlap by more than
    ``gap_s`` are two vehicles driving at the same time, so separate recordings (merged,
    their poses would zigzag between the two cars)."""
    if len(bags) < 2:
        return [tuple(Path(b) for b in bags)]
    from lidar2xodr.io.bag import bag_is_drive, bag_time_range

    ranges = sorted((*bag_time_range(Path(b)), str(b), Path(b)) for b in bags)
    gap_ns = round(gap_s * 1e9)
    groups: list[list[tuple[int, int, bool, Path]]] = []
    for start, end, _, path in ranges:
        whole = bag_is_drive(path)
        for group in groups:
            group_end = max(e for _, e, _, _ in group)
            other_car = whole and any(
                w and start < e - gap_ns and s < end - gap_ns for s, e, w, _ in group
            )
            if start <= group_end + gap_ns and not other_car:
                group.append((start, end, whole, path))
                break
        else:
            groups.append([(start, end, whole, path)])
    for group in groups:
        if len(group) > 1:
            log.info(
                "one recording in %d bags: %s", len(group), ", ".join(str(g[3]) for g in group)
            )
    return [tuple(g[3] for g in group) for group in groups]


def recording_name(paths: Sequence[Path]) -> str:
    """The name of a recording in logs and the workspace: its bags, comma-separated."""
    return ", ".join(str(p) for p in paths)


def read_poses(
    paths: Sequence[Path], topics: Topics, calib: Path | None, *, options: BagOptions = BagOptions()
) -> BagPoses:
    """The GNSS/INS trajectory and the LiDAR extrinsic of one recording, after the check
    of its clocks (disjoint: :class:`~lidar2xodr.errors.BagError`; in part: the poses of
    the shared span alone, with a warning)."""
    name = recording_name(paths)
    with _reader(paths, topics, calib, options=options) as reader:
        span = reader.clock_span(tolerance_s=options.clock_tolerance_s)
        trajectory = reader.read_trajectory(outage_gap_s=options.outage_gap_s)
        extrinsic = reader.extrinsic()
    span_ns = (span.start_ns, span.end_ns) if span.partial else None
    if span_ns is not None:
        keep = (trajectory.time_ns >= span_ns[0]) & (trajectory.time_ns <= span_ns[1])
        trajectory = trajectory.slice(np.flatnonzero(keep))
    if len(trajectory) == 0:
        raise InputError(f"{name}: no usable GNSS pose")
    return BagPoses(tuple(Path(p) for p in paths), name, trajectory, extrinsic, span_ns)


def lidar_frames(
    bag: BagPoses,
    topics: Topics,
    calib: Path | None,
    *,
    noise: LivoxNoise = "off",
    options: BagOptions = BagOptions(),
    between_ns: tuple[int, int] | None = None,
) -> Iterator[LidarFrame]:
    """The recording's LiDAR frames in time order, read once (only those in its
    ``span_ns``, and with ``between_ns`` (start, end) only those of that bag-time range);
    Livox tag noise of confidence ``noise`` or more dropped."""
    start_ns, end_ns = between_ns if between_ns is not None else (None, None)
    with _reader(bag.paths, topics, calib, noise=noise, options=options) as reader:
        for frame in reader.iter_lidar_frames(start_ns, end_ns):
            if bag.span_ns is None or bag.span_ns[0] <= frame.stamp_ns <= bag.span_ns[1]:
                yield frame


def _reader(
    paths: Sequence[Path],
    topics: Topics,
    calib: Path | None,
    *,
    noise: LivoxNoise = "off",
    options: BagOptions,
) -> DriveReader:
    from lidar2xodr.io.bag import DriveReader

    return DriveReader(
        list(paths),
        lidar_topic=topics["lidar"],
        fix_topic=topics["fix"],
        imu_topic=topics["imu"],
        odom_topic=topics["odom"],
        calib=calib,
        lidar_noise=noise,
        lidar_time_offset_s=options.lidar_time_offset_s,
        odom_origin=options.odom_origin,
        base_frame=options.base_frame,
    )


def _positions(bags: Sequence[BagPoses]) -> tuple[FloatArray, FloatArray]:
    """(lat_deg, lon_deg) of every GNSS position of the drive."""
    lat = np.concatenate([b.trajectory.lat_deg for b in bags])
    lon = np.concatenate([b.trajectory.lon_deg for b in bags])
    return lat, lon


def frame_of(bags: Sequence[BagPoses]) -> LocalFrame:
    """The local tmerc around all GNSS positions of the drive (rounded, reproducible)."""
    return LocalFrame.around(*_positions(bags))


def corridor_of(bags: Sequence[BagPoses], *, margin_m: float) -> Corridor | None:
    """The box of all GNSS positions of the drive grown by ``margin_m``: the OSM ways the
    segments can need (issue 18: a state or country extract is read for this box only)."""
    lat, lon = _positions(bags)
    ok = np.isfinite(lat) & np.isfinite(lon)
    if not ok.any():
        return None
    from lidar2xodr.io.osm import Corridor

    return Corridor.around(lat[ok].tolist(), lon[ok].tolist(), margin_m)


def fingerprint(
    bags: Sequence[Path], osm: Path, config: Config, topics: Topics, calib: Path | None
) -> dict[str, Any]:
    """What the segments depend on: input files (size, mtime), topics, config."""
    return {
        "bags": [_file_stamp(Path(b)) for b in bags],
        "osm": _file_stamp(Path(osm)),
        "calib": _file_stamp(calib) if calib is not None else None,
        "topics": dict(topics),
        "config_sha256": hashlib.sha256(dump_config(config).encode()).hexdigest(),
    }


def _file_stamp(path: Path) -> list[Any]:
    if not path.exists():
        raise InputError(f"{path}: no such file or folder")
    files = sorted(path.rglob("*")) if path.is_dir() else [path]
    stats = [f.stat() for f in files if f.is_file()]
    size = sum(s.st_size for s in stats)
    mtime_ns = max((s.st_mtime_ns for s in stats), default=0)
    return [str(path.resolve()), size, mtime_ns]


def previous(workspace: Path | str, stamp: Mapping[str, Any], *, force: bool) -> Workspace | None:
    """The workspace already in ``workspace`` when it can be reused in whole or in part;
    None when there is none or ``force`` rebuilds it.

    Reusable are workspaces built from the same inputs, finished or not, and those that
    differ in their bags alone (a drive added or removed, issue 16 item 5): their segments
    no bag change touches are kept (:func:`kept_segments`). One built from another OSM map,
    config, calibration or topics is only replaced with ``force``.
    """
    if force or not Workspace.exists(workspace):
        return None
    existing = Workspace.open(workspace)
    if _without_bags(existing.inputs) != _without_bags(stamp):
        raise WorkspaceError(
            f"{workspace}: a workspace built from other inputs; use --force to rebuild it"
        )
    return existing


def _without_bags(stamp: Mapping[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in stamp.items() if k != "bags"}


def bag_stamps(paths: Sequence[Path]) -> list[list[Any]]:
    """The fingerprint entries of a recording's bags (see :func:`fingerprint`)."""
    return [_file_stamp(Path(p)) for p in paths]


def kept_segments(
    existing: Workspace,
    segments: Sequence[Segment],
    frame: LocalFrame,
    recordings: Mapping[str, Sequence[Path]],
) -> set[str]:
    """Ids of the ``segments`` whose stored data is what segmenting them again would give
    (issue 16 item 5): same map frame, the segment listed in the manifest (written in
    whole) with an equal definition (edge, passes, origin, crop), and every bag of its
    passes unchanged since (``recordings``: recording name -> its bags). Their data and
    results stay as they are; the others are segmented and extracted again."""
    if existing.frame != frame:
        log.info("%s: the map frame moved, every segment again", existing.location)
        return set()
    manifest = existing.manifest()
    before = {tuple(s) for s in existing.inputs.get("bags", [])}
    same_bags = {
        name: all(tuple(s) in before for s in bag_stamps(paths))
        for name, paths in recordings.items()
    }
    kept: set[str] = set()
    for segment in segments:
        if segment.id not in manifest or not all(same_bags[p.bag] for p in segment.passes):
            continue
        try:
            stored = existing.read_segment(segment.id)
        except WorkspaceError:
            continue
        if _as_json(stored) == _as_json(segment):
            kept.add(segment.id)
    return kept


def _as_json(segment: Segment) -> Any:
    """The segment as its JSON file holds it (tuples as lists)."""
    return json.loads(json.dumps(segment_to_json(segment)))
