"""C1 cubic Hermite splines by banded least squares, the core of the fits of paper III-H.

A spline over knots q_0 < ... < q_K holds a value and a slope per knot; each piece is the
cubic Hermite interpolant of its two knots, so the spline is C1 by construction. It is used
for the plan view (:mod:`.fit`, D = 2, with the foot points of :func:`project`) and for
the 1-D profiles (:mod:`.profile`, D = 1).

Cost is linear in the number of points N and knots K. A Hermite basis function touches two
neighbouring knots, so with the unknowns ordered (value_0, slope_0, value_1, slope_1, ...) the
normal equations are a symmetric positive definite band matrix (half bandwidth ``_BAND``),
solved by banded Cholesky (``scipy.linalg.solveh_banded``) in O(N + K). Arc lengths of all
pieces come from one vectorised Gauss-Legendre evaluation.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.linalg import solveh_banded
from scipy.optimize import isotonic_regression

from lidar2xodr.geometry import blocks, for_blocks
from lidar2xodr.model import FloatArray, IntArray

# Numerical constants, not tuning (not in ExportConfig): the band width that the matrix
# structure implies, and the quadrature of the arc lengths (its panel ends are also the points
# of the arc-length check, whose tolerance is the config's fit_arc_tolerance_m x fit_arc_margin).
_BAND = 3  # half bandwidth of the normal equations (a piece couples 4 unknowns)
_ARC_PANELS = 16  # Gauss-Legendre panels per piece for arc lengths (17 checked points)
_GL_NODES, _GL_WEIGHTS = np.polynomial.legendre.leggauss(10)


@dataclass(frozen=True, slots=True)
class Spline:
    """C1 Hermite spline in the data parameter q: knots (K+1,), values and slopes (K+1, D).

    ``forced``: (K+1,) bool, knots that the merge step of the plan-view fit must keep.
    """

    knots: FloatArray
    values: FloatArray
    slopes: FloatArray
    forced: NDArray[np.bool_]


# --------------------------------------------------------------------------- Hermite basics
def locate(knots: FloatArray, q: FloatArray) -> tuple[IntArray, FloatArray, FloatArray]:
    """Piece index, piece length h and local t in [0, 1] of parameters ``q``."""
    k = np.clip(np.searchsorted(knots, q, side="right") - 1, 0, len(knots) - 2)
    h = knots[k + 1] - knots[k]
    return k, h, (q - knots[k]) / h


def basis(knots: FloatArray, q: FloatArray) -> tuple[IntArray, FloatArray]:
    """Piece index and (N, 4) Hermite weights of (value_k, slope_k, value_k+1, slope_k+1)."""
    k, h, t = locate(knots, q)
    t2, t3 = t * t, t * t * t
    b = np.stack([2 * t3 - 3 * t2 + 1, (t3 - 2 * t2 + t) * h, -2 * t3 + 3 * t2, (t3 - t2) * h], 1)
    return k, b


# --------------------------------------------------------------------------- banded solver
@dataclass(slots=True)
class Normal:
    """Normal equations A x = rhs; A in upper banded storage ``band`` (_BAND + 1, M)."""

    band: FloatArray
    rhs: FloatArray

    @classmethod
    def empty(cls, unknowns: int, dims: int) -> Normal:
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


def bending_rows(knots: FloatArray) -> tuple[IntArray, FloatArray]:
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


def hermite_fit(
    knots: FloatArray,
    q: FloatArray,
    data: FloatArray,
    weights: FloatArray,
    *,
    bending_weight: float,
    fixed: Mapping[int, tuple[FloatArray, FloatArray]] | None = None,
) -> tuple[FloatArray, FloatArray]:
    """Weighted least squares for knot values and slopes; ``data`` (N, D) (paper III-H).

    Plus ``bending_weight`` times the bending energy of the spline (a smoothing spline
    with a tiny weight): stretches without data take the stiffest continuation instead of
    an arbitrary one, whatever the data (a single gap of a few pieces made the old system
    singular and the re-parametrisation diverge).

    ``fixed``: knot index -> (value, slope) held exactly (window fits of the merge step).
    """
    n = len(knots)
    normal = Normal.empty(2 * n, data.shape[1])
    for block in blocks(len(q)):
        k, b = basis(knots, q[block])
        w = weights[block]
        normal.add_rows(2 * k, b, w, data[block] * w[:, None])
    start, coef = bending_rows(knots)
    normal.add_rows(start, coef, np.full(len(start), bending_weight))
    held: dict[int, FloatArray] = {}
    for i, (value, slope) in (fixed or {}).items():
        held[2 * i], held[2 * i + 1] = value, slope
    out = normal.solve(held)
    return out[0::2], out[1::2]


def hermite_point(spline: Spline, q: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Value and first derivative of the spline at ``q`` -> two (N, D), from one lookup of
    the pieces and one set of powers of t (the foot-point search needs both at each step)."""
    k, h1, t1 = locate(spline.knots, q)
    h, t = h1[:, None], t1[:, None]
    p0, p1 = spline.values[k], spline.values[k + 1]
    m0, m1 = spline.slopes[k] * h, spline.slopes[k + 1] * h
    t2, t3 = t**2, t**3
    # the terms as the Hermite basis writes them, each product and sum in that order; a
    # shared term is computed once (-2 t^3 + 3 t^2 and -6 t^2 + 6 t are exact negations)
    t3x2, t2x3, t2x6_tx6 = 2 * t3, 3 * t2, 6 * t2 - 6 * t
    value = (t3x2 - t2x3 + 1) * p0 + (t3 - 2 * t2 + t) * m0 + (t2x3 - t3x2) * p1 + (t3 - t2) * m1
    slope = (t2x6_tx6 * p0 + (t2x3 - 4 * t + 1) * m0 + ((t2x3 - 2 * t) * m1 - t2x6_tx6 * p1)) / h
    return np.asarray(value), np.asarray(slope)


