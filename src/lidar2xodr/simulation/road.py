"""Ground-truth motorway carriageway of a simulated drive (issue 3, METHOD.md III-G, III-H).

One one-way carriageway, described once as exact OpenDRIVE (lines, clothoids and arcs,
cubic elevation, superelevation and lane widths) in the convention our export uses: the
reference line is the middle of the leftmost lane (paper III-G), right lanes have negative ids,
``laneOffset`` = +half the leftmost lane width. Everything the sensors see (surface, markings,
guardrails, reflectivity) is derived from that document with :mod:`lidar2xodr.geometry`, so
the truth and the OpenDRIVE file cannot disagree. Here: the spec, the guardrail, ramp and
OSM truth types, the samplers (:class:`SimRoad`) and :func:`build_road`; the plan view and
profiles are drawn in :mod:`.road_geometry`, lanes and stripes in :mod:`.road_lanes`, the
ramps in :mod:`.road_ramps`, and the OpenDRIVE document is built in :mod:`.truth_map`.

Road coordinates: s along the reference line of the whole carriageway (m, the concatenation
of the main roads of the document), t lateral, positive to the left (m, measured in the rolled
surface as OpenDRIVE does). Map frame: ``frame`` (local tmerc), x east, y north, z ellipsoidal.
"""

from __future__ import annotations

import itertools
import logging
import math
from dataclasses import dataclass, replace
from typing import Literal

import numpy as np
from scipy.spatial import cKDTree

from lidar2xodr.config import Profile, load_profile
from lidar2xodr.errors import InputError
from lidar2xodr.geo import LocalFrame
from lidar2xodr.geometry import eval_cubics, sample_plan_view
from lidar2xodr.model import FloatArray, IntArray, OsmWay
from lidar2xodr.model.opendrive import Arc, Cubic, PlanGeometry, Road, Spiral
from lidar2xodr.simulation.road_geometry import (
    generate_elevation,
    generate_embankment,
    generate_plan_view,
    generate_superelevation,
)
from lidar2xodr.simulation.road_lanes import (
    Interval,
    LaneKind,
    StripeTruth,
    generate_intervals,
    generate_stripes,
)

log = logging.getLogger(__name__)

_DENSE_STEP_M = 0.1
_LEFT_STRIP_M = 0.75  # paved strip left of the left edge line (median side)
_VERGE_M = 1.5  # verge (banquette) beyond the paved edge, falling at _VERGE_SLOPE
_VERGE_SLOPE = 0.06
_EMBANKMENT_SLOPE = 1 / 1.5
_GUARDRAIL_GAP_M = 1.0  # guardrail beyond the paved edge
_GUARDRAIL_HEIGHT_M = 0.75
_RAIL_RAMP_GAP_M = 100.0  # no right guardrail this far beyond a ramp junction
_PROJECT_STEPS = 3
_TREE_STRIDE = 20  # KD-tree on every 2 m of the dense reference line


