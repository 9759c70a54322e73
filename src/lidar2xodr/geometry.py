"""OpenDRIVE road geometry as vectorised numpy: plan view, cubic profiles, lanes, 3D points.

Used by the simulator (ground truth), the exporter (paper III-H) and the evaluator (paper IV).
Conventions (ASAM OpenDRIVE 1.7, chapters 7-9):

- s is the arc length along the reference line (m); t is lateral, positive to the left.
- A geometry's ``length`` is its arc length. For poly3 and paramPoly3 the declared length may
  differ from the curve's true arc length in files written by others: we map ds in
  [0, length] linearly onto the true arc length of the curve between p = 0 and p = p_end, so a
  geometry always spans its whole curve (joints stay where the file puts them).
- Superelevation is the roll angle of the cross section about the s axis (right-handed s, t, h
  frame): positive superelevation lifts the left side (t > 0) and lowers the right side.
  A point at (s, t) is at horizontal distance t cos(phi) from the reference line and at height
  elevation(s) + t sin(phi), i.e. t is measured in the rolled road surface.
"""

from __future__ import annotations

import functools
import os
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike
from scipy.spatial import cKDTree

from lidar2xodr.model import FloatArray, IntArray
from lidar2xodr.model.opendrive import (
    Arc,
    Cubic,
    Line,
    ParamPoly3,
    PlanGeometry,
    Poly3,
    Road,
    Spiral,
)

Coeffs4 = tuple[float, float, float, float]

_GL_NODES, _GL_WEIGHTS = np.polynomial.legendre.leggauss(10)
# Per-point work on long arrays (a whole chain's points) goes through in blocks of this many
# points (:func:`blocks`), so that its temporaries stay bounded however long the drive is
# (issue 18 item 2). Numerical, not tuning (not in the config).
_POINT_BLOCK = 32768


def blocks(count: int) -> list[slice]:
    """Consecutive slices of at most ``_POINT_BLOCK`` of ``count`` points."""
    return [slice(lo, lo + _POINT_BLOCK) for lo in range(0, count, _POINT_BLOCK)]


