"""The drive's inputs as the conductor needs them: every bag's poses before its LiDAR, the
fingerprint that decides whether a workspace can be reused, and the LiDAR frames streamed
from the bag readers (:mod:`lidar2xodr.io.bag`)."""

from __future__ import annotations

import hashlib
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from lidar2xodr.config import Config, LivoxNoise, dump_config
from lidar2xodr.errors import InputError, WorkspaceError
from lidar2xodr.geo import LocalFrame
from lidar2xodr.model import LidarFrame, Trajectory, Transform
from lidar2xodr.segmentation.workspace import Workspace

if TYPE_CHECKING:
    from lidar2xodr.io.bag import DriveReader

#: Topic role -> topic name given by the user (None: chosen by the reader).
Topics = Mapping[str, str | None]


@dataclass(frozen=True, slots=True)
class BagPoses:
    """One bag's cheap part, read before its LiDAR: poses (WGS84) and extrinsic."""

    path: Path
    name: str
    trajectory: Trajectory
    extrinsic: Transform


def read_poses(bag: Path, topics: Topics, calib: Path | None) -> BagPoses:
    """The GNSS/INS trajectory and the LiDAR extrinsic of one bag."""
    with _reader(bag, topics, calib) as reader:
        trajectory = reader.read_trajectory()
        extrinsic = reader.extrinsic()
    if len(trajectory) == 0:
        raise InputError(f"{bag}: no usable GNSS pose")
    return BagPoses(Path(bag), str(bag), trajectory, extrinsic)


def lidar_frames(
    bag: Path, topics: Topics, calib: Path | None, *, noise: LivoxNoise = "off"
) -> Iterator[LidarFrame]:
    """The bag's LiDAR frames in time order, read once; Livox tag noise of confidence
    ``noise`` or more dropped."""
    with _reader(bag, topics, calib, noise=noise) as reader:
        yield from reader.iter_lidar_frames()


def _reader(
    bag: Path, topics: Topics, calib: Path | None, *, noise: LivoxNoise = "off"
) -> DriveReader:
    from lidar2xodr.io.bag import DriveReader

    return DriveReader(
        [bag],
        lidar_topic=topics["lidar"],
        fix_topic=topics["fix"],
        imu_topic=topics["imu"],
        odom_topic=topics["odom"],
        calib=calib,
        lidar_noise=noise,
    )


def frame_of(bags: Sequence[BagPoses]) -> LocalFrame:
    """The local tmerc around all GNSS positions of the drive (rounded, reproducible)."""
    lat = np.concatenate([b.trajectory.lat_deg for b in bags])
    lon = np.concatenate([b.trajectory.lon_deg for b in bags])
    return LocalFrame.around(lat, lon)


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


def reusable(workspace: Path, stamp: dict[str, Any], *, force: bool) -> Workspace | None:
    """The finished workspace built from the same inputs; None when it is to be (re)built.

    A workspace from other inputs is only replaced with ``force``; an unfinished one from
    the same inputs (segmentation interrupted) is rebuilt.
    """
    if force or not (workspace / "workspace.json").exists():
        return None
    existing = Workspace.open(workspace)
    if existing.inputs != stamp:
        raise WorkspaceError(
            f"{workspace}: a workspace built from other inputs; use --force to rebuild it"
        )
    return existing if existing.segmented else None
