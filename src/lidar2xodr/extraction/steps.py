"""The steps of :func:`lidar2xodr.extraction.run_extraction` with their settings.

The one place where :class:`~lidar2xodr.config.ExtractionConfig` and the national rules
(:class:`~lidar2xodr.config.Profile`) become the keyword arguments of the stage functions
(STYLE.md 3): each function here is one step of the recipe, named for it, and calls the
step modules with plain values. Nothing is computed here beyond that mapping and the
bookkeeping of the segment (its frame, its passes, its neighbours).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from lidar2xodr.config import ExtractionConfig, Profile
from lidar2xodr.errors import SegmentError
from lidar2xodr.extraction.accumulate import accumulate, points_to_accumulate
from lidar2xodr.extraction.classify import classify_stripe
from lidar2xodr.extraction.clustering import cluster_markings
from lidar2xodr.extraction.ground import GroundPlanes, fit_ground, ground_mask, travel_axis
from lidar2xodr.extraction.guide import Guide, build_guide, matched_guide
from lidar2xodr.extraction.lane_matching import (
    BorderScores,
    LaneMatch,
    ground_extent,
    match_lanes,
    neighbour_borders,
)
from lidar2xodr.extraction.linking import (
    chains_from_successors,
    consensus_directions,
    link_markings,
    markings_centres,
    rebuilt,
    solid_successors,
    with_ransac_directions,
)
from lidar2xodr.extraction.markings import marking_points, reflectivity_value
from lidar2xodr.extraction.reference_line import (
    ReferenceLine,
    dense_reference,
    driven_span,
    edge_lines_from_the_road_side,
    lane_widths,
    on_the_driven_road,
    without_jumps,
)
from lidar2xodr.extraction.refinement import refine_chains
from lidar2xodr.model import (
    FloatArray,
    IntArray,
    Marking,
    MarkingClass,
    SegmentData,
    SegmentResult,
)

Chains = tuple[tuple[int, ...], ...]
Track = tuple[FloatArray, FloatArray]


def accumulated(
    data: SegmentData, params: ExtractionConfig
) -> tuple[FloatArray, NDArray[np.float32], NDArray[np.bool_]]:
    """Step 1: de-skewed points (N, 3) in the segment frame, their reflectivity (N,) and
    which of them form the ground sample (N,) (:func:`.accumulate.points_to_accumulate`)."""
    keep, sampled = points_to_accumulate(
        data.intensity,
        sample_points=params.ground_sample_points,
        threshold=min(params.reflectivity_threshold, params.reflectivity_retry_threshold),
        diffuse_scale=params.diffuse_scale,
    )
    xyz = accumulate(
        xyz_sensor_m=np.take(data.xyz_sensor_m, keep, axis=0),  # 4x faster than [keep]
        time_ns=data.time_ns[keep],
        poses=data.poses,
        extrinsic=data.extrinsic,
        origin=data.segment.origin,
        grid_ns=params.deskew_grid_ns,
        grid_min_points=params.deskew_grid_min_points,
    )
    return xyz, data.intensity[keep], sampled


def ground(
    xyz: FloatArray,
    sampled: NDArray[np.bool_],
    track: Track,
    *,
    segment_id: str,
    params: ExtractionConfig,
) -> tuple[GroundPlanes, NDArray[np.bool_]]:
    """Step 2: planes fitted to the ``sampled`` points; the ground mask (N,) of all ``xyz``."""
    try:
        planes = fit_ground(
            xyz_m=np.take(xyz, np.flatnonzero(sampled), axis=0),
            axis=travel_axis(track[0]),
            window_m=params.ground_window_m,
            iterations=params.ground_ransac_iterations,
            inlier_m=params.ground_inlier_m,
            subsample=params.ground_subsample,
            max_tilt_deg=params.ground_max_tilt_deg,
            refine_max_deg=params.ground_refine_max_deg,
            min_window_points=params.ground_min_window_points,
            sparse_share=params.ground_sparse_share,
            kink_deg=params.ground_kink_deg,
            kink_neighbours=params.ground_kink_neighbours,
            seed=params.seed,
        )
    except ValueError as err:
        raise SegmentError(f"{segment_id}: {err}") from err
    return planes, ground_mask(xyz_m=xyz, planes=planes, inlier_m=params.ground_inlier_m)


def markings(
    xyz: FloatArray,
    on_ground: NDArray[np.bool_],
    intensity: NDArray[np.float32],
    *,
    threshold: float,
    params: ExtractionConfig,
) -> FloatArray:
    """Step 3: marking candidates (M, 3) at ``threshold`` (:func:`.markings.marking_points`)."""
    return marking_points(
        xyz_m=xyz,
        ground=on_ground,
        intensity=intensity,
        threshold=threshold,
        diffuse_scale=params.diffuse_scale,
        radius_m=params.outlier_radius_m,
        min_neighbours=params.outlier_min_neighbours,
    )


def clusters(cand: FloatArray, params: ExtractionConfig) -> tuple[tuple[Marking, ...], Chains]:
    """Step 4: markings and the chains of split solid clusters (:mod:`.clustering`)."""
    return cluster_markings(
        xyz_m=cand,
        eps_m=params.dbscan_eps_m,
        min_samples=params.dbscan_min_samples,
        solid_min_length_m=params.solid_min_length_m,
        part_length_m=params.solid_part_length_m,
        max_width_m=params.max_marking_width_m,
        merge_gap_m=params.merge_gap_m,
        merge_lateral_m=params.merge_lateral_m,
        end_m=params.merge_end_m,
        end_axis_m=params.merge_end_axis_m,
        axis_min_m=params.merge_axis_min_m,
        leaf_size=params.dbscan_leaf_size,
        voxel_m=params.dbscan_voxel_m,
    )


def links(
    found: tuple[Marking, ...], solid_chains: Chains, profile: Profile, params: ExtractionConfig
) -> tuple[tuple[Marking, ...], FloatArray, IntArray]:
    """Step 5: markings with their RANSAC directions, the directions (M, 3) and the
    successor (M,) of every marking (:mod:`.linking`)."""
    found = with_ransac_directions(
        found,
        iterations=params.line_ransac_iterations,
        inlier_m=params.line_inlier_m,
        score_points=params.line_score_points,
        seed=params.seed,
    )
    dirs = consensus_directions(
        centres_m=np.array([m.centre_m for m in found]),
        directions=np.array([m.direction for m in found]),
        lengths_m=np.array([m.length_m for m in found]),
        min_length_m=params.direction_min_length_m,
        radius_m=params.direction_radius_m,
        nearest=params.direction_nearest,
        weight_max_m=params.direction_weight_max_m,
    )
    found = rebuilt(found, dirs)
    succ = link_markings(
        centres_m=np.array([m.centre_m for m in found]),
        directions=dirs,
        successor=solid_successors(len(found), solid_chains),
        step_m=params.search_step_m,
        max_distance_m=params.search_max_factor * profile.markings.centre_distance_m,
        radius_m=params.search_radius_factor * profile.lanes.lane_width_m,
        gamma=params.gamma,
        lateral_m=params.link_lateral_m,
        max_lateral_m=params.link_max_lateral_m,
        min_ahead_m=params.link_min_ahead_m,
        min_step_m=params.link_min_step_m,
        reliable=np.array([m.length_m >= params.direction_min_length_m for m in found]),
    )
    return found, dirs, succ


def refined(
    found: tuple[Marking, ...],
    dirs: FloatArray,
    succ: IntArray,
    profile: Profile,
    params: ExtractionConfig,
) -> Chains:
    """Step 6: the linked chains fused through their ends (:mod:`.refinement`)."""
    chains = refine_chains(
        chains=chains_from_successors(succ),
        centres_m=np.array([m.centre_m for m in found]),
        directions=dirs,
        step_m=params.search_step_m,
        max_distance_m=params.refine_max_factor * profile.markings.centre_distance_m,
        radius_m=params.search_radius_factor * profile.lanes.lane_width_m,
        absorb_lateral_m=params.absorb_lateral_m,
        max_lateral_m=params.link_max_lateral_m,
        curve_span_m=params.refine_curve_span_m,
        curve_fit_m=params.refine_curve_fit_m,
        curve_fit_rms_m=params.refine_curve_fit_rms_m,
        min_radius_m=params.refine_min_radius_m,
        min_ahead_m=params.refine_min_ahead_m,
        absorb_margin=params.absorb_margin,
        absorb_beyond_m=params.absorb_beyond_m,
    )
    return tuple(tuple(c) for c in chains)


def classify(
    chain: Sequence[int], found: Sequence[Marking], profile: Profile, params: ExtractionConfig
) -> MarkingClass:
    """Step 7: solid / dashed / unknown of one stripe (:mod:`.classify`)."""
    return classify_stripe(
        lengths_m=np.array([found[i].length_m for i in chain]),
        centres_m=markings_centres(found, chain),
        solid_parts=sum(found[i].solid for i in chain),
        dash_length_m=profile.markings.dash_length_m,
        gap_length_m=profile.markings.gap_length_m,
        solid_min_length_m=params.solid_min_length_m,
        tolerance=params.dash_length_tolerance,
        dashed_share=params.dashed_share,
        min_markings=params.distance_rule_min_markings,
        solid_coverage=params.solid_coverage,
        paint_gap_share=params.paint_gap_share,
        period_tolerance_factor=params.period_tolerance_factor,
        coverage_min_dashes=params.solid_coverage_min_dashes,
    )


def guide(
    found: Sequence[Marking], chains: Chains, track: Track, params: ExtractionConfig
) -> Guide:
    """Step 8a: the guide from every marking and chain (:func:`.guide.build_guide`)."""
    return build_guide(
        markings=found,
        chains=chains,
        bin_m=params.guide_bin_m,
        max_deviation_rad=params.guide_max_deviation_rad,
        link_min_m=params.guide_link_min_m,
        link_max_m=params.guide_link_max_m,
        weight_max_m=params.guide_weight_max_m,
        step_m=params.guide_step_m,
        track=track,
    )


def asphalt(
    xyz: FloatArray,
    intensity: NDArray[np.float32],
    on_ground: NDArray[np.bool_],
    sampled: NDArray[np.bool_],
    *,
    threshold: float,
    params: ExtractionConfig,
) -> FloatArray:
    """Step 8b input: an even sample (A, 3) of the ground returns in the ground sample that
    are darker than the marking ``threshold`` (the road's extent, paper III-G)."""
    dark = intensity < reflectivity_value(threshold, diffuse_scale=params.diffuse_scale)
    return every_nth(xyz, dark & on_ground & sampled, params.ground_extent_sample_points)


def every_nth(xyz: FloatArray, mask: NDArray[np.bool_], at_most: int) -> FloatArray:
    """The points (K, 3) of ``mask`` at an even stride that leaves about ``at_most``."""
    index = np.flatnonzero(mask)
    out: FloatArray = np.take(xyz, index[:: max(1, index.shape[0] // at_most)], axis=0)
    return out


def lanes(
    first: Guide,
    found: Sequence[Marking],
    chains: Chains,
    kinds: Sequence[MarkingClass],
    *,
    asphalt_m: FloatArray,
    data: SegmentData,
    neighbours: Sequence[SegmentResult],
    profile: Profile,
    params: ExtractionConfig,
    border_shift: int,
) -> LaneMatch:
    """Step 8b: stripes matched to lane borders with the OSM lane count, the profile's rules
    and the neighbours' borders (:func:`.lane_matching.match_lanes`), moved by
    ``border_shift`` lanes where the chain's joint assignment says so."""
    rules = profile.lanes
    return match_lanes(
        first,
        markings=found,
        chains=chains,
        kinds=kinds,
        lanes=data.segment.edge.lanes,
        max_lanes=rules.max_lanes,
        lane_width_m=rules.lane_width_m,
        right_lane_width_m=rules.right_lane_width_m,
        shoulder_m=rules.shoulder_width_m if data.segment.edge.shoulder_right else 0.0,
        narrow_m=profile.markings.separator_width_m,
        wide_m=profile.markings.edge_width_m,
        ground_extent_m=ground_extent(
            first,
            asphalt_m,
            bin_m=params.guide_bin_m,
            min_points=params.ground_extent_min_points,
            bin_points=params.ground_extent_bin_points,
            percentile=params.ground_extent_percentile,
        ),
        neighbour_borders_m=neighbour_borders(neighbours, to_segment=data.segment.origin.inverse()),
        group_tolerance_m=params.group_tolerance_m,
        min_width_difference_m=params.width_class_min_difference_m,
        match_m=params.neighbour_match_m,
        extend_m=params.neighbour_extend_m,
        extend_step_m=params.neighbour_extend_step_m,
        direction_points=params.neighbour_direction_points,
        vote_share=params.neighbour_vote_share,
        max_misfit_m=params.border_max_misfit_m,
        margin=params.ambiguity_margin,
        ground_margin_m=params.ground_extent_margin_m,
        scores=BorderScores(
            misfit_m=params.score_misfit_m,
            class_fit=params.score_class,
            class_wrong=params.score_class_wrong,
            width=params.score_width,
            vote=params.score_vote,
            unmatched=params.score_unmatched,
            no_ground=params.score_no_ground,
            per_lane=params.score_per_lane,
        ),
        shift=border_shift,
    )


def reference_line(
    first: Guide,
    found: Sequence[Marking],
    chains: Chains,
    match: LaneMatch,
    *,
    kinds: Sequence[MarkingClass],
    planes: GroundPlanes,
    track: Track,
    data: SegmentData,
    profile: Profile,
    params: ExtractionConfig,
) -> tuple[FloatArray, ReferenceLine]:
    """Step 8c: the measured lane widths (n,) (NaN where unseen) and the dense reference
    line (:mod:`.reference_line`), placed on the guide rebuilt from the matched stripes,
    without the members of a chain beyond a jump off its line (:func:`without_jumps`); the
    widths are measured again without them (a member a metre off a border made a lane 0.5 m
    wider, and the whole line followed: sweep seed 3, drive 3). The edge lines' markings
    (``kinds`` of the stripes not ``dashed``) are placed from their road side first
    (:func:`.reference_line.edge_lines_from_the_road_side`)."""
    edges = [
        border if kind != "dashed" else None
        for border, kind in zip(match.stripe_borders, kinds, strict=True)
    ]
    found = edge_lines_from_the_road_side(
        found,
        chains,
        edges,
        lanes=match.lanes,
        edge_width_m=profile.markings.edge_width_m,
        min_points=params.edge_line_min_points,
    )

    def widths_of(
        guide: Guide, chains: Chains, borders: Sequence[int | None]
    ) -> tuple[FloatArray, FloatArray]:
        return lane_widths(
            guide,
            markings=found,
            chains=chains,
            stripe_borders=borders,
            lanes=match.lanes,
            lane_width_m=profile.lanes.lane_width_m,
            right_lane_width_m=profile.lanes.right_lane_width_m,
            max_gap_m=params.lane_width_max_gap_m,
            min_samples=params.lane_width_min_samples,
            tolerance=params.lane_width_tolerance,
        )

    _, widths = widths_of(first, chains, match.stripe_borders)
    chains, borders = without_jumps(
        markings=found,
        chains=chains,
        stripe_borders=match.stripe_borders,
        lane_widths_m=widths,
        track_m=track[0],
        max_jump_m=params.reference_max_jump_m,
        reach_m=params.reference_jump_reach_m,
    )
    # The first guide had to be built from every marking; the widths and the reference line
    # are measured on the guide rebuilt from the matched stripes (free of stray markings at
    # the segment start, which bent the first one 0.5 m over 80 m: sweep seed 3, drive 3)
    final = matched_guide(
        markings=found,
        chains=chains,
        stripe_borders=borders,
        fallback=first,
        bin_m=params.guide_bin_m,
        max_deviation_rad=params.guide_max_deviation_rad,
        link_min_m=params.guide_link_min_m,
        link_max_m=params.guide_link_max_m,
        weight_max_m=params.guide_weight_max_m,
        step_m=params.guide_step_m,
        track=track,
    )
    measured, widths = widths_of(final, chains, borders)
    span = driven_span(
        final,
        poses=data.poses,
        passes=data.segment.passes,
        to_segment=data.segment.origin.inverse(),
    )
    line = dense_reference(
        final,
        markings=found,
        chains=chains,
        stripe_borders=borders,
        lane_widths_m=widths,
        planes=planes,
        span_m=span,
        spacing_m=params.reference_spacing_m,
        half_window_m=params.reference_window_m,
        max_off_m=params.border_max_misfit_m,
        sample_step_m=params.reference_sample_step_m,
        fit_min_points=params.reference_fit_min_points,
        fit_passes=params.reference_fit_passes,
        outlier_sigmas=params.reference_outlier_sigmas,
        outlier_floor_m=params.reference_outlier_floor_m,
    )
    return measured, line


def on_the_road(
    segment_id: str,
    line: ReferenceLine,
    track: Track,
    *,
    lanes: int,
    profile: Profile,
    params: ExtractionConfig,
) -> tuple[FloatArray, float]:
    """Step 8d: the reference line without points off the driven road, and their share
    (:func:`.reference_line.on_the_driven_road`)."""
    return on_the_driven_road(
        segment_id,
        line.reference_m,
        track[0],
        lanes=lanes,
        lane_width_m=profile.lanes.lane_width_m,
        margin_lanes=params.off_road_margin_lanes,
        max_share=params.max_off_road_share,
    )
