"""Plan-view fit of a stitched reference line: paramPoly3 pieces (paper III-H).

The plan view is one C1 cubic Hermite spline per chain of roads (:mod:`.hermite`), fitted by
weighted linear least squares (the points at segment ends, where the stitch appended the
successor's first point, get ``end_weight``; paper III-H after Eisemann et al.). Each spline
piece becomes one ``paramPoly3`` in its own local frame with ``pRange="arcLength"``:

- the piece starts at the previous piece's end point with the previous piece's end tangent
  (shared knot value and derivative): joints are continuous in position and heading by
  construction, not by tolerance;
- the data are re-parametrised by the arc length of the fitted curve and the spline refitted,
  so the spline parameter is the arc length (checked to ``arc_tolerance_m`` per piece, pieces
  that miss it are split); each piece's p is scaled so that p_end equals the true arc length
  (numerically integrated), which is the declared ``length``;
- piece lengths are adaptive: start at ``max_piece_m``, split where the (noise-averaged)
  lateral residual exceeds ``tolerance_m``, then merge back every knot whose removal keeps
  the pieces around it within tolerance. Forced knots (road ends, junction cuts) are never
  removed.

Cost is linear in the number of points N and knots K: the normal equations are banded
(:mod:`.hermite`), and removing a knot is tried on a window of the three pieces around it,
with the window's outer knots held (value and slope), so each trial costs O(points of the
window). The settings (:class:`PlanFitSettings`) come from ``ExportConfig``
(:func:`lidar2xodr.export.plan_fit_settings`). Elevation, superelevation and widths:
:mod:`.profile`.
"""

from __future__ import annotations

import itertools
import logging
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from lidar2xodr.errors import SegmentError
from lidar2xodr.export.erratic import road_like
from lidar2xodr.export.hermite import (
    Projection,
    Spline,
    arc_at,
    arc_deviation,
    chord_parameter,
    hermite_fit,
    knot_arc,
    locate,
    monomials,
    piece_arcs,
    project,
)
from lidar2xodr.export.profile import sample_sorted
from lidar2xodr.geometry import paramPoly3_arc_length
from lidar2xodr.model import FloatArray, IntArray
from lidar2xodr.model.opendrive import ParamPoly3

log = logging.getLogger(__name__)


@dataclass(frozen=True, slots=True)
class PlanFitSettings:
    """Settings of :func:`fit_plan_view` (paper III-H), mapped from ``ExportConfig`` by
    :func:`lidar2xodr.export.plan_fit_settings` (``fit_`` + the name, unless noted)."""

    tolerance_m: float  # allowed lateral residual, averaged over residual_window_m
    residual_window_m: float
    min_piece_m: float  # min_piece_length_m
    max_piece_m: float  # max_piece_length_m
    arc_tolerance_m: float  # max |arc length(p) - p| per piece
    arc_margin: float  # share of arc_tolerance_m allowed at the checked points
    bending_weight: float  # of the bending energy (hermite.hermite_fit)
    settle_rounds: int  # fit / re-parametrise rounds of the first fit
    max_split_rounds: int  # max_split_rounds, max_arc_growth: see _split_until_fit
    max_arc_growth: float
    max_turn_rad: float  # max_turn_rad ... fill_m: see erratic.road_like
    turn_base_m: float
    turn_margin_m: float
    spike_base_m: float
    spike_m: float
    fill_m: float

    @property
    def arc_check_m(self) -> float:
        """Allowed |arc length(p) - p| at the checked points (the maximum lies in between)."""
        return self.arc_tolerance_m * self.arc_margin


@dataclass(frozen=True, slots=True)
class PlanFit:
    """A fitted plan view of one chain (s from the chain start).

    ``geometries``: paramPoly3 pieces, ``s_m`` chain s. ``knot_s_m``: (K+1,) chain s of the
    piece starts plus the end. ``point_s_m``: (N,) chain s of each input point's foot point.
    ``residual_m``: (N,) distance of each input point to the fitted curve.
    ``forced_s_m``: chain s of the forced knots (chain ends included), ascending.
    """

    geometries: tuple[ParamPoly3, ...]
    knot_s_m: FloatArray
    point_s_m: FloatArray
    residual_m: FloatArray
    forced_s_m: FloatArray

    @property
    def length_m(self) -> float:
        return float(self.knot_s_m[-1])


