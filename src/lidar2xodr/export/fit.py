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
  the pieces around it within tolerance. Forced knots (road ends, junction cuts) are never
  removed.

Cost is linear in the number of points N and knots K. A Hermite basis function touches two
neighbouring knots, so with the unknowns ordered (value_0, slope_0, value_1, slope_1, ...) the
normal equations are a symmetric positive definite band matrix (half bandwidth
``_BAND``), solved by banded Cholesky (``scipy.linalg.solveh_banded``) in O(N + K). Removing a
knot is tried on a window of the three pieces around it, with the window's outer knots held
(value and slope), so each trial costs O(points of the window); arc lengths of all pieces come
from one vectorised Gauss-Legendre evaluation.

Elevation and superelevation are cubic Hermite least-squares fits (no weighting, paper
III-H) with knots at the segment joints: one cubic per segment, C1 at every joint.
"""

from __future__ import annotations

import itertools
import logging
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.linalg import solveh_banded
from scipy.spatial import cKDTree
from sklearn.isotonic import isotonic_regression

from lidar2xodr.errors import SegmentError
from lidar2xodr.geometry import paramPoly3_arc_length, sample_geometry
from lidar2xodr.model import FloatArray, IntArray
from lidar2xodr.model.opendrive import Cubic, ParamPoly3, PlanGeometry

log = logging.getLogger(__name__)

_DENSE_STEP_M = 0.25  # sampling step of the plan view for projecting map points
_BAND = 3  # half bandwidth of the normal equations (a piece couples 4 unknowns)
# weight of the bending energy against data weights ~1 per 0.5 m point: it smooths only
# below ~0.5 m wavelength, keeps pieces without data determined (bridged gaps, erratic
# segment results) and the normal equations definite
_BENDING_WEIGHT = 1e-4
_ARC_PANELS = 16  # Gauss-Legendre panels per piece for arc lengths (17 checked points)
_ARC_MARGIN = 0.9  # share of arc_tolerance_m allowed at the checked points (max in between)
_GL_NODES, _GL_WEIGHTS = np.polynomial.legendre.leggauss(10)
_MAX_ROUNDS = 40
_MAX_TURN_RAD = 0.3  # see road_like
_TURN_BASE_M = 2.0
_TURN_MARGIN_M = 3.0
_SPIKE_BASE_M = 5.0  # see _spikes
_SPIKE_M = 1.0
_FILL_M = 20.0  # kept runs shorter than this between dropped points are dropped too
_MAX_ARC_GROWTH = 0.1  # a split round may lengthen the curve by this share at most (diverging: x2)
_SETTLE_ROUNDS = 3  # fit / re-parametrise rounds of the first fit
_COEFF_EQUAL = 1e-9
_PROFILE_ROW = 1e-6  # weak pulls that keep profile intervals without data determined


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


@dataclass(frozen=True, slots=True)
class _Tolerances:
    tol_m: float  # averaged lateral residual
    window_m: float  # averaging window of the residual
    arc_m: float  # |arc length(p) - p| per piece
    min_piece_m: float
    max_piece_m: float

    @property
    def arc_check_m(self) -> float:
        return self.arc_m * _ARC_MARGIN


# --------------------------------------------------------------------------- Hermite basics
def _locate(knots: FloatArray, q: FloatArray) -> tuple[IntArray, FloatArray, FloatArray]:
    """Piece index, piece length h and local t in [0, 1] of parameters ``q``."""
    k = np.clip(np.searchsorted(knots, q, side="right") - 1, 0, len(knots) - 2)
    h = knots[k + 1] - knots[k]
    return k, h, (q - knots[k]) / h


def _basis(knots: FloatArray, q: FloatArray) -> tuple[IntArray, FloatArray]:
    """Piece index and (N, 4) Hermite weights of (value_k, slope_k, value_k+1, slope_k+1)."""
    k, h, t = _locate(knots, q)
    t2, t3 = t * t, t * t * t
    b = np.stack([2 * t3 - 3 * t2 + 1, (t3 - 2 * t2 + t) * h, -2 * t3 + 3 * t2, (t3 - t2) * h], 1)
    return k, b


# --------------------------------------------------------------------------- banded solver
@dataclass(slots=True)
class _Normal:
    """Normal equations A x = rhs; A in upper banded storage ``band`` (_BAND + 1, M)."""

    band: FloatArray
    rhs: FloatArray

    @classmethod
    def empty(cls, unknowns: int, dims: int) -> _Normal:
        return cls(np.zeros((_BAND + 1, unknowns)), np.zeros((unknowns, dims)))

    def add_rows(
        self,
        start: IntArray,
        coef: FloatArray,
        weight: FloatArray,
        target: FloatArray | None = None,
    ) -> None:
        """Add rows r_i (``coef`` (M, L) on unknowns start_i .. start_i + L - 1) with weights
        w_i: A += sum w_i r_i r_i^T; rhs += sum r_i target_i (``target`` (M, D) = w_i d_i)."""
        size = self.band.shape[1]
        width = coef.shape[1]
        for a in range(width):
            for b in range(a, width):
                self.band[_BAND - (b - a)] += np.bincount(
                    start + b, weights=weight * coef[:, a] * coef[:, b], minlength=size
                )
            if target is not None:
                for d in range(self.rhs.shape[1]):
                    self.rhs[:, d] += np.bincount(
                        start + a, weights=coef[:, a] * target[:, d], minlength=size
                    )

    def solve(self, fixed: Mapping[int, FloatArray]) -> FloatArray:
        """Solution with the unknowns in ``fixed`` (index -> (D,) value) held exactly."""
        band, rhs = self.band.copy(), self.rhs.copy()
        size = band.shape[1]
        for j, value in fixed.items():
            for off in range(1, _BAND + 1):
                if j - off >= 0:  # A[j - off, j]
                    rhs[j - off] -= band[_BAND - off, j] * value
                    band[_BAND - off, j] = 0.0
                if j + off < size:  # A[j, j + off]
                    rhs[j + off] -= band[_BAND - off, j + off] * value
                    band[_BAND - off, j + off] = 0.0
            band[_BAND, j] = 1.0
            rhs[j] = value
        out = solveh_banded(band, rhs, lower=False, check_finite=False)
        for j, value in fixed.items():
            out[j] = value
        return np.asarray(out, dtype=np.float64)


def _bending_rows(knots: FloatArray) -> tuple[IntArray, FloatArray]:
    """Two rows per piece whose squares sum to its bending energy, the integral of x''^2.

    On a piece of length h, x'' is linear from a (start) to b (end) and the integral is
    h/3 (a^2 + ab + b^2) = (sqrt(h/3) (a + b/2))^2 + (sqrt(h/4) b)^2. Rows on the 4 unknowns
    (value, slope) of the piece's two knots, from 2i.
    """
    h = np.diff(knots)
    start_x2 = np.stack([-6 / h**2, -4 / h, 6 / h**2, -2 / h], 1)  # x''(start of piece)
    end_x2 = np.stack([6 / h**2, 2 / h, -6 / h**2, 4 / h], 1)  # x''(end of piece)
    first = np.sqrt(h / 3)[:, None] * (start_x2 + end_x2 / 2)
    second = np.sqrt(h / 4)[:, None] * end_x2
    start = 2 * np.arange(len(h), dtype=np.int64)
    return np.concatenate([start, start]), np.concatenate([first, second])


def _hermite_fit(
    knots: FloatArray,
    q: FloatArray,
    data: FloatArray,
    weights: FloatArray,
    fixed: Mapping[int, tuple[FloatArray, FloatArray]] | None = None,
) -> tuple[FloatArray, FloatArray]:
    """Weighted least squares for knot values and slopes; ``data`` (N, D).

    Plus ``_BENDING_WEIGHT`` times the bending energy of the spline (a smoothing spline
    with a tiny weight): stretches without data take the stiffest continuation instead of
    an arbitrary one, whatever the data (a single gap of a few pieces made the old system
    singular and the re-parametrisation diverge).

    ``fixed``: knot index -> (value, slope) held exactly (window fits of the merge step).
    """
    n = len(knots)
    normal = _Normal.empty(2 * n, data.shape[1])
    k, b = _basis(knots, q)
    normal.add_rows(2 * k, b, weights, data * weights[:, None])
    start, coef = _bending_rows(knots)
    normal.add_rows(start, coef, np.full(len(start), _BENDING_WEIGHT))
    held: dict[int, FloatArray] = {}
    for i, (value, slope) in (fixed or {}).items():
        held[2 * i], held[2 * i + 1] = value, slope
    out = normal.solve(held)
    return out[0::2], out[1::2]


def _hermite_eval(spline: _Spline, q: FloatArray, derivative: int = 0) -> FloatArray:
    """Value (0) or first derivative (1) of the spline at ``q`` -> (N, D)."""
    k, h1, t1 = _locate(spline.knots, q)
    h, t = h1[:, None], t1[:, None]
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


def _monomials(spline: _Spline) -> FloatArray:
    """(K, 4, D) monomial coefficients in t in [0, 1] of every piece."""
    h = np.diff(spline.knots)[:, None]
    p0, p1 = spline.values[:-1], spline.values[1:]
    m0, m1 = spline.slopes[:-1] * h, spline.slopes[1:] * h
    return np.stack([p0, m0, -3 * p0 - 2 * m0 + 3 * p1 - m1, 2 * p0 + m0 - 2 * p1 + m1], 1)


def _speed(mono: FloatArray, t: FloatArray) -> FloatArray:
    """|dx/dt| of pieces ``mono`` (M, 4, D) at t (M, T) -> (M, T)."""
    d1, d2, d3 = mono[:, 1, None, :], 2 * mono[:, 2, None, :], 3 * mono[:, 3, None, :]
    tt = t[..., None]
    return np.asarray(np.linalg.norm(d1 + tt * (d2 + tt * d3), axis=-1))


def _piece_arcs(spline: _Spline) -> FloatArray:
    """(K, _ARC_PANELS + 1) arc length of each piece from its start to t = j / _ARC_PANELS."""
    mono = _monomials(spline)
    edges = np.linspace(0.0, 1.0, _ARC_PANELS + 1)
    half = 0.5 / _ARC_PANELS
    nodes = ((edges[:-1] + half)[:, None] + half * _GL_NODES).ravel()
    speed = _speed(mono, np.broadcast_to(nodes, (len(mono), len(nodes))))
    panels = speed.reshape(len(mono), _ARC_PANELS, len(_GL_NODES)) @ _GL_WEIGHTS * half
    return np.concatenate([np.zeros((len(mono), 1)), np.cumsum(panels, axis=1)], axis=1)


def _arc_deviation(arcs: FloatArray) -> FloatArray:
    """(K,) max |arc length(p) - p| per piece, p = t * length (pieces from _piece_arcs)."""
    t = np.linspace(0.0, 1.0, arcs.shape[1])
    return np.asarray(np.abs(arcs - t * arcs[:, -1:]).max(axis=1))


def _arc_at(spline: _Spline, q: FloatArray, knot_arc: FloatArray) -> FloatArray:
    """Arc length of the spline from its start to ``q`` (``knot_arc``: (K+1,) at knots)."""
    k, _, t = _locate(spline.knots, q)
    mono = _monomials(spline)[k]
    nodes = t[:, None] * (1 + _GL_NODES) / 2
    return np.asarray(knot_arc[k] + _speed(mono, nodes) @ _GL_WEIGHTS * t / 2)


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

    Recipe: knots every <= ``max_piece_m`` between the forced ones; fit and re-parametrise
    by arc length; split bad pieces until they fit; merge knots back where a local refit of
    the three pieces around a knot stays within tolerance; refit globally and split again
    wherever the global refit misses (rare).
    """
    xy = np.asarray(points_m, dtype=np.float64)[:, :2]
    w = np.asarray(weights, dtype=np.float64)
    if len(xy) < 4:
        raise SegmentError(f"reference line with {len(xy)} points: cannot fit a plan view")
    tols = _Tolerances(tolerance_m, residual_window_m, arc_tolerance_m, min_piece_m, max_piece_m)
    forced = np.asarray(forced_index, dtype=np.int64)
    try:
        return _fit_points(xy, w, forced, tols, strict=True)
    except _DivergedError as err:
        log.warning("plan view: %s; refitting without the stretches that turn too fast", err)
    # erratic stretches are left out of the fit and placed on the curve afterwards
    keep = road_like(xy)
    keep[forced], keep[0], keep[-1] = True, True, True
    index = np.flatnonzero(keep)
    plan = _fit_points(xy[index], w[index], np.searchsorted(index, forced), tols, strict=False)
    point_s = np.interp(np.arange(len(xy)), index, plan.point_s_m)
    x, y, _ = sample_sorted(plan.geometries, point_s)
    residual = np.hypot(x - xy[:, 0], y - xy[:, 1])
    return PlanFit(plan.geometries, plan.knot_s_m, point_s, residual, plan.forced_s_m)