def monomials(spline: Spline) -> FloatArray:
    """(K, 4, D) monomial coefficients in t in [0, 1] of every piece."""
    h = np.diff(spline.knots)[:, None]
    p0, p1 = spline.values[:-1], spline.values[1:]
    m0, m1 = spline.slopes[:-1] * h, spline.slopes[1:] * h
    return np.stack([p0, m0, -3 * p0 - 2 * m0 + 3 * p1 - m1, 2 * p0 + m0 - 2 * p1 + m1], 1)


# --------------------------------------------------------------------------- arc lengths
def _speed(mono: FloatArray, t: FloatArray) -> FloatArray:
    """|dx/dt| of pieces ``mono`` (M, 4, D) at t (M, T) -> (M, T)."""
    d1, d2, d3 = mono[:, 1, None, :], 2 * mono[:, 2, None, :], 3 * mono[:, 3, None, :]
    tt = t[..., None]
    return _norm_last(d1 + tt * (d2 + tt * d3))


def _norm_last(v: FloatArray) -> FloatArray:
    """``np.linalg.norm(v, axis=-1)``: for plane points (D = 2) by its own two products and
    one sum, the same floats without the reduction machinery (a million rows per 100 km)."""
    if v.shape[-1] != 2:
        return np.asarray(np.linalg.norm(v, axis=-1))
    x, y = v[..., 0], v[..., 1]
    return np.asarray(np.sqrt(x * x + y * y))


def piece_arcs(spline: Spline) -> FloatArray:
    """(K, _ARC_PANELS + 1) arc length of each piece from its start to t = j / _ARC_PANELS."""
    mono = monomials(spline)
    edges = np.linspace(0.0, 1.0, _ARC_PANELS + 1)
    half = 0.5 / _ARC_PANELS
    nodes = ((edges[:-1] + half)[:, None] + half * _GL_NODES).ravel()
    speed = _speed(mono, np.broadcast_to(nodes, (len(mono), len(nodes))))
    panels = speed.reshape(len(mono), _ARC_PANELS, len(_GL_NODES)) @ _GL_WEIGHTS * half
    return np.concatenate([np.zeros((len(mono), 1)), np.cumsum(panels, axis=1)], axis=1)


