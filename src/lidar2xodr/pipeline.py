"""The method end to end, read as Fig. 2 of the paper: segment, extract per segment, export.

- :func:`segment_drive` (III-B, III-C reduction): poses of every bag -> map matching ->
  segments -> one streaming pass over the LiDAR that reduces each frame and routes it to its
  segment(s) -> the workspace.
- :func:`run_segments`: the segments as independent units of work on a pluggable executor
  (in-process, a local process pool, or Dask distributed), one code path; resumable.
- :func:`extract_task`: the unit of work of III-C to III-G for one segment.
"""

from __future__ import annotations

import hashlib
import logging
import os
import time
import uuid
from collections.abc import Callable, Iterator, Mapping, Sequence
from concurrent.futures import Future, ProcessPoolExecutor, as_completed
from contextlib import contextmanager
from dataclasses import dataclass, field, replace
from multiprocessing import get_context
from pathlib import Path
from typing import Any, Protocol, TypeGuard

import numpy as np
from numpy.typing import NDArray

from lidar2xodr.config import Config, SegmentationConfig, dump_config
from lidar2xodr.errors import InputError, WorkspaceError
from lidar2xodr.geo import LocalFrame, trajectory_to_map
from lidar2xodr.model import (
    IntArray,
    LidarFrame,
    OsmEdge,
    OsmNetwork,
    Pass,
    PoseSeries,
    Segment,
    SegmentData,
    SegmentResult,
    SegmentStatus,
    Trajectory,
    Transform,
)
from lidar2xodr.segmentation.matching import MatchResult, match_trajectory
from lidar2xodr.segmentation.reduce import height_mask, lateral_mask
from lidar2xodr.segmentation.segments import MatchedDrive, build_segments
from lidar2xodr.segmentation.workspace import SegmentRecord, Workspace, read_npz, write_npz

log = logging.getLogger(__name__)

#: ``progress(stage, done, total)``: called as work advances (the CLI draws a bar).
Progress = Callable[[str, float, float], None]

#: Statuses a resumed run does not redo (``force`` redoes them).
FINISHED = frozenset({SegmentStatus.DONE, SegmentStatus.FLAGGED, SegmentStatus.MANUAL})


# =========================================================================== segmentation
@dataclass(frozen=True, slots=True)
class _Bag:
    """One bag's cheap part: its poses (map frame) and extrinsic, read before the LiDAR."""

    path: Path
    name: str
    trajectory: Trajectory
    extrinsic: Transform
    poses: PoseSeries | None = None


def segment_drive(
    bags: Sequence[Path],
    osm: Path,
    workspace: Path,
    *,
    config: Config,
    lidar_topic: str | None = None,
    fix_topic: str | None = None,
    imu_topic: str | None = None,
    odom_topic: str | None = None,
    calib: Path | None = None,
    force: bool = False,
    progress: Progress | None = None,
) -> Workspace:
    """Build the segment store of a drive (paper III-B, and III-C steps 2-3 while reading).

    Every bag is one recording (a ROS 2 bag folder or a ROS 1 file). The poses are read
    first, map-matched and cut into segments; then the LiDAR of each bag is streamed once,
    each frame reduced and routed to the segments whose pass covers it (from
    ``frame_lead_s`` before the pass start, since the LiDAR looks ahead). A segment is
    written as soon as its last pass has ended, so memory does not grow with the drive.
    An existing workspace built from the same inputs is returned as it is, unless ``force``.
    """
    from lidar2xodr.io.osm import read_osm

    topics = {"lidar": lidar_topic, "fix": fix_topic, "imu": imu_topic, "odom": odom_topic}
    if not bags:
        raise InputError("no bag given")
    fingerprint = _fingerprint(bags, osm, config, topics, calib)
    reused = _reusable(workspace, fingerprint, force=force)
    if reused is not None:
        log.info("%s: segments already built from the same inputs", workspace)
        return reused
    network = read_osm(osm, highway_classes=config.profile.road_classes)
    read = [_read_poses(bag, topics, calib) for bag in bags]
    read.sort(key=lambda b: int(b.trajectory.time_ns[0]) if len(b.trajectory) else 0)
    frame = _frame_of(read)
    params = config.segmentation
    drives = [_match(bag, network, frame, config) for bag in read]
    segments = build_segments(
        [d for _, d in drives],
        network,
        frame,
        merge_window_h=params.merge_window_h,
        lane_width_m=config.profile.lanes.lane_width_m,
        link_lane_width_m=config.profile.lanes.link_lane_width_m,
        shoulder_width_m=config.profile.lanes.shoulder_width_m,
        default_lanes=params.default_lanes,
        default_link_lanes=params.default_link_lanes,
    )
    if not segments:
        names = ", ".join(b.name for b in read)
        raise InputError(f"{names}: no timestep matched an OSM edge of {osm}")
    store = Workspace.create(
        workspace,
        config=config,
        frame=frame,
        network=network,
        inputs=fingerprint,
        overwrite=True,
    )
    bags_by_name = {b.name: b for b, _ in drives}
    router = _Router(store, segments, bags_by_name, params)
    for bag, _ in drives:
        router.stream(bag, topics, calib, progress)
    router.finish()
    store.mark_segmented()
    log.info("%s: %d segments", workspace, len(segments))
    return store