def for_blocks(count: int, work: Callable[[slice], None]) -> None:
    """``work`` on as many blocks of ``count`` points as :func:`blocks` makes, of one size
    (42 000 points: two of 21 000, not 32 768 and 9 232, which kept a thread waiting for
    the other), on a thread per core when there are several (issue 18 item 2: the export
    of a long chain runs alone, the workers done). For per-point work only: each block
    writes its own rows, so the floats are the same however the points are blocked and
    shared out, and numpy releases the GIL while it computes a block's arrays."""
    if count <= 0:
        return
    size = -(-count // len(blocks(count)))
    parts = [slice(lo, lo + size) for lo in range(0, count, size)]
    threads = min(len(parts), os.cpu_count() or 1)
    if threads < 2:
        for part in parts:
            work(part)
        return
    with ThreadPoolExecutor(threads, thread_name_prefix="blocks") as pool:
        for _ in pool.map(work, parts):  # re-raises a block's exception
            pass


_SPIRAL_PANEL_RAD = 0.2  # heading change per quadrature panel of a spiral
_SPIRAL_PANEL_MAX_M = 20.0
_CUBIC_PANELS = 64
_NEWTON_STEPS = 4


# --------------------------------------------------------------------------- plan view
def sample_geometry(
    geom: PlanGeometry, ds_m: ArrayLike
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """x, y (m, map frame) and heading (rad) at distance ``ds_m`` from the geometry start.

    Line and arc in closed form, spiral (clothoid, curvature linear in ds) by Gauss-Legendre
    quadrature of its heading (exact to ~1e-12 m), poly3 and paramPoly3 by inverting their
    arc length; the heading of a cubic is its tangent direction. ds outside [0, length]
    extrapolates the same curve.
    """
    ds = np.asarray(ds_m, dtype=np.float64)
    if isinstance(geom, Arc):
        u, v, h = _arc_local(geom.curvature_per_m, ds)
    elif isinstance(geom, Spiral):
        rate = (geom.curv_end_per_m - geom.curv_start_per_m) / geom.length_m
        u, v, h = _spiral_local(geom.curv_start_per_m, rate, geom.length_m, ds)
    elif isinstance(geom, Poly3):
        u, v, h = _poly3_local(geom, ds)
    elif isinstance(geom, ParamPoly3):
        p_end = geom.length_m if geom.p_range == "arcLength" else 1.0
        u, v, h = _cubic_local(geom.u, geom.v, p_end, geom.length_m, ds)
    elif isinstance(geom, Line):
        u, v, h = ds.copy(), np.zeros_like(ds), np.zeros_like(ds)
    else:  # pragma: no cover - PlanGeometry is closed
        raise TypeError(f"unknown geometry {geom!r}")
    return _to_map(geom, u, v, h)


def sample_plan_view(
    plan_view: Sequence[PlanGeometry], s_m: ArrayLike
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """x, y, heading of the reference line at road s (m); each geometry from its ``s_m`` on.

    s before the first geometry or after the last extrapolates the first or last geometry.
    """
    s = np.asarray(s_m, dtype=np.float64)
    if not plan_view:
        raise ValueError("empty plan view")
    starts = np.array([g.s_m for g in plan_view])
    index = np.clip(np.searchsorted(starts, s, side="right") - 1, 0, len(plan_view) - 1)
    x, y, hdg = (np.empty_like(s) for _ in range(3))
    # group the samples by geometry once (O(N log N)), not one mask per geometry (O(G N))
    flat = index.ravel()
    order = np.argsort(flat, kind="stable")
    bounds = np.searchsorted(flat[order], np.arange(len(plan_view) + 1))
    xf, yf, hf, sf = x.reshape(-1), y.reshape(-1), hdg.reshape(-1), s.reshape(-1)
    for k in range(len(plan_view)):
        take = order[bounds[k] : bounds[k + 1]]
        if take.size:
            xf[take], yf[take], hf[take] = sample_geometry(plan_view[k], sf[take] - starts[k])
    return x, y, hdg


def paramPoly3_arc_length(u: Coeffs4, v: Coeffs4, p_end: float) -> float:  # noqa: N802
    """True arc length (m) of the cubic curve (u(p), v(p)) for p in [0, p_end].

    Composite 10-point Gauss-Legendre on 64 panels: exact to ~1e-12 for road-like curves.
    """
    return _arc_table(tuple(u), tuple(v), float(p_end))[4]


def _to_map(
    geom: PlanGeometry, u: FloatArray, v: FloatArray, h: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Local (u along the start heading, v to its left) -> map frame."""
    cos, sin = np.cos(geom.hdg_rad), np.sin(geom.hdg_rad)
    x = geom.x_m + cos * u - sin * v
    y = geom.y_m + sin * u + cos * v
    return x, y, geom.hdg_rad + h


def _arc_local(curv: float, ds: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Circular arc via its chord (stable for curvature -> 0)."""
    half = curv * ds / 2
    chord = ds * np.sinc(half / np.pi)  # 2 sin(k ds / 2) / k
    return chord * np.cos(half), chord * np.sin(half), curv * ds


def _spiral_local(
    curv0: float, rate: float, length: float, ds: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Clothoid: heading k0 ds + rate ds^2 / 2, position by quadrature of (cos, sin)."""
    lo = min(0.0, float(ds.min(initial=0.0)))
    hi = max(length, float(ds.max(initial=0.0)))
    k_max = max(abs(curv0 + rate * lo), abs(curv0 + rate * hi), 1e-12)
    panel = min(_SPIRAL_PANEL_MAX_M, _SPIRAL_PANEL_RAD / k_max)
    grid = np.linspace(lo, hi, int(np.ceil((hi - lo) / panel)) + 1)
    knots = np.unique(np.concatenate([grid, ds.ravel(), [0.0]]))
    a, b = knots[:-1], knots[1:]
    mid, half = (a + b) / 2, (b - a) / 2
    nodes = mid[:, None] + half[:, None] * _GL_NODES[None, :]
    theta = curv0 * nodes + rate * nodes**2 / 2
    du = (np.cos(theta) * _GL_WEIGHTS).sum(axis=1) * half
    dv = (np.sin(theta) * _GL_WEIGHTS).sum(axis=1) * half
    cum_u = np.concatenate([[0.0], np.cumsum(du)])
    cum_v = np.concatenate([[0.0], np.cumsum(dv)])
    at = np.searchsorted(knots, ds)
    zero = np.searchsorted(knots, 0.0)
    u = cum_u[at] - cum_u[zero]
    v = cum_v[at] - cum_v[zero]
    return u, v, curv0 * ds + rate * ds**2 / 2


def _poly3_local(geom: Poly3, ds: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Poly3 = paramPoly3 with u(p) = p; its p range ends where the arc length is ``length``."""
    u = (0.0, 1.0, 0.0, 0.0)
    v = (geom.a, geom.b, geom.c, geom.d)
    p_end = _p_at_arc_length(u, v, geom.length_m)
    return _cubic_local(u, v, p_end, geom.length_m, ds)


def _cubic_local(
    u: Coeffs4, v: Coeffs4, p_end: float, length: float, ds: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Point and tangent heading at the p whose arc length is ds / length of the true one."""
    true_length = paramPoly3_arc_length(u, v, p_end)
    target = ds * (true_length / length) if length > 0 else np.zeros_like(ds)
    p = _invert_arc_length(u, v, p_end, target)
    uu, vv = _polyval(u, p), _polyval(v, p)
    du, dv = _polyval(_derivative(u), p), _polyval(_derivative(v), p)
    return uu, vv, np.arctan2(dv, du)


def _p_at_arc_length(u: Coeffs4, v: Coeffs4, length: float) -> float:
    """p_end with arc length ``length`` (poly3); bracketed guess then Newton."""
    p_hi = max(length, 1e-9)
    while paramPoly3_arc_length(u, v, p_hi) < length:
        p_hi *= 2
    return float(_invert_arc_length(u, v, p_hi, np.array([length]))[0])


def _invert_arc_length(u: Coeffs4, v: Coeffs4, p_end: float, target: FloatArray) -> FloatArray:
    """p with arc length ``target`` from p = 0: table lookup, then Newton on each sample."""
    edges, table, speed0, speed1, _ = _arc_table(tuple(u), tuple(v), float(p_end))
    p = np.interp(target, table, edges)
    p = np.where(target < 0, target / speed0, p)
    p = np.where(target > table[-1], p_end + (target - table[-1]) / speed1, p)
    for _ in range(_NEWTON_STEPS):
        k = np.clip(np.searchsorted(edges, p, side="right") - 1, 0, _CUBIC_PANELS - 1)
        arc = table[k] + _cubic_arc_between(u, v, edges[k], p)
        p = p - (arc - target) / np.maximum(_speed(u, v, p), 1e-12)
    return np.asarray(p, dtype=np.float64)


@functools.lru_cache(maxsize=1 << 14)
def _arc_table(
    u: tuple[float, ...], v: tuple[float, ...], p_end: float
) -> tuple[FloatArray, FloatArray, float, float, float]:
    """The panels' edges in p, the arc length at each edge, the speed at both ends and the
    whole arc length (the panels summed) of a cubic: the same for every sampling of the
    curve, which the export repeats tens of times per geometry (read-only arrays)."""
    edges = np.linspace(0.0, p_end, _CUBIC_PANELS + 1)
    panels = _cubic_arc_between(u, v, edges[:-1], edges[1:])
    table = np.concatenate([[0.0], np.cumsum(panels)])
    speed0, speed1 = _speed(u, v, np.array([0.0, p_end]))
    edges.flags.writeable = table.flags.writeable = False
    return edges, table, float(speed0), float(speed1), float(panels.sum())


def _cubic_arc_between(
    u: Sequence[float], v: Sequence[float], a: FloatArray, b: FloatArray
) -> FloatArray:
    """Arc length of the cubic between p = a and p = b, per element (10-point Gauss)."""
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    mid, half = (a + b) / 2, (b - a) / 2
    nodes = mid[..., None] + half[..., None] * _GL_NODES
    return np.asarray((_speed(u, v, nodes) * _GL_WEIGHTS).sum(axis=-1) * half)


def _speed(u: Sequence[float], v: Sequence[float], p: FloatArray) -> FloatArray:
    return np.asarray(np.hypot(_polyval(_derivative(u), p), _polyval(_derivative(v), p)))


def _derivative(c: Sequence[float]) -> tuple[float, ...]:
    return tuple(k * c[k] for k in range(1, len(c)))


def _polyval(c: Sequence[float], x: FloatArray) -> FloatArray:
    """Horner for ascending coefficients (from the highest one on: the same floats as
    starting from zero, one pass less; the export evaluates a few hundred thousand)."""
    x = np.asarray(x, dtype=np.float64)
    if len(c) < 2:
        return np.full_like(x, c[0] if c else 0.0)
    out = c[-1] * x + c[-2]
    for coef in reversed(c[:-2]):
        out = out * x + coef
    return np.asarray(out)


# --------------------------------------------------------------------------- profiles, lanes
def eval_cubics(records: Sequence[Cubic], s_m: ArrayLike, *, derivative: int = 0) -> FloatArray:
    """Piecewise cubic ``a + b ds + c ds^2 + d ds^3`` (or its 1st-3rd derivative) at s.

    Each record holds from its ``s_m`` on (ds = s - record.s_m); s before the first record
    uses the first record, no records give 0.
    """
    s = np.asarray(s_m, dtype=np.float64)
    if not records:
        return np.zeros_like(s)
    starts = np.array([r.s_m for r in records])
    table = np.array([[r.a, r.b, r.c, r.d] for r in records])
    for _ in range(derivative):
        table = table[:, 1:] * np.arange(1, table.shape[1])
    flat = s.reshape(-1)
    out = np.zeros(len(flat))

    def evaluate(block: slice) -> None:
        index = np.clip(np.searchsorted(starts, flat[block], side="right") - 1, 0, len(records) - 1)
        coeffs, ds = table[index], flat[block] - starts[index]
        value = np.zeros(len(ds))
        for col in range(coeffs.shape[1] - 1, -1, -1):
            value = value * ds + coeffs[:, col]
        out[block] = value

    for_blocks(len(flat), evaluate)
    return out.reshape(s.shape)


def lane_section_ends_m(road: Road) -> list[float]:
    """Where each lane section ends: the next one's start, the road's length for the last."""
    return [sec.s_m for sec in road.lane_sections[1:]] + [road.length_m]


def lane_section_at(road: Road, s_m: ArrayLike) -> IntArray:
    """Index of the lane section holding each s (the last one starting at or before s)."""
    s = np.asarray(s_m, dtype=np.float64)
    starts = np.array([sec.s_m for sec in road.lane_sections])
    index = np.searchsorted(starts, s, side="right") - 1
    return np.clip(index, 0, len(starts) - 1).astype(np.int64)


def lane_borders_t(
    road: Road, s_m: ArrayLike, *, in_section: int | None = None
) -> dict[int, FloatArray]:
    """Lateral t (m) of the outer border of every lane id at s (0 -> the laneOffset).

    Lanes not present in the section at s get NaN there. Widths are evaluated with
    ds = s - section.s_m - width.s_m (OpenDRIVE 1.7, 9.5.1). ``in_section``: every s in
    that section (its end included, where the next section already starts).
    """
    s = np.asarray(s_m, dtype=np.float64)
    offset = eval_cubics(road.lane_offset, s)
    at = lane_section_at(road, s) if in_section is None else np.full(s.shape, in_section)
    ids = {lane.id for sec in road.lane_sections for lane in (*sec.left, *sec.right)}
    borders: dict[int, FloatArray] = {i: np.full_like(s, np.nan) for i in sorted(ids)}
    borders[0] = offset
    for k, section in enumerate(road.lane_sections):
        mask = at == k
        if not mask.any():
            continue
        local_s = s[mask] - section.s_m
        for side, sign in ((section.left, 1.0), (section.right, -1.0)):
            t = offset[mask].copy()
            for lane in sorted(side, key=lambda ln: abs(ln.id)):
                t = t + sign * eval_cubics(lane.widths, local_s)
                borders[lane.id][mask] = t
    return borders


def road_xyz(road: Road, s_m: ArrayLike, t_m: ArrayLike) -> FloatArray:
    """(N, 3) map-frame point at (s, t): plan view, elevation and superelevation roll.

    Horizontal offset t cos(phi) along the left normal, height elevation(s) + t sin(phi);
    positive superelevation phi lowers the right side (module docstring).
    """
    s = np.asarray(s_m, dtype=np.float64)
    t = np.broadcast_to(np.asarray(t_m, dtype=np.float64), s.shape)
    x, y, hdg = sample_plan_view(road.plan_view, s)
    phi = eval_cubics(road.superelevation, s)
    horizontal = t * np.cos(phi)
    z = eval_cubics(road.elevation, s) + t * np.sin(phi)
    return np.stack([x - np.sin(hdg) * horizontal, y + np.cos(hdg) * horizontal, z], axis=-1)


# --------------------------------------------------------------------------- polylines
def end_direction(line_m: FloatArray, *, at_end: bool, points: int) -> FloatArray:
    """Unit direction (2,) at the start or end of an (N, 2+) polyline, over ``points``
    points."""
    span = min(points, len(line_m) - 1)
    d = line_m[-1, :2] - line_m[-1 - span, :2] if at_end else line_m[span, :2] - line_m[0, :2]
    return np.asarray(d / max(float(np.hypot(*d)), 1e-12))


def end_tangent(line_m: FloatArray, *, at_end: bool, length_m: float) -> FloatArray:
    """Unit tangent (2,) at the start or end of an (N, 2+) polyline: the derivative of
    quadratics in arc length fitted to its last / first ``length_m`` (a curve's end heading,
    not a chord's: robust to the noise of single points, exact on circles to O(length^2))."""
    pts = np.asarray(line_m, dtype=np.float64)[:, :2]
    pts = pts[::-1] if at_end else pts
    q = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(pts, axis=0).T))])
    near = q <= length_m
    if near.sum() < 4:
        return end_direction(line_m, at_end=at_end, points=len(line_m) - 1)
    coef = np.polynomial.polynomial.polyfit(q[near] / length_m, pts[near], 2)
    d = coef[1] * (-1.0 if at_end else 1.0)  # derivative at q = 0, in driving direction
    return np.asarray(d / max(float(np.hypot(*d)), 1e-12))


def lateral_offset_m(line_m: FloatArray, point_m: FloatArray, *, points: int) -> float:
    """Signed distance (left positive) of ``point_m`` from the end tangent of ``line_m``
    (its direction over the last ``points`` points): the step at a joint of two lines."""
    unit = end_direction(line_m, at_end=True, points=points)
    diff = point_m[:2] - line_m[-1, :2]
    return float(unit[0] * diff[1] - unit[1] * diff[0])


@dataclass(frozen=True, slots=True)
class Polyline:
    """A polyline in the map frame with its stations ``s_m``, unit tangents and left normals
    (horizontal), all (N, ...); points are projected onto it at their nearest vertex."""

    points_m: FloatArray
    s_m: FloatArray
    tangent: FloatArray
    normal: FloatArray
    tree: cKDTree

    @staticmethod
    def of(points_m: FloatArray) -> Polyline:
        """From (N, 2+) points in order."""
        xy = points_m[:, :2]
        step = np.hypot(*np.diff(xy, axis=0).T)
        s = np.concatenate([[0.0], np.cumsum(step)])
        tangent = np.gradient(xy, axis=0) if len(xy) > 1 else np.array([[1.0, 0.0]])
        tangent = tangent / np.maximum(np.linalg.norm(tangent, axis=1, keepdims=True), 1e-12)
        normal = np.stack([-tangent[:, 1], tangent[:, 0]], axis=1)
        return Polyline(points_m, s, tangent, normal, cKDTree(xy))

    def station_offset(self, xy_m: FloatArray) -> tuple[FloatArray, FloatArray, IntArray]:
        """Station s, lateral offset t (left positive) of (M, 2+) points, and the index of
        the vertex each was projected at."""
        _, k = self.tree.query(xy_m[:, :2])
        d = xy_m[:, :2] - self.points_m[k, :2]
        s = self.s_m[k] + np.einsum("ij,ij->i", d, self.tangent[k])
        t = np.einsum("ij,ij->i", d, self.normal[k])
        return s, t, np.asarray(k, dtype=np.int64)
