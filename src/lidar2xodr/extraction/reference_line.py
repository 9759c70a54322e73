"""Step 8, third part (paper III-G): lane widths and the dense reference line.

The reference line is the middle of lane 1, the leftmost lane (German motorways; border
numbering in :mod:`.lane_matching`). For each marking of a matched stripe, points along its
axis are moved along the in-plane normal (road-plane normal x road direction) by the
offset of its border to the middle of lane 1 (the sum of lane widths between them, lane 1
counted half; measured widths where both borders are seen, lanes between two seen borders
sharing the span as the profile's widths do, else the profile's: the rightmost lane
``right_lane_width_m``, the others ``lane_width_m``; the edge lines' markings placed from
their road side first, :func:`edge_lines_from_the_road_side`). The union
is fitted by a robust local linear fit of ``t(s)`` and ``z(s)`` on the guide (:mod:`.guide`;
two passes, outliers beyond 3 robust sigmas dropped): the guide carries the curvature, so
the fit does not cut curves. The line is cut to the segment's passes, and points that
cannot lie on the road the vehicle drove are left out (:func:`on_the_driven_road`).
"""

from __future__ import annotations

import itertools
import logging
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from lidar2xodr.errors import SegmentError
from lidar2xodr.extraction.ground import GroundPlanes
from lidar2xodr.extraction.guide import Guide
from lidar2xodr.extraction.lane_matching import profile_widths_m
from lidar2xodr.extraction.linking import markings_centres
from lidar2xodr.geometry import Polyline
from lidar2xodr.model import FloatArray, Marking, Pass, PoseSeries, Transform

log = logging.getLogger(__name__)

_MAD_TO_SIGMA = 1.4826  # not tuning: a normal distribution's sigma per median absolute deviation
_HALF_TOLERANCE = 1e-9  # not tuning: cumulated weights this close to half are half (rounding)
_TRACK_STEP_M = 5.0  # numerical: track points this far apart: a tangent free of GNSS noise
_SPACED_WINDOW = 64  # numerical: track points tested at once by _spaced (no effect on it)
# not tuning: the road-side quantile of an edge marking's points across (0.5 +- this)
_EDGE_QUANTILE_FROM_MIDDLE = 0.4


@dataclass(frozen=True, slots=True)
class ReferenceLine:
    """The dense reference line (R, 3) cut to the segment's passes and uncut (segment frame),
    the lane borders ``borders_m`` (border index -> (R', 3) line) and the RMS distance of the
    matched marking centres to their border line (``residual_m``)."""

    reference_m: FloatArray
    full_reference_m: FloatArray
    borders_m: dict[int, FloatArray]
    residual_m: float


def edge_lines_from_the_road_side(
    markings: Sequence[Marking],
    chains: Sequence[Sequence[int]],
    stripe_borders: Sequence[int | None],
    *,
    lanes: int,
    edge_width_m: float,
    min_points: int,
) -> list[Marking]:
    """The markings with those of the edge lines (borders 0 and ``lanes``) placed from the
    side of their points towards the road (paper III-G, beyond the paper).

    Beyond an edge line without shoulder lies the verge, whose returns can be as bright as
    paint and join the line's cluster: on the simulator's curvy roads the right edge line's
    markings came out 5.6 cm outward (median across, RTK-class poses), the other borders'
    within 0.5 cm. The road side is asphalt, dark, so its quantile is clean. For a uniform
    band of ``edge_width_m`` the 90 % quantile of the points across lies 0.4 of the width
    from its middle (for n points on average (1 + 0.9 (n - 1)) / (n + 1) - 0.5 of it); the
    centre is that quantile (10 % for the left edge, whose road lies to its right) moved back
    by as much. Markings with fewer than ``min_points`` points keep their centre.
    """
    out = list(markings)
    for chain, border in zip(chains, stripe_borders, strict=True):
        if border not in (0, lanes):
            continue
        road_side = -1.0 if border == 0 else 1.0  # left normal: the road is on its left
        for i in chain:
            out[i] = _placed_from(out[i], road_side, edge_width_m, min_points)
    return out


