"""The drawn geometry of a simulated carriageway: its plan view (lines, clothoids and arcs,
curvature continuous), elevation (tangent grades joined by parabolic vertical curves),
superelevation (crossfall, superelevation on arcs, C1 transitions along the clothoids) and
the terrain height below the verge foot, from a :class:`~.road.RoadSpec` and its RNG.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

from lidar2xodr.geometry import sample_plan_view
from lidar2xodr.model import FloatArray
from lidar2xodr.model.opendrive import Arc, Cubic, Line, PlanGeometry, Spiral

if TYPE_CHECKING:
    from lidar2xodr.simulation.road import RoadSpec

_CURVE_TRIES = 10


# --------------------------------------------------------------------------- plan view
def generate_plan_view(
    spec: RoadSpec, rng: np.random.Generator, start: tuple[float, float], heading: float
) -> tuple[PlanGeometry, ...]:
    """line -> clothoid -> arc -> clothoid -> line ... (curvature continuous); a curve that
    does not fit before the end is replaced by a longer final line."""
    pieces: list[tuple[str, float, float]] = []  # kind, length, curvature at the end
    total = float(rng.uniform(*spec.line_length_m))
    pieces.append(("line", total, 0.0))
    side = 1.0 if rng.random() < 0.5 else -1.0
    while True:
        for _ in range(_CURVE_TRIES):  # a curve that fits in the rest of the road
            radius = float(rng.uniform(*spec.radius_m))
            spiral = radius * float(rng.uniform(*spec.clothoid_factor)) ** 2  # A^2 / R
            arc = float(rng.uniform(*spec.arc_length_m))
            line = float(rng.uniform(*spec.line_length_m))
            if total + 2 * spiral + arc + spec.line_length_m[0] <= spec.length_m:
                break
        else:
            break
        k = side / radius
        pieces += [
            ("spiral", spiral, k),
            ("arc", arc, k),
            ("spiral", spiral, 0.0),
            ("line", line, 0.0),
        ]
        total += 2 * spiral + arc + line
        side = -side if rng.random() < 0.7 else side
    kind, length, k_end = pieces[-1]
    pieces[-1] = (kind, length + spec.length_m - total, k_end)
    geoms: list[PlanGeometry] = []
    s, x, y, hdg, k0 = 0.0, start[0], start[1], heading, 0.0
    for kind, length, k1 in pieces:
        if kind == "spiral":
            geom: PlanGeometry = Spiral(s, x, y, hdg, length, k0, k1)
        elif kind == "arc":
            geom = Arc(s, x, y, hdg, length, k1)
        else:
            geom = Line(s, x, y, hdg, length)
        geoms.append(geom)
        ex, ey, eh = sample_plan_view((geom,), np.array([length + s]))
        s, x, y, hdg, k0 = s + length, float(ex[0]), float(ey[0]), float(eh[0]), k1
    return tuple(geoms)


# --------------------------------------------------------------------------- profiles
def generate_elevation(spec: RoadSpec, rng: np.random.Generator) -> tuple[Cubic, ...]:
    """Tangent grades joined by parabolic vertical curves (C1), as cubic records."""
    pvis = [0.0]
    while pvis[-1] < spec.length_m:
        pvis.append(pvis[-1] + float(rng.uniform(*spec.pvi_spacing_m)))
    grades = [float(rng.uniform(-spec.max_grade, spec.max_grade)) for _ in range(len(pvis))]
    records: list[Cubic] = []
    z, s_cur, g_cur = spec.height_m, 0.0, grades[0]
    for k in range(1, len(pvis)):
        if pvis[k] >= spec.length_m:
            break
        g_next = grades[k]
        spacing = min(pvis[k] - pvis[k - 1], (pvis[k + 1] if k + 1 < len(pvis) else 1e9) - pvis[k])
        lv = min(max(spec.vertical_k_m * abs(g_next - g_cur), 60.0), 0.8 * spacing)
        s_vc = pvis[k] - lv / 2
        if s_vc > s_cur:
            records.append(Cubic(s_cur, z, g_cur))
            z += g_cur * (s_vc - s_cur)
            s_cur = s_vc
        records.append(Cubic(s_cur, z, g_cur, (g_next - g_cur) / (2 * lv)))
        z += g_cur * lv + (g_next - g_cur) * lv / 2
        s_cur, g_cur = s_cur + lv, g_next
    records.append(Cubic(s_cur, z, g_cur))
    return tuple(records)


def generate_superelevation(spec: RoadSpec, plan_view: Sequence[PlanGeometry]) -> tuple[Cubic, ...]:
    """Crossfall on lines (falling right, positive), superelevation falling to the inside on
    arcs, smooth (C1) transitions along the clothoids (OpenDRIVE sign: positive lowers the
    right side)."""

    def target(curv: float) -> float:
        if abs(curv) < 1e-12:
            return math.atan(spec.crossfall)
        q = min(spec.max_superelevation, max(spec.crossfall, 0.06 * 900.0 * abs(curv)))
        return math.atan(q) * (-1.0 if curv > 0 else 1.0)

    records: list[Cubic] = []
    for g in plan_view:
        if isinstance(g, Spiral):
            a, b = target(g.curv_start_per_m), target(g.curv_end_per_m)
            length = g.length_m
            records.append(Cubic(g.s_m, a, 0.0, 3 * (b - a) / length**2, -2 * (b - a) / length**3))
        elif isinstance(g, Arc):
            records.append(Cubic(g.s_m, target(g.curvature_per_m)))
        else:
            records.append(Cubic(g.s_m, target(0.0)))
    return tuple(records)


def generate_embankment(spec: RoadSpec, rng: np.random.Generator) -> FloatArray:
    """Terrain height below the verge foot along s (positive = fill), smooth."""
    s = np.linspace(0.0, spec.length_m, max(int(spec.length_m / 25.0), 2) + 1)
    lo, hi = spec.embankment_m
    h = np.zeros_like(s)
    for wavelength in (900.0, 400.0, 170.0):
        h += rng.uniform(0.3, 1.0) * np.sin(2 * np.pi * s / wavelength + rng.uniform(0, 2 * np.pi))
    h = lo + (hi - lo) * (h - h.min()) / max(float(np.ptp(h)), 1e-9)
    return np.column_stack([s, h])
