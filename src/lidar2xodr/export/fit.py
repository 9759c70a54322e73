"""Plan view, elevation and superelevation fits of a stitched reference line (paper III-H).

The plan view is one C1 cubic Hermite spline per chain of roads, fitted by weighted linear
least squares (the points at segment ends, where the stitch appended the successor's first
point, get ``end_weight``; paper III-H after Eisemann et al.). Each spline piece becomes one
``paramPoly3`` in its own local frame with ``pRange="arcLength"``:

- the piece starts at the previous piece's end point with the previous piece's end tangent
  (shared knot value and derivative): joints are continuous in position and heading by
  construction, not by tolerance;
- the data are re-parametrised by the arc length of the fitted curve and the spline refitted,
  so the spline parameter is the arc length (checked to ``arc_tolerance_m`` per piece, pieces
  that miss it are split); each piece's p is scaled so that p_end equals the true arc length
  (numerically integrated), which is the declared ``length``;
- piece lengths are adaptive: start at ``max_piece_m``, split where the (noise-averaged)
  lateral residual exceeds ``tolerance_m``, then merge back every knot whose removal keeps
  every piece within tolerance. Forced knots (road ends, junction cuts) are never removed.

Elevation and superelevation are cubic Hermite least-squares fits (no weighting, paper
III-H) with knots at the segment joints: one cubic per segment, C1 at every joint.
"""

from __future__ import annotations

import itertools
import logging
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial import cKDTree

from lidar2xodr.errors import SegmentError
from lidar2xodr.geometry import paramPoly3_arc_length, sample_plan_view
from lidar2xodr.io.opendrive import Cubic, ParamPoly3
from lidar2xodr.model import FloatArray

log = logging.getLogger(__name__)

_DENSE_STEP_M = 0.25  # sampling step of the fitted curve for arc length tables and projection
_REGULARISATION = 1e-9  # ties slopes of empty pieces to their neighbours (never active on data)
_MAX_ROUNDS = 40
_COEFF_EQUAL = 1e-9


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


@dataclass(frozen=True, slots=True)
class _Spline:
    """C1 Hermite spline in the data parameter q: knots (K+1,), values and slopes (K+1, D).

    ``forced``: (K+1,) bool, knots that the merge step must keep.
    """

    knots: FloatArray
    values: FloatArray
    slopes: FloatArray
    forced: NDArray[np.bool_]