def _placed_from(marking: Marking, road_side: float, width_m: float, min_points: int) -> Marking:
    if marking.points_m.shape[0] < min_points:
        return marking
    d = marking.direction
    side = np.array([-d[1], d[0], 0.0])
    side /= max(float(np.linalg.norm(side)), 1e-12)
    across = (marking.points_m - marking.centre_m) @ side
    share = 0.5 + road_side * _EDGE_QUANTILE_FROM_MIDDLE
    inner = float(np.quantile(across, share))
    # where numpy's (linear) quantile of n uniform points falls on average, as a share of
    # the band from its middle: 0.4 for many points, 0.27 for five (the sample's extremes
    # lie inside the band), so that sparse markings are not pulled towards the road
    n = marking.points_m.shape[0]
    expected = (1.0 + share * (n - 1)) / (n + 1) - 0.5
    return replace(marking, centre_m=marking.centre_m + (inner - expected * width_m) * side)


def lane_widths(
    guide: Guide,
    *,
    markings: Sequence[Marking],
    chains: Sequence[Sequence[int]],
    stripe_borders: Sequence[int | None],
    lanes: int,
    lane_width_m: float,
    right_lane_width_m: float,
    max_gap_m: float,
    min_samples: int,
    tolerance: float,
) -> tuple[FloatArray, FloatArray]:
    """Measured widths (n,) of the lanes (NaN where unseen) and the widths to use: the
    measured ones within ``tolerance`` x the profile's, else the profile's
    (:func:`measure_lane_widths` for ``max_gap_m`` and ``min_samples``; the profile's widths:
    :func:`.lane_matching.profile_widths_m`)."""
    border_st: dict[int, tuple[FloatArray, FloatArray]] = {}
    for chain, border in zip(chains, stripe_borders, strict=True):
        if border is not None:
            s, t = guide.to_st(markings_centres(markings, chain))
            old = border_st.get(border, (np.zeros(0), np.zeros(0)))
            border_st[border] = (np.concatenate([old[0], s]), np.concatenate([old[1], t]))
    rules = profile_widths_m(lanes, lane_width_m, right_lane_width_m)
    measured = measure_lane_widths(
        border_st=border_st,
        lanes=lanes,
        max_gap_m=max_gap_m,
        min_samples=min_samples,
        profile_widths=rules,
    )
    usable = np.isfinite(measured) & (np.abs(measured - rules) <= tolerance * rules)
    return measured, np.where(usable, measured, rules)


def driven_span(
    guide: Guide, *, poses: PoseSeries, passes: Sequence[Pass], to_segment: Transform
) -> tuple[float, float]:
    """Arc length of the segment's passes on the guide (the reference line is cut to it).

    ``to_segment``: segment <- map; all poses when fewer than two lie within the passes.
    """
    keep = np.zeros(len(poses), dtype=bool)
    for p in passes:
        keep |= (poses.time_ns >= p.start_ns) & (poses.time_ns <= p.end_ns)
    if keep.sum() < 2:
        keep[:] = True
    s, _ = guide.to_st(to_segment.apply(poses.position_m[keep]))
    return float(s.min()), float(s.max())


