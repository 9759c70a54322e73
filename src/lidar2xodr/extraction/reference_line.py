"""Step 8 (paper III-G): stripes -> lane borders -> dense reference line (middle of lane 1).

Conventions. Border 0 is the left edge of the leftmost lane, border k the right border of
lane k (counted from the left); with n lanes, border n is the right edge line. German
motorways (RMS/RAA) and our simulator: border 0 solid wide (0.30 m), borders 1..n-1 dashed
narrow (0.15 m), border n solid wide (0.30 m) *between the last lane and the shoulder*; the
shoulder (Standstreifen) lies outside border n and has no outer line. This is our assumption;
a painted outer shoulder line would appear as a stripe about a shoulder width right of
border n, fit no border and stay unmatched (``border_index=None``). Lane borders are the
centre lines of the paint (OpenDRIVE road marks are centred on the lane border).

Lateral coordinates come from a *guide*: a curve integrated from the marking directions
(and the vectors between linked centres), so every stripe has a nearly constant lateral
offset ``t`` (left positive) along it, whichever stripes are visible where. The guide never
uses the ego trajectory (ego lane changes).

Matching stripes to borders (paper: solid edges, dashed separators by count, ambiguous
cases by the position in the cropped point cloud): stripes of equal offset are grouped;
every placement of border 0 and, when OSM gives no lane count, every count is scored:
class (solid at an edge, dashed inside), paint width (wide at an edge, narrow inside), the
misfit to the lane-width grid, the extent of the ground returns left and right of the
road, and - beyond the paper - the borders of neighbouring segments (continuity across the
segment border). When the best score does not beat the second by ``margin``, the result is
marked ambiguous and says why.

Reference line: for each marking, points along its axis are moved along the in-plane
normal (road-plane normal x marking direction) by the offset of its border to the middle of
lane 1 (the sum of lane widths between them, lane 1 counted half). The union is fitted by a
robust local linear fit of ``t(s)`` and ``z(s)`` on the guide (two passes, outliers beyond 3
MAD dropped): the guide carries the curvature, so the fit does not cut curves.
"""

from __future__ import annotations

import itertools
import logging
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from lidar2xodr.extraction.accumulate import dot_rows
from lidar2xodr.model import FloatArray, Marking, MarkingClass

log = logging.getLogger(__name__)

_UP = np.array([0.0, 0.0, 1.0])
_EXTRAPOLATE_M = 10_000.0
_SAMPLE_STEP_M = 1.0
_LINK_MAX_M = 40.0
_GROUND_MARGIN_M = 1.5
_MIN_FIT_POINTS = 3