# =========================================================================== specification
@dataclass(frozen=True, slots=True)
class RoadSpec:
    """Every parameter of a simulated carriageway; positions of events as fractions of length.

    Radii, clothoid parameters, grades and cross slopes follow the German RAA values the issue
    names (R >= 900 m on motorways, A ~ R/2..R, grade <= 4 %, crossfall 2.5 %, superelevation
    <= 6 %). ``lane_width_m`` / ``right_lane_width_m`` / ``shoulder_width_m`` default to the
    profile's; ``shoulder_width_m = 0`` means no hard shoulder. ``osm_noise_m``: the range
    of the OSM nodes' position error (m, in a random direction), as traced from imagery.
    """

    seed: int = 1
    length_m: float = 3000.0
    profile: str = "de_motorway"
    lanes: int = 3
    lane_width_m: float | None = None
    right_lane_width_m: float | None = None
    shoulder_width_m: float | None = None
    radius_m: tuple[float, float] = (900.0, 2500.0)
    clothoid_factor: tuple[float, float] = (0.5, 1.0)
    line_length_m: tuple[float, float] = (150.0, 500.0)
    arc_length_m: tuple[float, float] = (100.0, 450.0)
    max_grade: float = 0.03
    vertical_k_m: float = 15000.0
    pvi_spacing_m: tuple[float, float] = (400.0, 900.0)
    crossfall: float = 0.025
    max_superelevation: float = 0.06
    lane_drop_at: float | None = None
    lane_add_at: float | None = None
    taper_length_m: float = 150.0
    exit_at: float | None = None
    entry_at: float | None = None
    ramp_taper_m: float = 60.0
    ramp_parallel_m: float = 250.0
    ramp_radius_m: float = 350.0
    ramp_length_m: float = 180.0
    embankment_m: tuple[float, float] = (-1.5, 2.5)
    osm_noise_m: tuple[float, float] = (1.0, 3.0)
    lat0_deg: float = 48.66
    lon0_deg: float = 9.02
    height_m: float = 450.0
    heading_deg: float | None = None
    ref: str = "A 81"
    maxspeed: str = "130"
    exit_ref: str = "22"
    exit_name: str = "Böblingen-Hulb"
    worn_fraction: float = 0.0
    missing_fraction: float = 0.0
    ramp_dash_m: float = 6.0
    ramp_gap_m: float = 6.0
    ramp_line_width_m: float = 0.30


# =========================================================================== truth types
@dataclass(frozen=True, slots=True)
class GuardrailTruth:
    """A steel guardrail at constant lateral ``t_m`` for ``s_start_m`` <= s <= ``s_end_m``."""

    t_m: float
    height_m: float
    s_start_m: float
    s_end_m: float


@dataclass(frozen=True, slots=True)
class Ramp:
    """A motorway_link road of the document; ``s_m`` where it leaves / joins the main road."""

    road: Road
    kind: Literal["exit", "entry"]
    s_m: float


@dataclass(frozen=True, slots=True)
class OsmTruth:
    """The OSM map generated for the road (see :mod:`lidar2xodr.simulation.osm_map`).

    ``nodes``: id -> (lat_deg, lon_deg, tags); ``edge_s_m``: (E + 1,) s of the main-way nodes
    in driving order; ``edge_ids``: (E,) OsmEdge ids of the main carriageway in driving order.
    """

    nodes: dict[int, tuple[float, float, dict[str, str]]]
    ways: tuple[OsmWay, ...]
    edge_s_m: FloatArray
    edge_ids: tuple[str, ...]