# --------------------------------------------------------------------------- plan view
def fit_plan_view(
    points_m: ArrayLike,
    *,
    weights: ArrayLike,
    forced_index: Sequence[int] = (),
    settings: PlanFitSettings,
) -> PlanFit:
    """Fit paramPoly3 pieces through ordered points (N, 2+) of one chain (paper III-H).

    ``weights``: (N,) least-squares weights (``end_weight`` at segment ends).
    ``forced_index``: point indices where a knot must sit (road boundaries, junction cuts).
    ``settings.tolerance_m``: allowed lateral residual, averaged over
    ``settings.residual_window_m`` so that measurement noise does not split pieces
    (systematic misfit does).

    Recipe: knots every <= ``max_piece_m`` between the forced ones; fit and re-parametrise
    by arc length; split bad pieces until they fit; merge knots back where a local refit of
    the three pieces around a knot stays within tolerance; refit globally and split again
    wherever the global refit misses (rare).
    """
    xy = np.asarray(points_m, dtype=np.float64)[:, :2]
    w = np.asarray(weights, dtype=np.float64)
    if len(xy) < 4:
        raise SegmentError(f"reference line with {len(xy)} points: cannot fit a plan view")
    forced = np.asarray(forced_index, dtype=np.int64)
    try:
        return _fit_points(xy, w, forced, settings, strict=True)
    except _DivergedError as err:
        log.warning("plan view: %s; refitting without the stretches that turn too fast", err)
    # erratic stretches are left out of the fit and placed on the curve afterwards
    keep = road_like(
        xy,
        max_turn_rad=settings.max_turn_rad,
        turn_base_m=settings.turn_base_m,
        turn_margin_m=settings.turn_margin_m,
        spike_base_m=settings.spike_base_m,
        spike_m=settings.spike_m,
        fill_m=settings.fill_m,
    )
    keep[forced], keep[0], keep[-1] = True, True, True
    index = np.flatnonzero(keep)
    plan = _fit_points(xy[index], w[index], np.searchsorted(index, forced), settings, strict=False)
    point_s = np.interp(np.arange(len(xy)), index, plan.point_s_m)
    x, y, _ = sample_sorted(plan.geometries, point_s)
    residual = np.hypot(x - xy[:, 0], y - xy[:, 1])
    return PlanFit(plan.geometries, plan.knot_s_m, point_s, residual, plan.forced_s_m)


class _DivergedError(Exception):
    """Splitting pieces lengthened the curve: the points do not follow a road."""


def _fit_points(
    xy: FloatArray,
    w: FloatArray,
    forced_index: IntArray,
    settings: PlanFitSettings,
    *,
    strict: bool,
) -> PlanFit:
    """:func:`fit_plan_view` of ordered points; ``strict``: see :func:`_split_until_fit`."""
    q = chord_parameter(xy)
    forced_q = np.unique(np.concatenate([[q[0], q[-1]], q[np.asarray(forced_index, int)]]))
    knots, forced = _initial_knots(forced_q, settings.max_piece_m)
    bend = settings.bending_weight
    spline = Spline(knots, *hermite_fit(knots, q, xy, w, bending_weight=bend), forced)
    spline, q = _settle(spline, q, xy, w, rounds=settings.settle_rounds, bending_weight=bend)
    spline, q = _split_until_fit(spline, q, xy, w, settings, strict=strict)
    spline, q = _merge_knots(spline, q, xy, w, settings)
    spline, q = _settle(spline, q, xy, w, rounds=1, bending_weight=bend)
    spline, q = _split_until_fit(spline, q, xy, w, settings, strict=strict)
    return _to_plan_fit(spline, q, xy)


def _initial_knots(
    forced_q: FloatArray, max_piece_m: float
) -> tuple[FloatArray, NDArray[np.bool_]]:
    knots: list[float] = []
    forced: list[bool] = []
    for a, b in itertools.pairwise(forced_q):
        count = max(1, int(np.ceil((b - a) / max_piece_m)))
        knots.extend(np.linspace(a, b, count + 1)[:-1].tolist())
        forced.extend([True] + [False] * (count - 1))
    knots.append(float(forced_q[-1]))
    forced.append(True)
    return np.asarray(knots), np.asarray(forced, dtype=bool)