class _DivergedError(Exception):
    """Splitting pieces lengthened the curve: the points do not follow a road."""


def _fit_points(
    xy: FloatArray, w: FloatArray, forced_index: IntArray, tols: _Tolerances, *, strict: bool
) -> PlanFit:
    """:func:`fit_plan_view` of ordered points; ``strict``: see :func:`_split_until_fit`."""
    q = _chord_parameter(xy)
    forced_q = np.unique(np.concatenate([[q[0], q[-1]], q[np.asarray(forced_index, int)]]))
    knots, forced = _initial_knots(forced_q, tols.max_piece_m)
    spline = _Spline(knots, *_hermite_fit(knots, q, xy, w), forced)
    spline, q = _settle(spline, q, xy, w, rounds=_SETTLE_ROUNDS)
    spline, q = _split_until_fit(spline, q, xy, w, tols, strict=strict)
    spline, q = _merge_knots(spline, q, xy, w, tols)
    spline, q = _settle(spline, q, xy, w, rounds=1)
    spline, q = _split_until_fit(spline, q, xy, w, tols, strict=strict)
    return _to_plan_fit(spline, q, xy)


def road_like(xy: FloatArray) -> NDArray[np.bool_]:
    """True for points of ``xy`` (N, 2) on a road-like line, False where it turns too fast.

    A road's reference line turns by less than ``_MAX_TURN_RAD`` within ``_TURN_BASE_M``
    (0.3 rad in 2 m is a radius of 7 m; the tightest ramps have 30 m or more) and has no
    spikes (:func:`_spikes`). Faster turns and spikes are zig-zags of an erratic segment
    result (degraded poses, a stripe at the wrong border for a few metres): the points
    within ``_TURN_MARGIN_M`` of them are left out, and the fit bridges them by its
    stiffest continuation instead of following them. Used only when the fit through all
    points diverges (:func:`fit_plan_view`).
    """
    out = np.ones(len(xy), dtype=bool)
    step = np.diff(xy, axis=0)
    length = np.hypot(step[:, 0], step[:, 1])
    moving = length > 1e-6
    if moving.sum() < 3:
        return out
    heading = np.unwrap(np.arctan2(step[moving, 1], step[moving, 0]))
    at = np.concatenate([[0.0], np.cumsum(length)])[:-1][moving] + length[moving] / 2
    ahead = np.searchsorted(at, at + _TURN_BASE_M, side="right") - 1
    turn = np.abs(heading[ahead] - heading)
    q = _chord_parameter(xy)
    fast = np.union1d(at[turn > _MAX_TURN_RAD], q[_spikes(xy, q)])
    if fast.size == 0:
        return out
    near = np.searchsorted(fast, q)
    gap = np.minimum(
        np.abs(q - fast[np.clip(near - 1, 0, fast.size - 1)]),
        np.abs(fast[np.clip(near, 0, fast.size - 1)] - q),
    )
    out[gap <= _TURN_MARGIN_M + _TURN_BASE_M] = False
    # one erratic stretch, not a sieve: points between dropped ones close together go too
    dropped = np.flatnonzero(~out)
    close = np.flatnonzero(np.diff(q[dropped]) < _FILL_M)
    for a, b in zip(dropped[close], dropped[close + 1], strict=True):
        out[a:b] = False
    if out.sum() < 4:
        return np.ones(len(xy), dtype=bool)
    log.info(
        "plan view: %d of %d points on stretches turning faster than a road (> %.1f rad in "
        "%.0f m) are bridged",
        int((~out).sum()),
        len(xy),
        _MAX_TURN_RAD,
        _TURN_BASE_M,
    )
    return out


