"""The plan view of a ramp from its OSM link way: a clothoid spline (paper III-H).

A ramp leaves (an exit) or joins (an entry) the main carriageway tangentially: its path
starts at the *branch pose* on the main road (the middle of the lane it continues, with that
road's heading and curvature) and then follows the OSM link way. The link way's nodes are
traced from aerial imagery, a metre or more off the real ramp, and the node where the way
meets the carriageway lies on the carriageway's centre line, not on the ramp; it is left out.

Model: curvature linear in s between ``n + 1`` evenly spaced knots over the path length L
(a chain of clothoids, as road designers lay out ramps), kappa_0 fixed to the main road's
curvature at the branch, so the ramp is G2 there. Unknowns kappa_1..kappa_n and L, solved by
robust least squares (``scipy.optimize.least_squares``, soft-L1) on:

- each interior node's lateral distance to the path, over ``node_sigma_m``;
- the last node's offset to the path's end (both axes), over ``node_sigma_m``;
- the curvature change between neighbouring knots, over ``curvature_change_sigma_per_m``
  (a prior that keeps a few noisy nodes from bending the path).

An entry is fitted backwards from its branch pose (heading + pi, curvature negated) through
the nodes in reverse, then turned around (:func:`reverse_plan`). The result is a tuple of
OpenDRIVE spirals (arcs or lines where the curvature does not change), continuous in
position, heading and curvature by construction: each piece starts where the exact
evaluation of the previous one (:func:`lidar2xodr.geometry.sample_geometry`) ends.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np
from scipy.optimize import least_squares

from lidar2xodr.geometry import sample_geometry
from lidar2xodr.model import FloatArray
from lidar2xodr.model.opendrive import Arc, Line, PlanGeometry, Spiral

# Numerical constants of the fit, not tuning: the sampling step of the path while fitting
# (positions by the trapezoid rule: error far below a millimetre at ramp curvatures), and the
# curvature below which a constant-curvature piece is written as a line.
_STEP_M = 0.5
_FLAT_PER_M = 1e-9


@dataclass(frozen=True, slots=True)
class BranchPose:
    """Where a ramp meets the main road: x, y (m, map frame), heading (rad) and curvature
    (1/m, left positive) of the ramp's reference line there."""

    x_m: float
    y_m: float
    hdg_rad: float
    curvature_per_m: float


@dataclass(frozen=True, slots=True)
class RampFitSettings:
    """``ExportConfig`` ramp_*: knot spacing (m), OSM node sigma (m), curvature change sigma
    per knot (1/m)."""

    knot_spacing_m: float
    node_sigma_m: float
    curvature_change_sigma_per_m: float


def fit_ramp_path(
    branch: BranchPose, nodes_xy: FloatArray, *, at_start: bool, settings: RampFitSettings
) -> tuple[PlanGeometry, ...]:
    """The ramp's plan view (s from 0) from the branch through ``nodes_xy`` (M, 2).

    ``nodes_xy``: the link way's nodes in driving order, without the node on the main road.
    ``at_start``: the ramp starts at the branch (an exit); else it ends there (an entry) and
    ``nodes_xy`` lead to it.
    """
    if len(nodes_xy) < 1:
        raise ValueError("a ramp path needs at least one link way node off the main road")
    if at_start:
        return _fit_forward(branch, np.asarray(nodes_xy, dtype=np.float64), settings)
    back = BranchPose(branch.x_m, branch.y_m, branch.hdg_rad + math.pi, -branch.curvature_per_m)
    return reverse_plan(_fit_forward(back, np.asarray(nodes_xy, dtype=np.float64)[::-1], settings))


def _fit_forward(
    branch: BranchPose, nodes: FloatArray, settings: RampFitSettings
) -> tuple[PlanGeometry, ...]:
    start = np.array([branch.x_m, branch.y_m])
    polyline = np.vstack([start, nodes])
    length0 = float(np.hypot(*np.diff(polyline, axis=0).T).sum())
    pieces = max(1, round(length0 / settings.knot_spacing_m))
    kappa0 = _initial_curvatures(branch, polyline, pieces, length0)

    def residuals(x: FloatArray) -> FloatArray:
        kappa = np.concatenate([[branch.curvature_per_m], x[:-1]])
        xy, tangent = _sample(branch, kappa, float(x[-1]))
        lateral = _lateral(xy, tangent, nodes[:-1])
        end = xy[-1] - nodes[-1]
        smooth = np.diff(kappa) / settings.curvature_change_sigma_per_m
        sigma = settings.node_sigma_m
        return np.concatenate([lateral / sigma, end / sigma, smooth])

    x0 = np.concatenate([kappa0, [length0]])
    lower = np.concatenate([np.full(pieces, -np.inf), [0.5 * length0]])
    upper = np.concatenate([np.full(pieces, np.inf), [2.0 * length0]])
    solution = least_squares(residuals, x0, bounds=(lower, upper), loss="soft_l1", x_scale="jac")
    kappa = np.concatenate([[branch.curvature_per_m], solution.x[:-1]])
    return _spirals(branch, kappa, float(solution.x[-1]))


def _initial_curvatures(
    branch: BranchPose, polyline: FloatArray, pieces: int, length_m: float
) -> FloatArray:
    """Knot curvatures from the polyline's turn (heading change over length per piece)."""
    d = np.diff(polyline, axis=0)
    heading = np.unwrap(np.concatenate([[branch.hdg_rad], np.arctan2(d[:, 1], d[:, 0])]))
    s_mid = np.concatenate([[0.0], np.cumsum(np.hypot(d[:, 0], d[:, 1])) - np.hypot(*d.T) / 2])
    knots = np.linspace(0.0, length_m, pieces + 1)
    h = np.interp(knots, s_mid, heading)
    step = length_m / pieces
    per_piece = np.diff(h) / step
    return np.asarray(np.interp(knots[1:], (knots[:-1] + knots[1:]) / 2, per_piece))


