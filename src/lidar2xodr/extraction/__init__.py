"""Per-segment lane markings and reference line (paper III-C to III-G).

:func:`extract_segment` reads like the paper, one module per step:

1. :mod:`.accumulate` - de-skewed points in the segment frame (III-C);
2. :mod:`.ground` - RANSAC ground planes per distance window, inliers + below (III-C);
3. :mod:`.markings` - reflectivity 25 % (retry 20 %), radius outlier removal (III-C);
4. :mod:`.clustering` - DBSCAN, long clusters cut into solid 6 m parts (III-D);
5. :mod:`.linking` - RANSAC line directions, directed search with γ stabilisation (III-D);
6. :mod:`.refinement` - chain ends fused with the 3.5x search (III-E);
7. :mod:`.classify` - solid / dashed / unknown (III-F);
8. :mod:`.reference_line` - border matching, dense reference line, lane borders (III-G).

The retry at the lower threshold happens when the first threshold yields no cluster or no
two consecutive markings. A segment fails (:class:`~lidar2xodr.errors.SegmentError`) only
when there is nothing to go on; a border assignment that relied on a guess is returned with
``quality["ambiguous"] = 1`` and the reason in ``SegmentResult.reason``, so the pipeline can
rerun it with the results of its ``neighbours`` (their borders in the map frame vote for the
border index of every stripe that continues theirs).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from lidar2xodr.config import ExtractionConfig, Profile
from lidar2xodr.errors import SegmentError
from lidar2xodr.extraction import accumulate as accumulate_step
from lidar2xodr.extraction import reference_line as ref
from lidar2xodr.extraction.classify import classify_stripe, resolve_by_rules
from lidar2xodr.extraction.clustering import cluster_markings
from lidar2xodr.extraction.ground import GroundPlanes, fit_ground, ground_mask
from lidar2xodr.extraction.linking import (
    chains_from_successors,
    consensus_directions,
    link_markings,
    rebuilt,
    solid_successors,
    with_ransac_directions,
)
from lidar2xodr.extraction.markings import (
    reflectivity_value,
    remove_radius_outliers,
    select_markings,
)
from lidar2xodr.extraction.refinement import refine_chains
from lidar2xodr.model import (
    FloatArray,
    IntArray,
    Marking,
    MarkingClass,
    SegmentData,
    SegmentResult,
    SegmentStatus,
    Stripe,
    quat_to_matrix,
)

__all__ = ["ExtractionTrace", "extract_segment", "run_extraction"]

log = logging.getLogger(__name__)

_MAX_GROUND_SAMPLE = 10_000
_MAX_OFF_ROAD_SHARE = 0.5  # a segment with more of its reference line off the road fails
_WIDTH_TOLERANCE = 0.15  # measured lane widths further off the profile are not used


@dataclass(frozen=True, slots=True)
class ExtractionTrace:
    """Intermediate results for plots (paper Fig. 4), all in the segment frame.

    ``marking_points_m``: (N, 3) marking candidates after outlier removal;
    ``markings`` / ``chains``: markings and fused chains; ``ground_points_m``: (G, 3)
    subsample of the ground; ``reference_m``: (R, 3) the uncropped reference line.
    """

    marking_points_m: FloatArray
    markings: tuple[Marking, ...]
    chains: tuple[tuple[int, ...], ...]
    ground_points_m: FloatArray
    reference_m: FloatArray
    threshold: float


class _Timer:
    def __init__(self) -> None:
        self.times: dict[str, float] = {}

    @contextmanager
    def step(self, name: str) -> Iterator[None]:
        start = time.perf_counter()
        yield
        self.times[f"time_{name}_s"] = self.times.get(f"time_{name}_s", 0.0) + (
            time.perf_counter() - start
        )


def extract_segment(
    data: SegmentData,
    *,
    profile: Profile,
    params: ExtractionConfig,
    neighbours: Sequence[SegmentResult] = (),
) -> SegmentResult:
    """Stripes, lane borders and the dense reference line of one segment (map frame)."""
    return run_extraction(data, profile=profile, params=params, neighbours=neighbours)[0]


def run_extraction(
    data: SegmentData,
    *,
    profile: Profile,
    params: ExtractionConfig,
    neighbours: Sequence[SegmentResult] = (),
) -> tuple[SegmentResult, ExtractionTrace]:
    """:func:`extract_segment` plus the intermediate results."""
    sid = data.segment.id
    timer = _Timer()
    if data.xyz_sensor_m.shape[0] == 0:
        raise SegmentError(f"{sid}: no LiDAR points")
    if len(data.poses) == 0:
        raise SegmentError(f"{sid}: no poses")
    with timer.step("accumulate"):
        keep, sampled = points_to_accumulate(data.intensity, params)
        xyz = accumulate_step.accumulate(
            xyz_sensor_m=data.xyz_sensor_m[keep],
            time_ns=data.time_ns[keep],
            poses=data.poses,
            extrinsic=data.extrinsic,
            origin=data.segment.origin,
        )
        intensity = data.intensity[keep]
    with timer.step("ground"):
        planes, ground = _ground(xyz, sampled, data, params)
    # indices instead of boolean masks on the (N, 3) cloud: masks are 3x slower here; the
    # reflectivity tests run on all accumulated points, combined with the ground mask
    found = _markings_with_retry(
        sid, xyz, ground, intensity=intensity, profile=profile, params=params, timer=timer
    )
    marking_points, markings, chains, threshold = found
    with timer.step("classify"):
        kinds = [_classify(c, markings, profile, params) for c in chains]
    with timer.step("reference_line"):
        track = _track(data)
        dark = intensity < reflectivity_value(threshold, diffuse_scale=params.diffuse_scale)
        asphalt = np.flatnonzero(dark & ground & sampled)
        geometry = _reference(
            data,
            markings=markings,
            chains=chains,
            kinds=kinds,
            planes=planes,
            asphalt_m=xyz[asphalt[:: max(1, asphalt.shape[0] // _MAX_GROUND_SAMPLE)]],
            profile=profile,
            params=params,
            neighbours=neighbours,
            track=track,
        )
        reference, off_road = _on_the_driven_road(
            sid, geometry.reference_m, track[0], lanes=geometry.lanes, profile=profile
        )
    final_kinds = [
        resolve_by_rules(
            kind, border, lanes=geometry.lanes, edges_solid=profile.markings.edges_solid
        )
        for kind, border in zip(kinds, geometry.stripe_borders, strict=True)
    ]
    ground_idx = np.flatnonzero(ground & sampled)
    quality: dict[str, float | int | str] = {
        "points_used": int(data.xyz_sensor_m.shape[0]),
        "points_accumulated": int(xyz.shape[0]),
        "ground_sample_points": int(np.count_nonzero(sampled)),
        "ground_points_in_sample": int(ground_idx.shape[0]),
        "marking_points": int(marking_points.shape[0]),
        "markings": len(markings),
        "stripes": len(chains),
        "stripes_matched": sum(b is not None for b in geometry.stripe_borders),
        "classes_from_rules": sum(a != b for a, b in zip(kinds, final_kinds, strict=True)),
        "threshold_used": threshold,
        "residual_m": geometry.residual_m,
        "ambiguous": int(bool(geometry.reason)),
        "off_road_share": off_road,
        "used_neighbours": int(geometry.used_neighbours),
        "lanes": geometry.lanes,
        **timer.times,
    }
    stripes = tuple(
        Stripe(
            markings_centres(markings, chain),
            tuple(chain),
            kind,
            border,
            _paint_width(markings, chain),
        )
        for chain, kind, border in zip(chains, final_kinds, geometry.stripe_borders, strict=True)
    )
    origin = data.segment.origin
    result = SegmentResult(
        segment_id=sid,
        reference_m=origin.apply(reference),
        borders_m={b: origin.apply(p) for b, p in geometry.borders_m.items()},
        lane_widths_m=geometry.lane_widths_m,
        stripes=stripes,
        quality=quality,
        status=SegmentStatus.DONE,
        reason=f"ambiguous: {geometry.reason}" if geometry.reason else "",
    )
    ground_sample = xyz[ground_idx[:: max(1, ground_idx.shape[0] // _MAX_GROUND_SAMPLE)]]
    trace = ExtractionTrace(
        marking_points, markings, chains, ground_sample, geometry.full_reference_m, threshold
    )
    log.info("%s: %d stripes, residual %.3f m", sid, len(stripes), geometry.residual_m)
    return result, trace


def markings_centres(markings: Sequence[Marking], chain: Sequence[int]) -> FloatArray:
    """(M, 3) centres of the chain's markings in chain order."""
    return np.array([markings[i].centre_m for i in chain], dtype=np.float64).reshape(-1, 3)