def _refit(
    spline: Spline,
    q: FloatArray,
    *,
    knots: FloatArray,
    forced: NDArray[np.bool_],
    xy: FloatArray,
    w: FloatArray,
    bending_weight: float,
) -> tuple[Spline, FloatArray]:
    """Refit on ``knots`` (current parameter) after re-parametrising points and knots by the
    arc length of the current spline. ``q``: initial foot parameters on ``spline``.
    Returns the new spline and the data parameters it was fitted with."""
    proj = project(spline, xy, q)
    arcs_m = knot_arc(spline)
    new_q = arc_at(spline, proj.q, arcs_m)
    new_knots = arc_at(spline, knots, arcs_m)
    new_knots[0], new_knots[-1] = arcs_m[0], arcs_m[-1]
    new_q[0], new_q[-1] = new_knots[0], new_knots[-1]
    values, slopes = hermite_fit(new_knots, new_q, xy, w, bending_weight=bending_weight)
    return Spline(new_knots, values, slopes, forced), new_q


def _settle(
    spline: Spline,
    q: FloatArray,
    xy: FloatArray,
    w: FloatArray,
    *,
    rounds: int,
    bending_weight: float,
) -> tuple[Spline, FloatArray]:
    """Re-parametrise by arc length and refit on the same knots, ``rounds`` times."""
    for _ in range(rounds):
        spline, q = _refit(
            spline,
            q,
            knots=spline.knots,
            forced=spline.forced,
            xy=xy,
            w=w,
            bending_weight=bending_weight,
        )
    return spline, q


def _split_until_fit(
    spline: Spline,
    q: FloatArray,
    xy: FloatArray,
    w: FloatArray,
    settings: PlanFitSettings,
    *,
    strict: bool,
) -> tuple[Spline, FloatArray]:
    """Halve every bad piece (longer than 2 ``min_piece_m``) and refit, until none is left.

    At most ``settings.max_split_rounds`` rounds. A round that makes the curve more than
    ``settings.max_arc_growth`` (a share) longer raises :class:`_DivergedError` when
    ``strict``, else it is undone and ends the splitting: a road's length does not change by
    splitting its pieces, so the new pieces loop through erratic points (a zig-zagging
    segment result) instead of following a road, and each further round would lengthen them
    more (the arc-length re-parametrisation diverges).
    """
    for _ in range(settings.max_split_rounds):
        proj = project(spline, xy, q)
        q = proj.q
        bad = _bad_pieces(spline, proj, settings)
        split = bad[np.diff(spline.knots)[bad] >= 2 * settings.min_piece_m]
        if not len(split):
            break
        finer, finer_q = _split_pieces(
            spline, q, split, xy, w, bending_weight=settings.bending_weight
        )
        before, after = float(knot_arc(spline)[-1]), float(knot_arc(finer)[-1])
        if after <= before * (1.0 + settings.max_arc_growth):
            spline, q = finer, finer_q
            continue
        message = (
            f"splitting the pieces between {spline.knots[split[0]]:.0f} and "
            f"{spline.knots[split[-1] + 1]:.0f} m lengthened the curve from {before:.1f} "
            f"to {after:.1f} m"
        )
        if strict:
            raise _DivergedError(message)
        log.warning("plan view: %s; kept the coarser pieces there", message)
        break
    return spline, q


def _split_pieces(
    spline: Spline,
    q: FloatArray,
    split: IntArray,
    xy: FloatArray,
    w: FloatArray,
    *,
    bending_weight: float,
) -> tuple[Spline, FloatArray]:
    """The pieces ``split`` halved, refitted and settled once."""
    mids = (spline.knots[split] + spline.knots[split + 1]) / 2
    knots = np.concatenate([spline.knots, mids])
    mask = np.concatenate([spline.forced, np.zeros(len(mids), dtype=bool)])
    order = np.argsort(knots, kind="stable")
    finer, finer_q = _refit(
        spline,
        q,
        knots=knots[order],
        forced=mask[order],
        xy=xy,
        w=w,
        bending_weight=bending_weight,
    )
    return _settle(finer, finer_q, xy, w, rounds=1, bending_weight=bending_weight)