def _sample(
    branch: BranchPose, kappa: FloatArray, length_m: float
) -> tuple[FloatArray, FloatArray]:
    """Positions (K, 2) and unit tangents (K, 2) every ~``_STEP_M`` along the spline."""
    count = max(2, math.ceil(length_m / _STEP_M) + 1)
    s = np.linspace(0.0, length_m, count)
    knots = np.linspace(0.0, length_m, len(kappa))
    k = np.interp(s, knots, kappa)
    ds = s[1] - s[0]
    heading = branch.hdg_rad + np.concatenate([[0.0], np.cumsum((k[1:] + k[:-1]) / 2 * ds)])
    tangent = np.stack([np.cos(heading), np.sin(heading)], axis=1)
    steps = (tangent[1:] + tangent[:-1]) / 2 * ds
    xy = np.array([branch.x_m, branch.y_m]) + np.vstack([[0.0, 0.0], np.cumsum(steps, axis=0)])
    return xy, tangent


def _lateral(xy: FloatArray, tangent: FloatArray, points: FloatArray) -> FloatArray:
    """Signed distance (left positive) of ``points`` to the sampled path: at the nearest
    sample, across its tangent (samples are 0.5 m apart: the along-path error is small)."""
    if len(points) == 0:
        return np.zeros(0)
    d2 = ((points[:, None, :] - xy[None, :, :]) ** 2).sum(axis=2)
    k = np.argmin(d2, axis=1)
    rel = points - xy[k]
    return np.asarray(tangent[k, 0] * rel[:, 1] - tangent[k, 1] * rel[:, 0])


def _spirals(branch: BranchPose, kappa: FloatArray, length_m: float) -> tuple[PlanGeometry, ...]:
    """Chained OpenDRIVE geometries of the spline, each starting at its predecessor's exact
    end."""
    step = length_m / (len(kappa) - 1)
    x, y, hdg = branch.x_m, branch.y_m, branch.hdg_rad
    out: list[PlanGeometry] = []
    for i in range(len(kappa) - 1):
        geom = _piece(i * step, (x, y, hdg), step, float(kappa[i]), float(kappa[i + 1]))
        out.append(geom)
        ex, ey, eh = sample_geometry(geom, np.array(step))
        x, y, hdg = float(ex), float(ey), float(eh)
    return tuple(out)


def _piece(
    s_m: float, pose: tuple[float, float, float], length_m: float, k0: float, k1: float
) -> PlanGeometry:
    """Spiral from ``pose`` (x, y, heading), or arc / line where the curvature does not
    change (readers divide by the curvature's rate of a spiral)."""
    x, y, hdg = pose
    if abs(k1 - k0) > _FLAT_PER_M:
        return Spiral(s_m, x, y, hdg, length_m, k0, k1)
    if abs(k0) > _FLAT_PER_M:
        return Arc(s_m, x, y, hdg, length_m, k0)
    return Line(s_m, x, y, hdg, length_m)


def reverse_plan(plan: Sequence[PlanGeometry]) -> tuple[PlanGeometry, ...]:
    """The same path driven the other way: pieces in reverse order, each starting at the old
    end with the heading turned by pi and its curvature negated (lines, arcs, spirals)."""
    out: list[PlanGeometry] = []
    s = 0.0
    for geom in reversed(plan):
        ex, ey, eh = sample_geometry(geom, np.array(geom.length_m))
        hdg = math.remainder(float(eh) + math.pi, 2 * math.pi)
        k0, k1 = _curvatures(geom)
        out.append(_piece(s, (float(ex), float(ey), hdg), geom.length_m, -k1, -k0))
        s += geom.length_m
    return tuple(out)


def _curvatures(geom: PlanGeometry) -> tuple[float, float]:
    if isinstance(geom, Spiral):
        return geom.curv_start_per_m, geom.curv_end_per_m
    if isinstance(geom, Arc):
        return geom.curvature_per_m, geom.curvature_per_m
    if isinstance(geom, Line):
        return 0.0, 0.0
    raise TypeError(f"ramp paths hold lines, arcs and spirals, not {type(geom).__name__}")


def split_plan(
    plan: Sequence[PlanGeometry], s_m: float
) -> tuple[tuple[PlanGeometry, ...], tuple[PlanGeometry, ...]]:
    """The path before and after ``s_m`` (each with s from 0); a piece containing ``s_m`` is
    cut in two exactly (clothoids stay clothoids)."""
    before: list[PlanGeometry] = []
    after: list[PlanGeometry] = []
    for geom in plan:
        a, b = geom.s_m, geom.s_m + geom.length_m
        if b <= s_m + 1e-9:
            before.append(geom)
        elif a >= s_m - 1e-9:
            # a piece starting at the cut starts the road at s = 0 exactly: CARLA's parser
            # crashes on a road whose first geometry starts at 1e-14 (issue 14 item 3)
            after.append(replace(geom, s_m=a - s_m if after else 0.0))
        else:
            k0, k1 = _curvatures(geom)
            cut = s_m - a
            k_cut = k0 + (k1 - k0) * cut / geom.length_m
            before.append(_piece(a, (geom.x_m, geom.y_m, geom.hdg_rad), cut, k0, k_cut))
            ex, ey, eh = sample_geometry(geom, np.array(cut))
            after.append(_piece(0.0, (float(ex), float(ey), float(eh)), b - s_m, k_cut, k1))
    return tuple(before), tuple(after)
