"""The conductor, read as Fig. 2 of the paper: segment, extract per segment, reconcile, export.

It knows the order of the stages and hands the per-segment work to an executor; the work
itself is in the steps (:mod:`~lidar2xodr.segmentation`, :mod:`~lidar2xodr.extraction`,
:mod:`~lidar2xodr.reconcile`, :mod:`~lidar2xodr.export`), the config is mapped onto them in
:mod:`.stages`, files are read and written by :mod:`lidar2xodr.io`.

- :func:`segment_drive` (III-B, III-C reduction): poses of every bag -> their degraded GNSS
  episodes fused with the INS (:mod:`~lidar2xodr.trajectory`, beyond the paper) -> map matching ->
  segments -> one streaming pass over the LiDAR that reduces each frame and routes it to its
  segment(s) -> the workspace.
- :func:`build`: segments -> extraction of every segment (:mod:`.executor`, :mod:`.tasks`;
  a pool starts each as soon as it is written) -> second pass for the segments
  reconciliation picks -> :func:`export_workspace`.

Work already in the workspace is reused: segments whose definition and bags are unchanged
keep their data (a drive added re-segments only the segments it drives, issue 16 item 5),
finished segments are not extracted again, and a second-pass result is kept while what it
was made from (:func:`.tasks.second_pass_inputs`) is unchanged.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import replace
from functools import partial
from pathlib import Path
from typing import Any

from lidar2xodr.config import Config
from lidar2xodr.errors import InputError
from lidar2xodr.geo import trajectory_to_map, with_reported_sigma
from lidar2xodr.model import LidarFrame, PoseEpisode, Segment, SegmentStatus
from lidar2xodr.pipeline import inputs, stages
from lidar2xodr.pipeline.executor import (
    Progress,
    SegmentOutcome,
    executor_session,
    run_segments,
    with_outcome,
)
from lidar2xodr.pipeline.exporting import export_workspace
from lidar2xodr.pipeline.scenario import write_drive_scenario
from lidar2xodr.pipeline.stats import RunStats, run_stats, write_pose_episodes, write_run_stats
from lidar2xodr.pipeline.tasks import (
    extract_task,
    first_pass_outcome,
    neighbour_task,
    second_pass_inputs,
    shift_flag,
)
from lidar2xodr.segmentation.router import BagProgress, SegmentRouter, SegmentWritten
from lidar2xodr.segmentation.segments import MatchedDrive
from lidar2xodr.segmentation.workspace import Workspace

__all__ = [
    "Progress",
    "RunStats",
    "build",
    "export_workspace",
    "segment_drive",
    "write_drive_scenario",
]

log = logging.getLogger(__name__)

#: what the workers of a build run, imported by each as soon as it starts
WORKER_MODULES = (extract_task.__module__, "lidar2xodr.extraction")


def segment_drive(
    bags: Sequence[Path],
    osm: Path,
    workspace: Path | str,
    *,
    config: Config,
    lidar_topic: str | None = None,
    fix_topic: str | None = None,
    imu_topic: str | None = None,
    odom_topic: str | None = None,
    calib: Path | None = None,
    base_frame: str | None = None,
    lidar_time_offset_s: float = 0.0,
    odom_origin: tuple[float, float, float] | None = None,
    profile_from_osm: bool = False,
    force: bool = False,
    progress: Progress | None = None,
    on_segment: SegmentWritten | None = None,
) -> Workspace:
    """Build the segment store of a drive (paper III-B, and III-C steps 2-3 while reading).

    Bags that follow each other in time (a split recording, one bag per sensor) are one
    recording, the others separate ones (:func:`.inputs.recordings`). The clocks of each
    recording are checked (``lidar_time_offset_s`` added to the LiDAR stamps), its poses
    read, map-matched and cut into segments; then the LiDAR of each recording is streamed
    once through the :class:`~lidar2xodr.segmentation.router.SegmentRouter`. With
    ``odom_origin`` (lat_deg, lon_deg, alt_m), ``odom_topic`` (or a bag without NavSatFix)
    gives the poses from nav_msgs/Odometry (:class:`~lidar2xodr.io.bag.DriveReader`);
    ``base_frame`` is the vehicle frame the sensors are resolved to (issue 15). An existing
    workspace built from the same inputs is returned as it is, unless ``force``. With
    ``profile_from_osm`` the national profile is the one of the OSM country of the drive.
    ``on_segment(workspace location, segment id)`` hears of each segment written.
    """
    from lidar2xodr.io.osm import read_osm

    topics = {"lidar": lidar_topic, "fix": fix_topic, "imu": imu_topic, "odom": odom_topic}
    if not bags:
        raise InputError("no bag given")
    stamp = inputs.fingerprint(bags, osm, config, topics, calib)
    stamp["profile_from_osm"] = profile_from_osm
    if lidar_time_offset_s:
        stamp["lidar_time_offset_s"] = lidar_time_offset_s
    if odom_origin is not None:
        stamp["odom_origin"] = list(odom_origin)
    if base_frame is not None:
        stamp["base_frame"] = base_frame
    existing = inputs.previous(workspace, stamp, force=force)
    if existing is not None and existing.segmented and existing.inputs == stamp:
        log.info("%s: segments already built from the same inputs", workspace)
        return existing
    options = inputs.BagOptions(
        lidar_time_offset_s,
        config.segmentation.clock_tolerance_s,
        odom_origin,
        base_frame,
        config.trajectory.outage_gap_s,
    )
    groups = inputs.recordings(bags, gap_s=config.segmentation.recording_gap_s)
    read = [inputs.read_poses(group, topics, calib, options=options) for group in groups]
    read.sort(key=lambda b: int(b.trajectory.time_ns[0]) if len(b.trajectory) else 0)
    corridor = inputs.corridor_of(read, margin_m=config.segmentation.osm_corridor_m)
    network = read_osm(osm, highway_classes=config.profile.road_classes, corridor=corridor)
    if profile_from_osm:
        config = stages.with_country_profile(config, network)
    frame = inputs.frame_of(read)
    drives = []
    episodes: list[PoseEpisode] = []
    for bag in read:
        estimate = stages.estimate_poses(
            trajectory_to_map(bag.trajectory, frame),
            bag.trajectory,
            bag.name,
            config=config,
            lidar=(_frames_between(bag, topics, calib, config, options), bag.extrinsic),
        )
        poses = with_reported_sigma(estimate.poses, bag.trajectory)
        episodes += estimate.episodes
        match = stages.match_poses(poses, network, frame, config=config)
        log.info(
            "%s: %d of %d timesteps matched (%.2f %%)",
            bag.name,
            len(match) - match.unmatched_count,
            len(match),
            100 * match.matched_share,
        )
        drives.append(MatchedDrive(bag.name, poses, match))
    segments = stages.cut_segments(drives, network, frame, config=config)
    if not segments:
        names = ", ".join(b.name for b in read)
        raise InputError(f"{names}: no timestep matched an OSM edge of {osm}")
    kept: set[str] = set()
    if existing is not None:
        kept = inputs.kept_segments(existing, segments, frame, {b.name: b.paths for b in read})
    if kept and existing is not None:
        store = _start_update(existing, segments, kept, stamp)
    else:
        store = Workspace.create(
            workspace, config=config, frame=frame, network=network, inputs=stamp, overwrite=True
        )
    write_pose_episodes(store, episodes)
    todo = [s for s in segments if s.id not in kept]
    router = SegmentRouter(
        store,
        todo,
        poses={d.bag: d.poses for d in drives},
        extrinsics={b.name: b.extrinsic for b in read},
        params=config.segmentation,
        on_written=on_segment,
    )
    try:
        for bag in read:
            if router.needs(bag.name):
                frames = inputs.lidar_frames(
                    bag, topics, calib, noise=config.segmentation.livox_noise, options=options
                )
                router.stream(bag.name, frames, bag.extrinsic, _bag_progress(bag.name, progress))
        router.finish()
    finally:
        router.close()
    if kept:
        records = store.manifest()
        store.write_manifest(records[s.id] for s in segments)
    store.mark_segmented()
    log.info(
        "%s: %d segments, %d (re)written, %d kept", workspace, len(segments), len(todo), len(kept)
    )
    return store


def _frames_between(
    bag: inputs.BagPoses,
    topics: inputs.Topics,
    calib: Path | None,
    config: Config,
    options: inputs.BagOptions,
) -> Callable[[int, int], Iterator[LidarFrame]]:
    """The recording's LiDAR frames of a time range, read when the trajectory step asks."""

    def between(start_ns: int, end_ns: int) -> Iterator[LidarFrame]:
        noise = config.segmentation.livox_noise
        return inputs.lidar_frames(
            bag, topics, calib, noise=noise, options=options, between_ns=(start_ns, end_ns)
        )

    return between