def _fingerprint(
    bags: Sequence[Path],
    osm: Path,
    config: Config,
    topics: Mapping[str, str | None],
    calib: Path | None,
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


def _reusable(workspace: Path, fingerprint: dict[str, Any], *, force: bool) -> Workspace | None:
    """The finished workspace built from the same inputs; None when it is to be (re)built.

    A workspace from other inputs is only replaced with ``force``; an unfinished one from
    the same inputs (segmentation interrupted) is rebuilt.
    """
    if force or not (workspace / "workspace.json").exists():
        return None
    existing = Workspace.open(workspace)
    if existing.inputs != fingerprint:
        raise WorkspaceError(
            f"{workspace}: a workspace built from other inputs; use --force to rebuild it"
        )
    return existing if existing.segmented else None


def _read_poses(bag: Path, topics: Mapping[str, str | None], calib: Path | None) -> _Bag:
    from lidar2xodr.io.rosbag import DriveReader

    with DriveReader(
        [bag],
        lidar_topic=topics["lidar"],
        fix_topic=topics["fix"],
        imu_topic=topics["imu"],
        odom_topic=topics["odom"],
        calib=calib,
    ) as reader:
        trajectory = reader.read_trajectory()
        extrinsic = reader.extrinsic()
    if len(trajectory) == 0:
        raise InputError(f"{bag}: no usable GNSS pose")
    return _Bag(Path(bag), str(bag), trajectory, extrinsic)


def _frame_of(bags: Sequence[_Bag]) -> LocalFrame:
    """The local tmerc around all GNSS positions of the drive (rounded, reproducible)."""
    lat = np.concatenate([b.trajectory.lat_deg for b in bags])
    lon = np.concatenate([b.trajectory.lon_deg for b in bags])
    return LocalFrame.around(lat, lon)


def match_poses(
    poses: PoseSeries, network: OsmNetwork, frame: LocalFrame, *, config: Config
) -> MatchResult:
    """Paper III-B map matching with the config's parameters (the one place that maps them)."""
    params = config.segmentation
    return match_trajectory(
        poses,
        network,
        frame,
        radius_m=params.match_radius_m,
        heading_tolerance_deg=params.heading_tolerance_deg,
        distance_weight=params.distance_weight,
        heading_weight_m_per_rad=params.heading_weight_m_per_rad,
        continuity_penalty_m=params.continuity_penalty_m,
        layer_penalty_m=params.layer_penalty_m,
        continuity_gap_s=params.continuity_gap_s,
        along_weight=params.along_weight,
        branch_penalty_m=params.branch_penalty_m,
        branch_hops=params.branch_hops,
        road_classes=config.profile.road_classes,
    )


def _match(
    bag: _Bag, network: OsmNetwork, frame: LocalFrame, config: Config
) -> tuple[_Bag, MatchedDrive]:
    poses = trajectory_to_map(bag.trajectory, frame)
    match = match_poses(poses, network, frame, config=config)
    log.info(
        "%s: %d of %d timesteps matched (%.2f %%)",
        bag.name,
        len(match) - match.unmatched_count,
        len(match),
        100 * match.matched_share,
    )
    return replace(bag, poses=poses), MatchedDrive(bag.name, poses, match)


# --------------------------------------------------------------------------- routing
@dataclass(frozen=True, slots=True)
class _Window:
    """Frames with ``start_ns <= stamp < end_ns`` of one bag belong to ``segment``'s pass."""

    start_ns: int
    end_ns: int
    segment: Segment
    one_pass: Pass


@dataclass(slots=True)
class _Buffer:
    """Reduced points gathered for one segment until its last pass has ended."""

    extrinsic: Transform
    remaining_passes: int
    xyz: list[NDArray[np.float32]] = field(default_factory=list)
    intensity: list[NDArray[np.float32]] = field(default_factory=list)
    time_ns: list[IntArray] = field(default_factory=list)
    spilled: list[Path] = field(default_factory=list)
    frames: int = 0


class _Router:
    """Routes reduced LiDAR frames to segment buffers and writes each finished segment."""

    def __init__(
        self,
        store: Workspace,
        segments: Sequence[Segment],
        bags: Mapping[str, _Bag],
        params: SegmentationConfig,
    ) -> None:
        self._store = store
        self._bags = bags
        self._params = params
        lead_ns = int(params.frame_lead_s * 1e9)
        self._windows: dict[str, list[_Window]] = {}
        for segment in segments:
            for p in segment.passes:
                window = _Window(p.start_ns - lead_ns, p.end_ns, segment, p)
                self._windows.setdefault(p.bag, []).append(window)
        for windows in self._windows.values():
            windows.sort(key=lambda w: (w.start_ns, w.segment.id))
        self._buffers = {
            s.id: _Buffer(bags[s.passes[0].bag].extrinsic, len(s.passes)) for s in segments
        }
        self._segments = {s.id: s for s in segments}
        self._records: list[SegmentRecord] = []

    def stream(
        self,
        bag: _Bag,
        topics: Mapping[str, str | None],
        calib: Path | None,
        progress: Progress | None,
    ) -> None:
        """Read the bag's LiDAR once, in time order, routing every frame."""
        from lidar2xodr.io.rosbag import DriveReader

        windows = self._windows.get(bag.name, [])
        if not windows:
            return
        first_ns, last_ns = windows[0].start_ns, max(w.end_ns for w in windows)
        active: list[_Window] = []
        upcoming = iter(windows)
        pending = next(upcoming, None)
        with DriveReader(
            [bag.path],
            lidar_topic=topics["lidar"],
            fix_topic=topics["fix"],
            imu_topic=topics["imu"],
            odom_topic=topics["odom"],
            calib=calib,
        ) as reader:
            for frame in reader.iter_lidar_frames():
                stamp = frame.stamp_ns
                while pending is not None and pending.start_ns <= stamp:
                    active.append(pending)
                    pending = next(upcoming, None)
                for window in [w for w in active if w.end_ns <= stamp]:
                    active.remove(window)
                    self._close(window)
                if active:
                    self._route(frame, active, bag.extrinsic)
                if progress is not None:
                    done_s = (min(stamp, last_ns) - first_ns) / 1e9
                    progress(f"lidar {bag.name}", max(done_s, 0.0), (last_ns - first_ns) / 1e9)
        for window in active:
            self._close(window)
        while pending is not None:
            self._close(pending)
            pending = next(upcoming, None)

    def _route(self, frame: LidarFrame, active: Sequence[_Window], extrinsic: Transform) -> None:
        keep_height, y_base = height_mask(
            frame.xyz_sensor_m,
            extrinsic=extrinsic,
            drop_above_sensor_m=self._params.drop_above_sensor_m,
        )
        for window in active:
            keep = keep_height & lateral_mask(
                y_base,
                max_road_width_m=window.segment.max_road_width_m,
                lateral_margin_m=self._params.lateral_margin_m,
            )
            buffer = self._buffers[window.segment.id]
            xyz = frame.xyz_sensor_m[keep]
            if buffer.extrinsic is not extrinsic:
                xyz = _to_sensor(xyz, extrinsic, buffer.extrinsic)
            buffer.xyz.append(xyz)
            buffer.intensity.append(frame.intensity[keep])
            buffer.time_ns.append(frame.time_ns[keep])
            buffer.frames += 1

    def _close(self, window: _Window) -> None:
        """A pass ended: write the segment if it was its last pass, else spill to disk."""
        buffer = self._buffers[window.segment.id]
        buffer.remaining_passes -= 1
        if buffer.remaining_passes > 0:
            self._spill(window.segment.id, buffer)
        else:
            self._write(window.segment, buffer)
            del self._buffers[window.segment.id]

    def _spill(self, segment_id: str, buffer: _Buffer) -> None:
        path = self._store.path / "segments" / f".{segment_id}.part{len(buffer.spilled)}.npz"
        write_npz(path, _concatenated(buffer))
        buffer.spilled.append(path)
        buffer.xyz, buffer.intensity, buffer.time_ns = [], [], []

    def _write(self, segment: Segment, buffer: _Buffer) -> None:
        parts = [read_npz(p) for p in buffer.spilled]
        parts.append(_concatenated(buffer))
        arrays = {k: np.concatenate([p[k] for p in parts]) for k in parts[-1]}
        data = SegmentData(
            segment,
            self._poses_of(segment),
            buffer.extrinsic,
            arrays["xyz_sensor_m"],
            arrays["intensity"],
            arrays["time_ns"],
        )
        self._store.write_segment_data(data)
        for path in buffer.spilled:
            path.unlink(missing_ok=True)
        self._records.append(
            SegmentRecord(
                segment.id,
                segment.edge.way_id,
                segment.edge.id,
                segment.length_m,
                len(segment.passes),
                buffer.frames,
                int(arrays["time_ns"].size),
            )
        )

    def _poses_of(self, segment: Segment) -> PoseSeries:
        """The poses of every pass plus the margins (lead before, margin on both sides)."""
        before_ns = int((self._params.frame_lead_s + self._params.pose_margin_s) * 1e9)
        after_ns = int(self._params.pose_margin_s * 1e9)
        pieces = []
        for p in segment.passes:
            poses = self._bags[p.bag].poses
            assert poses is not None
            lo, hi = np.searchsorted(poses.time_ns, [p.start_ns - before_ns, p.end_ns + after_ns])
            pieces.append((poses, slice(int(lo), int(hi) + 1)))
        return PoseSeries(
            np.concatenate([s.time_ns[i] for s, i in pieces]),
            np.concatenate([s.position_m[i] for s, i in pieces]),
            np.concatenate([s.rotation_xyzw[i] for s, i in pieces]),
        )

    def finish(self) -> None:
        """Write the manifest (time order) once every segment is on disk."""
        order = {s: i for i, s in enumerate(self._segments)}
        self._records.sort(key=lambda r: order[r.id])
        self._store.update_manifest(self._records)


def _concatenated(buffer: _Buffer) -> dict[str, NDArray[Any]]:
    return {
        "xyz_sensor_m": np.concatenate(buffer.xyz or [np.zeros((0, 3), np.float32)]),
        "intensity": np.concatenate(buffer.intensity or [np.zeros(0, np.float32)]),
        "time_ns": np.concatenate(buffer.time_ns or [np.zeros(0, np.int64)]),
    }


def _to_sensor(
    xyz: NDArray[np.float32], source: Transform, target: Transform
) -> NDArray[np.float32]:
    """Points of one bag's sensor frame in another bag's sensor frame (same base_link)."""
    if np.array_equal(source.translation_m, target.translation_m) and np.array_equal(
        source.rotation_xyzw, target.rotation_xyzw
    ):
        return xyz
    moved = (target.inverse() @ source).apply(xyz.astype(np.float64))
    return moved.astype(np.float32)


# =========================================================================== executor
@dataclass(frozen=True, slots=True)
class SegmentOutcome:
    """What one unit of work reports back to the parent (goes into the manifest)."""

    status: SegmentStatus
    reason: str = ""
    time_s: float = 0.0
    quality: Mapping[str, float | int | str] = field(default_factory=dict)
    flags: tuple[str, ...] = ()


#: A unit of work: (workspace folder or fsspec URL, segment id) -> outcome; top-level and
#: picklable (workers on other machines open the workspace through the URL).
SegmentTask = Callable[[str, str], SegmentOutcome]


class _Executor(Protocol):
    def run(
        self, task: SegmentTask, workspace: str, segment_ids: Sequence[str]
    ) -> Iterator[tuple[str, SegmentOutcome | Exception]]:
        """(segment id, outcome or the exception it raised), in completion order."""
        ...


class _Inline:
    """jobs=1: in this process, one segment after the other."""

    def run(
        self, task: SegmentTask, workspace: str, segment_ids: Sequence[str]
    ) -> Iterator[tuple[str, SegmentOutcome | Exception]]:
        for segment_id in segment_ids:
            try:
                yield segment_id, task(workspace, segment_id)
            except Exception as err:  # recorded as the segment's failure
                yield segment_id, err


class _Pool:
    """jobs=N: a local process pool (spawned workers: safe next to threads)."""

    def __init__(self, jobs: int) -> None:
        self._jobs = jobs

    def run(
        self, task: SegmentTask, workspace: str, segment_ids: Sequence[str]
    ) -> Iterator[tuple[str, SegmentOutcome | Exception]]:
        with ProcessPoolExecutor(self._jobs, mp_context=get_context("spawn")) as pool:
            futures: dict[Future[SegmentOutcome], str] = {
                pool.submit(task, workspace, s): s for s in segment_ids
            }
            try:
                for future in as_completed(futures):
                    yield futures[future], _outcome_of(future)
            finally:
                for future in futures:
                    future.cancel()


class _Dask:
    """A Dask distributed client: an existing scheduler or a local cluster started here."""

    def __init__(self, scheduler: str | None, workers: int | None) -> None:
        self._scheduler = scheduler
        self._workers = workers

    def run(
        self, task: SegmentTask, workspace: str, segment_ids: Sequence[str]
    ) -> Iterator[tuple[str, SegmentOutcome | Exception]]:
        from distributed import Client, LocalCluster
        from distributed import as_completed as dask_completed

        run = uuid.uuid4().hex[:12]
        with _dask_client(Client, LocalCluster, self._scheduler, self._workers) as client:
            futures = {
                client.submit(task, workspace, s, pure=False, key=f"segment-{s}-{run}"): s
                for s in segment_ids
            }
            for future in dask_completed(list(futures)):  # type: ignore[no-untyped-call]
                try:
                    outcome: SegmentOutcome | Exception = future.result()
                except Exception as err:  # recorded as the segment's failure
                    outcome = err
                yield futures[future], outcome


@contextmanager
def _dask_client(
    client_cls: Any, cluster_cls: Any, scheduler: str | None, workers: int | None
) -> Iterator[Any]:
    if scheduler is not None:
        with client_cls(scheduler) as client:
            yield client
        return
    with (
        cluster_cls(
            n_workers=workers or 1,
            threads_per_worker=1,
            processes=True,
            host="127.0.0.1",
            dashboard_address=None,
        ) as cluster,
        client_cls(cluster) as client,
    ):
        yield client


def _outcome_of(future: Future[SegmentOutcome]) -> SegmentOutcome | Exception:
    try:
        return future.result()
    except Exception as err:  # recorded as the segment's failure
        return err


def make_executor(
    *, jobs: int | None = None, scheduler: str | None = None, dask_workers: int | None = None
) -> _Executor:
    """The executor for the options: Dask if a scheduler or Dask workers are given, else a
    process pool of ``jobs`` workers (default: all cores), in-process for ``jobs=1``."""
    if scheduler is not None or dask_workers is not None:
        if dask_workers is not None and dask_workers < 1:
            raise InputError(f"--dask-workers must be at least 1, got {dask_workers}")
        return _Dask(scheduler, dask_workers)
    count = jobs if jobs is not None else (os.cpu_count() or 1)
    if count < 1:
        raise InputError(f"--jobs must be at least 1, got {count}")
    return _Inline() if count == 1 else _Pool(count)


def run_segments(
    workspace: Workspace,
    task: SegmentTask,
    segment_ids: Sequence[str] | None = None,
    *,
    jobs: int | None = None,
    scheduler: str | None = None,
    dask_workers: int | None = None,
    force: bool = False,
    progress: Progress | None = None,
) -> dict[str, SegmentOutcome]:
    """Run ``task`` on segments (default: all) and record every outcome in the manifest.

    Segments already done, flagged or manual are skipped unless ``force`` (resume). A task
    that raises is recorded as failed with the exception text as reason; the run goes on.
    Only this (parent) process writes the manifest, once per outcome as it arrives, so a
    run killed at any time resumes where it stopped. Returns the outcomes of the segments
    run (skipped ones are not included). The workspace may live behind an fsspec URL; the
    tasks get :attr:`Workspace.location` (the folder or the URL) to open it.
    """
    manifest = workspace.manifest()
    wanted = list(manifest) if segment_ids is None else list(segment_ids)
    unknown = [s for s in wanted if s not in manifest]
    if unknown:
        raise WorkspaceError(f"{workspace.location}: unknown segments: {', '.join(unknown)}")
    todo = [s for s in wanted if force or manifest[s].status not in FINISHED]
    log.info(
        "%s: %d segments to run, %d skipped",
        workspace.location,
        len(todo),
        len(wanted) - len(todo),
    )
    outcomes: dict[str, SegmentOutcome] = {}
    if not todo:
        return outcomes
    executor = make_executor(jobs=jobs, scheduler=scheduler, dask_workers=dask_workers)
    for segment_id, result in executor.run(task, workspace.location, todo):
        outcome = result if isinstance(result, SegmentOutcome) else _failure(segment_id, result)
        if outcome.status is SegmentStatus.FAILED:
            workspace.delete_result(segment_id)
        workspace.update_manifest([_record(manifest[segment_id], outcome)])
        outcomes[segment_id] = outcome
        if progress is not None:
            progress("segments", len(outcomes), len(todo))
    return outcomes


def _failure(segment_id: str, err: BaseException) -> SegmentOutcome:
    from lidar2xodr.errors import SegmentError

    reason = str(err) if isinstance(err, SegmentError) else f"{type(err).__name__}: {err}"
    log.warning("segment %s failed: %s", segment_id, reason)
    return SegmentOutcome(SegmentStatus.FAILED, reason)


def _record(record: SegmentRecord, outcome: SegmentOutcome) -> SegmentRecord:
    stripes = outcome.quality.get("stripes", 0)
    return replace(
        record,
        status=outcome.status,
        reason=outcome.reason,
        flags=outcome.flags,
        stripes=stripes if isinstance(stripes, int) else 0,
        time_s=float(outcome.time_s),
    )


def extract_task(workspace_path: str, segment_id: str) -> SegmentOutcome:
    """The unit of work of paper III-C to III-G: extract one segment, write its result.

    ``workspace_path`` is a folder or an fsspec URL (see :meth:`Workspace.open`). Raises
    :class:`~lidar2xodr.errors.SegmentError` when the segment cannot be done (the executor
    records it as failed with that reason).
    """
    from lidar2xodr.extraction import extract_segment

    start_s = time.perf_counter()
    workspace = Workspace.open(workspace_path)
    data = workspace.read_segment_data(segment_id)
    result = extract_segment(
        data, profile=workspace.config.profile, params=workspace.config.extraction
    )
    workspace.write_result(result)
    flags = (result.reason,) if result.status is SegmentStatus.FLAGGED and result.reason else ()
    return SegmentOutcome(
        result.status, result.reason, time.perf_counter() - start_s, dict(result.quality), flags
    )


def neighbour_task(workspace_path: str, segment_id: str) -> SegmentOutcome:
    """Second chance for a failed or ambiguous segment: extract again with the results of
    the segments before and after it (issue 5, beyond the paper)."""
    from lidar2xodr.extraction import extract_segment

    start_s = time.perf_counter()
    workspace = Workspace.open(workspace_path)
    neighbours = [
        result
        for other in _neighbour_ids(workspace, segment_id)
        if _usable(result := workspace.read_result(other))
    ]
    data = workspace.read_segment_data(segment_id)
    result = extract_segment(
        data,
        profile=workspace.config.profile,
        params=workspace.config.extraction,
        neighbours=neighbours,
    )
    workspace.write_result(result)
    flags = (result.reason,) if result.status is SegmentStatus.FLAGGED and result.reason else ()
    return SegmentOutcome(
        result.status, result.reason, time.perf_counter() - start_s, dict(result.quality), flags
    )


def _neighbour_ids(workspace: Workspace, segment_id: str) -> list[str]:
    """Segments sharing an OSM node with this one (the graph neighbours), else time order."""
    ids = workspace.segment_ids()
    return _neighbours_of(segment_id, ids, {i: workspace.read_segment(i).edge for i in ids})


def _neighbours_of(segment_id: str, ids: Sequence[str], edges: Mapping[str, OsmEdge]) -> list[str]:
    """:func:`_neighbour_ids` from the segment ids in time order and their edges."""
    nodes = {edges[segment_id].from_node, edges[segment_id].to_node}
    linked = [
        other
        for other in ids
        if other != segment_id and {edges[other].from_node, edges[other].to_node} & nodes
    ]
    if linked:
        return linked
    k = list(ids).index(segment_id)
    return [ids[i] for i in (k - 1, k + 1) if 0 <= i < len(ids)]


def _usable(result: SegmentResult | None) -> TypeGuard[SegmentResult]:
    """A stored result that did not fail (a neighbour's borders can vote)."""
    return result is not None and result.status is not SegmentStatus.FAILED


# =========================================================================== build, export
@dataclass(frozen=True, slots=True)
class RunStats:
    """Figures of one run (paper IV: success rate by distance, processing vs driving time)."""

    segments: int
    done: int
    flagged: int
    failed: int
    manual: int
    driven_length_m: float
    converted_length_m: float
    driving_time_s: float
    processing_time_s: float
    stage_time_s: Mapping[str, float]
    peak_memory_mb: float
    failed_reasons: Mapping[str, str]
    flagged_reasons: Mapping[str, tuple[str, ...]]

    @property
    def success_rate(self) -> float:
        """Share of the driven distance converted into the map."""
        return self.converted_length_m / self.driven_length_m if self.driven_length_m else 0.0

    @property
    def real_time_factor(self) -> float:
        """Processing time / driving time (below 1: faster than real time)."""
        return self.processing_time_s / self.driving_time_s if self.driving_time_s else 0.0

    def as_dict(self) -> dict[str, Any]:
        data = {name: getattr(self, name) for name in self.__dataclass_fields__}
        data["success_rate"] = self.success_rate
        data["real_time_factor"] = self.real_time_factor
        data["stage_time_s"] = dict(self.stage_time_s)
        data["failed_reasons"] = dict(self.failed_reasons)
        data["flagged_reasons"] = {k: list(v) for k, v in self.flagged_reasons.items()}
        return data


def export_workspace(workspace: Workspace, out: Path, *, accuracy_m: float | None = None) -> Any:
    """Export the map from the results in ``workspace`` (paper III-H); no reprocessing.

    Uses every result whose status is done, flagged or manual; failed segments are listed
    in the report for manual work. Segments the export flags (lateral offset to a neighbour)
    get status flagged with the reason in the manifest. Returns the ExportReport.
    """
    from lidar2xodr.export import export_map
    from lidar2xodr.io.opendrive import write_opendrive

    manifest = workspace.manifest()
    if not manifest:
        raise WorkspaceError(f"{workspace.location}: no segments (run segment or build first)")
    segments = [workspace.read_segment(s) for s in workspace.segment_ids()]
    results = []
    for segment in segments:
        if manifest[segment.id].status in FINISHED:
            result = workspace.read_result(segment.id)
            if result is not None:
                results.append(result)
    failed = [s.id for s in segments if s.id not in {r.segment_id for r in results}]
    doc, report = export_map(
        results,
        segments,
        workspace.network,
        frame=workspace.frame,
        profile=workspace.config.profile,
        params=workspace.config.export,
        failed=failed,
        accuracy_m=accuracy_m,
    )
    write_opendrive(doc, out)
    _record_flags(workspace, report.flagged)
    return report


def _record_flags(workspace: Workspace, flagged: Mapping[str, tuple[str, ...]]) -> None:
    manifest = workspace.manifest()
    changed = [
        replace(
            manifest[segment_id],
            status=SegmentStatus.FLAGGED,
            reason="; ".join(reasons),
            flags=tuple(reasons),
        )
        for segment_id, reasons in sorted(flagged.items())
        if segment_id in manifest and manifest[segment_id].status is SegmentStatus.DONE
    ]
    if changed:
        workspace.update_manifest(changed)


def build(
    bags: Sequence[Path],
    osm: Path,
    out: Path,
    *,
    workspace: Path,
    config: Config,
    jobs: int | None = None,
    scheduler: str | None = None,
    dask_workers: int | None = None,
    lidar_topic: str | None = None,
    fix_topic: str | None = None,
    imu_topic: str | None = None,
    calib: Path | None = None,
    scenario: Path | None = None,
    objects_topic: str | None = None,
    min_track_s: float = 2.0,
    force: bool = False,
    progress: Progress | None = None,
) -> RunStats:
    """The main job, Fig. 2 of the paper: segment -> extract every segment -> export.

    Extraction runs twice: every segment on its own, then the failed and ambiguous ones
    again with their neighbours' results. Run statistics go to ``run_stats.json`` in the
    workspace.
    """
    times: dict[str, float] = {}
    clock = time.perf_counter()
    store = segment_drive(
        bags,
        osm,
        workspace,
        config=config,
        lidar_topic=lidar_topic,
        fix_topic=fix_topic,
        imu_topic=imu_topic,
        calib=calib,
        force=force,
        progress=progress,
    )
    times["segment"], clock = time.perf_counter() - clock, time.perf_counter()

    def run(task: SegmentTask, ids: Sequence[str] | None, redo: bool) -> None:
        run_segments(
            store,
            task,
            ids,
            jobs=jobs,
            scheduler=scheduler,
            dask_workers=dask_workers,
            force=redo,
            progress=progress,
        )

    run(extract_task, None, force)
    retry = _second_chance(store)
    if retry:
        log.info("%d segments again with their neighbours: %s", len(retry), ", ".join(retry))
        run(neighbour_task, retry, True)
    times["extract"], clock = time.perf_counter() - clock, time.perf_counter()
    report = export_workspace(store, out)
    times["export"], clock = time.perf_counter() - clock, time.perf_counter()
    if scenario is not None:
        write_drive_scenario(
            bags, out, scenario, objects_topic=objects_topic, min_track_s=min_track_s
        )
        times["scenario"] = time.perf_counter() - clock
    stats = _run_stats(store, report, times)
    _write_json_atomic(store.path / "run_stats.json", stats.as_dict())
    return stats


def _second_chance(workspace: Workspace) -> list[str]:
    """Failed segments, done ones whose lane assignment was a guess, and done ones off by
    a lane from every neighbour (a confident but wrong assignment, see :func:`_off_by_lane`).

    Every segment and result is read once (a drive has thousands of segments)."""
    ids = workspace.segment_ids()
    edges = {i: workspace.read_segment(i).edge for i in ids}
    results = {i: workspace.read_result(i) for i in ids}
    half_lane_m = workspace.config.profile.lanes.lane_width_m / 2
    retry = []
    for segment_id, record in workspace.manifest().items():
        result = results.get(segment_id)
        if record.status is SegmentStatus.FAILED:
            retry.append(segment_id)
        elif record.status is SegmentStatus.DONE and result is not None:
            neighbours = [
                r for o in _neighbours_of(segment_id, ids, edges) if _usable(r := results[o])
            ]
            if int(result.quality.get("ambiguous", 0) or 0) or _off_by_lane(
                result, neighbours, min_offset_m=half_lane_m
            ):
                retry.append(segment_id)
    return retry


def _off_by_lane(
    result: SegmentResult, neighbours: Sequence[SegmentResult], *, min_offset_m: float
) -> bool:
    """True when the segment's reference line misses both neighbours' by ``min_offset_m``.

    Consecutive segments meet at their shared OSM node, so their reference lines join to
    centimetres; a gap of half a lane width or more to both neighbours means this
    segment's stripes were most likely matched to the wrong borders (else both neighbours
    would be wrong). With one neighbour only it is unknown which side is wrong: False.
    """
    if result.reference_m.shape[0] == 0:
        return False
    ends = result.reference_m[[0, -1], :2]
    gaps = [
        float(np.hypot(*(n.reference_m[:, None, :2] - ends[None]).transpose(2, 0, 1)).min())
        for n in neighbours
    ]
    return len(gaps) >= 2 and min(gaps) >= min_offset_m


def _run_stats(workspace: Workspace, report: Any, times: Mapping[str, float]) -> RunStats:
    import resource

    manifest = workspace.manifest()
    counts = dict.fromkeys(SegmentStatus, 0)
    for record in manifest.values():
        counts[record.status] += 1
    driving_s = 0.0
    for segment_id in workspace.segment_ids():
        for p in workspace.read_segment(segment_id).passes:
            driving_s += (p.end_ns - p.start_ns) / 1e9
    peak_kb = max(
        resource.getrusage(resource.RUSAGE_SELF).ru_maxrss,
        resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss,
    )
    return RunStats(
        segments=len(manifest),
        done=counts[SegmentStatus.DONE],
        flagged=counts[SegmentStatus.FLAGGED],
        failed=counts[SegmentStatus.FAILED],
        manual=counts[SegmentStatus.MANUAL],
        driven_length_m=float(report.driven_length_m),
        converted_length_m=float(report.converted_length_m),
        driving_time_s=driving_s,
        processing_time_s=float(sum(times.values())),
        stage_time_s=dict(times),
        peak_memory_mb=peak_kb / 1024.0,
        failed_reasons={
            k: r.reason for k, r in manifest.items() if r.status is SegmentStatus.FAILED
        },
        flagged_reasons={
            k: r.flags or (r.reason,)
            for k, r in manifest.items()
            if r.status is SegmentStatus.FLAGGED
        },
    )


def _write_json_atomic(path: Path, data: Any) -> None:
    import json

    from lidar2xodr.files import atomic_write_bytes

    atomic_write_bytes(path, (json.dumps(data, indent=2, sort_keys=True) + "\n").encode())


def write_drive_scenario(
    bags: Sequence[Path],
    xodr: Path,
    out: Path,
    *,
    objects_topic: str | None = None,
    min_track_s: float = 2.0,
    fix_topic: str | None = None,
    imu_topic: str | None = None,
) -> int:
    """OpenSCENARIO of the recorded drive on ``xodr`` (paper IV): ego + tracked objects in
    the map's own projection; the map referenced relative to ``out``. Returns the number of
    entities written."""
    from lidar2xodr.export.scenario import build_scenario
    from lidar2xodr.io.opendrive import read_opendrive
    from lidar2xodr.io.openscenario import write_scenario
    from lidar2xodr.io.rosbag import DriveReader

    header = read_opendrive(xodr).header
    try:
        frame = LocalFrame.from_proj_string(header.geo_reference)
    except ValueError as err:
        raise InputError(f"{xodr}: geoReference is not a lidar2xodr frame: {err}") from err
    with DriveReader(
        list(bags),
        fix_topic=fix_topic,
        imu_topic=imu_topic,
        objects_topic=objects_topic,
        require_lidar=False,
    ) as reader:
        if reader.selection.objects is None:
            raise InputError(f"{bags[0]}: no object list topic (give --objects-topic)")
        trajectory = reader.read_trajectory()
        scenario = build_scenario(
            trajectory,
            reader.iter_objects(),
            frame=frame,
            xodr_relpath=os.path.relpath(xodr.resolve(), out.resolve().parent),
            min_track_s=min_track_s,
        )
    write_scenario(scenario, out)
    return len(scenario.tracks)


# =========================================================================== demo
@dataclass(frozen=True, slots=True)
class DemoResult:
    """What ``lidar2xodr demo`` made: the files, the run statistics, the accuracy."""

    files: Mapping[str, Path]
    stats: RunStats
    evaluation: Any


def run_demo(
    out_dir: Path,
    *,
    scenario: str = "gentle",
    length_km: float = 2.0,
    seed: int | None = None,
    jobs: int | None = None,
    progress: Progress | None = None,
) -> DemoResult:
    """Simulate a short drive, build its map and evaluate it against the exact truth.

    Everything the tool does on a real drive, on a built-in one: the simulator writes a
    ROS 2 bag and an OSM extract (with the ground-truth map beside them), ``build`` makes the
    OpenDRIVE and the OpenSCENARIO, and the evaluation compares the map with the truth as
    the paper's Table I does.
    """
    from lidar2xodr.config import load_config
    from lidar2xodr.evaluation.metrics import evaluate_maps
    from lidar2xodr.io.opendrive import read_opendrive
    from lidar2xodr.simulation.simulate import simulate

    out_dir.mkdir(parents=True, exist_ok=True)
    sim = out_dir / "simulation"

    def simulated(fraction: float) -> None:
        if progress is not None:
            progress("simulate", fraction * 100.0, 100.0)

    simulate(scenario, sim, seed=seed, length_km=length_km, progress=simulated)
    truth = sim / "ground_truth.xodr"
    xodr = out_dir / "map.xodr"
    xosc = out_dir / "drive.xosc"
    stats = build(
        [sim / "drive"],
        sim / "map.osm",
        xodr,
        workspace=out_dir / "workspace",
        config=load_config(),
        jobs=jobs,
        scenario=xosc,
        force=True,
        progress=progress,
    )
    evaluation = evaluate_maps(read_opendrive(xodr), read_opendrive(truth))
    # now the accuracy is known: it goes into the map's header (dataQuality)
    export_workspace(Workspace.open(out_dir / "workspace"), xodr, accuracy_m=evaluation.rmse_m)
    files = {
        "map": xodr,
        "scenario": xosc,
        "workspace": out_dir / "workspace",
        "drive (ROS 2 bag)": sim / "drive",
        "OSM": sim / "map.osm",
        "ground truth": truth,
    }
    return DemoResult(files, stats, evaluation)