def dense_reference(
    guide: Guide,
    *,
    markings: Sequence[Marking],
    chains: Sequence[Sequence[int]],
    stripe_borders: Sequence[int | None],
    lane_widths_m: FloatArray,
    planes: GroundPlanes,
    span_m: tuple[float, float],
    spacing_m: float,
    half_window_m: float,
    max_off_m: float,
    sample_step_m: float,
    fit_min_points: int,
    fit_passes: int,
    outlier_sigmas: float,
    outlier_floor_m: float,
) -> ReferenceLine:
    """The reference line every ``spacing_m`` from the markings of the matched stripes.

    ``lane_widths_m``: (n,) the widths to use (:func:`lane_widths`); ``span_m``: the arc
    length of the passes (:func:`driven_span`), the line covers it and the markings;
    ``max_off_m``: see :func:`_on_their_line`; ``sample_step_m``: see
    :func:`reference_candidates`; ``half_window_m`` and the fit's numbers: see
    :func:`robust_local_fit`.
    """
    to_ref = offsets_to_reference(lane_widths_m)
    used = _on_their_line(
        guide, markings=markings, chains=chains, stripe_borders=stripe_borders, max_off_m=max_off_m
    )
    sel = [markings[i] for i, _ in used]
    centres = np.array([m.centre_m for m in sel])
    _, tangents, _ = guide.frame_at(guide.to_st(centres)[0])
    cands = reference_candidates(
        markings=sel,
        offsets_m=[float(to_ref[b]) for _, b in used],
        normals=planes.normal_at(centres),
        tangents=tangents,
        step_m=sample_step_m,
    )
    s_c, t_c = guide.to_st(cands)
    lo = min(float(s_c.min()), span_m[0])
    hi = max(float(s_c.max()), span_m[1])
    step = spacing_m
    stations = np.arange(lo, hi + step / 2, step)

    def fit(values: FloatArray) -> FloatArray:
        return robust_local_fit(
            s_m=s_c,
            values=values,
            stations_m=stations,
            half_window_m=half_window_m,
            min_points=fit_min_points,
            passes=fit_passes,
            outlier_sigmas=outlier_sigmas,
            outlier_floor_m=outlier_floor_m,
        )

    t_fit = fit(t_c)
    z_fit = fit(cands[:, 2])
    point, tangent, left = guide.frame_at(stations)
    full = point + left * t_fit[:, None]
    full[:, 2] = z_fit
    tangent3 = np.gradient(full, axis=0) if full.shape[0] > 1 else tangent
    in_plane = in_plane_left(normals=planes.normal_at(full), tangents=tangent3)
    borders = {b: full - in_plane * float(to_ref[b]) for b in range(to_ref.shape[0])}
    inside = (stations >= span_m[0] - step / 2) & (stations <= span_m[1] + step / 2)
    residual = _residual(
        guide,
        centres=centres,
        borders=[b for _, b in used],
        stations=stations,
        t_fit=t_fit,
        to_ref=to_ref,
    )
    return ReferenceLine(
        reference_m=full[inside] if inside.sum() >= 2 else full,
        full_reference_m=full,
        borders_m=borders,
        residual_m=residual,
    )


def _on_their_line(
    guide: Guide,
    *,
    markings: Sequence[Marking],
    chains: Sequence[Sequence[int]],
    stripe_borders: Sequence[int | None],
    max_off_m: float,
) -> list[tuple[int, int]]:
    """(marking, border) of matched stripes, without members off their stripe's line.

    A wrong link can put a marking of another line into a chain; it is dropped here when its
    offset is more than ``max_off_m`` from the chain's median offset. The median weighs each
    member by its length (issue 14): a chain along an edge line can hold more short blobs
    beside the line (verge, shoulder clutter) than 6 m parts of the line itself, and a
    median by count then sat on the blobs and dropped the line's own parts (seed 2 drive 7
    of the sweep: a segment start 0.9 m off).
    """
    used: list[tuple[int, int]] = []
    for chain, border in zip(chains, stripe_borders, strict=True):
        if border is None:
            continue
        _, t = guide.to_st(markings_centres(markings, chain))
        lengths = np.array([markings[i].length_m for i in chain], dtype=np.float64)
        keep = np.abs(t - weighted_median(t, lengths)) <= max_off_m
        used.extend((i, border) for i, k in zip(chain, keep, strict=True) if k)
    return used