def _bad_pieces(spline: Spline, proj: Projection, settings: PlanFitSettings) -> IntArray:
    """Pieces whose averaged lateral residual exceeds the tolerance or whose p is not the
    arc length to ``settings.arc_tolerance_m``, ascending."""
    smooth = _moving_mean(proj.q, proj.lateral_m, settings.residual_window_m)
    piece, _, _ = locate(spline.knots, proj.q)
    worst = np.zeros(len(spline.knots) - 1)
    np.maximum.at(worst, piece, np.abs(smooth))
    arc_bad = arc_deviation(piece_arcs(spline)) > settings.arc_check_m
    bad = (worst > settings.tolerance_m) | arc_bad
    return np.flatnonzero(bad)


def _moving_mean(q: FloatArray, values: FloatArray, window_m: float) -> FloatArray:
    """Mean of ``values`` over points within ±window/2 of each point's parameter."""
    order = np.argsort(q, kind="stable")
    qs, vs = q[order], values[order]
    cum = np.concatenate([[0.0], np.cumsum(vs)])
    lo = np.searchsorted(qs, qs - window_m / 2, side="left")
    hi = np.searchsorted(qs, qs + window_m / 2, side="right")
    out = np.empty_like(values)
    out[order] = (cum[hi] - cum[lo]) / np.maximum(hi - lo, 1)
    return out


# --------------------------------------------------------------------------- local merges
@dataclass(frozen=True, slots=True)
class _Points:
    """Points sorted by foot parameter for window look-ups; ``q`` and ``lateral_m`` are
    updated in place when a merge is accepted."""

    order: IntArray
    q: FloatArray
    lateral_m: FloatArray
    xy: FloatArray
    w: FloatArray

    def span(self, a: float, b: float) -> slice:
        lo = int(np.searchsorted(self.q, a, side="left"))
        return slice(lo, int(np.searchsorted(self.q, b, side="right")))


@dataclass(frozen=True, slots=True)
class _Trial:
    """An accepted knot removal: new values/slopes of the window's free knots, new feet."""

    free: tuple[int, ...]  # knot indices (before the removal)
    values: FloatArray
    slopes: FloatArray
    points: slice
    q: FloatArray
    lateral_m: FloatArray


def _merge_knots(
    spline: Spline, q: FloatArray, xy: FloatArray, w: FloatArray, settings: PlanFitSettings
) -> tuple[Spline, FloatArray]:
    """Remove, left to right, every free knot whose removal keeps its neighbourhood within
    tolerance (a local refit of the window of pieces around it, see :func:`_try_removal`)."""
    proj = project(spline, xy, q)
    order = np.argsort(proj.q, kind="stable")
    pts = _Points(order, proj.q[order], proj.lateral_m[order], xy[order], w[order])
    knots = spline.knots.tolist()
    values = list(spline.values)
    slopes = list(spline.slopes)
    forced = spline.forced.tolist()
    k = 1
    while k < len(knots) - 1:
        if forced[k] or knots[k + 1] - knots[k - 1] > settings.max_piece_m:
            k += 1
            continue
        trial = _try_removal(
            k, knots=knots, values=values, slopes=slopes, pts=pts, settings=settings
        )
        if trial is None:
            k += 1
            continue
        for i, value, slope in zip(trial.free, trial.values, trial.slopes, strict=True):
            values[i], slopes[i] = value, slope
        pts.q[trial.points] = trial.q
        pts.lateral_m[trial.points] = trial.lateral_m
        for seq in (knots, values, slopes, forced):
            del seq[k]
    merged = Spline(
        np.asarray(knots), np.asarray(values), np.asarray(slopes), np.asarray(forced, dtype=bool)
    )
    out_q = np.empty_like(q)
    out_q[order] = pts.q
    log.debug("merge: %d -> %d pieces", len(spline.knots) - 1, len(knots) - 1)
    return merged, out_q