def _spikes(xy: FloatArray, q: FloatArray) -> NDArray[np.bool_]:
    """Points farther than ``_SPIKE_M`` from the chord between the points ``_SPIKE_BASE_M``
    before and after them (a road curve of radius R is L^2 / 8R off a chord of length L:
    0.4 m for 10 m at R = 30 m)."""
    back = np.clip(np.searchsorted(q, q - _SPIKE_BASE_M, side="right") - 1, 0, len(q) - 1)
    ahead = np.clip(np.searchsorted(q, q + _SPIKE_BASE_M, side="left"), 0, len(q) - 1)
    chord = xy[ahead] - xy[back]
    rel = xy - xy[back]
    length = np.hypot(chord[:, 0], chord[:, 1])
    off = np.abs(chord[:, 0] * rel[:, 1] - chord[:, 1] * rel[:, 0]) / np.maximum(length, 1e-9)
    out: NDArray[np.bool_] = (off > _SPIKE_M) & (length > _SPIKE_BASE_M)
    return out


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
    """Foot points of ``xy`` on the spline, by Newton from ``q0`` (two steps).

    The points are ordered along the chain, so their feet are too: the Newton result is
    replaced by its closest non-decreasing sequence (isotonic regression, unchanged when
    already ordered). Erratic stretches (a segment whose reference line zig-zags) would
    otherwise send feet back and forth, the refit would loop through them and the arc
    length re-parametrisation diverge.
    """
    q = np.clip(q0, spline.knots[0], spline.knots[-1])
    for _ in range(2):
        diff = _hermite_eval(spline, q) - xy
        tangent = _hermite_eval(spline, q, 1)
        q = q - (diff * tangent).sum(axis=1) / np.maximum((tangent**2).sum(axis=1), 1e-12)
        q = np.clip(q, spline.knots[0], spline.knots[-1])
    if bool(np.any(q[1:] < q[:-1])):
        q = np.asarray(isotonic_regression(q), dtype=np.float64)
    diff = xy - _hermite_eval(spline, q)
    tangent = _hermite_eval(spline, q, 1)
    unit = tangent / np.linalg.norm(tangent, axis=1, keepdims=True)
    lateral = unit[:, 0] * diff[:, 1] - unit[:, 1] * diff[:, 0]
    return _Projection(q, lateral, np.hypot(diff[:, 0], diff[:, 1]))


