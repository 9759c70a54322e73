"""Where the config meets the steps: one function per stage maps :class:`Config` onto the
step's own arguments (STYLE.md 3, 4). Nothing else reads a whole :class:`Config`; the steps
themselves take plain keyword arguments or their own config section.
"""

from __future__ import annotations

import logging
from collections import Counter
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import replace
from pathlib import Path

from lidar2xodr.config import Config, Profile, profile_for_country
from lidar2xodr.export import ExportReport, export_map
from lidar2xodr.export.lanelet2 import lanelet_map
from lidar2xodr.geo import LocalFrame
from lidar2xodr.model import (
    LidarFrame,
    OsmNetwork,
    PoseSeries,
    Segment,
    SegmentData,
    SegmentResult,
    SegmentStatus,
    Trajectory,
    Transform,
)
from lidar2xodr.model.lanelet2 import LaneletMap
from lidar2xodr.model.opendrive import OpenDrive
from lidar2xodr.reconcile import second_pass
from lidar2xodr.reconcile.lanes import JointLaneParams, joint_lane_shifts
from lidar2xodr.reconcile.sanity import implausible_segments
from lidar2xodr.segmentation.matching import MatchResult, match_trajectory
from lidar2xodr.segmentation.segments import MatchedDrive, build_segments
from lidar2xodr.trajectory import (
    LidarSource,
    TrajectoryEstimate,
    estimate_trajectory,
    imu_in_map,
)

log = logging.getLogger(__name__)


def country_profile(network: OsmNetwork) -> tuple[str, Profile | None]:
    """The OSM country of the network's edges (the most common; "" when none) and its
    shipped profile (None when none is shipped)."""
    countries = Counter(edge.country for edge in network.edges if edge.country)
    if not countries:
        return "", None
    country = max(sorted(countries), key=lambda c: countries[c])
    return country, profile_for_country(country)


def with_country_profile(config: Config, network: OsmNetwork) -> Config:
    """The config with the shipped profile of the OSM country of the drive (the national
    rules of III-F / III-G); unchanged, with a warning, when none is shipped for it."""
    country, profile = country_profile(network)
    if profile is None:
        log.warning(
            "no profile is shipped for OSM country %r; using %s (give --profile)",
            country,
            config.profile.name,
        )
        return config
    log.info("profile %s (OSM country %s)", profile.name, country)
    return config.model_copy(update={"profile": profile})


def drivability_problems(xodr: Path, *, config: Config) -> list[str]:
    """The places a simulator's car would jump in the written map (a lane sample more than
    the jump factor x the step from the previous one, or a broken link): a map with a loop
    or a lane-wide step at a joint shows here (:mod:`lidar2xodr.evaluation.drivability`)."""
    from lidar2xodr.evaluation.drivability import check_drivability
    from lidar2xodr.io.opendrive import read_opendrive

    params = config.evaluation
    found = check_drivability(
        read_opendrive(xodr),
        step_m=params.drivability_step_m,
        jump_factor=params.drivability_jump_factor,
    )
    return [problem.message() for problem in found.problems]


def match_poses(
    poses: PoseSeries, network: OsmNetwork, frame: LocalFrame, *, config: Config
) -> MatchResult:
    """Paper III-B map matching of one drive's poses."""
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


def cut_segments(
    drives: Sequence[MatchedDrive], network: OsmNetwork, frame: LocalFrame, *, config: Config
) -> list[Segment]:
    """Paper III-B: one segment per OSM edge driven, holding every pass over it; edges
    longer than ``segmentation.max_segment_length_m`` as sub-segments (issue 18)."""
    params, lanes = config.segmentation, config.profile.lanes
    return build_segments(
        drives,
        network,
        frame,
        lane_width_m=lanes.lane_width_m,
        link_lane_width_m=lanes.link_lane_width_m,
        shoulder_width_m=lanes.shoulder_width_m,
        default_lanes=params.default_lanes,
        default_link_lanes=params.default_link_lanes,
        max_segment_length_m=params.max_segment_length_m,
        overlap_m=params.segment_overlap_m,
    )


def extract(
    data: SegmentData,
    *,
    config: Config,
    neighbours: Sequence[SegmentResult] = (),
    border_shift: int = 0,
) -> SegmentResult:
    """Paper III-C to III-G for one segment (``border_shift``: see :func:`reconcile`)."""
    # imported here: the conducting process of a pool never extracts (its imports cost
    # the conducting process's start, issue 18 item 1)
    from lidar2xodr.extraction import extract_segment

    return extract_segment(
        data,
        profile=config.profile,
        params=config.extraction,
        neighbours=neighbours,
        border_shift=border_shift,
        merge_window_h=config.segmentation.merge_window_h,
    )