# --------------------------------------------------------------------------- guide
@dataclass(frozen=True, slots=True)
class Guide:
    """A road-following curve in the horizontal plane of the segment frame.

    ``axis``/``normal``: (3,) horizontal chord direction and its left normal; ``u_m``: (K,)
    grid along the axis; ``v_m``: (K,) lateral position of the guide; ``psi_rad``: (K,)
    heading relative to the axis; ``s_m``: (K,) arc length.
    """

    origin_m: FloatArray
    axis: FloatArray
    normal: FloatArray
    u_m: FloatArray
    v_m: FloatArray
    psi_rad: FloatArray
    s_m: FloatArray

    def to_st(self, xyz_m: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Arc length ``s`` and lateral offset ``t`` (left positive) of (N, 3) points."""
        rel = xyz_m - self.origin_m
        u, v = dot_rows(rel, self.axis), dot_rows(rel, self.normal)
        psi = np.interp(u, self.u_m, self.psi_rad)
        t = (v - np.interp(u, self.u_m, self.v_m)) * np.cos(psi)
        return np.interp(u, self.u_m, self.s_m), t

    def frame_at(self, s_m: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Guide points (N, 3) (z = origin z), unit tangents and left normals at arc length s."""
        u = np.interp(s_m, self.s_m, self.u_m)
        v = np.interp(s_m, self.s_m, self.v_m)
        psi = np.interp(s_m, self.s_m, self.psi_rad)
        point = self.origin_m + u[:, None] * self.axis + v[:, None] * self.normal
        tangent = np.cos(psi)[:, None] * self.axis + np.sin(psi)[:, None] * self.normal
        left = -np.sin(psi)[:, None] * self.axis + np.cos(psi)[:, None] * self.normal
        return point, tangent, left


def build_guide(
    *,
    markings: Sequence[Marking],
    chains: Sequence[Sequence[int]],
    bin_m: float,
    track: tuple[FloatArray, FloatArray] | None = None,
    max_deviation_rad: float = 0.08,
) -> Guide:
    """Guide from marking directions and linked-centre vectors, binned along the chord.

    ``track``: the vehicle's positions (P, 3) and forward unit vectors (P, 3) (segment
    frame). Beyond the paper: the vehicle drives along the road, so its mean heading per
    bin (from the INS attitude, smooth where GNSS positions jump) is a prior. Directions
    and links further than ``max_deviation_rad`` from it (a link across lanes, a stray
    marking at the segment start, where few true ones are) are left out of the bin's
    mean, and a bin left with none takes the vehicle's heading. A lane change turns the
    vehicle by < 0.05 rad.
    """
    centres = np.array([m.centre_m for m in markings])
    dirs = np.array([m.direction for m in markings])
    flat = dirs * np.array([1.0, 1.0, 0.0])
    axis = flat.sum(axis=0)
    axis = axis / max(float(np.linalg.norm(axis)), 1e-12)
    normal = np.cross(_UP, axis)
    origin = centres.mean(axis=0) * np.array([0.0, 0.0, 1.0])
    mids, vecs, weights = [centres], [flat], [np.minimum([m.length_m for m in markings], 6.0)]
    for chain in chains:
        a, b = centres[list(chain[:-1])], centres[list(chain[1:])]
        gap = np.linalg.norm(b - a, axis=1)
        keep = (gap > 1.0) & (gap < _LINK_MAX_M)
        mids.append((a[keep] + b[keep]) / 2)
        vecs.append(((b - a) * np.array([1.0, 1.0, 0.0]))[keep])
        weights.append(gap[keep])
    mid, vec, weight = np.concatenate(mids), np.concatenate(vecs), np.concatenate(weights)
    u_s = (mid - origin) @ axis
    psi_s = np.arctan2(vec @ normal, vec @ axis)
    lo, hi = float(u_s.min()) - bin_m, float(u_s.max()) + bin_m
    count = max(1, int(np.ceil((hi - lo) / bin_m)))
    index = np.clip(((u_s - lo) / bin_m).astype(np.int64), 0, count - 1)
    prior = None
    if track is not None:
        prior = _track_heading(track, origin=origin, axis=axis, lo=lo, bin_m=bin_m, count=count)
    if prior is not None:
        known = np.isfinite(prior[index])
        off = known & (np.abs(psi_s - np.where(known, prior[index], 0.0)) > max_deviation_rad)
        weight = np.where(off, 0.0, weight)
    w_sum = np.bincount(index, weights=weight, minlength=count)
    psi_bin = np.bincount(index, weights=weight * psi_s, minlength=count) / np.maximum(w_sum, 1e-12)
    centres_u = lo + bin_m * (np.arange(count) + 0.5)
    filled = w_sum > 0
    if prior is not None:
        from_track = ~filled & np.isfinite(prior)
        psi_bin[from_track] = prior[from_track]
        filled |= from_track
    psi_bin = np.interp(centres_u, centres_u[filled], psi_bin[filled])
    if count >= 3:
        psi_bin = np.convolve(np.pad(psi_bin, 1, mode="edge"), [0.25, 0.5, 0.25], "valid")
    grid = np.arange(lo, hi + 1.0, 1.0)
    psi = np.interp(grid, centres_u, psi_bin)
    v = _cumtrapz(np.tan(psi), grid)
    s = _cumtrapz(1.0 / np.cos(psi), grid) + lo
    grid, v, psi, s = _extend(grid, v, psi, s)
    return Guide(origin, axis, normal, grid, v, psi, s)


def _track_heading(
    track: tuple[FloatArray, FloatArray],
    *,
    origin: FloatArray,
    axis: FloatArray,
    lo: float,
    bin_m: float,
    count: int,
) -> FloatArray | None:
    """Mean heading (rad, against ``axis``) of the vehicle per bin; NaN where it was not."""
    position, forward = track
    if position.shape[0] == 0:
        return None
    normal = np.cross(_UP, axis)
    index = np.clip(((position - origin) @ axis - lo) / bin_m, 0, count - 1).astype(np.int64)
    psi = np.arctan2(forward @ normal, forward @ axis)
    total = np.bincount(index, minlength=count).astype(np.float64)
    out: FloatArray = np.full(count, np.nan)
    seen = total > 0
    out[seen] = np.bincount(index, weights=psi, minlength=count)[seen] / total[seen]
    return out


def matched_guide(
    *,
    markings: Sequence[Marking],
    chains: Sequence[Sequence[int]],
    stripe_borders: Sequence[int | None],
    bin_m: float,
    fallback: Guide,
    track: tuple[FloatArray, FloatArray] | None = None,
) -> Guide:
    """The guide again, from the markings of stripes matched to a lane border only.

    The first guide has to use every marking (borders are not known yet); stray ones
    (verge, guardrail, partial scans near the segment start) can bend it where few true
    markings are. Measured on simulated drives: worn_busy 0.064 -> 0.034 m RMSE (a 4 m
    excursion at the drive start gone), gentle unchanged, curvy 0.023 -> 0.049 m (a
    segment start now 0.27 m off). Segment starts were the weak spot until the vehicle's
    heading became the guide's prior (``track``, see :func:`build_guide`).
    """
    keep = [c for c, border in zip(chains, stripe_borders, strict=True) if border is not None]
    ids = sorted({i for chain in keep for i in chain})
    if len(ids) < 2:
        return fallback
    index = {old: new for new, old in enumerate(ids)}
    return build_guide(
        markings=[markings[i] for i in ids],
        chains=[[index[i] for i in chain] for chain in keep],
        bin_m=bin_m,
        track=track,
    )


def _cumtrapz(y: FloatArray, x: FloatArray) -> FloatArray:
    out = np.zeros_like(x)
    out[1:] = np.cumsum((y[1:] + y[:-1]) / 2 * np.diff(x))
    return out


def _extend(
    u: FloatArray, v: FloatArray, psi: FloatArray, s: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Straight continuation far beyond both ends (np.interp clamps otherwise)."""
    d = _EXTRAPOLATE_M
    u2 = np.concatenate([[u[0] - d], u, [u[-1] + d]])
    v2 = np.concatenate([[v[0] - d * np.tan(psi[0])], v, [v[-1] + d * np.tan(psi[-1])]])
    psi2 = np.concatenate([[psi[0]], psi, [psi[-1]]])
    s2 = np.concatenate([[s[0] - d / np.cos(psi[0])], s, [s[-1] + d / np.cos(psi[-1])]])
    return u2, v2, psi2, s2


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
) -> list[BorderGroup]:
    """Stripes within ``tolerance_m`` of a group's mean offset join it; groups left first.

    Not transitive: a chain of lines 0.4 m apart (border, guardrail foot, ...) does not
    melt into one group whose mean lies between them (seen on the simulator).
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
        wide = None if abs(wide_m - narrow_m) < 0.05 else width > (narrow_m + wide_m) / 2
        offset = float(np.average(offsets_m[bunch], weights=weight))
        groups.append(BorderGroup(tuple(bunch), offset, kind, wide, int(weight.sum())))
    return groups


def _bunch_offset(bunch: list[int], offsets_m: FloatArray, counts: Sequence[int]) -> float:
    weights = np.array([counts[i] for i in bunch], dtype=np.float64)
    return float(np.average(offsets_m[bunch], weights=weights))


# --------------------------------------------------------------------------- matching
@dataclass(frozen=True, slots=True)
class Assignment:
    """Border index per group (None = not a border of this road), lane count, confidence."""

    borders: tuple[int | None, ...]
    lanes: int
    score: float
    ambiguous: bool
    reason: str


def _group_score(
    group: BorderGroup, border: int, lanes: int, vote: int | None, misfit: float
) -> float:
    edge = border in (0, lanes)
    score = -misfit / 0.5
    if group.kind == "solid":
        score += 2.0 if edge else -3.0
    elif group.kind == "dashed":
        score += -3.0 if edge else 2.0
    if group.wide is not None:
        score += 1.0 if group.wide == edge else -1.0
    if vote is not None:
        score += 4.0 if vote == border else -4.0
    return score


def _ground_score(
    t0: float, tn: float, ground: tuple[float, float] | None, shoulder_m: float
) -> float:
    """-1 for each road edge placed where no ground was returned (the road cannot be there).

    Only this direction: more ground beyond an edge is normal (verge, median, the other
    carriageway) and says nothing.
    """
    if ground is None:
        return 0.0
    left, right = ground
    score = 0.0
    if left < t0 - _GROUND_MARGIN_M:
        score -= 1.0
    if right > tn - shoulder_m + _GROUND_MARGIN_M:
        score -= 1.0
    return score


def _evaluate(
    groups: Sequence[BorderGroup],
    t0: float,
    *,
    lanes: int,
    lane_w: float,
    votes: Sequence[int | None],
    max_misfit_m: float,
) -> tuple[float, tuple[int | None, ...]]:
    fits: list[tuple[int | None, float]] = []
    for group in groups:
        x = (t0 - group.offset_m) / lane_w
        nearest = round(x)
        misfit = abs(x - nearest) * lane_w
        ok = 0 <= nearest <= lanes and misfit <= max_misfit_m
        fits.append((nearest, misfit) if ok else (None, 0.0))
    best: dict[int, int] = {}  # border -> the group fitting it best (smallest misfit)
    for g, (b, misfit) in enumerate(fits):
        if b is not None and (b not in best or misfit < fits[best[b]][1]):
            best[b] = g
    borders: list[int | None] = []
    score = 0.0
    for g, (b, misfit) in enumerate(fits):
        if b is None or best[b] != g:
            borders.append(None)
            score -= 1.0 + (4.0 if votes[g] is not None else 0.0)
            continue
        borders.append(b)
        score += _group_score(groups[g], b, lanes, votes[g], misfit)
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
) -> Assignment:
    """Best placement of the lane-border grid on the groups (see the module docstring)."""
    counts = [lanes] if lanes is not None else list(range(1, max_lanes + 1))
    candidates: list[tuple[float, int, tuple[int | None, ...]]] = []
    for n, group, b in itertools.product(counts, groups, range(max_lanes + 1)):
        if b > n:
            continue
        t0 = group.offset_m + b * lane_width_m
        score, borders = _evaluate(
            groups, t0, lanes=n, lane_w=lane_width_m, votes=votes, max_misfit_m=max_misfit_m
        )
        score += _ground_score(t0, t0 - n * lane_width_m, ground_extent_m, shoulder_m)
        if lanes is None:
            score -= 0.25 * n  # prefer the smallest count that explains the stripes
        candidates.append((score, n, borders))
    candidates.sort(key=lambda c: -c[0])
    best_score, best_n, best = candidates[0]
    rival = next((c for c in candidates[1:] if c[2] != best or c[1] != best_n), None)
    reason = ""
    if all(b is None for b in best):
        reason = "no stripe fits a lane border"
    elif rival is not None and best_score - rival[0] < margin:
        reason = (
            f"border assignment {_fmt(best)} ({best_n} lanes, score {best_score:.1f}) vs "
            f"{_fmt(rival[2])} ({rival[1]} lanes, score {rival[0]:.1f})"
        )
    return Assignment(best, best_n, best_score, bool(reason), reason)


def _fmt(borders: Sequence[int | None]) -> str:
    return "[" + ", ".join("-" if b is None else str(b) for b in borders) + "]"


def neighbour_votes(
    *,
    group_points_m: Sequence[FloatArray],
    neighbour_borders_m: Sequence[dict[int, FloatArray]],
    match_m: float,
    extend_m: float,
) -> list[int | None]:
    """Border index the neighbours' borders give each group (majority within ``match_m``).

    Each neighbour border is continued straight by ``extend_m`` beyond both ends (the
    continuity of a stripe across the segment border), so a stripe that starts a few metres
    after the neighbour's last observation still finds it.
    """
    labels_list, points_list = [], []
    for borders in neighbour_borders_m:
        for index, line in borders.items():
            if line.shape[0]:
                pts = _extended(line, extend_m)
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
        votes.append(int(values[top]) if count[top] > 0.6 * hit.sum() else None)
    return votes


def _extended(line_m: FloatArray, extend_m: float) -> FloatArray:
    """Polyline (ordered along the road) with straight continuations at both ends."""
    if line_m.shape[0] < 2 or extend_m <= 0:
        return line_m
    steps = np.arange(1.0, extend_m + 1e-9, 1.0)[:, None]
    back = line_m[min(line_m.shape[0] - 1, 20)] - line_m[0]
    ahead = line_m[-1] - line_m[max(0, line_m.shape[0] - 21)]
    back = back / max(float(np.linalg.norm(back)), 1e-12)
    ahead = ahead / max(float(np.linalg.norm(ahead)), 1e-12)
    return np.concatenate([line_m[0] - steps[::-1] * back, line_m, line_m[-1] + steps * ahead])


# --------------------------------------------------------------------------- geometry
def offsets_to_reference(lane_widths_m: FloatArray) -> FloatArray:
    """Offset L(b) (m, to the left) from border b to the middle of lane 1, b = 0..n."""
    cum = np.concatenate([[0.0], np.cumsum(lane_widths_m)])
    out: FloatArray = cum - lane_widths_m[0] / 2
    return out


def measure_lane_widths(
    *, border_st: dict[int, tuple[FloatArray, FloatArray]], lanes: int, max_gap_m: float
) -> FloatArray:
    """Width of lane k (k = 1..n) where borders k-1 and k are both seen (NaN otherwise)."""
    widths = np.full(lanes, np.nan)
    for k in range(1, lanes + 1):
        if k - 1 not in border_st or k not in border_st:
            continue
        s_l, t_l = border_st[k - 1]
        s_r, t_r = border_st[k]
        order = np.argsort(s_r)
        s_r, t_r = s_r[order], t_r[order]
        near = (s_l >= s_r[0] - max_gap_m) & (s_l <= s_r[-1] + max_gap_m)
        if near.any():
            widths[k - 1] = float(np.median(t_l[near] - np.interp(s_l[near], s_r, t_r)))
    return widths


def reference_candidates(
    *,
    markings: Sequence[Marking],
    offsets_m: Sequence[float],
    normals: FloatArray,
    tangents: FloatArray,
) -> FloatArray:
    """Dense reference points (P, 3): marking axis samples moved by their border offset.

    ``normals``: (M, 3) upward road-plane normal at each marking; ``tangents``: (M, 3) road
    direction there (the guide's: a partial scan's own direction is too noisy to carry a
    point 9 m across the road). The move is along the in-plane left normal.
    """
    out = []
    for marking, offset, up, tangent in zip(markings, offsets_m, normals, tangents, strict=True):
        left = np.cross(up, tangent)
        left /= max(float(np.linalg.norm(left)), 1e-12)
        half = marking.length_m / 2
        steps = np.arange(-half, half + 1e-9, _SAMPLE_STEP_M) if half >= 0.5 else np.zeros(1)
        axis = marking.centre_m + steps[:, None] * tangent
        out.append(axis + offset * left)
    return np.concatenate(out) if out else np.zeros((0, 3))


def robust_local_fit(
    *, s_m: FloatArray, values: FloatArray, stations_m: FloatArray, half_window_m: float
) -> FloatArray:
    """Local linear fit of ``values(s)`` at each station, box kernel, two robust passes.

    Stations without enough data in their window are interpolated from their neighbours.
    """
    keep = np.ones(s_m.shape[0], dtype=bool)
    fitted = np.full(stations_m.shape[0], np.nan)
    for _ in range(2):
        fitted = _local_linear(s_m[keep], values[keep], stations_m, half_window_m)
        good = np.isfinite(fitted)
        if not good.any():
            return fitted
        fitted = np.interp(stations_m, stations_m[good], fitted[good])
        resid = values - np.interp(s_m, stations_m, fitted)
        mad = float(np.median(np.abs(resid[keep]))) * 1.4826
        keep = np.abs(resid) <= max(3.0 * mad, 0.05)
    return fitted


def _local_linear(
    s: FloatArray, y: FloatArray, stations: FloatArray, half: float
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
    xs = stations - ref
    with np.errstate(invalid="ignore", divide="ignore"):
        slope = (n * sxy - sx * sy) / det
        intercept = (sy - slope * sx) / n
        line = intercept + slope * xs
    flat = sy / np.maximum(n, 1)
    spread_ok = det > 1e-6 * np.maximum(n, 1) ** 2
    out = np.where(spread_ok, line, flat)
    out = np.where(n >= _MIN_FIT_POINTS, out, np.nan)
    return np.asarray(out, dtype=np.float64)


def in_plane_left(*, normals: FloatArray, tangents: FloatArray) -> FloatArray:
    """Unit left normals (N, 3) in the road plane from plane normals and road tangents."""
    left = np.cross(normals, tangents)
    out: FloatArray = left / np.maximum(np.linalg.norm(left, axis=1, keepdims=True), 1e-12)
    return out