def _knot_arc(spline: _Spline) -> FloatArray:
    """(K+1,) arc length of the spline from its start to each knot."""
    return np.concatenate([[0.0], np.cumsum(_piece_arcs(spline)[:, -1])])


def _refit(
    spline: _Spline,
    q: FloatArray,
    *,
    knots: FloatArray,
    forced: NDArray[np.bool_],
    xy: FloatArray,
    w: FloatArray,
) -> tuple[_Spline, FloatArray]:
    """Refit on ``knots`` (current parameter) after re-parametrising points and knots by the
    arc length of the current spline. ``q``: initial foot parameters on ``spline``.
    Returns the new spline and the data parameters it was fitted with."""
    proj = _project(spline, xy, q)
    knot_arc = _knot_arc(spline)
    new_q = _arc_at(spline, proj.q, knot_arc)
    new_knots = _arc_at(spline, knots, knot_arc)
    new_knots[0], new_knots[-1] = knot_arc[0], knot_arc[-1]
    new_q[0], new_q[-1] = new_knots[0], new_knots[-1]
    values, slopes = _hermite_fit(new_knots, new_q, xy, w)
    return _Spline(new_knots, values, slopes, forced), new_q


def _settle(
    spline: _Spline, q: FloatArray, xy: FloatArray, w: FloatArray, *, rounds: int
) -> tuple[_Spline, FloatArray]:
    """Re-parametrise by arc length and refit on the same knots, ``rounds`` times."""
    for _ in range(rounds):
        spline, q = _refit(spline, q, knots=spline.knots, forced=spline.forced, xy=xy, w=w)
    return spline, q