# --------------------------------------------------------------------------- Hermite basics
def _hermite_rows(knots: FloatArray, q: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Design matrices (N, K+1) for knot values and knot slopes at parameters ``q``."""
    k = np.clip(np.searchsorted(knots, q, side="right") - 1, 0, len(knots) - 2)
    h = knots[k + 1] - knots[k]
    t = (q - knots[k]) / h
    t2, t3 = t * t, t * t * t
    rows = np.arange(len(q))
    a_val = np.zeros((len(q), len(knots)))
    a_slope = np.zeros((len(q), len(knots)))
    a_val[rows, k] = 2 * t3 - 3 * t2 + 1
    a_val[rows, k + 1] = -2 * t3 + 3 * t2
    a_slope[rows, k] = (t3 - 2 * t2 + t) * h
    a_slope[rows, k + 1] = (t3 - t2) * h
    return a_val, a_slope


def _hermite_fit(
    knots: FloatArray, q: FloatArray, data: FloatArray, weights: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """Weighted least squares for knot values and slopes; ``data`` (N, D)."""
    a_val, a_slope = _hermite_rows(knots, q)
    design = np.hstack([a_val, a_slope]) * np.sqrt(weights)[:, None]
    rhs = data * np.sqrt(weights)[:, None]
    # weak second-difference penalty on the slopes keeps pieces without data determined
    n = len(knots)
    reg = np.zeros((max(n - 2, 0), 2 * n))
    for i in range(n - 2):
        reg[i, n + i : n + i + 3] = (1.0, -2.0, 1.0)
    design = np.vstack([design, reg * _REGULARISATION])
    rhs = np.vstack([rhs, np.zeros((reg.shape[0], data.shape[1]))])
    solution, *_ = np.linalg.lstsq(design, rhs, rcond=None)
    out = np.asarray(solution, dtype=np.float64)
    return out[:n], out[n:]


def _hermite_eval(spline: _Spline, q: FloatArray, derivative: int = 0) -> FloatArray:
    """Value (0) or first derivative (1) of the spline at ``q`` -> (N, D)."""
    knots = spline.knots
    k = np.clip(np.searchsorted(knots, q, side="right") - 1, 0, len(knots) - 2)
    h = (knots[k + 1] - knots[k])[:, None]
    t = ((q - knots[k]) / h[:, 0])[:, None]
    p0, p1 = spline.values[k], spline.values[k + 1]
    m0, m1 = spline.slopes[k] * h, spline.slopes[k + 1] * h
    if derivative == 0:
        return np.asarray(
            (2 * t**3 - 3 * t**2 + 1) * p0
            + (t**3 - 2 * t**2 + t) * m0
            + (-2 * t**3 + 3 * t**2) * p1
            + (t**3 - t**2) * m1
        )
    return (
        np.asarray(
            ((6 * t**2 - 6 * t) * p0 + (3 * t**2 - 4 * t + 1) * m0)
            + ((-6 * t**2 + 6 * t) * p1 + (3 * t**2 - 2 * t) * m1)
        )
        / h
    )


def _piece_monomials(spline: _Spline, k: int) -> FloatArray:
    """(4, D) monomial coefficients in t in [0, 1] of piece ``k``."""
    h = spline.knots[k + 1] - spline.knots[k]
    p0, p1 = spline.values[k], spline.values[k + 1]
    m0, m1 = spline.slopes[k] * h, spline.slopes[k + 1] * h
    return np.stack([p0, m0, -3 * p0 - 2 * m0 + 3 * p1 - m1, 2 * p0 + m0 - 2 * p1 + m1])


# --------------------------------------------------------------------------- plan view
def fit_plan_view(
    points_m: ArrayLike,
    *,
    weights: ArrayLike,
    forced_index: Sequence[int] = (),
    tolerance_m: float,
    residual_window_m: float,
    min_piece_m: float,
    max_piece_m: float,
    arc_tolerance_m: float = 1e-3,
) -> PlanFit:
    """Fit paramPoly3 pieces through ordered points (N, 2+) of one chain (paper III-H).

    ``weights``: (N,) least-squares weights (``end_weight`` at segment ends).
    ``forced_index``: point indices where a knot must sit (road boundaries, junction cuts).
    ``tolerance_m``: allowed lateral residual, averaged over ``residual_window_m`` so that
    measurement noise does not split pieces (systematic misfit does).
    """
    xy = np.asarray(points_m, dtype=np.float64)[:, :2]
    w = np.asarray(weights, dtype=np.float64)
    if len(xy) < 4:
        raise SegmentError(f"reference line with {len(xy)} points: cannot fit a plan view")
    q = _chord_parameter(xy)
    forced_q = np.unique(np.concatenate([[q[0], q[-1]], q[np.asarray(forced_index, int)]]))
    knots, forced = _initial_knots(forced_q, max_piece_m)
    spline = _reparametrised_fit(knots, forced, q, xy, w, rounds=3)
    for _ in range(_MAX_ROUNDS):
        bad = _bad_pieces(spline, xy, tolerance_m, residual_window_m, arc_tolerance_m)
        split = [k for k in bad if spline.knots[k + 1] - spline.knots[k] >= 2 * min_piece_m]
        if not split:
            break
        mids = (spline.knots[np.array(split)] + spline.knots[np.array(split) + 1]) / 2
        knots = np.concatenate([spline.knots, mids])
        mask = np.concatenate([spline.forced, np.zeros(len(mids), dtype=bool)])
        order = np.argsort(knots, kind="stable")
        spline = _refit(spline, knots[order], mask[order], xy, w)
    spline = _merge_knots(
        spline,
        xy,
        w,
        tol_m=tolerance_m,
        window_m=residual_window_m,
        arc_tol_m=arc_tolerance_m,
        max_piece_m=max_piece_m,
    )
    return _to_plan_fit(spline, xy)


def _chord_parameter(xy: FloatArray) -> FloatArray:
    step = np.hypot(*np.diff(xy, axis=0).T)
    return np.concatenate([[0.0], np.cumsum(step)])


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


@dataclass(frozen=True, slots=True)
class _Projection:
    q: FloatArray  # foot parameter of each point
    lateral_m: FloatArray  # signed lateral residual (left positive)
    distance_m: FloatArray


def _project(spline: _Spline, xy: FloatArray, q0: FloatArray) -> _Projection:
    """Foot points of ``xy`` on the spline, by Newton from ``q0`` (two steps)."""
    q = np.clip(q0, spline.knots[0], spline.knots[-1])
    for _ in range(2):
        diff = _hermite_eval(spline, q) - xy
        tangent = _hermite_eval(spline, q, 1)
        q = q - (diff * tangent).sum(axis=1) / np.maximum((tangent**2).sum(axis=1), 1e-12)
        q = np.clip(q, spline.knots[0], spline.knots[-1])
    diff = xy - _hermite_eval(spline, q)
    tangent = _hermite_eval(spline, q, 1)
    unit = tangent / np.linalg.norm(tangent, axis=1, keepdims=True)
    lateral = unit[:, 0] * diff[:, 1] - unit[:, 1] * diff[:, 0]
    return _Projection(q, lateral, np.hypot(diff[:, 0], diff[:, 1]))


def _arc_table(spline: _Spline) -> tuple[FloatArray, FloatArray]:
    """Dense (q, arc length from the start) of the spline."""
    parts = []
    for a, b in zip(spline.knots[:-1], spline.knots[1:], strict=True):
        count = max(2, int(np.ceil((b - a) / _DENSE_STEP_M)))
        parts.append(np.linspace(a, b, count + 1)[:-1])
    q = np.concatenate([*parts, spline.knots[-1:]])
    pts = _hermite_eval(spline, q)
    return q, _chord_parameter(pts)


def _reparametrised_fit(
    knots: FloatArray,
    forced: NDArray[np.bool_],
    q: FloatArray,
    xy: FloatArray,
    w: FloatArray,
    *,
    rounds: int,
) -> _Spline:
    """Fit, then re-parametrise points and knots by the fitted arc length, ``rounds`` times."""
    values, slopes = _hermite_fit(knots, q, xy, w)
    spline = _Spline(knots, values, slopes, forced)
    for _ in range(rounds):
        proj = _project(spline, xy, q)
        table_q, table_s = _arc_table(spline)
        q = np.interp(proj.q, table_q, table_s)
        knots = np.interp(spline.knots, table_q, table_s)
        q[0], q[-1] = knots[0], knots[-1]
        values, slopes = _hermite_fit(knots, q, xy, w)
        spline = _Spline(knots, values, slopes, forced)
    return spline


def _refit(
    spline: _Spline,
    knots: FloatArray,
    forced: NDArray[np.bool_],
    xy: FloatArray,
    w: FloatArray,
) -> _Spline:
    """Refit on new knots, re-using the current arc-length parameter of the points."""
    proj = _project(spline, xy, _point_q(spline, xy))
    table_q, table_s = _arc_table(spline)
    q = np.interp(proj.q, table_q, table_s)
    new_knots = np.interp(knots, table_q, table_s)
    q[0], q[-1] = new_knots[0], new_knots[-1]
    return _reparametrised_fit(new_knots, forced, q, xy, w, rounds=1)


def _point_q(spline: _Spline, xy: FloatArray) -> FloatArray:
    """Initial foot parameters: the nearest dense sample."""
    table_q, _ = _arc_table(spline)
    dense = _hermite_eval(spline, table_q)
    _, idx = cKDTree(dense).query(xy)
    return np.asarray(table_q[idx], dtype=np.float64)


def _bad_pieces(
    spline: _Spline, xy: FloatArray, tol_m: float, window_m: float, arc_tol_m: float
) -> list[int]:
    """Pieces whose averaged lateral residual exceeds ``tol_m`` or whose p is not arc length."""
    proj = _project(spline, xy, _point_q(spline, xy))
    smooth = _moving_mean(proj.q, proj.lateral_m, window_m)
    piece = np.clip(np.searchsorted(spline.knots, proj.q, side="right") - 1, 0, None)
    piece = np.minimum(piece, len(spline.knots) - 2)
    worst = np.zeros(len(spline.knots) - 1)
    np.maximum.at(worst, piece, np.abs(smooth))
    bad = {int(k) for k in np.flatnonzero(worst > tol_m)}
    bad |= {k for k in range(len(spline.knots) - 1) if _arc_deviation(spline, k) > arc_tol_m}
    return sorted(bad)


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


def _piece_uv(spline: _Spline, k: int) -> tuple[float, ...]:
    """Local (u, v) coefficients in t of piece k, its start heading and true arc length."""
    mono = _piece_monomials(spline, k)
    hdg = float(np.arctan2(mono[1, 1], mono[1, 0]))
    cos, sin = np.cos(hdg), np.sin(hdg)
    u = mono[:, 0] * cos + mono[:, 1] * sin
    v = -mono[:, 0] * sin + mono[:, 1] * cos
    ut = (0.0, float(u[1]), float(u[2]), float(u[3]))
    vt = (0.0, 0.0, float(v[2]), float(v[3]))
    length = paramPoly3_arc_length(ut, vt, 1.0)
    return (*ut[1:], *vt[2:], hdg, length)


def _to_param_poly3(spline: _Spline, k: int, s_m: float) -> ParamPoly3:
    """Piece k as a paramPoly3, p = t * length (pRange arcLength)."""
    u1, u2, u3, v2, v3, hdg, length = _piece_uv(spline, k)
    x0, y0 = spline.values[k]
    return ParamPoly3(
        s_m=s_m,
        x_m=float(x0),
        y_m=float(y0),
        hdg_rad=hdg,
        length_m=length,
        u=(0.0, u1 / length, u2 / length**2, u3 / length**3),
        v=(0.0, 0.0, v2 / length**2, v3 / length**3),
    )


def _arc_deviation(spline: _Spline, k: int) -> float:
    """max |arc length(p) - p| over piece k after scaling p to the true length (m)."""
    geom = _to_param_poly3(spline, k, 0.0)
    p = np.linspace(0.0, geom.length_m, 9)
    arc = np.array([paramPoly3_arc_length(geom.u, geom.v, float(pk)) for pk in p])
    return float(np.max(np.abs(arc - p)))


def _merge_knots(
    spline: _Spline,
    xy: FloatArray,
    w: FloatArray,
    *,
    tol_m: float,
    window_m: float,
    arc_tol_m: float,
    max_piece_m: float,
) -> _Spline:
    """Remove every free knot whose removal keeps all pieces within tolerance."""
    k = 1
    while k < len(spline.knots) - 1:
        span = spline.knots[k + 1] - spline.knots[k - 1]
        if spline.forced[k] or span > max_piece_m:
            k += 1
            continue
        trial = _refit(spline, np.delete(spline.knots, k), np.delete(spline.forced, k), xy, w)
        if _bad_pieces(trial, xy, tol_m, window_m, arc_tol_m):
            k += 1
        else:
            spline = trial
    return spline


def _to_plan_fit(spline: _Spline, xy: FloatArray) -> PlanFit:
    geometries: list[ParamPoly3] = []
    s = 0.0
    scale = np.empty(len(spline.knots) - 1)
    for k in range(len(spline.knots) - 1):
        geom = _to_param_poly3(spline, k, s)
        geometries.append(geom)
        scale[k] = geom.length_m / (spline.knots[k + 1] - spline.knots[k])
        s += geom.length_m
    knot_s = np.concatenate([[0.0], np.cumsum([g.length_m for g in geometries])])
    proj = _project(spline, xy, _point_q(spline, xy))
    piece = np.minimum(
        np.clip(np.searchsorted(spline.knots, proj.q, side="right") - 1, 0, None),
        len(geometries) - 1,
    )
    point_s = knot_s[piece] + (proj.q - spline.knots[piece]) * scale[piece]
    x, y, _ = sample_plan_view(geometries, point_s)
    residual = np.hypot(x - xy[:, 0], y - xy[:, 1])
    return PlanFit(tuple(geometries), knot_s, point_s, residual, knot_s[spline.forced])


# --------------------------------------------------------------------------- profiles
def fit_profile(
    s_m: ArrayLike,
    values: ArrayLike,
    *,
    knots_s_m: ArrayLike,
    scale: ArrayLike | None = None,
) -> tuple[Cubic, ...]:
    """Cubic records (s from the chain start), one per knot interval, C1 at the knots.

    Least squares of ``scale * f(s) = values`` (``scale`` (N,) defaults to 1; superelevation
    uses the lateral offsets of border points as scale, so that f = tan of the roll angle).
    Intervals without data follow from the C1 condition and the slope regularisation.
    """
    s = np.asarray(s_m, dtype=np.float64)
    z = np.asarray(values, dtype=np.float64)
    knots = np.unique(np.asarray(knots_s_m, dtype=np.float64))
    a_val, a_slope = _hermite_rows(knots, s)
    design = np.hstack([a_val, a_slope])
    if scale is not None:
        design = design * np.asarray(scale, dtype=np.float64)[:, None]
    n = len(knots)
    reg = np.zeros((n + max(n - 2, 0), 2 * n))
    for i in range(n):  # weak pull of slopes to 0 so that empty intervals stay determined
        reg[i, n + i] = 1e-6
    for i in range(n - 2):
        reg[n + i, i : i + 3] = (1e-6, -2e-6, 1e-6)
    solution, *_ = np.linalg.lstsq(
        np.vstack([design, reg]), np.concatenate([z, np.zeros(reg.shape[0])]), rcond=None
    )
    spline = _Spline(knots, solution[:n, None], solution[n:, None], np.ones(n, dtype=bool))
    records = []
    for k in range(n - 1):
        h = knots[k + 1] - knots[k]
        mono = _piece_monomials(spline, k)[:, 0]
        records.append(
            Cubic(float(knots[k]), float(mono[0]), mono[1] / h, mono[2] / h**2, mono[3] / h**3)
        )
    return tuple(records)


def compact_cubics(records: Sequence[Cubic]) -> tuple[Cubic, ...]:
    """Drop records that continue the previous polynomial (ASAM QC: no redundant records)."""
    out: list[Cubic] = []
    for rec in records:
        if out and _same_polynomial(out[-1], rec):
            continue
        out.append(rec)
    return tuple(out)


def shift_cubic(record: Cubic, s_m: float) -> Cubic:
    """The same polynomial re-expanded about ``s_m`` (a record starting at ``s_m``)."""
    d = s_m - record.s_m
    a = record.a + record.b * d + record.c * d**2 + record.d * d**3
    b = record.b + 2 * record.c * d + 3 * record.d * d**2
    c = record.c + 3 * record.d * d
    return Cubic(float(s_m), float(a), float(b), float(c), float(record.d))


def clip_cubics(records: Sequence[Cubic], start_m: float, end_m: float) -> tuple[Cubic, ...]:
    """Records covering [start, end), re-based so that s is relative to ``start_m``."""
    if not records:
        return ()
    starts = np.array([r.s_m for r in records])
    first = max(int(np.searchsorted(starts, start_m + 1e-9, side="right")) - 1, 0)
    out: list[Cubic] = []
    for rec in records[first:]:
        if rec.s_m >= end_m - 1e-9 and out:
            break
        at_start = rec.s_m <= start_m + 1e-6
        shifted = shift_cubic(rec, start_m if at_start else rec.s_m)
        local_s = 0.0 if at_start else shifted.s_m - start_m
        out.append(Cubic(local_s, shifted.a, shifted.b, shifted.c, shifted.d))
    return compact_cubics(out)


def _same_polynomial(prev: Cubic, rec: Cubic) -> bool:
    cont = shift_cubic(prev, rec.s_m)
    a = np.array([cont.a, cont.b, cont.c, cont.d])
    b = np.array([rec.a, rec.b, rec.c, rec.d])
    return bool(np.all(np.abs(a - b) < _COEFF_EQUAL))


def project_to_plan(
    geometries: Sequence[ParamPoly3], length_m: float, points_m: ArrayLike
) -> tuple[FloatArray, FloatArray]:
    """s (m, chain) and horizontal lateral offset t (m, left positive) of map points.

    Nearest dense sample of the plan view, then two along-track corrections.
    """
    pts = np.asarray(points_m, dtype=np.float64)[:, :2]
    dense_s = np.linspace(0.0, length_m, max(int(np.ceil(length_m / _DENSE_STEP_M)), 1) + 1)
    x, y, _ = sample_plan_view(geometries, dense_s)
    _, idx = cKDTree(np.stack([x, y], axis=1)).query(pts)
    s = dense_s[idx]
    for _ in range(2):
        x, y, hdg = sample_plan_view(geometries, s)
        along = np.cos(hdg) * (pts[:, 0] - x) + np.sin(hdg) * (pts[:, 1] - y)
        s = np.clip(s + along, 0.0, length_m)
    x, y, hdg = sample_plan_view(geometries, s)
    t = -np.sin(hdg) * (pts[:, 0] - x) + np.cos(hdg) * (pts[:, 1] - y)
    return s, t