def _paint_width(markings: Sequence[Marking], chain: Sequence[int]) -> float:
    widths = np.array([markings[i].width_m for i in chain])
    weights = np.array([markings[i].points_m.shape[0] for i in chain], dtype=np.float64)
    return float(np.average(widths, weights=weights))


# --------------------------------------------------------------------------- steps 1-6
def points_to_accumulate(
    intensity: NDArray[np.float32], params: ExtractionConfig
) -> tuple[IntArray, NDArray[np.bool_]]:
    """Indices of the points worth de-skewing, and which of them form the ground sample.

    Only two kinds of points are ever used after step 1 (paper III-C): marking candidates
    (reflectivity at or above the lower of the two thresholds, ~5 % of a motorway cloud)
    and the points the ground planes are fitted to. RANSAC draws ``ground_subsample``
    points per window anyway, so the planes come from an even stride of the cloud
    (``ground_sample_points``, default 40 k; every point when the cloud is smaller). The
    ground test (inlier or below) is then applied to the candidates only: the result for
    them is the paper's, at a fraction of the cost (the Horizon's 1 M points per 5 s).
    """
    count = intensity.shape[0]
    stride = max(1, -(-count // params.ground_sample_points))
    lowest = min(params.reflectivity_threshold, params.reflectivity_retry_threshold)
    wanted = select_markings(
        intensity=intensity, threshold=lowest, diffuse_scale=params.diffuse_scale
    )
    wanted[::stride] = True
    keep: IntArray = np.flatnonzero(wanted)
    return keep, keep % stride == 0


def _ground(
    xyz: FloatArray, sampled: NDArray[np.bool_], data: SegmentData, params: ExtractionConfig
) -> tuple[GroundPlanes, np.ndarray]:
    """Planes fitted to the ``sampled`` points; the ground mask (N,) of all ``xyz``."""
    seg_pos = data.segment.origin.inverse().apply(data.poses.position_m)
    chord = (seg_pos[-1] - seg_pos[0]) * np.array([1.0, 1.0, 0.0])
    norm = float(np.linalg.norm(chord))
    axis = chord / norm if norm > 1.0 else np.array([1.0, 0.0, 0.0])
    try:
        planes = fit_ground(
            xyz_m=xyz[sampled],
            axis=axis,
            window_m=params.ground_window_m,
            iterations=params.ground_ransac_iterations,
            inlier_m=params.ground_inlier_m,
            subsample=params.ground_subsample,
            max_tilt_deg=params.ground_max_tilt_deg,
            seed=params.seed,
        )
    except ValueError as err:
        raise SegmentError(f"{data.segment.id}: {err}") from err
    return planes, ground_mask(xyz_m=xyz, planes=planes, inlier_m=params.ground_inlier_m)


def _markings_with_retry(
    sid: str,
    xyz: FloatArray,
    ground: np.ndarray,
    *,
    intensity: np.ndarray,
    profile: Profile,
    params: ExtractionConfig,
    timer: _Timer,
) -> tuple[FloatArray, tuple[Marking, ...], tuple[tuple[int, ...], ...], float]:
    thresholds = (params.reflectivity_threshold, params.reflectivity_retry_threshold)
    best: tuple[FloatArray, tuple[Marking, ...], tuple[tuple[int, ...], ...], float] | None = None
    for threshold in thresholds:
        with timer.step("markings"):
            bright = select_markings(
                intensity=intensity, threshold=threshold, diffuse_scale=params.diffuse_scale
            )
            cand = xyz[np.flatnonzero(np.logical_and(bright, ground, out=bright))]
            cand = cand[
                remove_radius_outliers(
                    xyz_m=cand,
                    radius_m=params.outlier_radius_m,
                    min_neighbours=params.outlier_min_neighbours,
                )
            ]
        markings, chains = _markings_and_chains(cand, profile, params, timer)
        if markings and (best is None or not best[1]):
            best = (cand, markings, chains, threshold)
        if markings and any(len(c) >= 2 for c in chains):
            return cand, markings, chains, threshold
        log.info("%s: no consecutive markings at %.0f %%", sid, threshold * 100)
    if best is None:
        raise SegmentError(f"{sid}: no marking cluster after retry at {thresholds[-1] * 100:.0f} %")
    return best


def _markings_and_chains(
    cand: FloatArray, profile: Profile, params: ExtractionConfig, timer: _Timer
) -> tuple[tuple[Marking, ...], tuple[tuple[int, ...], ...]]:
    rules = profile.markings
    with timer.step("clustering"):
        markings, solid_chains = cluster_markings(
            xyz_m=cand,
            eps_m=params.dbscan_eps_m,
            min_samples=params.dbscan_min_samples,
            solid_min_length_m=params.solid_min_length_m,
            part_length_m=params.solid_part_length_m,
            max_width_m=params.max_marking_width_m,
            merge_gap_m=params.merge_gap_m,
            merge_lateral_m=params.merge_lateral_m,
            voxel_m=params.dbscan_voxel_m,
        )
    if not markings:
        return (), ()
    radius = params.search_radius_factor * profile.lanes.lane_width_m
    with timer.step("linking"):
        markings = with_ransac_directions(
            markings,
            iterations=params.line_ransac_iterations,
            inlier_m=params.line_inlier_m,
            seed=params.seed,
        )
        centres = np.array([m.centre_m for m in markings])
        dirs = consensus_directions(
            centres_m=centres,
            directions=np.array([m.direction for m in markings]),
            lengths_m=np.array([m.length_m for m in markings]),
            min_length_m=params.direction_min_length_m,
            radius_m=params.direction_radius_m,
        )
        markings = rebuilt(markings, dirs)
        centres = np.array([m.centre_m for m in markings])
        succ = link_markings(
            centres_m=centres,
            directions=dirs,
            successor=solid_successors(len(markings), solid_chains),
            step_m=params.search_step_m,
            max_distance_m=params.search_max_factor * rules.centre_distance_m,
            radius_m=radius,
            gamma=params.gamma,
            lateral_m=params.link_lateral_m,
            max_lateral_m=params.link_max_lateral_m,
            reliable=np.array([m.length_m >= params.direction_min_length_m for m in markings]),
        )
    with timer.step("refinement"):
        chains = refine_chains(
            chains=chains_from_successors(succ),
            centres_m=centres,
            directions=dirs,
            step_m=params.search_step_m,
            max_distance_m=params.refine_max_factor * rules.centre_distance_m,
            radius_m=radius,
            absorb_lateral_m=params.absorb_lateral_m,
            max_lateral_m=params.link_max_lateral_m,
        )
    return markings, tuple(tuple(c) for c in chains)


def _classify(
    chain: Sequence[int], markings: Sequence[Marking], profile: Profile, params: ExtractionConfig
) -> MarkingClass:
    return classify_stripe(
        lengths_m=np.array([markings[i].length_m for i in chain]),
        centres_m=markings_centres(markings, chain),
        solid_parts=sum(markings[i].solid for i in chain),
        dash_length_m=profile.markings.dash_length_m,
        gap_length_m=profile.markings.gap_length_m,
        solid_min_length_m=params.solid_min_length_m,
        tolerance=params.dash_length_tolerance,
        dashed_share=params.dashed_share,
        min_markings=params.distance_rule_min_markings,
        solid_coverage=params.solid_coverage,
    )


# --------------------------------------------------------------------------- step 8
@dataclass(frozen=True, slots=True)
class _Geometry:
    reference_m: FloatArray
    full_reference_m: FloatArray
    borders_m: dict[int, FloatArray]
    lane_widths_m: FloatArray
    stripe_borders: tuple[int | None, ...]
    residual_m: float
    reason: str
    used_neighbours: bool
    lanes: int


def _reference(
    data: SegmentData,
    *,
    markings: tuple[Marking, ...],
    chains: tuple[tuple[int, ...], ...],
    kinds: Sequence[MarkingClass],
    planes: GroundPlanes,
    asphalt_m: FloatArray,
    profile: Profile,
    params: ExtractionConfig,
    neighbours: Sequence[SegmentResult],
    track: tuple[FloatArray, FloatArray],
) -> _Geometry:
    lanes_rule = profile.lanes
    lane_w = lanes_rule.lane_width_m
    guide = ref.build_guide(markings=markings, chains=chains, bin_m=params.guide_bin_m, track=track)
    st = [guide.to_st(markings_centres(markings, c)) for c in chains]
    offsets = np.array([float(np.median(t)) for _, t in st])
    groups = ref.group_stripes(
        offsets_m=offsets,
        kinds=kinds,
        widths_m=np.array([_paint_width(markings, c) for c in chains]),
        counts=[len(c) for c in chains],
        tolerance_m=params.group_tolerance_m,
        narrow_m=profile.markings.separator_width_m,
        wide_m=profile.markings.edge_width_m,
    )
    votes = _votes(
        data, groups, chains=chains, markings=markings, neighbours=neighbours, params=params
    )
    shoulder = lanes_rule.shoulder_width_m if data.segment.edge.shoulder_right else 0.0
    assignment = ref.assign_borders(
        groups=groups,
        lanes=data.segment.edge.lanes,
        max_lanes=lanes_rule.max_lanes,
        lane_width_m=lane_w,
        shoulder_m=shoulder,
        ground_extent_m=_ground_extent(guide, asphalt_m, params.guide_bin_m),
        votes=votes,
        max_misfit_m=params.border_max_misfit_m,
        margin=params.ambiguity_margin,
    )
    stripe_borders: list[int | None] = [None] * len(chains)
    for group, border in zip(groups, assignment.borders, strict=True):
        for i in group.stripes:
            stripe_borders[i] = border
    n = assignment.lanes
    border_st: dict[int, tuple[FloatArray, FloatArray]] = {}
    for (s, t), border in zip(st, stripe_borders, strict=True):
        if border is not None:
            old = border_st.get(border, (np.zeros(0), np.zeros(0)))
            border_st[border] = (np.concatenate([old[0], s]), np.concatenate([old[1], t]))
    measured = ref.measure_lane_widths(border_st=border_st, lanes=n, max_gap_m=10.0)
    usable = np.isfinite(measured) & (np.abs(measured - lane_w) <= _WIDTH_TOLERANCE * lane_w)
    widths = np.where(usable, measured, lane_w)
    to_ref = ref.offsets_to_reference(widths)

    def dense(on: ref.Guide) -> _Geometry:
        return _dense_reference(
            data,
            guide=on,
            markings=markings,
            chains=chains,
            stripe_borders=stripe_borders,
            to_ref=to_ref,
            planes=planes,
            params=params,
            measured=measured,
            assignment=assignment,
            used_neighbours=any(v is not None for v in votes),
        )

    # The guide had to be built from every marking; the reference line is placed on the
    # guide rebuilt from the matched stripes (free of stray markings at the segment start).
    return dense(
        ref.matched_guide(
            markings=markings,
            chains=chains,
            stripe_borders=stripe_borders,
            bin_m=params.guide_bin_m,
            fallback=guide,
            track=track,
        )
    )


def _dense_reference(
    data: SegmentData,
    *,
    guide: ref.Guide,
    markings: tuple[Marking, ...],
    chains: tuple[tuple[int, ...], ...],
    stripe_borders: Sequence[int | None],
    to_ref: FloatArray,
    planes: GroundPlanes,
    params: ExtractionConfig,
    measured: FloatArray,
    assignment: ref.Assignment,
    used_neighbours: bool,
) -> _Geometry:
    used = _on_their_line(
        guide,
        markings=markings,
        chains=chains,
        stripe_borders=stripe_borders,
        max_off_m=params.border_max_misfit_m,
    )
    sel = [markings[i] for i, _ in used]
    centres = np.array([m.centre_m for m in sel])
    _, tangents, _ = guide.frame_at(guide.to_st(centres)[0])
    cands = ref.reference_candidates(
        markings=sel,
        offsets_m=[float(to_ref[b]) for _, b in used],
        normals=planes.normal_at(centres),
        tangents=tangents,
    )
    s_c, t_c = guide.to_st(cands)
    span = _span(data, guide)
    lo = min(float(s_c.min()), span[0])
    hi = max(float(s_c.max()), span[1])
    step = params.reference_spacing_m
    stations = np.arange(lo, hi + step / 2, step)
    half = params.reference_window_m
    t_fit = ref.robust_local_fit(s_m=s_c, values=t_c, stations_m=stations, half_window_m=half)
    z_fit = ref.robust_local_fit(
        s_m=s_c, values=cands[:, 2], stations_m=stations, half_window_m=half
    )
    point, tangent, left = guide.frame_at(stations)
    full = point + left * t_fit[:, None]
    full[:, 2] = z_fit
    tangent3 = np.gradient(full, axis=0) if full.shape[0] > 1 else tangent
    in_plane = ref.in_plane_left(normals=planes.normal_at(full), tangents=tangent3)
    borders = {b: full - in_plane * float(to_ref[b]) for b in range(assignment.lanes + 1)}
    inside = (stations >= span[0] - step / 2) & (stations <= span[1] + step / 2)
    residual = _residual(
        guide,
        centres=centres,
        borders=[b for _, b in used],
        stations=stations,
        t_fit=t_fit,
        to_ref=to_ref,
    )
    return _Geometry(
        reference_m=full[inside] if inside.sum() >= 2 else full,
        full_reference_m=full,
        borders_m=borders,
        lane_widths_m=measured,
        stripe_borders=tuple(stripe_borders),
        residual_m=residual,
        reason=assignment.reason,
        used_neighbours=used_neighbours,
        lanes=assignment.lanes,
    )


def _on_their_line(
    guide: ref.Guide,
    *,
    markings: tuple[Marking, ...],
    chains: tuple[tuple[int, ...], ...],
    stripe_borders: Sequence[int | None],
    max_off_m: float,
) -> list[tuple[int, int]]:
    """(marking, border) of matched stripes, without members off their stripe's line.

    A wrong link can put a marking of another line into a chain; it is dropped here when its
    offset is more than ``max_off_m`` from the chain's median offset.
    """
    used: list[tuple[int, int]] = []
    for chain, border in zip(chains, stripe_borders, strict=True):
        if border is None:
            continue
        _, t = guide.to_st(markings_centres(markings, chain))
        keep = np.abs(t - np.median(t)) <= max_off_m
        used.extend((i, border) for i, k in zip(chain, keep, strict=True) if k)
    return used


def _residual(
    guide: ref.Guide,
    *,
    centres: FloatArray,
    borders: Sequence[int],
    stations: FloatArray,
    t_fit: FloatArray,
    to_ref: FloatArray,
) -> float:
    """RMS lateral distance of the matched marking centres to their final border line."""
    s, t = guide.to_st(centres)
    expected = np.interp(s, stations, t_fit) - to_ref[np.asarray(borders)]
    return float(np.sqrt(np.mean((t - expected) ** 2)))


def _span(data: SegmentData, guide: ref.Guide) -> tuple[float, float]:
    """Arc length of the segment's passes on the guide (the reference line is cut to it)."""
    poses = data.poses
    keep = np.zeros(len(poses), dtype=bool)
    for p in data.segment.passes:
        keep |= (poses.time_ns >= p.start_ns) & (poses.time_ns <= p.end_ns)
    if keep.sum() < 2:
        keep[:] = True
    pos = data.segment.origin.inverse().apply(poses.position_m[keep])
    s, _ = guide.to_st(pos)
    return float(s.min()), float(s.max())


def _on_the_driven_road(
    sid: str, reference_m: FloatArray, track_m: FloatArray, *, lanes: int, profile: Profile
) -> tuple[FloatArray, float]:
    """The reference line without the points that cannot be on the road the vehicle drove.

    The reference line is the middle of the leftmost lane, so it lies at most
    ``lanes - 1`` lane widths beside the vehicle's track; the limit allows one and a half
    lanes more (an exit or added lane OSM does not count, the shoulder, a lane change).
    Points farther off come from a segment whose
    poses or stripes went wrong (degraded GNSS: 27 m off at a segment end) and are left
    out (the export bridges them). Returns the kept points and the share left out; raises
    SegmentError when more than half of the line is off the road.
    """
    if track_m.shape[0] == 0 or reference_m.shape[0] == 0:
        return reference_m, 0.0
    limit_m = (max(lanes, 1) + 0.5) * profile.lanes.lane_width_m
    distance, _ = cKDTree(track_m[:, :2]).query(reference_m[:, :2])
    keep = distance <= limit_m
    share = float(1.0 - keep.mean())
    if share > _MAX_OFF_ROAD_SHARE:
        raise SegmentError(
            f"{sid}: reference line off the driven road: {share:.0%} of it farther than "
            f"{limit_m:.1f} m from the vehicle's track"
        )
    if share > 0:
        log.info("%s: %.0f %% of the reference line off the driven road left out", sid, share * 100)
    return reference_m[keep], share


def _track(data: SegmentData) -> tuple[FloatArray, FloatArray]:
    """Vehicle positions (P, 3) and forward unit vectors (P, 3) in the segment frame."""
    to_segment = data.segment.origin.inverse()
    position = to_segment.apply(data.poses.position_m)
    forward_map = quat_to_matrix(data.poses.rotation_xyzw)[:, :, 0]
    forward = to_segment.apply(forward_map) - to_segment.apply(np.zeros((1, 3)))
    return position, forward


def _ground_extent(
    guide: ref.Guide, asphalt_m: FloatArray, bin_m: float
) -> tuple[float, float] | None:
    """Median over distance bins of the leftmost / rightmost asphalt return (t, m).

    ``asphalt_m``: the asphalt returns, or an evenly strided sample of them.
    """
    if asphalt_m.shape[0] < 100:
        return None
    s, t = guide.to_st(asphalt_m)
    index = np.floor((s - s.min()) / bin_m).astype(np.int64)
    # the bins' members by one sort instead of one mask per bin (percentiles ignore order)
    order = np.argsort(index, kind="stable")
    t_sorted = t[order]
    starts = np.flatnonzero(np.diff(index[order], prepend=-1))
    left, right = [], []
    for tk in np.split(t_sorted, starts[1:]):
        if tk.size >= 20:
            low, high = np.percentile(tk, [1.0, 99.0])
            left.append(high)
            right.append(low)
    if not left:
        return None
    return float(np.median(left)), float(np.median(right))


def _votes(
    data: SegmentData,
    groups: Sequence[ref.BorderGroup],
    *,
    chains: tuple[tuple[int, ...], ...],
    markings: tuple[Marking, ...],
    neighbours: Sequence[SegmentResult],
    params: ExtractionConfig,
) -> list[int | None]:
    to_segment = data.segment.origin.inverse()
    usable = [
        {b: to_segment.apply(p) for b, p in nb.borders_m.items()}
        for nb in neighbours
        if nb.status != SegmentStatus.FAILED and not int(nb.quality.get("ambiguous", 0))
    ]
    if not usable:
        return [None] * len(groups)
    group_points = [
        np.concatenate([markings_centres(markings, chains[i]) for i in g.stripes]) for g in groups
    ]
    return ref.neighbour_votes(
        group_points_m=group_points,
        neighbour_borders_m=usable,
        match_m=params.neighbour_match_m,
        extend_m=params.neighbour_extend_m,
    )