def _start_update(
    store: Workspace, segments: Sequence[Segment], kept: set[str], stamp: dict[str, Any]
) -> Workspace:
    """Ready ``store`` for segmenting again all ``segments`` but the ``kept`` ones (a drive
    added or removed, issue 16 item 5): the others, and segments no bag drives any more,
    lose their data and results, and their manifest records until the router writes them
    again; the kept ones stay untouched."""
    ids = {s.id for s in segments}
    manifest = store.manifest()
    # unfinished first, then no record, then no file: a run killed in between finds every
    # listed segment whole, so the next run keeps it or segments it again
    store.begin_update(stamp)
    store.write_manifest(r for i, r in manifest.items() if i in kept and i in ids)
    for segment_id in manifest:
        if segment_id not in kept:
            store.remove_segment(segment_id)
    log.info(
        "%s: %d of %d segments unchanged by the bags, kept",
        store.location,
        len(kept),
        len(segments),
    )
    return store


def _bag_progress(name: str, progress: Progress | None) -> BagProgress | None:
    if progress is None:
        return None
    return lambda done_s, total_s: progress(f"lidar {name}", done_s, total_s)


def build(
    bags: Sequence[Path],
    osm: Path,
    out: Path,
    *,
    workspace: Path | str,
    config: Config,
    jobs: int | None = None,
    scheduler: str | None = None,
    dask_workers: int | None = None,
    lidar_topic: str | None = None,
    fix_topic: str | None = None,
    imu_topic: str | None = None,
    odom_topic: str | None = None,
    calib: Path | None = None,
    base_frame: str | None = None,
    lidar_time_offset_s: float = 0.0,
    odom_origin: tuple[float, float, float] | None = None,
    profile_from_osm: bool = False,
    scenario: Path | None = None,
    objects_topic: str | None = None,
    min_track_s: float = 2.0,
    force: bool = False,
    allow_partial: bool = False,
    lanelet2: Path | None = None,
    progress: Progress | None = None,
) -> RunStats:
    """The main job, Fig. 2 of the paper: segment -> extract every segment -> reconcile ->
    export. Run statistics go to ``run_stats.json`` in the workspace.
    ``lidar_time_offset_s``, ``odom_topic``, ``odom_origin``, ``base_frame``,
    ``profile_from_osm``: see
    :func:`segment_drive`; ``allow_partial`` and ``lanelet2`` (also write a Lanelet2 map
    there): see :func:`export_workspace`."""
    times: dict[str, float] = {}
    clock = time.perf_counter()
    with executor_session(
        jobs=jobs, scheduler=scheduler, dask_workers=dask_workers, warm=WORKER_MODULES
    ) as executor:
        store = segment_drive(
            bags,
            osm,
            workspace,
            config=config,
            lidar_topic=lidar_topic,
            fix_topic=fix_topic,
            imu_topic=imu_topic,
            odom_topic=odom_topic,
            calib=calib,
            base_frame=base_frame,
            lidar_time_offset_s=lidar_time_offset_s,
            odom_origin=odom_origin,
            profile_from_osm=profile_from_osm,
            force=force,
            progress=progress,
            on_segment=partial(executor.start, extract_task),  # first pass beside the stream
        )
        times["segment"], clock = time.perf_counter() - clock, time.perf_counter()
        extracted = run_segments(
            store,
            extract_task,
            executor=executor,
            force=force,
            progress=progress,
        )
        total = len(store.segment_ids())
        log.info(
            "%s: extracted %d of %d segments, %d reused",
            workspace,
            len(extracted),
            total,
            total - len(extracted),
        )
        retry = _reconcile(store)
        digests = second_pass_inputs(store, retry)
        before = store.second_pass_inputs()
        again = [
            s
            for s in retry
            if force or before.get(s) != digests[s] or not store.has_result(s, second_pass=True)
        ]
        second: dict[str, SegmentOutcome] = {}
        if again:
            log.info("%d segments again with their neighbours: %s", len(again), ", ".join(again))
            second = run_segments(
                store,
                neighbour_task,
                again,
                executor=executor,
                force=True,
                second_pass=True,
                progress=progress,
            )
        if len(again) < len(retry):
            log.info("%d second-pass results reused", len(retry) - len(again))
        _drop_second_pass(store, keep=set(retry))
        after = {s: digests[s] for s in retry if store.has_result(s, second_pass=True)}
        if after != before:
            store.write_second_pass_inputs(after)
        _restore_records(store, run={*extracted, *again})
    times["extract"], clock = time.perf_counter() - clock, time.perf_counter()
    report = export_workspace(store, out, allow_partial=allow_partial, lanelet2=lanelet2)
    problems = stages.drivability_problems(out, config=store.config)
    for problem in problems[:5]:
        log.warning("%s: not drivable: %s", out, problem)
    times["export"], clock = time.perf_counter() - clock, time.perf_counter()
    if scenario is not None:
        write_drive_scenario(
            bags,
            out,
            scenario,
            objects_topic=objects_topic,
            min_track_s=min_track_s,
            fix_topic=fix_topic,
            imu_topic=imu_topic,
            odom_topic=odom_topic,
            odom_origin=odom_origin,
        )
        times["scenario"] = time.perf_counter() - clock
    stats = run_stats(
        store,
        report,
        times,
        drivability_problems=len(problems),
        extracted=len(extracted),
        second_pass=len(again),
        workers_peak_memory_kb=max(
            (o.peak_memory_kb for o in (*extracted.values(), *second.values())), default=0
        ),
    )
    write_run_stats(store, stats)
    return stats