def without_jumps(
    *,
    markings: Sequence[Marking],
    chains: Sequence[Sequence[int]],
    stripe_borders: Sequence[int | None],
    lane_widths_m: FloatArray,
    track_m: FloatArray,
    max_jump_m: float,
    reach_m: float,
) -> tuple[tuple[tuple[int, ...], ...], tuple[int | None, ...]]:
    """The chains without their members on the wrong side of a jump (:func:`_jumped_off`)
    and their borders (None for a chain left with no member), for the guide and the line.

    ``lane_widths_m``: (n,) the widths to use (:func:`lane_widths`); ``track_m``: (P, 3)
    the vehicle's positions in time order (segment frame).
    """
    off: set[int] = set()
    if len(track_m) >= 2:
        off = _jumped_off(
            markings=markings,
            chains=chains,
            stripe_borders=stripe_borders,
            to_ref_m=offsets_to_reference(lane_widths_m),
            track_m=track_m,
            max_jump_m=max_jump_m,
            reach_m=reach_m,
        )
    kept = [tuple(i for i in chain if i not in off) for chain in chains]
    return (
        tuple(k if k else tuple(c) for k, c in zip(kept, chains, strict=True)),
        tuple(b if k else None for k, b in zip(kept, stripe_borders, strict=True)),
    )


def _jumped_off(
    *,
    markings: Sequence[Marking],
    chains: Sequence[Sequence[int]],
    stripe_borders: Sequence[int | None],
    to_ref_m: FloatArray,
    track_m: FloatArray,
    max_jump_m: float,
    reach_m: float,
) -> set[int]:
    """Markings of matched chains on the wrong side of a lateral jump off their line (issue
    14).

    A chain along an edge line can be linked on into the verge clutter beside it (US drive
    22 of the 100 km sweep: the left edge line's chain left the line for blobs 0.9-2 m
    beside it for its last 40 m, and the reference line followed them 0.7 m off). The guide
    bends with such a chain, so it cannot show the jump; the vehicle's track can. Offsets
    are measured from the track (P, 3, time order); the track's own lateral motion (lane
    keeping, lane changes) moves every border alike.

    - *Cut*: between two consecutive members of a chain, a step of more than ``max_jump_m``
      that differs by more than ``max_jump_m`` from the step of every other matched chain
      over the same stretch (the chain that moved against the others, not the ones that
      stayed; a chain ending within ``reach_m`` counts as going on as it ends). Where no
      other chain reaches the stretch nothing is cut: a lone line cannot be told from the
      vehicle's own motion.
    - *Keep*: each part of a cut chain whose reference offset (its offset plus its
      border's ``to_ref_m``) is within ``max_jump_m`` of that of the chains without a cut
      that reach it; a part none reaches is kept only when it has the most paint of its
      chain. The markings of the other parts are returned.
    """
    track = Polyline.of(_spaced(track_m, _TRACK_STEP_M))
    members: list[_Member] = []
    for chain, border in zip(chains, stripe_borders, strict=True):
        if border is None or len(chain) < 2:
            continue
        s, t, _ = track.station_offset(markings_centres(markings, chain))
        order = np.argsort(s, kind="stable")
        ref = t[order] + float(to_ref_m[border])
        members.append(_Member(s[order], t[order], ref, [chain[k] for k in order]))
    cuts = [_cuts(k, members, max_jump_m=max_jump_m, reach_m=reach_m) for k in range(len(members))]
    whole = [m for m, c in zip(members, cuts, strict=True) if not c]
    off: set[int] = set()
    for member, at in zip(members, cuts, strict=True):
        if not at:
            continue
        parts = np.split(np.arange(len(member.s_m)), at)
        paint = [sum(markings[member.ids[q]].length_m for q in part) for part in parts]
        for p, part in enumerate(parts):
            near = _others_reference(whole, member.s_m[part], reach_m=reach_m)
            agrees = (
                abs(float(np.median(member.ref_m[part])) - near) <= max_jump_m
                if np.isfinite(near)
                else p == int(np.argmax(paint))
            )
            if not agrees:
                off.update(member.ids[q] for q in part)
    return off


def _cuts(k: int, members: Sequence[_Member], *, max_jump_m: float, reach_m: float) -> list[int]:
    """Where chain ``k`` jumps (:func:`_jumped_off`): the index of each first member after."""
    others = [m for j, m in enumerate(members) if j != k]
    s, t = members[k].s_m, members[k].t_m
    return [
        q + 1
        for q in range(len(s) - 1)
        if _jumped(
            t[q + 1] - t[q], _other_steps(others, s[q], s[q + 1], reach_m=reach_m), max_jump_m
        )
    ]


