"""Lanes, lane sections and roads of a fitted chain (paper III-H).

The reference line is the middle of the leftmost lane (paper III-G), so the centre lane 0
sits at t = +c, c = half the leftmost lane's width: this constant ``laneOffset`` (one value
per chain, so linked roads agree) is the one unavoidable offset. Driving lanes are on the
right, ids -1..-n from the left, then the shoulder (type "shoulder") where OSM tags one.

- widths: from the measured lane borders (projected onto the fitted reference line), else
  the segment's ``lane_widths_m``, else the profile (the rightmost lane
  ``right_lane_width_m``); a C1 cubic per segment;
- road marks: the classified stripes (solid / broken, measured width), else the rules
  (edges solid ``edge_width_m``, separators broken ``separator_width_m``). Lane -k carries
  the mark of its outer (right) border k; the centre lane carries border 0, the left edge;
- lane count change: the rightmost lane fades out where the count drops, or fades in where
  it grows (cubic width 0 <-> w with zero slope at both ends); the fading lane has no link on
  its zero-width side. Where the stripes show the taper (:func:`measured_taper`: the lane's
  measured width on the side OSM counts it, the unmatched edge line right of the last lane
  on the other side), it fades where they show it, over the OSM node of the change; else
  over ``TaperSettings.length_m`` before the drop (after the add), as the profile expects;
- superelevation: from the heights of the projected border points across the road
  (:func:`superelevation_of`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from lidar2xodr.config import Profile
from lidar2xodr.export.fit import PlanFit
from lidar2xodr.export.profile import clip_cubics, compact_cubics, fit_profile, project_to_plan
from lidar2xodr.export.stitch import Chain, Piece
from lidar2xodr.geometry import blocks, eval_cubics
from lidar2xodr.model import FloatArray
from lidar2xodr.model.opendrive import Cubic, Lane, LaneSection, RoadMark


@dataclass(frozen=True, slots=True)
class LaneSpec:
    """A right lane of a chain section; ``widths`` in chain s (or section s when fading)."""

    id: int
    type: str
    widths: tuple[Cubic, ...]
    mark: RoadMark
    fade: str = ""  # "", "in" or "out"


@dataclass(frozen=True, slots=True)
class ChainSection:
    """Lanes between chain s ``start_m`` and ``end_m``; ``centre_mark`` the left edge;
    ``guessed``: a fade the stripes did not show (its place or length the profile's)."""

    start_m: float
    end_m: float
    lanes: tuple[LaneSpec, ...]
    centre_mark: RoadMark
    guessed: bool = False


@dataclass(frozen=True, slots=True)
class ChainLayout:
    lane_offset_m: float
    sections: tuple[ChainSection, ...]


# --------------------------------------------------------------------------- layout
def chain_layout(
    chain: Chain,
    plan: PlanFit,
    piece_s_m: FloatArray,
    borders: BorderOffsets,
    *,
    profile: Profile,
    taper: TaperSettings,
    projection_step_m: float,
    width_step_m: float,
    pull_scale: float,
) -> ChainLayout:
    """Lane sections of a chain over chain s (paper III-H). ``piece_s_m``: (P+1,) piece
    boundaries; ``borders``: the measured border points (:func:`border_offsets`).
    ``taper``: where a lane count change fades (module docstring);
    ``projection_step_m``: of :func:`.profile.project_to_plan` (stripe points);
    ``width_step_m``: sample step of widths without measured borders; ``pull_scale``: of
    :func:`.profile.fit_profile`."""
    offset = _lane_offset(borders, profile)
    counts = [lane_count(p) for p in chain.pieces]
    widths = {
        i: _lane_widths(
            chain,
            borders,
            piece_s_m,
            i,
            offset_m=offset,
            profile=profile,
            step_m=width_step_m,
            pull_scale=pull_scale,
        )
        for i in range(1, max(counts) + 1)
    }
    groups = _groups(chain, counts)
    spans = [(float(piece_s_m[f]), float(piece_s_m[k + 1])) for f, k in groups]
    fades: list[LaneFade | None] = []
    for g in range(len(groups) - 1):
        before, after = counts[groups[g][0]], counts[groups[g + 1][0]]
        if before == after:
            fades.append(None)
            continue
        default = _default_fade(spans[g], spans[g + 1], dropped=after < before, taper=taper)
        seen = measured_taper(
            chain, plan, piece_s_m, borders,
            boundary_m=spans[g][1], lanes=max(before, after), dropped=after < before,
            offset_m=offset, taper=taper, step_m=projection_step_m,
        )  # fmt: skip
        previous = next((f for f in reversed(fades) if f is not None), None)
        lo = (previous.end_m if previous is not None else spans[g][0]) + 1.0
        # room for the next change's fade, at most a third of the group after
        hi = spans[g + 1][1] - (
            1.0 if g + 2 == len(groups) else (spans[g + 1][1] - spans[g + 1][0]) / 3
        )
        fits = seen is not None and lo <= seen.start_m and seen.end_m <= hi
        fades.append(seen if fits else default)
    sections: list[ChainSection] = []
    for g, (first, last) in enumerate(groups):
        n = counts[first]
        fade_before = fades[g - 1] if g > 0 else None
        fade_after = fades[g] if g < len(fades) else None
        body_start = fade_before.end_m if fade_before is not None else spans[g][0]
        body_end = fade_after.start_m if fade_after is not None else spans[g][1]
        piece = chain.pieces[first]
        sections.append(_section(piece, body_start, body_end, n, widths=widths, profile=profile))
        if fade_after is not None:
            lanes = max(n, counts[groups[g + 1][0]])
            owner = chain.pieces[last] if fade_after.dropped else chain.pieces[groups[g + 1][0]]
            sections.append(_fading(owner, fade_after, lanes, widths=widths, profile=profile))
    return ChainLayout(offset, tuple(sections))


#: the fitted fade's grid (m): lengths, and starts around the OSM node
_FADE_LENGTH_STEP_M = 5.0
_FADE_START_STEP_M = 2.0
#: a width sample at most this far off the fade counts (m): a stray stripe does not decide
_FADE_RESIDUAL_CAP_M = 1.0
#: the lane's full width: this percentile of its widths on the side that counts it (a few
#: samples inside its own taper pull it down less than the median would)
_FULL_WIDTH_PERCENTILE = 90.0


@dataclass(frozen=True, slots=True)
class TaperSettings:
    """``ExportConfig`` taper_*: the fade's length where the stripes do not show it, how
    far around the change they are searched, its least length, the least stripe points
    that show it, and how far right of the last lane its edge line may be (m, from
    ``min_width_m``: nearer, it is the last lane's own border)."""

    length_m: float
    search_m: float
    min_length_m: float
    min_points: int
    min_width_m: float
    max_width_m: float


@dataclass(frozen=True, slots=True)
class LaneFade:
    """A lane count change: the last lane fades over chain s [start_m, end_m] (out where
    ``dropped``, else in), from or to its fitted width where the fade meets its body."""

    start_m: float
    end_m: float
    dropped: bool
    guessed: bool = False  # the profile's place or length, not the stripes'


def _default_fade(
    before: tuple[float, float], after: tuple[float, float], *, dropped: bool, taper: TaperSettings
) -> LaneFade:
    """The profile's fade: ``taper.length_m`` (at most a third of the group) inside the
    group that counts the lane, ending (drop) or starting (add) at the change."""
    if dropped:
        length = min(taper.length_m, (before[1] - before[0]) / 3)
        return LaneFade(before[1] - length, before[1], True, guessed=True)
    length = min(taper.length_m, (after[1] - after[0]) / 3)
    return LaneFade(after[0], after[0] + length, False, guessed=True)


def fade_share(u: FloatArray) -> FloatArray:
    """The share of its full width a fading lane keeps at ``u`` (0..1) of its fade out:
    1 - 3u^2 + 2u^3, zero slope at both ends (the cubic :func:`_fading` writes)."""
    u = np.clip(u, 0.0, 1.0)
    return 1.0 - 3.0 * u**2 + 2.0 * u**3


def measured_taper(
    chain: Chain,
    plan: PlanFit,
    piece_s_m: FloatArray,
    borders: Mapping[int, list[tuple[FloatArray, FloatArray]]],
    *,
    boundary_m: float,
    lanes: int,
    dropped: bool,
    offset_m: float,
    taper: TaperSettings,
    step_m: float,
) -> LaneFade | None:
    """Where lane ``lanes`` (the last of the group that counts it) fades at a count change at
    chain s ``boundary_m``, from the stripes (paper III-H; beyond the paper: OSM puts the
    change at one node, anywhere along the taper). Width samples within ``taper.search_m``:
    on the side that counts the lane its measured width, on the other side the unmatched
    stripe points right of the last lane's right border (the fading lane's edge line,
    ``min_width_m``..``max_width_m`` right of it). The fade is the cubic
    w (1 - 3u^2 + 2u^3) from full width w (here a high percentile of the widths on the
    counting side; in the map the fitted width where the fade meets the lane's body) over a
    length of ``taper.min_length_m``..``search_m`` that contains the OSM node, fitted to the
    samples (least squares, each residual capped). With fewer than ``taper.min_points``
    edge line points on the other side, the samples of the counting side place a fade of
    the profile's ``taper.length_m`` (the lane seen at full width up to the node fades
    after it); None with fewer on the counting side."""
    near = taper.search_m
    measured = _measured_width(borders, lanes, offset_m)
    if measured is None:
        return None
    own_lo, own_hi = (boundary_m - near, boundary_m) if dropped else (boundary_m, boundary_m + near)
    inside = (measured[0] >= own_lo) & (measured[0] <= own_hi)
    s_own, w_own = measured[0][inside], measured[1][inside]
    far = (boundary_m, boundary_m + near) if dropped else (boundary_m - near, boundary_m)
    s_far, d_far = outside_offsets(
        chain, plan, piece_s_m, borders, lanes=lanes - 1, window=far, step_m=step_m
    )
    keep = (d_far >= taper.min_width_m) & (d_far <= taper.max_width_m)
    s_far, d_far = s_far[keep], d_far[keep]
    if len(s_own) < taper.min_points:
        return None
    lengths = np.arange(taper.min_length_m, near + 1e-9, _FADE_LENGTH_STEP_M)
    if len(s_far) < taper.min_points:  # its edge line unseen: where it starts, not how long
        s_far, d_far = s_far[:0], d_far[:0]
        lengths = np.array([min(taper.length_m, near)])
    full = float(np.percentile(w_own, _FULL_WIDTH_PERCENTILE))
    sign = 1.0 if dropped else -1.0  # mirrored: an add is a drop read against the driving
    x = sign * (np.concatenate([s_own, s_far]) - boundary_m)
    w = np.concatenate([w_own, d_far])
    best: tuple[float, float, float] | None = None
    cap = _FADE_RESIDUAL_CAP_M**2
    for length in lengths:
        # the node lies inside the fade
        for start in np.arange(-length, 1e-9, _FADE_START_STEP_M):
            model = full * fade_share((x - start) / length)
            cost = float(np.minimum((w - model) ** 2, cap).sum())
            if best is None or cost < best[0]:
                best = (cost, float(start), float(length))
    assert best is not None
    _, start, length = best
    guessed = len(s_far) == 0  # where it starts is seen, its length is the profile's
    if dropped:
        return LaneFade(boundary_m + start, boundary_m + start + length, True, guessed)
    return LaneFade(boundary_m - start - length, boundary_m - start, False, guessed)


def lane_count(piece: Piece) -> int:
    if piece.edge.lanes:
        return piece.edge.lanes
    if piece.result is not None and len(piece.result.lane_widths_m):
        return len(piece.result.lane_widths_m)
    return 2


def _groups(chain: Chain, counts: Sequence[int]) -> list[tuple[int, int]]:
    """Runs of pieces with the same lane count and shoulder flag (first, last index)."""
    out: list[tuple[int, int]] = []
    for k, piece in enumerate(chain.pieces):
        key = (counts[k], piece.edge.shoulder_right)
        if out:
            ref = chain.pieces[out[-1][0]]
            if (counts[out[-1][0]], ref.edge.shoulder_right) == key:
                out[-1] = (out[-1][0], k)
                continue
        out.append((k, k))
    return out


#: (piece index, border index) -> (s, t) of that piece's measured border points on the
#: fitted plan view (:func:`project_borders`)
ProjectedBorders = dict[tuple[int, int], tuple[FloatArray, FloatArray]]
#: border index -> the (s, t) arrays of its measured points, one per piece (:func:`border_offsets`)
BorderOffsets = dict[int, list[tuple[FloatArray, FloatArray]]]


def project_borders(chain: Chain, plan: PlanFit, *, step_m: float) -> ProjectedBorders:
    """(s, t) of every measured border point of the chain (paper III-H), in piece order
    and, within a piece, in its result's border order.

    All of them in one call (one dense sampling of the plan view every ``step_m``), once
    per chain: the layout, the superelevation and each ramp's auxiliary lane read them
    (each point's projection is its own, so the same floats as projected one user at a
    time), and the cost stays linear in the chain length however many ramps it has.
    """
    keys: list[tuple[int, int]] = []
    parts: list[FloatArray] = []
    for k, piece in enumerate(chain.pieces):
        if piece.result is None:
            continue
        for index, pts in piece.result.borders_m.items():
            if len(pts):
                keys.append((k, index))
                parts.append(np.asarray(pts, dtype=np.float64))
    if not parts:
        return {}
    s_all, t_all = project_to_plan(plan.geometries, plan.length_m, parts, step_m=step_m)
    stops = np.cumsum([len(p) for p in parts])
    return {
        key: (s_all[stop - len(part) : stop], t_all[stop - len(part) : stop])
        for key, stop, part in zip(keys, stops, parts, strict=True)
    }


def superelevation_of(
    chain: Chain,
    projected: ProjectedBorders,
    elevation: tuple[Cubic, ...],
    knots: FloatArray,
    *,
    pull_scale: float,
) -> tuple[Cubic, ...]:
    """Roll angle per segment from the lane borders' heights across the road (paper III-H).

    Each border point at (s, t) (``projected``: :func:`project_borders`) with height
    z gives t * tan(phi(s)) = z - elevation(s) (geometry.road_xyz: positive phi lifts the
    left side); least squares for tan(phi), stored as phi (roads are flat enough that
    tan(phi) = phi to 1e-5 rad). ``pull_scale``: of :func:`.profile.fit_profile`.
    """
    if not projected:
        return ()
    s, t, z = _off_centre_points(chain, projected)
    if len(s) < 4:
        return ()
    for block in blocks(len(s)):  # z - elevation(s) in place, without a chain-long temporary
        z[block] -= eval_cubics(elevation, s[block])
    records = fit_profile(s, z, knots_s_m=knots, pull_scale=pull_scale, scale=t)
    return compact_cubics([Cubic(r.s_m, float(np.arctan(r.a)), r.b, r.c, r.d) for r in records])


def _off_centre_points(
    chain: Chain, projected: ProjectedBorders
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """s, t and height z of the border points more than 0.5 m off the reference line (those
    that tell the roll), in the order of :func:`project_borders`: gathered border by
    border into arrays of their count, not masked out of chain-long copies (issue 18)."""
    offs = [np.abs(t) > 0.5 for _, t in projected.values()]
    counts = np.array([np.count_nonzero(off) for off in offs])
    stops = np.cumsum(counts)
    s_m, t_m, z_m = np.empty(stops[-1]), np.empty(stops[-1]), np.empty(stops[-1])
    spans = zip(stops - counts, stops, strict=True)
    for ((k, index), (s, t)), off, (at, stop) in zip(projected.items(), offs, spans, strict=True):
        result = chain.pieces[k].result
        assert result is not None  # only results' borders are projected
        s_m[at:stop], t_m[at:stop] = s[off], t[off]
        z_m[at:stop] = np.asarray(result.borders_m[index], dtype=np.float64)[off, 2]
    return s_m, t_m, z_m


def border_offsets(
    chain: Chain, projected: ProjectedBorders, piece_s_m: FloatArray
) -> BorderOffsets:
    """Border index -> list of (s, t) arrays of measured border points, per piece order:
    the borders of at least two points, within 1 m of their piece's s range."""
    out: BorderOffsets = {}
    for k, piece in enumerate(chain.pieces):
        if piece.result is None:
            continue
        for index, pts in sorted(piece.result.borders_m.items()):
            if len(pts) >= 2:
                s, t = projected[(k, index)]
                inside = (s > piece_s_m[k] - 1.0) & (s < piece_s_m[k + 1] + 1.0)
                out.setdefault(index, []).append((s[inside], t[inside]))
    return out


def outside_offsets(
    chain: Chain,
    plan: PlanFit,
    piece_s_m: FloatArray,
    borders: Mapping[int, list[tuple[FloatArray, FloatArray]]],
    *,
    lanes: int,
    window: tuple[float, float],
    step_m: float,
) -> tuple[FloatArray, FloatArray]:
    """(s, d) of the unmatched stripe points of pieces overlapping ``window``: d the distance
    right of border ``lanes`` (the last lane's right border, of :func:`border_offsets`) at
    the same s: the edge line of a lane OSM does not count there."""
    right = borders.get(lanes, [])
    if not right:
        return np.zeros(0), np.zeros(0)
    s_b = np.concatenate([s for s, _ in right])
    t_b = np.concatenate([t for _, t in right])
    order = np.argsort(s_b)
    s_b, t_b = s_b[order], t_b[order]
    parts: list[FloatArray] = []
    for k, piece in enumerate(chain.pieces):
        if piece.result is None or piece_s_m[k + 1] < window[0] or piece_s_m[k] > window[1]:
            continue
        parts.extend(
            piece.segment.origin.apply(np.asarray(stripe.centres_m))
            for stripe in piece.result.stripes
            if stripe.border_index is None and len(stripe.centres_m)
        )
    if not parts or len(s_b) < 2:
        return np.zeros(0), np.zeros(0)
    s, t = project_to_plan(plan.geometries, plan.length_m, parts, step_m=step_m)
    inside = (s >= max(window[0], s_b[0])) & (s <= min(window[1], s_b[-1]))
    s, t = s[inside], t[inside]
    return s, np.interp(s, s_b, t_b) - t


def _lane_offset(
    borders: Mapping[int, list[tuple[FloatArray, FloatArray]]], profile: Profile
) -> float:
    """laneOffset c = the left edge's lateral position (median), else half a lane width."""
    left = [t for _, t in borders.get(0, [])]
    if left and sum(len(t) for t in left) > 0:
        return round(float(np.median(np.concatenate(left))), 3)
    return round(profile.lanes.lane_width_m / 2, 3)


def _lane_widths(
    chain: Chain,
    borders: Mapping[int, list[tuple[FloatArray, FloatArray]]],
    piece_s_m: FloatArray,
    lane: int,
    *,
    offset_m: float,
    profile: Profile,
    step_m: float,
    pull_scale: float,
) -> tuple[Cubic, ...]:
    """C1 cubic records (chain s) of the width of lane ``lane`` (1 = leftmost); a piece
    without measured widths is sampled every ``step_m`` at its default width."""
    s_all: list[FloatArray] = []
    w_all: list[FloatArray] = []
    measured = _measured_width(borders, lane, offset_m)
    for k, piece in enumerate(chain.pieces):
        a, b = piece_s_m[k], piece_s_m[k + 1]
        if measured is not None:
            mask = (measured[0] >= a) & (measured[0] <= b)
            if mask.sum() >= 4:
                s_all.append(measured[0][mask])
                w_all.append(measured[1][mask])
                continue
        rightmost = lane == lane_count(piece)
        width = profile.lanes.right_lane_width_m if rightmost else profile.lanes.lane_width_m
        if piece.result is not None and len(piece.result.lane_widths_m) >= lane:
            value = float(piece.result.lane_widths_m[lane - 1])
            width = value if np.isfinite(value) else width
        grid = np.linspace(a, b, max(int((b - a) / step_m), 2) + 1)
        s_all.append(grid)
        w_all.append(np.full_like(grid, width))
    s = np.concatenate(s_all)
    w = np.concatenate(w_all)
    return compact_cubics(fit_profile(s, w, knots_s_m=piece_s_m, pull_scale=pull_scale))


def _measured_width(
    borders: Mapping[int, list[tuple[FloatArray, FloatArray]]], lane: int, offset_m: float
) -> tuple[FloatArray, FloatArray] | None:
    """(s, width) samples at the right border of ``lane`` where its left border is known."""
    right = borders.get(lane)
    if not right:
        return None
    s_r = np.concatenate([s for s, _ in right])
    t_r = np.concatenate([t for _, t in right])
    if lane == 1:
        return s_r, offset_m - t_r
    left = borders.get(lane - 1)
    if not left:
        return None
    s_l = np.concatenate([s for s, _ in left])
    t_l = np.concatenate([t for _, t in left])
    order = np.argsort(s_l)
    t_left = np.interp(s_r, s_l[order], t_l[order])
    inside = (s_r >= s_l.min()) & (s_r <= s_l.max())
    return s_r[inside], (t_left - t_r)[inside]


def _mark(piece: Piece, border: int, n: int, profile: Profile) -> RoadMark:
    """Road mark of border ``border``: the classified stripe, else the rules."""
    rules = profile.markings
    edge = border in (0, n)
    kind = "solid" if edge else "broken"
    width = rules.edge_width_m if edge else rules.separator_width_m
    if piece.result is not None:
        for stripe in piece.result.stripes:
            if stripe.border_index == border and stripe.kind != "unknown":
                kind = "solid" if stripe.kind == "solid" else "broken"
                if stripe.width_m > 0:
                    width = round(float(stripe.width_m), 2)
                break
    return RoadMark(0.0, kind, width)


def _shoulder(piece: Piece, n: int, profile: Profile) -> LaneSpec | None:
    if not piece.edge.shoulder_right:
        return None
    width = (Cubic(0.0, profile.lanes.shoulder_width_m),)
    return LaneSpec(-(n + 1), "shoulder", width, RoadMark(0.0, "none", 0.0))


def _section(
    piece: Piece,
    start: float,
    end: float,
    n: int,
    *,
    widths: Mapping[int, tuple[Cubic, ...]],
    profile: Profile,
) -> ChainSection:
    lanes = [
        LaneSpec(-i, "driving", widths[i], _mark(piece, i, n, profile)) for i in range(1, n + 1)
    ]
    shoulder = _shoulder(piece, n, profile)
    if shoulder is not None:
        lanes.append(shoulder)
    return ChainSection(start, end, tuple(lanes), _mark(piece, 0, n, profile))


def _fading(
    piece: Piece,
    found: LaneFade,
    n: int,
    *,
    widths: Mapping[int, tuple[Cubic, ...]],
    profile: Profile,
) -> ChainSection:
    """Section where lane -n fades in (0 -> w) or out (w -> 0) with a smooth cubic."""
    start, end = found.start_m, found.end_m
    fade = "out" if found.dropped else "in"
    base = _section(piece, start, end, n, widths=widths, profile=profile)
    length = end - start
    from lidar2xodr.geometry import eval_cubics

    # from (to) the width where the body meets the fade: no step in the lane's border
    w = float(eval_cubics(widths[n], np.array([end if fade == "in" else start]))[0])
    if fade == "in":
        cubic = Cubic(0.0, 0.0, 0.0, 3 * w / length**2, -2 * w / length**3)
    else:
        cubic = Cubic(0.0, w, 0.0, -3 * w / length**2, 2 * w / length**3)
    lanes = tuple(
        LaneSpec(
            ln.id, ln.type, (cubic,), RoadMark(0.0, "solid", profile.markings.edge_width_m), fade
        )
        if ln.id == -n
        else ln
        for ln in base.lanes
    )
    inner = tuple(
        LaneSpec(
            ln.id,
            ln.type,
            ln.widths,
            RoadMark(0.0, "broken", profile.markings.separator_width_m),
            ln.fade,
        )
        if ln.id == -(n - 1) and n > 1
        else ln
        for ln in lanes
    )
    return ChainSection(start, end, inner, base.centre_mark, found.guessed)


# --------------------------------------------------------------------------- road pieces
def lane_sections_for(layout: ChainLayout, start_m: float, end_m: float) -> tuple[LaneSection, ...]:
    """The chain sections over [start, end) as OpenDRIVE lane sections with s from start.

    Lane links inside the range are set (same id, except a fading lane on its zero side);
    links at the range ends are left to :func:`link_lane_ends`.
    """
    parts = [
        sec for sec in layout.sections if sec.end_m > start_m + 1e-6 and sec.start_m < end_m - 1e-6
    ]
    out: list[LaneSection] = []
    for k, sec in enumerate(parts):
        a = max(sec.start_m, start_m)
        prev = parts[k - 1] if k > 0 else None
        nxt = parts[k + 1] if k + 1 < len(parts) else None
        lanes = tuple(
            _lane(ln, sec, a, min(sec.end_m, end_m), prev=prev, nxt=nxt) for ln in sec.lanes
        )
        out.append(LaneSection(a - start_m, Lane(0, "none", road_marks=(sec.centre_mark,)), lanes))
    return tuple(out)


def _lane(
    ln: LaneSpec,
    sec: ChainSection,
    a: float,
    b: float,
    *,
    prev: ChainSection | None,
    nxt: ChainSection | None,
) -> Lane:
    if ln.fade:
        shift = a - sec.start_m  # fading widths are in section s
        widths = clip_cubics(ln.widths, shift, shift + (b - a))
    elif len(ln.widths) == 1 and ln.type == "shoulder":
        widths = ln.widths
    else:
        widths = clip_cubics(ln.widths, a, b)
    pred = _link_id(ln, prev, "pred")
    succ = _link_id(ln, nxt, "succ")
    return Lane(ln.id, ln.type, widths, (ln.mark,), pred, succ)


def _link_id(ln: LaneSpec, other: ChainSection | None, side: str) -> int | None:
    if other is None:
        return None
    if (ln.fade == "in" and side == "pred") or (ln.fade == "out" and side == "succ"):
        same = next((o for o in other.lanes if o.id == ln.id and o.fade == ln.fade), None)
        return same.id if same is not None else None
    for o in other.lanes:
        if o.type == ln.type and (o.id == ln.id or o.type == "shoulder"):
            if o.fade == "in" and side == "succ" and o.id != ln.id:
                continue
            return o.id
    return None


def end_lane_ids(section: LaneSection) -> dict[int, str]:
    """Lane id -> type of a section (for links across roads and junctions)."""
    return {ln.id: ln.type for ln in section.right}


def link_lane_ends(
    sections: tuple[LaneSection, ...],
    *,
    predecessor: LaneSection | None,
    successor: LaneSection | None,
) -> tuple[LaneSection, ...]:
    """Set lane predecessor (first section) / successor (last section) ids to the lanes of the
    same id and type in the linked road's contact section (None: leave unlinked)."""
    out = list(sections)
    if predecessor is not None:
        out[0] = _with_links(out[0], end_lane_ids(predecessor), "pred")
    if successor is not None:
        out[-1] = _with_links(out[-1], end_lane_ids(successor), "succ")
    return tuple(out)


def _with_links(section: LaneSection, other: Mapping[int, str], side: str) -> LaneSection:
    lanes = []
    for ln in section.right:
        target = ln.id if other.get(ln.id) == ln.type else None
        if ln.widths and _zero_at(ln, side, section):
            target = None
        if side == "pred":
            lanes.append(Lane(ln.id, ln.type, ln.widths, ln.road_marks, target, ln.successor))
        else:
            lanes.append(Lane(ln.id, ln.type, ln.widths, ln.road_marks, ln.predecessor, target))
    return LaneSection(section.s_m, section.center, tuple(lanes), section.left)


def _zero_at(ln: Lane, side: str, section: LaneSection) -> bool:
    del section
    first = ln.widths[0]
    return side == "pred" and abs(first.a) < 1e-6