def _split_until_fit(
    spline: _Spline,
    q: FloatArray,
    xy: FloatArray,
    w: FloatArray,
    tols: _Tolerances,
    *,
    strict: bool,
) -> tuple[_Spline, FloatArray]:
    """Halve every bad piece (longer than 2 ``min_piece_m``) and refit, until none is left.

    A round that makes the curve more than ``_MAX_ARC_GROWTH`` longer raises
    :class:`_DivergedError` when ``strict``, else it is undone and ends the splitting: a
    road's length does not change by splitting its pieces, so the new pieces loop through
    erratic points (a zig-zagging segment result) instead of following a road, and each
    further round would lengthen them more (the arc-length re-parametrisation diverges).
    """
    for _ in range(_MAX_ROUNDS):
        proj = _project(spline, xy, q)
        q = proj.q
        bad = _bad_pieces(spline, proj, tols)
        split = bad[np.diff(spline.knots)[bad] >= 2 * tols.min_piece_m]
        if not len(split):
            break
        finer, finer_q = _split_pieces(spline, q, split, xy, w)
        before, after = float(_knot_arc(spline)[-1]), float(_knot_arc(finer)[-1])
        if after <= before * (1.0 + _MAX_ARC_GROWTH):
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
    spline: _Spline, q: FloatArray, split: IntArray, xy: FloatArray, w: FloatArray
) -> tuple[_Spline, FloatArray]:
    """The pieces ``split`` halved, refitted and settled once."""
    mids = (spline.knots[split] + spline.knots[split + 1]) / 2
    knots = np.concatenate([spline.knots, mids])
    mask = np.concatenate([spline.forced, np.zeros(len(mids), dtype=bool)])
    order = np.argsort(knots, kind="stable")
    finer, finer_q = _refit(spline, q, knots=knots[order], forced=mask[order], xy=xy, w=w)
    return _settle(finer, finer_q, xy, w, rounds=1)