# =========================================================================== the road
class SimRoad:
    """The simulated carriageway: exact OpenDRIVE truth plus fast samplers for the sensors.

    Samplers use a dense table of the reference line (0.1 m; linear interpolation errs by
    < 2 um at R = 700 m); profiles and lane widths are evaluated exactly.
    """

    def __init__(
        self,
        *,
        spec: RoadSpec,
        profile: Profile,
        frame: LocalFrame,
        plan_view: tuple[PlanGeometry, ...],
        elevation: tuple[Cubic, ...],
        superelevation: tuple[Cubic, ...],
        intervals: tuple[Interval, ...],
        stripes: tuple[StripeTruth, ...],
        embankment: FloatArray,
        ramps: tuple[Ramp, ...],
    ) -> None:
        self.spec = spec
        self.profile = profile
        self.frame = frame
        self.length_m = float(spec.length_m)
        self.plan_view = plan_view
        self.elevation = elevation
        self.superelevation = superelevation
        self.intervals = intervals
        self.stripes = stripes
        self.ramps = ramps
        self._embankment = embankment  # (M, 2) s, height of the terrain below the road edge
        self.lane_offset_m = intervals[0].lanes[0].width[0] / 2  # laneOffset: t of border 0
        self._starts = np.array([iv.s0_m for iv in intervals])
        n_steps = max(round(self.length_m / _DENSE_STEP_M), 1)
        self._step_m = self.length_m / n_steps  # uniform grid: O(1) interpolation
        self.dense_s_m = np.linspace(0.0, self.length_m, n_steps + 1)
        x, y, hdg = sample_plan_view(plan_view, self.dense_s_m)
        self._x, self._y, self._hdg = x, y, np.unwrap(hdg)
        self._tree = cKDTree(np.column_stack([x, y])[::_TREE_STRIDE])
        self._curv = self.curvature(self.dense_s_m)
        self.max_borders = max(len(iv.lanes) for iv in intervals) + 1
        from lidar2xodr.simulation.truth_map import build_document  # it imports main_road_ranges

        self.odr = build_document(self)
        self.osm: OsmTruth | None = None

    # ------------------------------------------------------------------ reference line
    def reference(self, s_m: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """x, y, z (m, map) and heading (rad) of the reference line at s."""
        s = np.asarray(s_m, dtype=np.float64)
        index, w = self._bracket(s)
        x, y, hdg = (self._lerp(table, index, w) for table in (self._x, self._y, self._hdg))
        return x, y, eval_cubics(self.elevation, s), hdg

    def _bracket(self, s: FloatArray) -> tuple[IntArray, FloatArray]:
        """Dense-grid interval of each s and the weight within it (clamped at the ends)."""
        u = np.clip(s / self._step_m, 0.0, self.dense_s_m.size - 1)
        index = np.minimum(u.astype(np.int64), self.dense_s_m.size - 2)
        return index, u - index

    @staticmethod
    def _lerp(table: FloatArray, index: IntArray, w: FloatArray) -> FloatArray:
        return np.asarray(table[index] + w * (table[index + 1] - table[index]))

    def curvature(self, s_m: FloatArray) -> FloatArray:
        """Curvature (1/m, positive to the left) of the reference line at s."""
        s = np.asarray(s_m, dtype=np.float64)
        starts = np.array([g.s_m for g in self.plan_view])
        index = np.clip(np.searchsorted(starts, s, side="right") - 1, 0, len(starts) - 1)
        out = np.zeros_like(s)
        for k in np.unique(index):
            g, mask = self.plan_view[k], index == k
            if isinstance(g, Arc):
                out[mask] = g.curvature_per_m
            elif isinstance(g, Spiral):
                u = (s[mask] - g.s_m) / g.length_m
                out[mask] = g.curv_start_per_m + u * (g.curv_end_per_m - g.curv_start_per_m)
        return out

    # ------------------------------------------------------------------ lanes
    def _interval_index(self, s: FloatArray) -> IntArray:
        index = np.searchsorted(self._starts, s, side="right") - 1
        return np.clip(index, 0, len(self.intervals) - 1).astype(np.int64)

    def interval_at(self, s_m: float) -> Interval:
        """The lane interval (lane section) at s."""
        return self.intervals[int(self._interval_index(np.array([s_m]))[0])]

    def border_t(self, s_m: FloatArray) -> FloatArray:
        """(N, B) t of every lane border at s (index as StripeTruth.border_index; NaN where a
        border does not exist at s)."""
        s = np.asarray(s_m, dtype=np.float64).ravel()
        out = np.full((s.size, self.max_borders), np.nan)
        index = self._interval_index(s)
        for k in np.unique(index):
            iv, mask = self.intervals[k], index == k
            ds = s[mask] - iv.s0_m
            t = np.full(ds.shape, self.lane_offset_m)
            out[mask, 0] = t
            for j, lane in enumerate(iv.lanes, start=1):
                a, b, c, d = lane.width
                t = t - (a + ds * (b + ds * (c + ds * d)))
                out[mask, j] = t
        return out

    def lane_kinds(self, s_m: float) -> tuple[LaneKind, ...]:
        """Kinds of the lanes at s, from the left (driving, shoulder, exit, entry)."""
        return tuple(lane.kind for lane in self.interval_at(s_m).lanes)

    def lane_count(self, s_m: FloatArray) -> IntArray:
        """Driving lanes at s (without shoulder, exit/entry lanes and a lane in its taper)."""
        s = np.asarray(s_m, dtype=np.float64)
        counts = np.array([iv.driving for iv in self.intervals], dtype=np.int64)
        return counts[self._interval_index(s.ravel())].reshape(s.shape)

    def lane_centre_t(self, s_m: FloatArray, lane: int) -> FloatArray:
        """Centre t of lane ``lane`` (1 = leftmost; 0 for lane 1); NaN where it is absent."""
        borders = self.border_t(s_m)
        if not 1 <= lane < self.max_borders:
            return np.full(borders.shape[0], np.nan)
        return np.asarray((borders[:, lane - 1] + borders[:, lane]) / 2)

    def paved_edges_t(self, s_m: FloatArray) -> tuple[FloatArray, FloatArray]:
        """t of the left and right edge of the paved surface (incl. strip and shoulder)."""
        borders = self.border_t(s_m)
        return borders[:, 0] + _LEFT_STRIP_M, np.nanmin(borders, axis=1)

    # ------------------------------------------------------------------ surface
    def _cross_section(self, s: FloatArray, t: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Horizontal offset (m, left of the reference line) and height above the reference
        point of the ground at (s, t): rolled paved surface, verge, embankment, terrain."""
        phi = eval_cubics(self.superelevation, s)
        left, right = self.paved_edges_t(s)
        t_in = np.clip(t, right, left)
        horizontal = t_in * np.cos(phi) + (t - t_in)
        dz = t_in * np.sin(phi)
        beyond = np.abs(t - t_in)
        terrain = np.interp(s, self._embankment[:, 0], self._embankment[:, 1])
        verge = np.minimum(beyond, _VERGE_M)
        drop = -verge * _VERGE_SLOPE
        slope_d = np.maximum(beyond - _VERGE_M, 0.0)
        down = terrain + _VERGE_M * _VERGE_SLOPE  # fall (m) from the verge foot to the terrain
        fall = np.minimum(slope_d * _EMBANKMENT_SLOPE, np.abs(down)) * np.sign(down)
        return horizontal, dz + drop - fall

    def from_st(self, s_m: FloatArray, t_m: FloatArray) -> FloatArray:
        """(N, 3) surface point at road coordinates (s, t)."""
        s = np.asarray(s_m, dtype=np.float64).ravel()
        t = np.broadcast_to(np.asarray(t_m, dtype=np.float64), np.shape(s_m)).ravel()
        x, y, z, hdg = self.reference(s)
        horizontal, dz = self._cross_section(s, t)
        return np.column_stack([x - np.sin(hdg) * horizontal, y + np.cos(hdg) * horizontal, z + dz])

    def surface_z(self, s_m: FloatArray, t_m: FloatArray) -> FloatArray:
        """Height (m) of the ground at (s, t), verge and embankment included."""
        return self.from_st(s_m, t_m)[:, 2]

    def surface_normal(self, s_m: FloatArray, t_m: FloatArray) -> FloatArray:
        """(N, 3) upward unit normal of the ground at (s, t) (central differences)."""
        s = np.asarray(s_m, dtype=np.float64).ravel()
        t = np.broadcast_to(np.asarray(t_m, dtype=np.float64), np.shape(s_m)).ravel()
        h = 0.05
        ds = self.from_st(s + h, t) - self.from_st(s - h, t)
        dt = self.from_st(s, t + h) - self.from_st(s, t - h)
        n = np.cross(ds, dt)
        return np.asarray(n / np.linalg.norm(n, axis=1, keepdims=True))

    def to_st(self, x_m: FloatArray, y_m: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Projection of map x, y onto the reference line: (s, t) with from_st's horizontal
        position equal to (x, y) (t in the rolled surface on the paved part)."""
        x = np.asarray(x_m, dtype=np.float64).ravel()
        y = np.asarray(y_m, dtype=np.float64).ravel()
        _, nearest = self._tree.query(np.column_stack([x, y]))
        s = self.dense_s_m[nearest * _TREE_STRIDE]
        curv = np.interp(s, self.dense_s_m, self._curv)
        off = np.zeros_like(x)
        for _ in range(_PROJECT_STEPS):  # Newton on the interpolated line from_st uses
            index, w = self._bracket(s)
            rx, ry, hdg = (self._lerp(tab, index, w) for tab in (self._x, self._y, self._hdg))
            dx, dy = x - rx, y - ry
            cos, sin = np.cos(hdg), np.sin(hdg)
            along = dx * cos + dy * sin
            off = -dx * sin + dy * cos
            s = np.clip(s + along / np.maximum(1.0 - curv * off, 0.1), 0.0, self.length_m)
        return s, self._horizontal_to_t(s, off)

    def _horizontal_to_t(self, s: FloatArray, horizontal: FloatArray) -> FloatArray:
        phi = eval_cubics(self.superelevation, s)
        left, right = self.paved_edges_t(s)
        lo, hi = right * np.cos(phi), left * np.cos(phi)
        inside = horizontal / np.cos(phi)
        return np.where(
            horizontal > hi,
            left + horizontal - hi,
            np.where(horizontal < lo, right + horizontal - lo, inside),
        )

    # ------------------------------------------------------------------ appearance
    def ground_reflectivity(
        self, s_m: FloatArray, t_m: FloatArray, rng: np.random.Generator
    ) -> FloatArray:
        """Livox reflectivity (0-255) of the ground: asphalt 5-15, markings 35-90 (worn
        15-30), verge/grass 10-40."""
        s = np.asarray(s_m, dtype=np.float64).ravel()
        t = np.broadcast_to(np.asarray(t_m, dtype=np.float64), np.shape(s_m)).ravel()
        left, right = self.paved_edges_t(s)
        paved = (t <= left) & (t >= right)
        out = np.where(paved, rng.uniform(5.0, 15.0, s.size), rng.uniform(10.0, 40.0, s.size))
        borders = self.border_t(s)
        for stripe in self.stripes:
            if stripe.dashes_s_m.size == 0:
                continue
            k = np.searchsorted(stripe.dashes_s_m[:, 0], s, side="right") - 1
            valid = k >= 0
            kk = np.clip(k, 0, None)
            in_dash = valid & (s <= stripe.dashes_s_m[kk, 1])
            tb = borders[:, stripe.border_index]
            on = in_dash & (np.abs(t - tb) <= stripe.width_m / 2)
            if on.any():
                base = stripe.reflectivity[kk[on]]
                out[on] = np.clip(base + rng.normal(0.0, 4.0, int(on.sum())), 1.0, 150.0)
        return np.asarray(out)

    def guardrails(self) -> tuple[GuardrailTruth, ...]:
        """Left guardrail (median) along the whole road; right guardrails per stretch beyond
        the outermost paved edge, interrupted around exits and entries."""
        rails = [
            GuardrailTruth(
                self.lane_offset_m + _LEFT_STRIP_M + 1.5, _GUARDRAIL_HEIGHT_M, 0.0, self.length_m
            )
        ]
        junctions = [r.s_m for r in self.ramps]
        for iv in self.intervals:
            if any(lane.kind in ("exit", "entry") for lane in iv.lanes):
                continue
            s0 = iv.s0_m + (
                _RAIL_RAMP_GAP_M if any(abs(iv.s0_m - s) < 1.0 for s in junctions) else 0.0
            )
            s1 = iv.s1_m - (
                _RAIL_RAMP_GAP_M if any(abs(iv.s1_m - s) < 1.0 for s in junctions) else 0.0
            )
            if s1 - s0 < 20.0:
                continue
            grid = np.linspace(iv.s0_m + 0.01, iv.s1_m - 0.01, 64)
            t = float(np.nanmin(self.border_t(grid))) - _GUARDRAIL_GAP_M
            rails.append(GuardrailTruth(t, _GUARDRAIL_HEIGHT_M, s0, s1))
        return tuple(rails)

    def edge_at(self, s_m: FloatArray) -> list[str]:
        """True OSM edge id ("<way>:<index>:f") of the main carriageway at each s."""
        if self.osm is None:
            raise InputError("edge_at: the road has no OSM map yet (attach_osm not called)")
        s = np.asarray(s_m, dtype=np.float64).ravel()
        k = np.searchsorted(self.osm.edge_s_m, s, side="right") - 1
        k = np.clip(k, 0, len(self.osm.edge_ids) - 1)
        return [self.osm.edge_ids[i] for i in k]

    def attach_osm(self, osm: OsmTruth) -> None:
        """Set the OSM map generated for this road (osm_map.generate_osm)."""
        self.osm = osm


# =========================================================================== building
def build_road(spec: RoadSpec) -> SimRoad:
    """The carriageway of ``spec`` (deterministic in ``spec.seed``), with its OSM map."""
    from lidar2xodr.simulation.osm_map import generate_osm  # both import the types above
    from lidar2xodr.simulation.road_ramps import generate_ramps

    _validate(spec)
    profile = load_profile(spec.profile)
    rng = np.random.default_rng([spec.seed, 0x5EED])
    heading = (
        math.radians(spec.heading_deg)
        if spec.heading_deg is not None
        else float(rng.uniform(-math.pi, math.pi))
    )
    start = (-spec.length_m / 2 * math.cos(heading), -spec.length_m / 2 * math.sin(heading))
    plan_view = generate_plan_view(spec, rng, start, heading)
    elevation = generate_elevation(spec, rng)
    superelevation = generate_superelevation(spec, plan_view)
    intervals = generate_intervals(spec, profile)
    stripes = generate_stripes(spec, profile, intervals, rng)
    embankment = generate_embankment(spec, rng)
    frame = LocalFrame(spec.lat0_deg, spec.lon0_deg)

    def with_ramps(ramps: tuple[Ramp, ...]) -> SimRoad:
        return SimRoad(
            spec=spec,
            profile=profile,
            frame=frame,
            plan_view=plan_view,
            elevation=elevation,
            superelevation=superelevation,
            intervals=intervals,
            stripes=stripes,
            embankment=embankment,
            ramps=ramps,
        )

    # the ramps are placed on the road without them, then the road is made with them
    road = with_ramps(generate_ramps(with_ramps(()), spec, profile))
    road.attach_osm(generate_osm(road, np.random.default_rng([spec.seed, 0x05A])))
    return road


def _validate(spec: RoadSpec) -> None:
    problems = []
    if spec.length_m < 300.0:
        problems.append(f"length_m={spec.length_m} (< 300 m)")
    if not 2 <= spec.lanes <= 4:
        problems.append(f"lanes={spec.lanes} (2-4)")
    if spec.lane_drop_at is not None and spec.lanes < 3:
        problems.append("lane_drop_at needs lanes >= 3")
    for name in ("lane_drop_at", "lane_add_at", "exit_at", "entry_at"):
        value = getattr(spec, name)
        if value is not None and not 0.1 <= value <= 0.9:
            problems.append(f"{name}={value} (0.1-0.9)")
    if problems:
        raise InputError("road spec: " + "; ".join(problems))


def main_road_ranges(road: SimRoad) -> list[tuple[str, float, float]]:
    """(road id, s0, s1) of the main carriageway's roads: split at each ramp junction."""
    cuts = sorted({0.0, road.length_m, *(r.s_m for r in road.ramps)})
    return [(str(k + 1), a, b) for k, (a, b) in enumerate(itertools.pairwise(cuts))]


def with_length(spec: RoadSpec, length_m: float) -> RoadSpec:
    """``spec`` for another length (events stay at their fractions)."""
    return replace(spec, length_m=float(length_m))


__all__ = [
    "GuardrailTruth",
    "OsmTruth",
    "Ramp",
    "RoadSpec",
    "SimRoad",
    "build_road",
    "main_road_ranges",
    "with_length",
]