def _spaced(points_m: FloatArray, step_m: float) -> FloatArray:
    """The points (N, 3) in order, each at least ``step_m`` from the last one kept (a
    standing vehicle's repeated positions give a polyline no direction)."""
    keep = [0]
    xy = points_m[:, :2]
    k = 1
    while k < len(xy):  # the next point far enough, looked for _SPACED_WINDOW at a time
        step = xy[k : k + _SPACED_WINDOW] - xy[keep[-1]]
        far = np.flatnonzero(np.hypot(step[:, 0], step[:, 1]) >= step_m)
        if far.size:
            keep.append(k + int(far[0]))
            k = keep[-1] + 1
        else:
            k += _SPACED_WINDOW
    if len(keep) < 2:
        keep.append(len(points_m) - 1)
    return np.asarray(points_m[keep])


@dataclass(frozen=True, slots=True)
class _Member:
    """A matched chain seen from the track: stations, offsets and reference offsets (m) of
    its members in station order, and their marking ids."""

    s_m: FloatArray
    t_m: FloatArray
    ref_m: FloatArray
    ids: list[int]


def _others_reference(others: Sequence[_Member], s_m: FloatArray, *, reach_m: float) -> float:
    """Median reference offset of the other chains at the stations ``s_m`` they reach (within
    ``reach_m`` of their ends; NaN where none does)."""
    values = [
        np.interp(s_m[inside], o.s_m, o.ref_m)
        for o in others
        if (inside := (s_m >= o.s_m[0] - reach_m) & (s_m <= o.s_m[-1] + reach_m)).any()
    ]
    return float(np.median(np.concatenate(values))) if values else np.nan


def _jumped(step_m: float, other_steps_m: Sequence[float], max_jump_m: float) -> bool:
    """A step off the track that no other covering chain made (:func:`_jumped_off`)."""
    return (
        abs(step_m) > max_jump_m
        and len(other_steps_m) > 0
        and min(abs(step_m - o) for o in other_steps_m) > max_jump_m
    )


def _other_steps(
    others: Sequence[_Member], s0_m: float, s1_m: float, *, reach_m: float
) -> list[float]:
    """Lateral steps (m) from ``s0_m`` to ``s1_m`` of the chains reaching both (within
    ``reach_m`` of their ends, where they are taken as going on as they end)."""
    return [
        float(np.interp(s1_m, o.s_m, o.t_m) - np.interp(s0_m, o.s_m, o.t_m))
        for o in others
        if o.s_m[0] - reach_m <= s0_m and o.s_m[-1] + reach_m >= s1_m
    ]


def weighted_median(values: FloatArray, weights: FloatArray) -> float:
    """The median of ``values`` each counted ``weights`` times (np.median for equal weights:
    where half the weight falls between two values, their mean)."""
    order = np.argsort(values, kind="stable")
    v = np.asarray(values, dtype=np.float64)[order]
    w = np.maximum(np.asarray(weights, dtype=np.float64)[order], 0.0)
    total = float(w.sum())
    if total <= 0.0:
        return float(np.median(v))
    cum = np.cumsum(w)
    half = total / 2
    k = int(np.searchsorted(cum, half * (1 - _HALF_TOLERANCE), side="left"))
    if k + 1 < len(v) and abs(float(cum[k]) - half) <= half * _HALF_TOLERANCE:
        return float((v[k] + v[k + 1]) / 2)
    return float(v[k])