def _try_removal(
    k: int,
    *,
    knots: list[float],
    values: list[FloatArray],
    slopes: list[FloatArray],
    pts: _Points,
    settings: PlanFitSettings,
) -> _Trial | None:
    """Refit the pieces from knot k-2 to k+2 without knot k, the outer knots held (value and
    slope, so C1 with the rest of the chain is kept); accept if the averaged residual of the
    points within ``residual_window_m`` of the window and the arc check of its pieces pass."""
    last = len(knots) - 1
    lo, hi = max(k - 2, 0), min(k + 2, last)
    idx = [i for i in range(lo, hi + 1) if i != k]
    local_knots = np.asarray([knots[i] for i in idx])
    held = {}
    if lo > 0:
        held[0] = (values[lo], slopes[lo])
    if hi < last:
        held[len(idx) - 1] = (values[hi], slopes[hi])
    inside = pts.span(knots[lo], knots[hi])
    vals, slps = hermite_fit(
        local_knots,
        pts.q[inside],
        pts.xy[inside],
        pts.w[inside],
        bending_weight=settings.bending_weight,
        fixed=held,
    )
    local = Spline(local_knots, vals, slps, np.zeros(len(idx), dtype=bool))
    if np.any(arc_deviation(piece_arcs(local)) > settings.arc_check_m):
        return None
    proj = project(local, pts.xy[inside], pts.q[inside])
    window = settings.residual_window_m
    near = pts.span(knots[lo] - window, knots[hi] + window)
    q_near, lat_near = pts.q[near].copy(), pts.lateral_m[near].copy()
    part = slice(inside.start - near.start, inside.stop - near.start)
    q_near[part], lat_near[part] = proj.q, proj.lateral_m
    smooth = _moving_mean(q_near, lat_near, window)
    checked = (q_near >= knots[lo] - window / 2) & (q_near <= knots[hi] + window / 2)
    if np.any(np.abs(smooth[checked]) > settings.tolerance_m):
        return None
    free = [j for j in range(len(idx)) if j not in held]
    return _Trial(
        tuple(idx[j] for j in free), vals[free], slps[free], inside, proj.q, proj.lateral_m
    )


# --------------------------------------------------------------------------- paramPoly3
def _piece_uv(mono: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Start heading (K,), local u and v coefficients in t (K, 4) of pieces ``mono``."""
    hdg = np.arctan2(mono[:, 1, 1], mono[:, 1, 0])
    cos, sin = np.cos(hdg)[:, None], np.sin(hdg)[:, None]
    u = mono[:, :, 0] * cos + mono[:, :, 1] * sin
    v = -mono[:, :, 0] * sin + mono[:, :, 1] * cos
    u[:, 0] = 0.0
    v[:, :2] = 0.0
    return hdg, u, v


def _to_param_poly3s(spline: Spline) -> list[ParamPoly3]:
    """Pieces as paramPoly3s (chain s), p = t * length (pRange arcLength); ``length`` the
    true arc length as :func:`lidar2xodr.geometry.paramPoly3_arc_length` integrates it."""
    mono = monomials(spline)
    hdg, u, v = _piece_uv(mono)
    out: list[ParamPoly3] = []
    s = 0.0
    for k in range(len(mono)):
        ut = (0.0, float(u[k, 1]), float(u[k, 2]), float(u[k, 3]))
        vt = (0.0, 0.0, float(v[k, 2]), float(v[k, 3]))
        length = paramPoly3_arc_length(ut, vt, 1.0)
        out.append(
            ParamPoly3(
                s_m=s,
                x_m=float(spline.values[k, 0]),
                y_m=float(spline.values[k, 1]),
                hdg_rad=float(hdg[k]),
                length_m=length,
                u=(0.0, ut[1] / length, ut[2] / length**2, ut[3] / length**3),
                v=(0.0, 0.0, vt[2] / length**2, vt[3] / length**3),
            )
        )
        s += length
    return out


def _to_plan_fit(spline: Spline, q: FloatArray, xy: FloatArray) -> PlanFit:
    geometries = _to_param_poly3s(spline)
    knot_s = np.concatenate([[0.0], np.cumsum([g.length_m for g in geometries])])
    proj = project(spline, xy, q)
    piece, _, _ = locate(spline.knots, proj.q)
    arcs_m = knot_arc(spline)
    within = arc_at(spline, proj.q, arcs_m) - arcs_m[piece]
    point_s = knot_s[piece] + within
    x, y, _ = sample_sorted(geometries, point_s)
    residual = np.hypot(x - xy[:, 0], y - xy[:, 1])
    return PlanFit(tuple(geometries), knot_s, point_s, residual, knot_s[spline.forced])