def _bad_pieces(spline: _Spline, proj: _Projection, tols: _Tolerances) -> IntArray:
    """Pieces whose averaged lateral residual exceeds the tolerance or whose p is not the
    arc length to ``tols.arc_m``, ascending."""
    smooth = _moving_mean(proj.q, proj.lateral_m, tols.window_m)
    piece, _, _ = _locate(spline.knots, proj.q)
    worst = np.zeros(len(spline.knots) - 1)
    np.maximum.at(worst, piece, np.abs(smooth))
    bad = (worst > tols.tol_m) | (_arc_deviation(_piece_arcs(spline)) > tols.arc_check_m)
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
    spline: _Spline, q: FloatArray, xy: FloatArray, w: FloatArray, tols: _Tolerances
) -> tuple[_Spline, FloatArray]:
    """Remove, left to right, every free knot whose removal keeps its neighbourhood within
    tolerance (a local refit of the window of pieces around it, see :func:`_try_removal`)."""
    proj = _project(spline, xy, q)
    order = np.argsort(proj.q, kind="stable")
    pts = _Points(order, proj.q[order], proj.lateral_m[order], xy[order], w[order])
    knots = spline.knots.tolist()
    values = list(spline.values)
    slopes = list(spline.slopes)
    forced = spline.forced.tolist()
    k = 1
    while k < len(knots) - 1:
        if forced[k] or knots[k + 1] - knots[k - 1] > tols.max_piece_m:
            k += 1
            continue
        trial = _try_removal(k, knots=knots, values=values, slopes=slopes, pts=pts, tols=tols)
        if trial is None:
            k += 1
            continue
        for i, value, slope in zip(trial.free, trial.values, trial.slopes, strict=True):
            values[i], slopes[i] = value, slope
        pts.q[trial.points] = trial.q
        pts.lateral_m[trial.points] = trial.lateral_m
        for seq in (knots, values, slopes, forced):
            del seq[k]
    merged = _Spline(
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
    tols: _Tolerances,
) -> _Trial | None:
    """Refit the pieces from knot k-2 to k+2 without knot k, the outer knots held (value and
    slope, so C1 with the rest of the chain is kept); accept if the averaged residual of the
    points within ``window_m`` of the window and the arc-length check of its pieces pass."""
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
    vals, slps = _hermite_fit(local_knots, pts.q[inside], pts.xy[inside], pts.w[inside], fixed=held)
    local = _Spline(local_knots, vals, slps, np.zeros(len(idx), dtype=bool))
    if np.any(_arc_deviation(_piece_arcs(local)) > tols.arc_check_m):
        return None
    proj = _project(local, pts.xy[inside], pts.q[inside])
    near = pts.span(knots[lo] - tols.window_m, knots[hi] + tols.window_m)
    q_near, lat_near = pts.q[near].copy(), pts.lateral_m[near].copy()
    part = slice(inside.start - near.start, inside.stop - near.start)
    q_near[part], lat_near[part] = proj.q, proj.lateral_m
    smooth = _moving_mean(q_near, lat_near, tols.window_m)
    checked = (q_near >= knots[lo] - tols.window_m / 2) & (q_near <= knots[hi] + tols.window_m / 2)
    if np.any(np.abs(smooth[checked]) > tols.tol_m):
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