def arc_deviation(arcs: FloatArray) -> FloatArray:
    """(K,) max |arc length(p) - p| per piece, p = t * length (pieces from piece_arcs)."""
    t = np.linspace(0.0, 1.0, arcs.shape[1])
    return np.asarray(np.abs(arcs - t * arcs[:, -1:]).max(axis=1))


def arc_at(spline: Spline, q: FloatArray, knot_arc_m: FloatArray) -> FloatArray:
    """Arc length of the spline from its start to ``q`` (``knot_arc_m``: (K+1,) at knots)."""
    mono = monomials(spline)
    out = np.empty(len(q))

    def arcs(block: slice) -> None:
        k, _, t = locate(spline.knots, q[block])
        nodes = t[:, None] * (1 + _GL_NODES) / 2
        # a row-wise sum, not BLAS: a row's result must not depend on the block's size
        quadrature = (_speed(mono[k], nodes) * _GL_WEIGHTS).sum(axis=1)
        out[block] = knot_arc_m[k] + quadrature * t / 2

    for_blocks(len(q), arcs)
    return out


def knot_arc(spline: Spline) -> FloatArray:
    """(K+1,) arc length of the spline from its start to each knot."""
    return np.concatenate([[0.0], np.cumsum(piece_arcs(spline)[:, -1])])


# --------------------------------------------------------------------------- data parameter
def chord_parameter(xy: FloatArray) -> FloatArray:
    """(N,) cumulative chord length of ordered points ``xy`` (N, 2), the first data parameter."""
    step = np.hypot(*np.diff(xy, axis=0).T)
    return np.concatenate([[0.0], np.cumsum(step)])


@dataclass(frozen=True, slots=True)
class Projection:
    """Foot points of data points on a spline (:func:`project`)."""

    q: FloatArray  # foot parameter of each point
    lateral_m: FloatArray  # signed lateral residual (left positive)
    distance_m: FloatArray


def project(spline: Spline, xy: FloatArray, q0: FloatArray) -> Projection:
    """Foot points of ``xy`` on the spline, by Newton from ``q0`` (two steps).

    The points are ordered along the chain, so their feet are too: the Newton result is
    replaced by its closest non-decreasing sequence (isotonic regression, unchanged when
    already ordered). Erratic stretches (a segment whose reference line zig-zags) would
    otherwise send feet back and forth, the refit would loop through them and the arc
    length re-parametrisation diverge.
    """
    q = np.clip(q0, spline.knots[0], spline.knots[-1])

    def feet(block: slice) -> None:
        q[block] = _newton(spline, xy[block], q[block])

    for_blocks(len(q), feet)
    if bool(np.any(q[1:] < q[:-1])):
        q = np.asarray(isotonic_regression(q).x, dtype=np.float64)
    lateral, distance = np.empty(len(q)), np.empty(len(q))

    def residuals(block: slice) -> None:
        point, tangent = hermite_point(spline, q[block])
        diff = xy[block] - point
        unit = tangent / _norm_last(tangent)[:, None]
        lateral[block] = unit[:, 0] * diff[:, 1] - unit[:, 1] * diff[:, 0]
        distance[block] = np.hypot(diff[:, 0], diff[:, 1])

    for_blocks(len(q), residuals)
    return Projection(q, lateral, distance)


def _newton(spline: Spline, xy: FloatArray, q: FloatArray) -> FloatArray:
    """Two Newton steps of the foot parameters ``q`` of ``xy``, within the knots."""
    for _ in range(2):
        point, tangent = hermite_point(spline, q)
        diff = point - xy
        q = q - (diff * tangent).sum(axis=1) / np.maximum((tangent**2).sum(axis=1), 1e-12)
        q = np.clip(q, spline.knots[0], spline.knots[-1])
    return q