def _reconcile(workspace: Workspace) -> list[str]:
    """The segments :mod:`lidar2xodr.reconcile` sends to the second pass, decided from the
    first-pass results alone (each segment and result read once: a drive has thousands)."""
    ids = workspace.segment_ids()
    segments = [workspace.read_segment(i) for i in ids]
    results = {i: workspace.read_result(i, first_pass=True) for i in ids}
    statuses = {i: r.status for i, r in workspace.manifest().items()}
    retry, shifts = stages.reconcile(statuses, segments, results, config=workspace.config)
    workspace.write_lane_shifts(shifts)
    return retry


def _drop_second_pass(workspace: Workspace, *, keep: set[str]) -> None:
    """Delete the second-pass results of segments reconciliation no longer sends to the
    second pass (a drive added changed their neighbours, issue 16 item 5)."""
    for segment_id in workspace.segment_ids():
        if segment_id not in keep and workspace.has_result(segment_id, second_pass=True):
            workspace.delete_result(segment_id, second_pass_only=True)


def _restore_records(workspace: Workspace, *, run: set[str]) -> None:
    """The manifest records of the finished segments not ``run`` in this build back to the
    outcome of their latest result, as a fresh build leaves them before the export (which
    flags some again): an earlier export's flags or a dropped second pass do not linger
    (issue 16 item 5). Manual segments stay as they are."""
    shifts = workspace.lane_shifts()
    changed = []
    for segment_id, record in workspace.manifest().items():
        if segment_id in run or record.status not in (SegmentStatus.DONE, SegmentStatus.FLAGGED):
            continue
        second = workspace.has_result(segment_id, second_pass=True)
        result = workspace.read_result(segment_id)
        if result is None:
            continue
        outcome = first_pass_outcome(result, time_s=record.time_s)
        if second and segment_id in shifts:
            outcome = replace(outcome, flags=(*outcome.flags, shift_flag(shifts[segment_id])))
        if (new := with_outcome(record, outcome)) != record:
            changed.append(new)
    if changed:
        workspace.update_manifest(changed)