def _to_param_poly3s(spline: _Spline) -> list[ParamPoly3]:
    """Pieces as paramPoly3s (chain s), p = t * length (pRange arcLength); ``length`` the
    true arc length as :func:`lidar2xodr.geometry.paramPoly3_arc_length` integrates it."""
    mono = _monomials(spline)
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


def _to_plan_fit(spline: _Spline, q: FloatArray, xy: FloatArray) -> PlanFit:
    geometries = _to_param_poly3s(spline)
    knot_s = np.concatenate([[0.0], np.cumsum([g.length_m for g in geometries])])
    proj = _project(spline, xy, q)
    piece, _, _ = _locate(spline.knots, proj.q)
    knot_arc = _knot_arc(spline)
    within = _arc_at(spline, proj.q, knot_arc) - knot_arc[piece]
    point_s = knot_s[piece] + within
    x, y, _ = sample_sorted(geometries, point_s)
    residual = np.hypot(x - xy[:, 0], y - xy[:, 1])
    return PlanFit(tuple(geometries), knot_s, point_s, residual, knot_s[spline.forced])


def sample_sorted(
    geometries: Sequence[PlanGeometry], s_m: ArrayLike
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """x, y, heading at plan-view s (as :func:`lidar2xodr.geometry.sample_plan_view`), in
    O(N log N + G): samples are grouped by geometry once instead of masked per geometry."""
    s = np.asarray(s_m, dtype=np.float64)
    starts = np.array([g.s_m for g in geometries])
    index = np.clip(np.searchsorted(starts, s, side="right") - 1, 0, len(geometries) - 1)
    order = np.argsort(index, kind="stable")
    bounds = np.searchsorted(index[order], np.arange(len(geometries) + 1))
    x, y, hdg = (np.empty_like(s) for _ in range(3))
    for k in range(len(geometries)):
        rows = order[bounds[k] : bounds[k + 1]]
        if len(rows):
            x[rows], y[rows], hdg[rows] = sample_geometry(geometries[k], s[rows] - starts[k])
    return x, y, hdg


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
    Intervals without data follow from the C1 condition and weak pulls (slopes to 0, second
    differences of the values to 0). Banded normal equations: O(N + knots).
    """
    s = np.asarray(s_m, dtype=np.float64)
    z = np.asarray(values, dtype=np.float64)
    knots = np.unique(np.asarray(knots_s_m, dtype=np.float64))
    row = np.ones_like(s) if scale is None else np.asarray(scale, dtype=np.float64)
    n = len(knots)
    normal = _Normal.empty(2 * n, 1)
    k, b = _basis(knots, s)
    normal.add_rows(2 * k, b, row**2, (row * z)[:, None])
    reg = np.full(n, _PROFILE_ROW**2)
    normal.add_rows(2 * np.arange(n) + 1, np.ones((n, 1)), reg)
    if n > 2:
        second = np.tile([1.0, 0.0, -2.0, 0.0, 1.0], (n - 2, 1))
        normal.add_rows(2 * np.arange(n - 2), second, reg[: n - 2])
    solution = normal.solve({})
    spline = _Spline(knots, solution[0::2], solution[1::2], np.ones(n, dtype=bool))
    mono = _monomials(spline)[:, :, 0]
    h = np.diff(knots)
    return tuple(
        Cubic(float(knots[i]), float(c[0]), c[1] / h[i], c[2] / h[i] ** 2, c[3] / h[i] ** 3)
        for i, c in enumerate(mono)
    )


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
    x, y, _ = sample_sorted(geometries, dense_s)
    _, idx = cKDTree(np.stack([x, y], axis=1)).query(pts)
    s = dense_s[idx]
    for _ in range(2):
        x, y, hdg = sample_sorted(geometries, s)
        along = np.cos(hdg) * (pts[:, 0] - x) + np.sin(hdg) * (pts[:, 1] - y)
        s = np.clip(s + along, 0.0, length_m)
    x, y, hdg = sample_sorted(geometries, s)
    t = -np.sin(hdg) * (pts[:, 0] - x) + np.cos(hdg) * (pts[:, 1] - y)
    return s, t