def reconcile(
    statuses: Mapping[str, SegmentStatus],
    segments: Sequence[Segment],
    results: Mapping[str, SegmentResult | None],
    *,
    config: Config,
) -> tuple[list[str], dict[str, int]]:
    """The segments that get a second pass (in time order), and for those the joint
    assignment of their chain moves the lane shift of their own best assignment that the
    second pass applies (:func:`lidar2xodr.reconcile.lanes.joint_lane_shifts`)."""
    params = config.reconcile
    edges = {s.id: s.edge for s in segments}
    half_lane_m = config.profile.lanes.lane_width_m / 2
    retry = second_pass(statuses, edges, results, min_offset_m=half_lane_m)
    shifts: dict[str, int] = {}
    if params.joint_lanes:
        decisions = joint_lane_shifts(
            segments,
            results,
            params=JointLaneParams(
                lane_width_m=config.profile.lanes.lane_width_m,
                max_shift=params.max_shift,
                joint_sigma_m=params.joint_sigma_m,
                joint_cap=params.joint_cap,
                lane_change_cap=params.lane_change_cap,
                shift_weight=params.shift_weight,
                unknown_shift_cost=params.unknown_shift_cost,
                heading_points=params.heading_points,
                accept_offset_m=params.accept_offset_m,
            ),
        )
        for d in decisions:  # absolute: the first pass may have been moved already
            result = results[d.segment_id]
            done = result.quality.get("border_shift", 0) if result is not None else 0
            shifts[d.segment_id] = d.shift + (done if isinstance(done, int) else 0)
            log.info("%s: the chain moves its lanes by %+d (cost %.1f saved)", d.segment_id,
                     d.shift, d.gain)  # fmt: skip
    chosen = set(retry) | set(shifts)
    return [s for s in statuses if s in chosen], shifts


def export(
    results: Sequence[SegmentResult],
    segments: Sequence[Segment],
    network: OsmNetwork,
    *,
    frame: LocalFrame,
    config: Config,
    failed: Sequence[str] = (),
    accuracy_m: float | None = None,
) -> tuple[OpenDrive, ExportReport]:
    """Paper III-H: stitch, fit and write the roads, lanes and junctions; segments whose
    reference line is not a road's (:mod:`lidar2xodr.reconcile.sanity`) are bridged."""
    implausible = implausible_segments(
        results,
        segments,
        max_wiggle_m=config.reconcile.sanity_max_wiggle_m,
        window_m=config.reconcile.sanity_window_m,
        max_step_m=config.reconcile.sanity_max_step_m,
        heading_points=config.reconcile.heading_points,
    )
    for segment_id, reason in implausible.items():
        log.warning("segment %s left out: %s", segment_id, reason)
    doc, report = export_map(
        [r for r in results if r.segment_id not in implausible],
        segments,
        network,
        frame=frame,
        profile=config.profile,
        params=config.export,
        failed=[*failed, *implausible],
        accuracy_m=accuracy_m,
    )
    flagged = dict(report.flagged)
    for segment_id, reason in implausible.items():
        flagged[segment_id] = (f"implausible: {reason}", *flagged.get(segment_id, ()))
    return doc, replace(report, flagged=flagged)


def lanelet2_map(doc: OpenDrive, *, config: Config) -> LaneletMap:
    """Issue 20: the lanes of the exported OpenDRIVE map as Lanelet2 lanelets."""
    params = config.export
    return lanelet_map(
        doc,
        step_m=params.lanelet2_step_m,
        location=params.lanelet2_location,
        thick_m=(config.profile.markings.separator_width_m + config.profile.markings.edge_width_m)
        / 2,
    )


def estimate_poses(
    poses: PoseSeries,
    trajectory: Trajectory,
    bag: str,
    *,
    config: Config,
    lidar: tuple[Callable[[int, int], Iterable[LidarFrame]], Transform] | None = None,
) -> TrajectoryEstimate:
    """The poses that go into map matching and segmentation (issue 17): ``poses`` (map
    frame, of ``trajectory``) with the degraded GNSS episodes fused with the INS, or as
    read with ``trajectory.poses = "raw"``; the episodes found either way. The IMU samples
    inside the outages (``trajectory.outage_imu``) dead-reckon through them; ``lidar``
    (frames of a time range, the extrinsic) refines the episodes by the road markings,
    paint as III-C step 6 sees it."""
    source = None
    if lidar is not None:
        paint = config.extraction.reflectivity_threshold * config.extraction.diffuse_scale
        source = LidarSource(lidar[0], lidar[1], paint)
    return estimate_trajectory(
        poses,
        trajectory.position_sigma_m,
        trajectory.fix_status,
        trajectory.acceleration_mps2,
        bag=bag,
        params=config.trajectory,
        outage_imu=imu_in_map(trajectory, poses),
        lidar=source,
    )
