"""Typed settings: national rules from ``profiles/*.toml`` plus algorithm parameters.

Every number the paper gives (METHOD.md) is a default here, never a literal in a stage,
and so is every tuning number we added: one section per stage, each field with a one-line
comment naming its paper section. The resolved config is written into every workspace
(``config.toml``) and printed by ``lidar2xodr config --dump``. Stage functions take plain
keyword arguments (STYLE.md 3, 4): the conductor maps a :class:`Config` onto the steps in
one place (:mod:`lidar2xodr.pipeline.stages`), and a step with many functions maps its own
section onto them in one module (:mod:`lidar2xodr.extraction.steps`,
:func:`lidar2xodr.export.plan_fit_settings`).
"""

from __future__ import annotations

import tomllib
from importlib import resources
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, ValidationError

from lidar2xodr.errors import ConfigError
from lidar2xodr.files import toml_text

#: Livox ``tag`` noise confidence from which points are dropped (io/bag/lidar.py)
LivoxNoise = Literal["off", "high", "moderate", "low"]


class _Frozen(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")


class MarkingRules(_Frozen):
    dash_length_m: float
    gap_length_m: float
    separator_width_m: float
    edge_width_m: float
    edges_solid: bool = True

    @property
    def centre_distance_m(self) -> float:
        """Regulatory distance between the centres of consecutive dashes."""
        return self.dash_length_m + self.gap_length_m


class LaneRules(_Frozen):
    lane_width_m: float
    right_lane_width_m: float
    shoulder_width_m: float
    link_lane_width_m: float
    max_lanes: int
    #: III-H (beyond the paper): the parallel length of the deceleration lane before an exit
    #: and the acceleration lane after an entry where the stripes show none (0: no guess)
    aux_lane_length_m: float = 0.0


class Profile(_Frozen):
    """National marking and lane rules for one road class (paper III-F, III-G)."""

    name: str
    country: str
    road_classes: list[str]
    markings: MarkingRules
    lanes: LaneRules


class SegmentationConfig(_Frozen):
    """Paper III-B and the point reduction of III-C."""

    match_radius_m: float = 25.0  # III-B: OSM edges farther from a pose are no candidates
    heading_tolerance_deg: float = 45.0  # III-B: edges turned more are no candidates
    distance_weight: float = 1.0  # III-B: cost per metre between pose and edge
    heading_weight_m_per_rad: float = 10.0  # III-B: cost of heading difference, metres per radian
    continuity_penalty_m: float = 5.0  # III-B: cost of leaving the last edge's neighbours
    merge_window_h: float = 8.0  # III-B: passes of one edge closer in time are one observation
    drop_above_sensor_m: float = 0.0  # III-C step 2: points this far above the sensor are dropped
    lateral_margin_m: float = 1.0  # III-C step 3: kept beyond the OSM road width on each side
    layer_penalty_m: float = 10.0  # III-B: cost of an edge on another layer (overpasses)
    continuity_gap_s: float = 1.0  # III-B: a time gap this long resets the continuity term
    frame_lead_s: float = 1.0  # III-C: frames this long before a pass see its road ahead
    pose_margin_s: float = 1.0  # III-C: poses kept beyond a pass for the de-skew
    default_lanes: int = 2  # III-B: lanes of a carriageway without an OSM lanes tag
    default_link_lanes: int = 1  # III-B: lanes of a link (ramp) without an OSM lanes tag
    along_weight: float = 50.0  # III-B: cost of a pose beyond an edge's ends, per share of it
    branch_penalty_m: float = 1000.0  # III-B: cost of an edge not reachable from the last one
    branch_hops: int = 3  # III-B: graph hops that count as reachable
    livox_noise: LivoxNoise = "moderate"  # III-A: Livox-tagged noise this sure or surer is dropped
    clock_tolerance_s: float = 1.0  # III-A: a sensor range sticking out less: no partial overlap
    recording_gap_s: float = 2.0  # III-A: bags closer in time are pieces of one recording
    osm_corridor_m: float = 2000.0  # III-B: OSM ways farther from every pose are not read in
    max_segment_length_m: float = 500.0  # III-B, issue 18: longer edges: sub-segments (inf: none)
    segment_overlap_m: float = 25.0  # III-B, issue 18: a sub-segment's poses beyond each cut


class ExtractionConfig(_Frozen):
    """Paper III-C to III-G; thresholds as fractions of diffuse reflectance (Livox 0-150)."""

    ground_ransac_iterations: int = 100  # III-C step 4: RANSAC hypotheses per ground window
    ground_inlier_m: float = 0.08  # III-C step 4: plane distance of a ground inlier
    reflectivity_threshold: float = 0.25  # III-C step 6: paint from 25 % diffuse reflectance
    reflectivity_retry_threshold: float = 0.20  # III-C step 6: the retry at 25 % - 5 %
    outlier_radius_m: float = 0.3  # III-C step 7: radius of the outlier removal
    outlier_min_neighbours: int = 3  # III-C step 7: fewer neighbours in it: an outlier
    dbscan_eps_m: float = 0.35  # III-D: DBSCAN neighbourhood radius
    dbscan_min_samples: int = 4  # III-D: DBSCAN core point size
    dbscan_voxel_m: float = 0.08  # III-D: DBSCAN sees one point per voxel (speed)
    solid_min_length_m: float = 12.0  # III-D: longer clusters are solid
    solid_part_length_m: float = 6.0  # III-D: solid clusters are cut into parts this long
    gamma: float = 0.5  # III-D: direction stabilisation v(i+1) = g v*(i) + (1 - g) v*(i-1)
    search_step_m: float = 3.0  # III-D: step of the search distance d
    search_max_factor: float = 1.5  # III-D: d_max = this x the regulatory centre distance
    refine_max_factor: float = 3.5  # III-E: d_max of the chain-end search
    dash_length_tolerance: float = 0.10  # III-F: dash length within +-10 % of the rule
    dashed_share: float = 0.5  # III-F: dashed if more than this share of markings fit
    distance_rule_min_markings: int = 4  # III-F: the centre-distance rule needs more markings
    reference_spacing_m: float = 0.5  # III-G: spacing of the dense reference line
    # Additions of the extraction stage (issue 5); not numbers of the paper unless noted.
    diffuse_scale: float = 150.0  # III-C: Livox reflectivity 0-150 = 0-100 % diffuse
    ground_window_m: float = 10.0  # III-C step 4: road length of one RANSAC plane
    ground_subsample: int = 1000  # III-C step 4: points drawn per window for hypotheses
    ground_sample_points: int = 40_000  # III-C step 4: even stride of the cloud fitted to
    ground_max_tilt_deg: float = 15.0  # III-C step 4: steeper RANSAC planes are no ground
    line_ransac_iterations: int = 40  # III-D: hypotheses of the RANSAC 3D line fit
    line_inlier_m: float = 0.1  # III-D: inlier distance of the RANSAC 3D line fit
    max_marking_width_m: float = 0.8  # III-D: wider clusters are not paint (grass, vehicles)
    search_radius_factor: float = 0.5  # III-D: ball radius = this x the lane width
    solid_coverage: float = 0.7  # III-F: painted share of a span above which solid
    border_max_misfit_m: float = 0.8  # III-G: a stripe farther off every border matches none
    group_tolerance_m: float = 0.5  # III-G: stripes laterally closer are one border
    ambiguity_margin: float = 1.0  # III-G: a best assignment closer to the next is ambiguous
    neighbour_match_m: float = 0.75  # III-G: a neighbour border this near votes for a stripe
    neighbour_extend_m: float = 25.0  # III-G: neighbour borders continued beyond ends
    reference_window_m: float = 6.0  # III-G: half window of the robust local line fit
    guide_bin_m: float = 10.0  # III-G: along-road bin of the guide and the asphalt extent
    direction_min_length_m: float = 2.0  # III-D: shorter markings take neighbours' direction
    direction_radius_m: float = 20.0  # III-D: neighbours a short marking's direction comes from
    merge_gap_m: float = 2.0  # III-D: collinear fragments closer are one marking
    merge_lateral_m: float = 0.4  # III-D: lateral limit of that merge
    absorb_lateral_m: float = 0.4  # III-E: chains on another's line are one stripe
    link_lateral_m: float = 0.5  # III-D: this near the search line: nearest wins
    link_max_lateral_m: float = 1.0  # III-D: farther off the search line: never linked
    seed: int = 0  # III-C/D: seed of every RANSAC draw (reproducible maps)
    # Tuning numbers once module constants of extraction/: all beyond the paper (it gives none).
    # accumulate.py (III-C)
    deskew_grid_ns: int = 1_000_000  # III-C: time grid of the fast de-skew (slerp at its nodes)
    deskew_grid_min_points: int = 10_000  # III-C: fewer points are each slerped exactly
    # ground.py (III-C)
    ground_min_window_points: int = 30  # III-C: fewest points a window's own plane is fitted to
    ground_sparse_share: float = 0.1  # III-C: windows below this x the median borrow a plane
    ground_kink_deg: float = 2.0  # III-C: a plane tilted more against its neighbours borrows one
    ground_kink_neighbours: int = 2  # III-C: windows on each side the kink test compares with
    ground_refine_max_deg: float = 5.0  # III-C: a refit turning the RANSAC plane more is dropped
    # clustering.py (III-D)
    merge_end_m: float = 0.5  # III-D: points this close to a cluster's extreme form its end
    merge_end_axis_m: float = 4.0  # III-D: points this close to an end give its local direction
    merge_axis_min_m: float = 1.0  # III-D: a local end direction needs points spread this far
    dbscan_leaf_size: int = 16  # III-D: k-d tree leaf size of DBSCAN, speed only (same labels)
    # linking.py (III-D)
    line_score_points: int = 96  # III-D: RANSAC lines are scored on this many points at most
    direction_nearest: int = 5  # III-D: a lone short marking takes this many nearest long ones
    direction_weight_max_m: float = 6.0  # III-D: direction weight: marking length up to this
    link_min_ahead_m: float = 0.5  # III-D: a linked candidate lies at least this far ahead
    link_min_step_m: float = 1.0  # III-D: a link this long is a short marking's direction
    # refinement.py (III-E)
    refine_curve_span_m: float = 30.0  # III-E: chains spanning more search along a fitted parabola
    refine_curve_fit_m: float = 80.0  # III-E: the parabola fits the centres this near the end
    refine_curve_fit_rms_m: float = 0.1  # III-E: the parabola is used when its RMS is below this
    refine_min_radius_m: float = 300.0  # III-E: parabola clipped to this radius (tightest motorway)
    refine_min_ahead_m: float = 0.5  # III-E: a fused chain start lies at least this far ahead
    absorb_margin: float = 0.25  # III-E: share of a polyline piece a point may lie beyond its ends
    absorb_beyond_m: float = 10.0  # III-E: a point may lie this far beyond a polyline's end centres
    # classify.py (III-F)
    paint_gap_share: float = 0.5  # III-F: paint nearer than this x the gap is one run
    period_tolerance_factor: float = 1.5  # III-F: run spacing within this x dash_length_tolerance
    solid_coverage_min_dashes: float = 2.0  # III-F: the coverage rule needs this many dashes
    # guide.py (III-G)
    guide_max_deviation_rad: float = 0.08  # III-G: directions further off the vehicle's are unused
    guide_link_min_m: float = 1.0  # III-G: shorter links between centres give no direction
    guide_link_max_m: float = 40.0  # III-G: longer links between centres give no direction
    guide_weight_max_m: float = 6.0  # III-G: direction weight: marking length up to this
    guide_step_m: float = 1.0  # III-G: grid step the guide's heading is integrated on
    # lane_matching.py (III-G)
    ground_extent_sample_points: int = 10_000  # III-G: asphalt returns sampled for the extent
    ground_extent_min_points: int = 100  # III-G: fewer asphalt returns give no road extent
    ground_extent_bin_points: int = 20  # III-G: a distance bin needs this many asphalt returns
    ground_extent_percentile: float = 1.0  # III-G: asphalt extent: this and 100 - this percentile
    ground_extent_margin_m: float = 1.5  # III-G: a road edge this far beyond the asphalt costs
    width_class_min_difference_m: float = 0.05  # III-G: closer paint widths tell no class
    neighbour_vote_share: float = 0.6  # III-G: share of a group's hits one neighbour border needs
    neighbour_extend_step_m: float = 1.0  # III-G: point spacing of a border's continuation
    neighbour_direction_points: int = 20  # III-G: end points a continuation's direction comes from
    score_misfit_m: float = 0.5  # III-G: a misfit to the lane grid this large costs one point
    score_class: float = 2.0  # III-G: points for a class fitting its border (solid edge, dashed)
    score_class_wrong: float = 3.0  # III-G: points lost for a class contradicting its border
    score_width: float = 1.0  # III-G: points won (lost) for a paint width that fits (does not)
    score_vote: float = 4.0  # III-G: points won (lost) for agreeing with a neighbour (not)
    score_unmatched: float = 1.0  # III-G: points lost per stripe group left without a border
    score_no_ground: float = 1.0  # III-G: points lost per road edge placed beyond the asphalt
    score_per_lane: float = 0.25  # III-G: points lost per lane when OSM gives no lane count
    # reference_line.py (III-G)
    lane_width_max_gap_m: float = 10.0  # III-G: border points this far beyond the other are unused
    lane_width_min_samples: int = 3  # III-G: fewer border points beside the other: not measured
    lane_width_tolerance: float = 0.15  # III-G: widths further off the profile's (share) are unused
    edge_line_min_points: int = 4  # III-G: an edge marking with fewer keeps its median centre
    reference_sample_step_m: float = 1.0  # III-G: spacing of the points moved from a marking's axis
    reference_fit_min_points: int = 3  # III-G: stations with fewer points are interpolated
    reference_fit_passes: int = 2  # III-G: passes of the robust local line fit
    reference_outlier_sigmas: float = 3.0  # III-G: residuals beyond this x 1.4826 MAD are dropped
    reference_outlier_floor_m: float = 0.05  # III-G: residuals below this are never dropped
    reference_max_jump_m: float = 0.4  # III-G: a chain stepping this far off the others is cut
    reference_jump_reach_m: float = 10.0  # III-G: borders judge a cut chain this far past ends
    off_road_margin_lanes: float = 0.5  # III-G: reference within lanes + this widths of the track
    max_off_road_share: float = 0.5  # III-G: a segment with more of its reference line off fails
    # fusion.py (several passes of one segment, beyond the paper)
    coregister_max_lateral_m: float = 1.0  # border / dash of another pass within this: the same
    coregister_max_along_m: float = 3.0  # dash centres of two passes this close: the same dash
    coregister_min_points: int = 20  # fewer border points shared: no lateral / height offset
    coregister_min_dashes: int = 3  # fewer dashes shared: no longitudinal offset
    change_threshold_m: float = 0.3  # observations > 8 h apart this far apart: the road changed
    change_shift_sigmas: float = 3.0  # a whole-road shift: also beyond this x the two passes' sigma
    fusion_gnss_sigma_m: float = 0.05  # a pass's horizontal GNSS 1-sigma when its fixes report none
    fusion_marking_sigma_m: float = 0.05  # lateral 1-sigma of one marking point (pass weight)


class ReconcileConfig(_Frozen):
    """Reconciliation across segments (issue 14, beyond the paper): reconcile/lanes.py and
    reconcile/sanity.py."""

    joint_lanes: bool = True  # decide every chain's lane indices jointly (False: per segment)
    max_shift: int = 2  # lanes by which the chain may move a segment's own assignment
    joint_sigma_m: float = 0.25  # lateral offset at a joint that costs one point
    joint_cap: float = 40.0  # most a joint can cost (a disagreement of unknown cause)
    lane_change_cap: float = 6.0  # most a joint costs where the OSM lane count changes there
    shift_weight: float = 1.0  # cost per III-G score point a shift loses in the segment
    unknown_shift_cost: float = 20.0  # cost per lane where the segment reports no shift cost
    heading_points: int = 5  # reference points of the end direction at a joint
    accept_offset_m: float = 0.5  # a moved segment must meet its neighbours this closely
    sanity_max_wiggle_m: float = 0.25  # reconcile/sanity.py: a line further off a cubic: bridged
    sanity_window_m: float = 50.0  # reconcile/sanity.py: length of the cubic windows
    sanity_max_step_m: float = 0.5  # reconcile/sanity.py: off both neighbours more: bridged


class ExportConfig(_Frozen):
    """Paper III-H."""

    odr_version: str = "1.7"  # III-H: OpenDRIVE version written (1.6 or 1.7)
    fit_tolerance_m: float = 0.02  # III-H: paramPoly3 pieces are split until this close
    end_weight: float = 100.0  # III-H: weight of segment start/end points in the fit
    flag_lateral_offset_m: float = 0.2  # III-H: joint offset above this is flagged for review
    date: str = "2024-01-01T00:00:00"  # III-H: header date (fixed: same input, same bytes)
    ramp_length_m: float = 150.0  # III-H: ramp's connecting road in the junction, at most
    junction_length_m: float = 20.0  # III-H: length of the junction's connecting roads
    taper_length_m: float = 100.0  # III-H: a lane count change fades in / out over this
    taper_search_m: float = 300.0  # beyond the paper: III-H a fade's stripes sought this far
    taper_min_length_m: float = 30.0  # beyond the paper: III-H shortest fade fitted to them
    taper_min_points: int = 3  # beyond the paper: III-H fewer edge line points: taper_length_m
    taper_min_width_m: float = 0.2  # beyond the paper: III-H a fading lane's edge line this far
    fit_residual_window_m: float = 10.0  # III-H: window of the fit residual check
    min_piece_length_m: float = 5.0  # III-H: shortest paramPoly3 piece
    max_piece_length_m: float = 300.0  # III-H: longest paramPoly3 piece (and profile knot spacing)
    # Numbers of the export stage that the paper does not give (export/*.py, PlanFitSettings).
    fit_arc_tolerance_m: float = 1e-3  # beyond the paper: III-H max |arc length(p) - p| per piece
    fit_arc_margin: float = 0.9  # beyond the paper: III-H share of it allowed at checked points
    fit_bending_weight: float = 1e-4  # beyond the paper: III-H bending energy weight (data 1/point)
    fit_max_split_rounds: int = 40  # beyond the paper: III-H max rounds of halving bad pieces
    fit_max_turn_rad: float = 0.3  # beyond the paper: III-H faster turn in fit_turn_base_m: erratic
    fit_turn_base_m: float = 2.0  # beyond the paper: III-H distance over which a turn is measured
    fit_turn_margin_m: float = 3.0  # beyond the paper: III-H points this near erratic turns: out
    fit_spike_base_m: float = 5.0  # beyond the paper: III-H half chord of the spike test
    fit_spike_m: float = 1.0  # beyond the paper: III-H points this far off that chord: spikes
    fit_fill_m: float = 20.0  # beyond the paper: III-H shorter runs between outs go too
    fit_max_arc_growth: float = 0.1  # beyond the paper: III-H max curve growth of a split round
    fit_settle_rounds: int = 3  # beyond the paper: III-H fit / arc-length rounds of first fit
    profile_pull_scale: float = 1e-6  # beyond the paper: III-H row scale of weak pulls in profiles
    projection_step_m: float = 0.25  # beyond the paper: III-H plan-view step to project points
    lanelet2_step_m: float = 1.0  # beyond the paper: node spacing of the Lanelet2 bounds (issue 20)
    lanelet2_location: str = "nonurban"  # beyond the paper: Lanelet2 ``location`` of the lanelets
    width_sample_step_m: float = 2.0  # beyond the paper: III-H step of default lane width samples
    bridge_step_m: float = 0.5  # beyond the paper: III-H point spacing of bridged segments
    end_heading_points: int = 5  # beyond the paper: III-H points of a reference line end heading
    bridge_heading_m: float = 40.0  # beyond the paper: III-H a bridge's end tangents from this
    cut_feather_m: float = 20.0  # III-H, issue 18: a step at a sub-segment cut spread this far
    bounds_step_m: float = 1.0  # beyond the paper: III-H road sample step of the header bounds
    ramp_open_width_m: float = 0.01  # beyond the paper: III-H narrower lanes at a ramp: faded out
    aux_lane_search_m: float = 500.0  # beyond the paper: III-H exit/entry lane sought this far
    aux_lane_min_width_m: float = 2.5  # beyond the paper: III-H its edge line this far right..
    aux_lane_max_width_m: float = 4.5  # beyond the paper: III-H ..to this far of the last lane
    aux_lane_taper_m: float = 60.0  # beyond the paper: III-H RAA taper of an exit/entry lane
    aux_lane_max_gap_m: float = 100.0  # beyond the paper: III-H longest gap in its edge line
    aux_lane_min_points: int = 10  # beyond the paper: III-H fewer edge line points: no lane
    aux_lane_width_tolerance_m: float = 0.3  # beyond the paper: III-H its line this near its width
    ramp_knot_spacing_m: float = 20.0  # beyond the paper: III-H ramp path curvature knots
    ramp_osm_sigma_m: float = 2.0  # beyond the paper: III-H link node noise where not measured
    ramp_osm_sigma_floor_m: float = 0.1  # beyond the paper: III-H measured node noise at least
    ramp_osm_sigma_min_nodes: int = 5  # beyond the paper: III-H fewer nodes measured: the above
    ramp_osm_max_offset_m: float = 5.0  # beyond the paper: III-H nodes farther off: another road
    ramp_curvature_change_sigma_per_m: float = 0.0015  # beyond the paper: III-H prior per knot
    min_converted_share: float = 0.5  # beyond the paper: less of the drive converted: map unwritten


class TrajectoryConfig(_Frozen):
    """Beyond the paper (issue 17): pose quality and the poses that survive bad GNSS."""

    poses: Literal["corrected", "raw"] = "corrected"  # beyond: raw = the GNSS/INS poses as read
    degraded_sigma_m: float = 0.15  # beyond: a fix reporting more horizontal 1-sigma is degraded
    merge_gap_s: float = 1.0  # beyond: degraded stretches closer than this are one episode
    min_episode_s: float = 0.2  # beyond: shorter degraded stretches are no episode
    outage_gap_s: float = 0.5  # beyond: fixes this far apart leave a GNSS outage between them
    episode_pad_s: float = 1.0  # beyond: the fixes this close to an episode are distrusted too
    anchor_s: float = 3.0  # beyond: good fixes on each side of an episode anchor the smoother
    lateral_sigma_m: float = 0.002  # beyond: sideways slip of one INS step (non-holonomic car)
    vertical_sigma_m: float = 0.002  # beyond: motion along the body z axis in one INS step
    accel_sigma_mps2: float = 0.05  # beyond: IMU forward acceleration noise (speed change), m/s²
    correlation_s: float = 30.0  # beyond: a degraded fix's error stays this long (bias, not noise)
    huber_sigmas: float = 3.0  # beyond: GNSS residuals beyond this many sigma weigh less (Huber)
    irls_iterations: int = 5  # beyond: reweighting rounds of the robust least squares
    flag_sigma_m: float = 0.2  # beyond: an episode whose estimated sigma stays above is flagged
    outage_drift: float = 0.005  # beyond: Hermite bridge drift per metre of outage (no IMU in it)
    speed_window_s: float = (
        2.0  # beyond: fixes this long before / after an outage give its end speeds
    )
    outage_heading: Literal["rate", "rotation"] = (
        "rate"  # beyond: heading error closed in an outage
    )
    closure_iterations: int = (
        3  # beyond: Gauss-Newton rounds of the outage closure (heading, scale)
    )
    dead_reckoning_drift: float = 0.0002  # beyond: dead-reckoned drift per metre after the closure
    lidar_markings: bool = False  # beyond: refine episodes by the paint of consecutive windows
    marking_window_s: float = 0.3  # beyond: LiDAR frames grouped into windows this long
    marking_pairs: int = 3  # beyond: each window aligned with its next this many
    marking_min_range_m: float = 3.0  # beyond: paint from this far ahead of base_link ...
    marking_max_range_m: float = 40.0  # beyond: ... up to this far (paint returns thin out beyond)
    marking_max_lateral_m: float = 12.0  # beyond: paint up to this far left and right
    marking_ground_band_m: float = 0.15  # beyond: road-surface band around the fitted plane
    marking_bin_m: float = 0.02  # beyond: lateral profile bin
    marking_smooth_m: float = 0.04  # beyond: lateral profile smoothing (Gaussian sigma)
    marking_max_shift_m: float = 0.5  # beyond: largest shift searched between two windows
    marking_min_peak_ratio: float = 2.0  # beyond: the match peak over the mean correlation
    marking_min_points: int = 60  # beyond: paint points both windows need on their common stretch
    marking_shift_sigma_m: float = 0.015  # beyond: 1-sigma of one shift (measured on true poses)
    marking_reference_points: int = 300  # beyond: ... with this many points; fewer: sqrt growth


class EvaluationConfig(_Frozen):
    """Paper IV."""

    sample_step_m: float = 0.5  # IV: spacing of the points sampled on each reference line
    coverage_radius_m: float = 1.0  # IV: samples farther from the reference do not count (paper)
    drivability_step_m: float = 2.0  # IV: drivability check: lane-centre sample spacing along s
    drivability_jump_factor: float = 1.5  # IV: drivability: samples > this x step apart jump
    baseline_nodes_per_knot: int = 3  # IV: OSM-only baseline spline, a knot every 3 OSM nodes
    baseline_step_m: float = 0.5  # IV: OSM-only baseline reference point spacing (as III-G)


class Config(_Frozen):
    profile: Profile
    segmentation: SegmentationConfig = SegmentationConfig()
    extraction: ExtractionConfig = ExtractionConfig()
    reconcile: ReconcileConfig = ReconcileConfig()
    export: ExportConfig = ExportConfig()
    evaluation: EvaluationConfig = EvaluationConfig()
    trajectory: TrajectoryConfig = TrajectoryConfig()


def profile_names() -> list[str]:
    """Names of the profiles shipped with the package."""
    folder = resources.files("lidar2xodr") / "profiles"
    return sorted(
        p.name.removesuffix(".toml") for p in folder.iterdir() if p.name.endswith(".toml")
    )


def load_profile(name_or_path: str) -> Profile:
    """A shipped profile by name (``de_motorway``) or a TOML file by path."""
    path = Path(name_or_path)
    if path.suffix == ".toml":
        text = _read_text(path)
    elif name_or_path in profile_names():
        text = (resources.files("lidar2xodr") / "profiles" / f"{name_or_path}.toml").read_text()
    else:
        raise ConfigError(f"unknown profile {name_or_path!r}; known: {', '.join(profile_names())}")
    return Profile.model_validate(_parse(text, name_or_path))


def profile_for_country(country: str) -> Profile | None:
    """The shipped profile of an ISO 3166-1 alpha-2 country code, None when none is shipped."""
    for name in profile_names():
        profile = load_profile(name)
        if profile.country == country.upper():
            return profile
    return None


def names_a_profile(path: Path | None) -> bool:
    """Whether the config TOML at ``path`` chooses a profile itself (a ``profile`` key)."""
    return path is not None and "profile" in _parse(_read_text(path), str(path))


def load_config(path: Path | None = None, *, profile: str | None = None) -> Config:
    """Defaults, then a config TOML (sections as in :class:`Config`), then ``profile``."""
    text = _read_text(path) if path is not None else ""
    return loads_config(text, where=str(path) if path is not None else "config", profile=profile)


def loads_config(text: str, *, where: str, profile: str | None = None) -> Config:
    """:func:`load_config` from TOML text; ``where`` names its source in error messages."""
    data: dict[str, Any] = _parse(text, where) if text else {}
    if profile is not None:
        data["profile"] = load_profile(profile).model_dump()
    elif isinstance(data.get("profile"), str):
        data["profile"] = load_profile(data["profile"]).model_dump()
    elif "profile" not in data:
        data["profile"] = load_profile("de_motorway").model_dump()
    _drop_retired(data)
    try:
        return Config.model_validate(data)
    except ValidationError as err:
        first = err.errors()[0]
        loc = ".".join(str(p) for p in first["loc"])
        raise ConfigError(f"{where}: {loc}: {first['msg']}") from err


#: Settings that are gone; workspaces and configs written before still carry them with
#: their default value, which is dropped (any other value is an error: it cannot be honoured).
_RETIRED = {
    ("profile", "reference_line"): "left_lane_middle",
    # the spiral placeholder ramp (ramps follow their OSM link way now)
    ("export", "ramp_radius_m"): 300.0,
    ("export", "ramp_tail_length_m"): 50.0,
}


def _drop_retired(data: dict[str, Any]) -> None:
    for (section, key), value in _RETIRED.items():
        table = data.get(section)
        if isinstance(table, dict) and table.get(key) == value:
            del table[key]


def with_poses(config: Config, poses: str | None) -> Config:
    """``config`` with ``trajectory.poses`` set to ``poses`` ("corrected", "raw"; None: as
    it is), as the CLI's ``--poses`` gives it."""
    if poses is None:
        return config
    section = config.trajectory.model_copy(update={"poses": poses})
    return config.model_copy(update={"trajectory": section})


def dump_config(config: Config) -> str:
    """The resolved config as TOML text (sections, then keys, in model order)."""
    return toml_text(config.model_dump())


def _read_text(path: Path) -> str:
    try:
        return path.read_text(encoding="utf-8")
    except OSError as err:
        raise ConfigError(f"{path}: cannot read config: {err.strerror}") from err


def _parse(text: str, where: str) -> dict[str, Any]:
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(f"{where}: not valid TOML: {err}") from err
