"""Step 8, second part (paper III-G): stripes matched to the lane borders of the road.

Conventions. Border 0 is the left edge of the leftmost lane, border k the right border of
lane k (counted from the left); with n lanes, border n is the right edge line. German
motorways (RMS/RAA) and our simulator: border 0 solid wide (0.30 m), borders 1..n-1 dashed
narrow (0.15 m), border n solid wide (0.30 m) *between the last lane and the shoulder*; the
shoulder (Standstreifen) lies outside border n and has no outer line. This is our assumption;
a painted outer shoulder line would appear as a stripe about a shoulder width right of
border n, fit no border and stay unmatched (``border_index=None``). Lane borders are the
centre lines of the paint (OpenDRIVE road marks are centred on the lane border).

Matching stripes to borders (paper: solid edges, dashed separators by count, ambiguous
cases by the position in the cropped point cloud): stripes of equal offset on the guide
(:mod:`.guide`) are grouped; every placement of border 0 and, when OSM gives no lane count,
every count is scored (:class:`BorderScores`): class (solid at an edge, dashed inside),
paint width (wide at an edge, narrow inside), the misfit to the lane-width grid, the extent
of the ground returns left and right of the road, and - beyond the paper - the borders of
neighbouring segments (continuity across the segment border). When the best score does not
beat the second by ``margin``, the result is marked ambiguous and says why.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from lidar2xodr.extraction.guide import Guide
from lidar2xodr.extraction.linking import markings_centres, paint_width
from lidar2xodr.model import (
    FloatArray,
    Marking,
    MarkingClass,
    SegmentResult,
    SegmentStatus,
    Transform,
)


@dataclass(frozen=True, slots=True)
class LaneMatch:
    """Border index per stripe (None = not a border of this road), the lane count, why the
    assignment is ambiguous ("" when it is not) and whether neighbours voted."""

    stripe_borders: tuple[int | None, ...]
    lanes: int
    reason: str
    used_neighbours: bool
    shift_costs: tuple[float | None, ...] = ()


def match_lanes(
    guide: Guide,
    *,
    markings: Sequence[Marking],
    chains: Sequence[Sequence[int]],
    kinds: Sequence[MarkingClass],
    lanes: int | None,
    max_lanes: int,
    lane_width_m: float,
    right_lane_width_m: float,
    shoulder_m: float,
    narrow_m: float,
    wide_m: float,
    ground_extent_m: tuple[float, float] | None,
    neighbour_borders_m: Sequence[dict[int, FloatArray]],
    group_tolerance_m: float,
    min_width_difference_m: float,
    match_m: float,
    extend_m: float,
    extend_step_m: float,
    direction_points: int,
    vote_share: float,
    max_misfit_m: float,
    margin: float,
    ground_margin_m: float,
    scores: BorderScores,
    shift: int = 0,
) -> LaneMatch:
    """Border index of every stripe (chain of markings) and the lane count.

    The stripes are grouped by their median offset on ``guide`` (:func:`group_stripes`),
    the neighbours' borders (segment frame, :func:`neighbour_borders`) vote
    (:func:`neighbour_votes`), and the best placement of the border grid is chosen
    (:func:`assign_borders`); every stripe of a group gets the group's border.
    """
    groups = group_stripes(
        offsets_m=np.array(
            [float(np.median(guide.to_st(markings_centres(markings, c))[1])) for c in chains]
        ),
        kinds=kinds,
        widths_m=np.array([paint_width(markings, c) for c in chains]),
        counts=[len(c) for c in chains],
        tolerance_m=group_tolerance_m,
        narrow_m=narrow_m,
        wide_m=wide_m,
        min_width_difference_m=min_width_difference_m,
    )
    votes: list[int | None] = [None] * len(groups)
    if neighbour_borders_m:
        votes = neighbour_votes(
            group_points_m=[
                np.concatenate([markings_centres(markings, chains[i]) for i in g.stripes])
                for g in groups
            ],
            neighbour_borders_m=neighbour_borders_m,
            match_m=match_m,
            extend_m=extend_m,
            extend_step_m=extend_step_m,
            direction_points=direction_points,
            vote_share=vote_share,
        )
    assignment = assign_borders(
        groups=groups,
        lanes=lanes,
        max_lanes=max_lanes,
        lane_width_m=lane_width_m,
        right_lane_width_m=right_lane_width_m,
        shoulder_m=shoulder_m,
        ground_extent_m=ground_extent_m,
        votes=votes,
        max_misfit_m=max_misfit_m,
        margin=margin,
        ground_margin_m=ground_margin_m,
        scores=scores,
        shift=shift,
    )
    stripe_borders: list[int | None] = [None] * len(chains)
    for group, border in zip(groups, assignment.borders, strict=True):
        for i in group.stripes:
            stripe_borders[i] = border
    return LaneMatch(
        tuple(stripe_borders),
        assignment.lanes,
        assignment.reason,
        any(v is not None for v in votes),
        assignment.shift_costs,
    )


def neighbour_borders(
    neighbours: Sequence[SegmentResult], *, to_segment: Transform
) -> list[dict[int, FloatArray]]:
    """Lane borders (segment frame; ``to_segment``: segment <- map) of the neighbours that
    are not failed and not ambiguous themselves."""
    return [
        {b: to_segment.apply(p) for b, p in nb.borders_m.items()}
        for nb in neighbours
        if nb.status != SegmentStatus.FAILED and not int(nb.quality.get("ambiguous", 0))
    ]


def ground_extent(
    guide: Guide,
    asphalt_m: FloatArray,
    *,
    bin_m: float,
    min_points: int,
    bin_points: int,
    percentile: float,
) -> tuple[float, float] | None:
    """Median over distance bins of the leftmost / rightmost asphalt return (t, m).

    ``asphalt_m``: the asphalt returns, or an evenly strided sample of them (None below
    ``min_points``); per ``bin_m`` bin with at least ``bin_points`` returns, the
    ``100 - percentile`` and ``percentile`` percentiles of their offsets.
    """
    if asphalt_m.shape[0] < min_points:
        return None
    s, t = guide.to_st(asphalt_m)
    index = np.floor((s - s.min()) / bin_m).astype(np.int64)
    # the bins' members by one sort instead of one mask per bin (percentiles ignore order)
    order = np.argsort(index, kind="stable")
    t_sorted = t[order]
    starts = np.flatnonzero(np.diff(index[order], prepend=-1))
    left, right = [], []
    for tk in np.split(t_sorted, starts[1:]):
        if tk.size >= bin_points:
            low, high = np.percentile(tk, [percentile, 100.0 - percentile])
            left.append(high)
            right.append(low)
    if not left:
        return None
    return float(np.median(left)), float(np.median(right))


# --------------------------------------------------------------------------- groups
@dataclass(frozen=True, slots=True)
class BorderGroup:
    """Stripes at one lateral offset: one candidate lane border."""

    stripes: tuple[int, ...]
    offset_m: float
    kind: MarkingClass
    wide: bool | None
    markings: int


def group_stripes(
    *,
    offsets_m: FloatArray,
    kinds: Sequence[MarkingClass],
    widths_m: FloatArray,
    counts: Sequence[int],
    tolerance_m: float,
    narrow_m: float,
    wide_m: float,
    min_width_difference_m: float,
) -> list[BorderGroup]:
    """Stripes within ``tolerance_m`` of a group's mean offset join it; groups left first.

    Not transitive: a chain of lines 0.4 m apart (border, guardrail foot, ...) does not
    melt into one group whose mean lies between them (seen on the simulator). A group is
    wide when its paint is nearer ``wide_m`` than ``narrow_m``; when the profile's widths
    differ by less than ``min_width_difference_m``, the width tells nothing (``None``).
    """
    order = np.argsort(-offsets_m)
    bunches: list[list[int]] = []
    for i in order:
        if bunches and _bunch_offset(bunches[-1], offsets_m, counts) - offsets_m[i] <= tolerance_m:
            bunches[-1].append(int(i))
        else:
            bunches.append([int(i)])
    groups = []
    for bunch in bunches:
        weight = np.array([counts[i] for i in bunch], dtype=np.float64)
        votes: dict[MarkingClass, float] = {"solid": 0.0, "dashed": 0.0, "unknown": 0.0}
        for i in bunch:
            votes[kinds[i]] += counts[i]
        known: dict[MarkingClass, float] = {
            k: v for k, v in votes.items() if k != "unknown" and v > 0
        }
        kind: MarkingClass = max(known, key=lambda k: known[k]) if known else "unknown"
        width = float(np.average(widths_m[bunch], weights=weight))
        same = abs(wide_m - narrow_m) < min_width_difference_m
        wide = None if same else width > (narrow_m + wide_m) / 2
        offset = float(np.average(offsets_m[bunch], weights=weight))
        groups.append(BorderGroup(tuple(bunch), offset, kind, wide, int(weight.sum())))
    return groups


def _bunch_offset(bunch: list[int], offsets_m: FloatArray, counts: Sequence[int]) -> float:
    weights = np.array([counts[i] for i in bunch], dtype=np.float64)
    return float(np.average(offsets_m[bunch], weights=weights))


# --------------------------------------------------------------------------- matching
@dataclass(frozen=True, slots=True)
class BorderScores:
    """Points of one placement of the lane-border grid (:func:`assign_borders`), all >= 0.

    Per group: ``-misfit / misfit_m`` (its distance to the nearest border of the grid);
    ``+class_fit`` for a class that fits its border (solid at an edge, dashed inside),
    ``-class_wrong`` for one that contradicts it; ``+width`` / ``-width`` for a paint width
    that fits / does not; ``+vote`` / ``-vote`` for agreeing with a neighbour's border /
    not; ``-unmatched`` (and ``-vote`` when a neighbour voted) for a group on no border.
    Per placement: ``-no_ground`` per road edge beyond the asphalt; ``-per_lane`` per lane
    when OSM gives no lane count (the smallest count that explains the stripes wins).
    """

    misfit_m: float
    class_fit: float
    class_wrong: float
    width: float
    vote: float
    unmatched: float
    no_ground: float
    per_lane: float


@dataclass(frozen=True, slots=True)
class Assignment:
    """Border index per group (None = not a border of this road), lane count, confidence."""

    borders: tuple[int | None, ...]
    lanes: int
    score: float
    ambiguous: bool
    reason: str
    #: score lost by moving every border index by k, for k in SHIFTS (None: impossible)
    shift_costs: tuple[float | None, ...] = ()


def _group_score(
    group: BorderGroup,
    border: int,
    lanes: int,
    vote: int | None,
    misfit: float,
    *,
    scores: BorderScores,
) -> float:
    edge = border in (0, lanes)
    score = -misfit / scores.misfit_m
    if group.kind == "solid":
        score += scores.class_fit if edge else -scores.class_wrong
    elif group.kind == "dashed":
        score += -scores.class_wrong if edge else scores.class_fit
    if group.wide is not None:
        score += scores.width if group.wide == edge else -scores.width
    if vote is not None:
        score += scores.vote if vote == border else -scores.vote
    return score


def _ground_score(
    t0: float,
    tn: float,
    ground: tuple[float, float] | None,
    *,
    shoulder_m: float,
    margin_m: float,
    scores: BorderScores,
) -> float:
    """A penalty for each road edge placed where no ground was returned (the road cannot be
    there): more than ``margin_m`` beyond the asphalt's extent (right of the shoulder).

    Only this direction: more ground beyond an edge is normal (verge, median, the other
    carriageway) and says nothing.
    """
    if ground is None:
        return 0.0
    left, right = ground
    score = 0.0
    if left < t0 - margin_m:
        score -= scores.no_ground
    if right > tn - shoulder_m + margin_m:
        score -= scores.no_ground
    return score


def profile_widths_m(lanes: int, lane_width_m: float, right_lane_width_m: float) -> FloatArray:
    """The profile's width (n,) of each lane from the left: the rightmost lane
    ``right_lane_width_m``, the others ``lane_width_m``."""
    widths = np.full(lanes, lane_width_m)
    widths[-1] = right_lane_width_m
    return widths


def border_grid_m(lanes: int, lane_width_m: float, right_lane_width_m: float) -> FloatArray:
    """Offsets (n + 1,) of the borders 0..n to the right of border 0 (m), lanes as
    :func:`profile_widths_m`."""
    widths = profile_widths_m(lanes, lane_width_m, right_lane_width_m)
    return np.concatenate([[0.0], np.cumsum(widths)])


def _evaluate(
    groups: Sequence[BorderGroup],
    t0: float,
    *,
    lanes: int,
    grid_m: FloatArray,
    votes: Sequence[int | None],
    max_misfit_m: float,
    scores: BorderScores,
) -> tuple[float, tuple[int | None, ...]]:
    fits: list[tuple[int | None, float]] = []
    for group in groups:
        gap = np.abs(t0 - group.offset_m - grid_m)
        nearest = int(np.argmin(gap))
        misfit = float(gap[nearest])
        fits.append((nearest, misfit) if misfit <= max_misfit_m else (None, 0.0))
    best: dict[int, int] = {}  # border -> the group fitting it best (smallest misfit)
    for g, (b, misfit) in enumerate(fits):
        if b is not None and (b not in best or misfit < fits[best[b]][1]):
            best[b] = g
    borders: list[int | None] = []
    score = 0.0
    for g, (b, misfit) in enumerate(fits):
        if b is None or best[b] != g:
            borders.append(None)
            score -= scores.unmatched + (scores.vote if votes[g] is not None else 0.0)
            continue
        borders.append(b)
        score += _group_score(groups[g], b, lanes, votes[g], misfit, scores=scores)
    return score, tuple(borders)


def assign_borders(
    *,
    groups: Sequence[BorderGroup],
    lanes: int | None,
    max_lanes: int,
    lane_width_m: float,
    shoulder_m: float,
    ground_extent_m: tuple[float, float] | None,
    votes: Sequence[int | None],
    max_misfit_m: float,
    margin: float,
    ground_margin_m: float,
    scores: BorderScores,
    shift: int = 0,
    right_lane_width_m: float | None = None,
) -> Assignment:
    """Best placement of the lane-border grid on the groups (see the module docstring).

    The grid's lanes are ``lane_width_m`` wide; the rightmost is either that or
    ``right_lane_width_m`` (the profile's narrower right lane, RAA RQ 31), whichever
    places the stripes better: with one width for all, a right edge line 0.25 m inside the
    grid and verge clutter 0.85 m outside it fitted about equally (sweep seed 0, curvy 1).
    ``ground_extent_m``: leftmost and rightmost asphalt (:func:`ground_extent`), an edge
    placed more than ``ground_margin_m`` beyond it is penalised; ``scores``: the points.
    ``shift``: the joint assignment of the chain (:mod:`lidar2xodr.reconcile.lanes`) moved
    this segment's borders by that many lanes: the best placement so moved is returned.
    ``shift_costs``: what each shift in :data:`SHIFTS` would cost this segment's evidence.
    """
    counts = [lanes] if lanes is not None else list(range(1, max_lanes + 1))
    right_widths = sorted({lane_width_m, right_lane_width_m or lane_width_m})
    candidates: list[tuple[float, int, tuple[int | None, ...]]] = []
    for n, right_w in itertools.product(counts, right_widths):
        grid = border_grid_m(n, lane_width_m, right_w)
        for group, b in itertools.product(groups, range(n + 1)):
            t0 = group.offset_m + float(grid[b])
            score, borders = _evaluate(
                groups,
                t0,
                lanes=n,
                grid_m=grid,
                votes=votes,
                max_misfit_m=max_misfit_m,
                scores=scores,
            )
            score += _ground_score(
                t0,
                t0 - float(grid[n]),
                ground_extent_m,
                shoulder_m=shoulder_m,
                margin_m=ground_margin_m,
                scores=scores,
            )
            if lanes is None:
                score -= scores.per_lane * n  # prefer the smallest count that explains the stripes
            candidates.append((score, n, borders))
    candidates.sort(key=lambda c: -c[0])
    best_score, best_n, best = candidates[0]
    if shift:
        return _shifted(candidates, shift)
    costs = tuple(_shift_cost(candidates, candidates[0], k) for k in SHIFTS)
    rival = next((c for c in candidates[1:] if c[2] != best or c[1] != best_n), None)
    reason = ""
    if all(b is None for b in best):
        reason = "no stripe fits a lane border"
    elif rival is not None and best_score - rival[0] < margin:
        reason = (
            f"border assignment {_fmt(best)} ({best_n} lanes, score {best_score:.1f}) vs "
            f"{_fmt(rival[2])} ({rival[1]} lanes, score {rival[0]:.1f})"
        )
    return Assignment(best, best_n, best_score, bool(reason), reason, costs)


#: Lane shifts whose cost every assignment reports (for the joint assignment of a chain).
SHIFTS = (-2, -1, 1, 2)

_Candidate = tuple[float, int, tuple[int | None, ...]]


def _moved(candidate: _Candidate, best: _Candidate, k: int) -> bool:
    """Whether ``candidate`` is ``best`` with its border grid moved by ``k`` lanes: every
    group ``best`` places is moved by ``k`` or, pushed off the road, left unmatched, at
    least one is moved (groups ``best`` left out may now fit a border)."""
    pairs = [(a, b) for a, b in zip(candidate[2], best[2], strict=True) if b is not None]
    moved = [a is not None for a, _ in pairs]
    return candidate[1] == best[1] and any(moved) and all(a is None or a == b + k for a, b in pairs)


def _shift_cost(candidates: Sequence[_Candidate], base: _Candidate, k: int) -> float | None:
    """Score lost against ``base`` by the best candidate whose borders are ``base``'s moved
    by ``k`` (candidates sorted best first); None when no placement is so moved."""
    moved = next((c for c in candidates if _moved(c, base, k)), None)
    return None if moved is None else float(base[0] - moved[0])


def _shifted(candidates: Sequence[_Candidate], k: int) -> Assignment:
    """The best candidate moved by ``k`` lanes, as the chain's joint assignment decided;
    its shift costs are relative to it."""
    best = candidates[0]
    moved = next((c for c in candidates if _moved(c, best, k)), None)
    if moved is None:
        costs = tuple(_shift_cost(candidates, best, j) for j in SHIFTS)
        reason = f"the chain's lane shift {k:+d} does not fit this segment's stripes"
        return Assignment(best[2], best[1], best[0], True, reason, costs)
    costs = tuple(_shift_cost(candidates, moved, j) for j in SHIFTS)
    return Assignment(moved[2], moved[1], moved[0], False, "", costs)


def _fmt(borders: Sequence[int | None]) -> str:
    return "[" + ", ".join("-" if b is None else str(b) for b in borders) + "]"


def neighbour_votes(
    *,
    group_points_m: Sequence[FloatArray],
    neighbour_borders_m: Sequence[dict[int, FloatArray]],
    match_m: float,
    extend_m: float,
    extend_step_m: float,
    direction_points: int,
    vote_share: float,
) -> list[int | None]:
    """Border index the neighbours' borders give each group: the border of more than
    ``vote_share`` of the group's points that have one within ``match_m``.

    Each neighbour border is continued straight by ``extend_m`` beyond both ends (the
    continuity of a stripe across the segment border; points every ``extend_step_m``, in
    the direction of its last ``direction_points`` points), so a stripe that starts a few
    metres after the neighbour's last observation still finds it.
    """
    labels_list, points_list = [], []
    for borders in neighbour_borders_m:
        for index, line in borders.items():
            if line.shape[0]:
                pts = _extended(line, extend_m, step_m=extend_step_m, points=direction_points)
                points_list.append(pts)
                labels_list.append(np.full(pts.shape[0], index, dtype=np.int64))
    if not points_list:
        return [None] * len(group_points_m)
    tree = cKDTree(np.concatenate(points_list))
    labels = np.concatenate(labels_list)
    votes: list[int | None] = []
    for pts in group_points_m:
        dist, idx = tree.query(pts, distance_upper_bound=match_m)
        hit = np.isfinite(dist)
        if not hit.any():
            votes.append(None)
            continue
        values, count = np.unique(labels[idx[hit]], return_counts=True)
        top = int(np.argmax(count))
        votes.append(int(values[top]) if count[top] > vote_share * hit.sum() else None)
    return votes


def _extended(line_m: FloatArray, extend_m: float, *, step_m: float, points: int) -> FloatArray:
    """Polyline (ordered along the road) with straight continuations at both ends."""
    if line_m.shape[0] < 2 or extend_m <= 0:
        return line_m
    steps = np.arange(step_m, extend_m + 1e-9, step_m)[:, None]
    back = line_m[min(line_m.shape[0] - 1, points)] - line_m[0]
    ahead = line_m[-1] - line_m[max(0, line_m.shape[0] - 1 - points)]
    back = back / max(float(np.linalg.norm(back)), 1e-12)
    ahead = ahead / max(float(np.linalg.norm(ahead)), 1e-12)
    return np.concatenate([line_m[0] - steps[::-1] * back, line_m, line_m[-1] + steps * ahead])