def _residual(
    guide: Guide,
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


def on_the_driven_road(
    segment_id: str,
    reference_m: FloatArray,
    track_m: FloatArray,
    *,
    lanes: int,
    lane_width_m: float,
    margin_lanes: float,
    max_share: float,
) -> tuple[FloatArray, float]:
    """The reference line without the points that cannot be on the road the vehicle drove.

    The reference line is the middle of the leftmost lane, so it lies at most
    ``lanes - 1`` lane widths beside the vehicle's track (P, 3); the limit is
    ``lanes + margin_lanes`` lane widths, one and a half lanes more by default (an exit or
    added lane OSM does not count, the shoulder, a lane change). Points farther off come
    from a segment whose poses or stripes went wrong (degraded GNSS: 27 m off at a segment
    end) and are left out (the export bridges them). Returns the kept points and the share
    left out; raises SegmentError when more than ``max_share`` of the line is off the road.
    """
    if track_m.shape[0] == 0 or reference_m.shape[0] == 0:
        return reference_m, 0.0
    limit_m = (max(lanes, 1) + margin_lanes) * lane_width_m
    distance, _ = cKDTree(track_m[:, :2]).query(reference_m[:, :2])
    keep = distance <= limit_m
    share = float(1.0 - keep.mean())
    if share > max_share:
        raise SegmentError(
            f"{segment_id}: reference line off the driven road: {share:.0%} of it farther "
            f"than {limit_m:.1f} m from the vehicle's track"
        )
    if share > 0:
        log.info(
            "%s: %.0f %% of the reference line off the driven road left out",
            segment_id,
            share * 100,
        )
    return reference_m[keep], share


# --------------------------------------------------------------------------- pieces
def offsets_to_reference(lane_widths_m: FloatArray) -> FloatArray:
    """Offset L(b) (m, to the left) from border b to the middle of lane 1, b = 0..n."""
    cum = np.concatenate([[0.0], np.cumsum(lane_widths_m)])
    out: FloatArray = cum - lane_widths_m[0] / 2
    return out


def measure_lane_widths(
    *,
    border_st: dict[int, tuple[FloatArray, FloatArray]],
    lanes: int,
    max_gap_m: float,
    min_samples: int = 1,
    profile_widths: FloatArray | None = None,
) -> FloatArray:
    """Width of lane k (k = 1..n) where borders k-1 and k are both seen; the lanes between
    two seen borders with none seen between them share the span in the proportion of
    ``profile_widths`` (n,) (a worn separator does not leave the lanes beside it at the
    profile's width while the edge line beyond them is seen); NaN otherwise, or where fewer
    than ``min_samples`` left-border samples lie beside the right border (two marking
    centres made a 4 cm error in both lanes of a span: sweep seed 0, worn/busy drive 15)."""
    widths = np.full(lanes, np.nan)
    rules = np.ones(lanes) if profile_widths is None else np.asarray(profile_widths, float)
    seen = sorted(b for b in border_st if 0 <= b <= lanes)
    for left, right in itertools.pairwise(seen):
        span = _median_gap(border_st[left], border_st[right], max_gap_m, min_samples)
        if np.isfinite(span):
            share = rules[left:right] / rules[left:right].sum()
            widths[left:right] = span * share
    return widths


def _median_gap(
    left: tuple[FloatArray, FloatArray],
    right: tuple[FloatArray, FloatArray],
    max_gap_m: float,
    min_samples: int,
) -> float:
    """Median lateral distance (m) from the ``right`` border's (s, t) to the ``left`` one's,
    over the left samples within ``max_gap_m`` of the right one's extent (NaN: fewer than
    ``min_samples``)."""
    s_l, t_l = left
    order = np.argsort(right[0])
    s_r, t_r = right[0][order], right[1][order]
    near = (s_l >= s_r[0] - max_gap_m) & (s_l <= s_r[-1] + max_gap_m)
    if near.sum() < min_samples:
        return float("nan")
    return float(np.median(t_l[near] - np.interp(s_l[near], s_r, t_r)))


def reference_candidates(
    *,
    markings: Sequence[Marking],
    offsets_m: Sequence[float],
    normals: FloatArray,
    tangents: FloatArray,
    step_m: float,
) -> FloatArray:
    """Dense reference points (P, 3): marking axis samples moved by their border offset.

    ``normals``: (M, 3) upward road-plane normal at each marking; ``tangents``: (M, 3) road
    direction there (the guide's: a partial scan's own direction is too noisy to carry a
    point 9 m across the road). The move is along the in-plane left normal. The axis is
    sampled every ``step_m``; a marking shorter than one step gives its centre only.
    """
    out = []
    for marking, offset, up, tangent in zip(markings, offsets_m, normals, tangents, strict=True):
        left = np.cross(up, tangent)
        left /= max(float(np.linalg.norm(left)), 1e-12)
        half = marking.length_m / 2
        steps = np.arange(-half, half + 1e-9, step_m) if half >= step_m / 2 else np.zeros(1)
        axis = marking.centre_m + steps[:, None] * tangent
        out.append(axis + offset * left)
    return np.concatenate(out) if out else np.zeros((0, 3))


def robust_local_fit(
    *,
    s_m: FloatArray,
    values: FloatArray,
    stations_m: FloatArray,
    half_window_m: float,
    min_points: int,
    passes: int,
    outlier_sigmas: float,
    outlier_floor_m: float,
) -> FloatArray:
    """Local linear fit of ``values(s)`` at each station, box kernel, ``passes`` (2) passes.

    After each pass, values further from the fit than ``outlier_sigmas`` (3) robust standard
    deviations (1.4826 MAD), but at least ``outlier_floor_m``, are left out. Stations with
    fewer than ``min_points`` in their window are interpolated from their neighbours.
    """
    keep = np.ones(s_m.shape[0], dtype=bool)
    fitted = np.full(stations_m.shape[0], np.nan)
    for _ in range(passes):
        fitted = _local_linear(s_m[keep], values[keep], stations_m, half_window_m, min_points)
        good = np.isfinite(fitted)
        if not good.any():
            return fitted
        fitted = np.interp(stations_m, stations_m[good], fitted[good])
        resid = values - np.interp(s_m, stations_m, fitted)
        mad = float(np.median(np.abs(resid[keep]))) * _MAD_TO_SIGMA
        keep = np.abs(resid) <= max(outlier_sigmas * mad, outlier_floor_m)
    return fitted


def _local_linear(
    s: FloatArray, y: FloatArray, stations: FloatArray, half: float, min_points: int
) -> NDArray[np.float64]:
    order = np.argsort(s)
    s, y = s[order], y[order]
    ref = float(stations.mean()) if stations.size else 0.0
    x = s - ref
    c = [np.concatenate([[0.0], np.cumsum(v)]) for v in (np.ones_like(x), x, x * x, y, x * y)]
    lo = np.searchsorted(s, stations - half, side="left")
    hi = np.searchsorted(s, stations + half, side="right")
    n, sx, sxx, sy, sxy = (ci[hi] - ci[lo] for ci in c)
    det = n * sxx - sx * sx
    # a station beyond the points of its window takes the line at the nearest point: a
    # slope from a metre of points at a segment's first marking is not carried metres on
    first = s[np.minimum(lo, len(s) - 1)] if len(s) else stations
    last = s[np.maximum(hi - 1, 0)] if len(s) else stations
    xs = np.clip(stations, first, np.maximum(first, last)) - ref
    with np.errstate(invalid="ignore", divide="ignore"):
        slope = (n * sxy - sx * sy) / det
        intercept = (sy - slope * sx) / n
        line = intercept + slope * xs
    flat = sy / np.maximum(n, 1)
    spread_ok = det > 1e-6 * np.maximum(n, 1) ** 2  # not tuning: a degenerate window
    out = np.where(spread_ok, line, flat)
    out = np.where(n >= min_points, out, np.nan)
    return np.asarray(out, dtype=np.float64)


def in_plane_left(*, normals: FloatArray, tangents: FloatArray) -> FloatArray:
    """Unit left normals (N, 3) in the road plane from plane normals and road tangents."""
    left = np.cross(normals, tangents)
    out: FloatArray = left / np.maximum(np.linalg.norm(left, axis=1, keepdims=True), 1e-12)
    return out
