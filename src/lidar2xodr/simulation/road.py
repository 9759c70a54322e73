"""Ground-truth motorway carriageway of a simulated drive (issue 3, METHOD.md III-G, III-H).

One one-way carriageway, described once as exact OpenDRIVE (lines, clothoids and arcs,
cubic elevation, superelevation and lane widths) in the convention our export uses: the
reference line is the middle of the leftmost lane (paper III-G), right lanes have negative ids,
``laneOffset`` = +half the leftmost lane width. Everything the sensors see (surface, markings,
guardrails, reflectivity) is derived from that document with :mod:`lidar2xodr.geometry`, so
the truth and the OpenDRIVE file cannot disagree.

Road coordinates: s along the reference line of the whole carriageway (m, the concatenation
of the main roads of the document), t lateral, positive to the left (m, measured in the rolled
surface as OpenDRIVE does). Map frame: ``frame`` (local tmerc), x east, y north, z ellipsoidal.
"""

from __future__ import annotations

import itertools
import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Literal

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from lidar2xodr.config import Profile, load_profile
from lidar2xodr.errors import InputError
from lidar2xodr.geo import LocalFrame
from lidar2xodr.geometry import eval_cubics, sample_plan_view
from lidar2xodr.model import FloatArray, IntArray, OsmWay
from lidar2xodr.model.opendrive import (
    Arc,
    Connection,
    Cubic,
    Header,
    Junction,
    Lane,
    LaneLink,
    LaneSection,
    Line,
    OpenDrive,
    PlanGeometry,
    Road,
    RoadLink,
    RoadMark,
    Spiral,
)

log = logging.getLogger(__name__)

LaneKind = Literal["driving", "shoulder", "exit", "entry"]
MarkKind = Literal["solid", "broken", "none"]
_Style = tuple[MarkKind, float, float, float]  # mark, width, dash, gap

_DENSE_STEP_M = 0.1
_LEFT_STRIP_M = 0.75  # paved strip left of the left edge line (median side)
_VERGE_M = 1.5  # verge (banquette) beyond the paved edge, falling at _VERGE_SLOPE
_VERGE_SLOPE = 0.06
_EMBANKMENT_SLOPE = 1 / 1.5
_GUARDRAIL_GAP_M = 1.0  # guardrail beyond the paved edge
_GUARDRAIL_HEIGHT_M = 0.75
_RAIL_RAMP_GAP_M = 100.0  # no right guardrail this far beyond a ramp junction
_SOLID = "solid"
_CURVE_TRIES = 10
_PROJECT_STEPS = 3
_TREE_STRIDE = 20  # KD-tree on every 2 m of the dense reference line


# =========================================================================== specification
@dataclass(frozen=True, slots=True)
class RoadSpec:
    """Every parameter of a simulated carriageway; positions of events as fractions of length.

    Radii, clothoid parameters, grades and cross slopes follow the German RAA values the issue
    names (R >= 900 m on motorways, A ~ R/2..R, grade <= 4 %, crossfall 2.5 %, superelevation
    <= 6 %). ``lane_width_m`` / ``right_lane_width_m`` / ``shoulder_width_m`` default to the
    profile's; ``shoulder_width_m = 0`` means no hard shoulder.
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
class StripeTruth:
    """One painted line along a lane border (paper III-D to III-F).

    ``border_index``: 0 = left edge of lane 1, k = right border of lane k (from the left).
    ``dashes_s_m``: (K, 2) [s_from, s_to] of each painted dash (solid: one interval); missing
    dashes are not listed; ``worn_mask``: (K,) True = worn (reflectivity 15-30).
    ``reflectivity``: (K,) base Livox reflectivity of each dash.
    """

    border_index: int
    kind: Literal["solid", "dashed"]
    width_m: float
    s_start_m: float
    s_end_m: float
    dashes_s_m: FloatArray
    worn_mask: NDArray[np.bool_]
    reflectivity: FloatArray


@dataclass(frozen=True, slots=True)
class GuardrailTruth:
    """A steel guardrail at constant lateral ``t_m`` for ``s_start_m`` <= s <= ``s_end_m``."""

    t_m: float
    height_m: float
    s_start_m: float
    s_end_m: float


@dataclass(frozen=True, slots=True)
class LaneDef:
    """One lane of a lane section: ``width`` a cubic in ds from the section start;
    ``mark`` the line on its right (outer) border; ``key`` links it across sections."""

    key: str
    kind: LaneKind
    width: tuple[float, float, float, float]
    mark: MarkKind
    mark_width_m: float = 0.0
    dash_m: float = 0.0
    gap_m: float = 0.0


@dataclass(frozen=True, slots=True)
class Interval:
    """A stretch [s0_m, s1_m) of constant lane structure (one OpenDRIVE lane section)."""

    s0_m: float
    s1_m: float
    lanes: tuple[LaneDef, ...]

    @property
    def driving(self) -> int:
        return sum(1 for lane in self.lanes if lane.kind == "driving" and lane.key != "taper")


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
        self._lane1_half_m = intervals[0].lanes[0].width[0] / 2
        self._starts = np.array([iv.s0_m for iv in intervals])
        n_steps = max(round(self.length_m / _DENSE_STEP_M), 1)
        self._step_m = self.length_m / n_steps  # uniform grid: O(1) interpolation
        self.dense_s_m = np.linspace(0.0, self.length_m, n_steps + 1)
        x, y, hdg = sample_plan_view(plan_view, self.dense_s_m)
        self._x, self._y, self._hdg = x, y, np.unwrap(hdg)
        self._tree = cKDTree(np.column_stack([x, y])[::_TREE_STRIDE])
        self._curv = self.curvature(self.dense_s_m)
        self.max_borders = max(len(iv.lanes) for iv in intervals) + 1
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

    def border_t(self, s_m: FloatArray) -> FloatArray:
        """(N, B) t of every lane border at s (index as StripeTruth.border_index; NaN where a
        border does not exist at s)."""
        s = np.asarray(s_m, dtype=np.float64).ravel()
        out = np.full((s.size, self.max_borders), np.nan)
        index = self._interval_index(s)
        for k in np.unique(index):
            iv, mask = self.intervals[k], index == k
            ds = s[mask] - iv.s0_m
            t = np.full(ds.shape, self._lane1_half_m)
            out[mask, 0] = t
            for j, lane in enumerate(iv.lanes, start=1):
                a, b, c, d = lane.width
                t = t - (a + ds * (b + ds * (c + ds * d)))
                out[mask, j] = t
        return out

    def lane_kinds(self, s_m: float) -> tuple[LaneKind, ...]:
        """Kinds of the lanes at s, from the left (driving, shoulder, exit, entry)."""
        return tuple(
            lane.kind
            for lane in self.intervals[int(self._interval_index(np.array([s_m]))[0])].lanes
        )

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
                self._lane1_half_m + _LEFT_STRIP_M + 1.5, _GUARDRAIL_HEIGHT_M, 0.0, self.length_m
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
    _validate(spec)
    profile = load_profile(spec.profile)
    rng = np.random.default_rng([spec.seed, 0x5EED])
    heading = (
        math.radians(spec.heading_deg)
        if spec.heading_deg is not None
        else float(rng.uniform(-math.pi, math.pi))
    )
    start = (-spec.length_m / 2 * math.cos(heading), -spec.length_m / 2 * math.sin(heading))
    plan_view = _plan_view(spec, rng, start, heading)
    elevation = _elevation(spec, rng)
    superelevation = _superelevation(spec, plan_view)
    intervals = _intervals(spec, profile)
    stripes = _stripes(spec, profile, intervals, rng)
    embankment = _embankment(spec, rng)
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
    road = with_ramps(_ramps(with_ramps(()), spec, profile))
    from lidar2xodr.simulation.osm_map import generate_osm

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


# --------------------------------------------------------------------------- plan view
def _plan_view(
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
def _elevation(spec: RoadSpec, rng: np.random.Generator) -> tuple[Cubic, ...]:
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


def _superelevation(spec: RoadSpec, plan_view: Sequence[PlanGeometry]) -> tuple[Cubic, ...]:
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


def _embankment(spec: RoadSpec, rng: np.random.Generator) -> FloatArray:
    """Terrain height below the verge foot along s (positive = fill), smooth."""
    s = np.linspace(0.0, spec.length_m, max(int(spec.length_m / 25.0), 2) + 1)
    lo, hi = spec.embankment_m
    h = np.zeros_like(s)
    for wavelength in (900.0, 400.0, 170.0):
        h += rng.uniform(0.3, 1.0) * np.sin(2 * np.pi * s / wavelength + rng.uniform(0, 2 * np.pi))
    h = lo + (hi - lo) * (h - h.min()) / max(float(np.ptp(h)), 1e-9)
    return np.column_stack([s, h])


# --------------------------------------------------------------------------- lanes
def _smooth(w0: float, w1: float, length: float) -> tuple[float, float, float, float]:
    """Cubic width from w0 to w1 over length with zero slope at both ends (taper)."""
    dw = w1 - w0
    return (w0, 0.0, 3 * dw / length**2, -2 * dw / length**3)


def _event_s(spec: RoadSpec) -> dict[str, float]:
    return {
        name: getattr(spec, f"{name}_at") * spec.length_m
        for name in ("lane_drop", "lane_add", "exit", "entry")
        if getattr(spec, f"{name}_at") is not None
    }


def _intervals(spec: RoadSpec, profile: Profile) -> tuple[Interval, ...]:
    """Lane sections: boundaries at every lane-count, taper and ramp-lane change."""
    rules, marks = profile.lanes, profile.markings
    w_lane = spec.lane_width_m or rules.lane_width_m
    w_right = spec.right_lane_width_m or rules.right_lane_width_m
    w_shoulder = rules.shoulder_width_m if spec.shoulder_width_m is None else spec.shoulder_width_m
    w_link = rules.link_lane_width_m
    ev = _event_s(spec)
    tl, rt, rp = spec.taper_length_m, spec.ramp_taper_m, spec.ramp_parallel_m
    cuts = {0.0, spec.length_m}
    if "lane_drop" in ev:
        cuts |= {ev["lane_drop"], ev["lane_drop"] + tl}
    if "lane_add" in ev:
        cuts |= {ev["lane_add"], ev["lane_add"] + tl}
    if "exit" in ev:
        cuts |= {ev["exit"] - rp - rt, ev["exit"] - rp, ev["exit"]}
    if "entry" in ev:
        cuts |= {ev["entry"], ev["entry"] + rp, ev["entry"] + rp + rt}
    bounds = sorted(c for c in cuts if 0.0 <= c <= spec.length_m)
    edge: _Style = ("solid", marks.edge_width_m, 0.0, 0.0)
    sep: _Style = ("broken", marks.separator_width_m, marks.dash_length_m, marks.gap_length_m)
    ramp_line: _Style = ("broken", spec.ramp_line_width_m, spec.ramp_dash_m, spec.ramp_gap_m)

    def width_of(k: int) -> float:
        return w_right if k >= spec.lanes else w_lane

    out: list[Interval] = []
    for s0, s1 in itertools.pairwise(bounds):
        mid, length = (s0 + s1) / 2, s1 - s0
        n = spec.lanes
        taper: tuple[float, float, float, float] | None = None
        if "lane_drop" in ev and mid > ev["lane_drop"]:
            if mid < ev["lane_drop"] + tl:
                taper = _smooth(width_of(n), 0.0, length)
            n -= 1
        if "lane_add" in ev and mid > ev["lane_add"]:
            if mid < ev["lane_add"] + tl:
                taper = _smooth(0.0, width_of(n + 1), length)
            else:
                n += 1
        special: LaneDef | None = None
        if "exit" in ev and ev["exit"] - rp - rt < mid < ev["exit"]:
            w = _smooth(0.0, w_link, length) if mid < ev["exit"] - rp else (w_link, 0.0, 0.0, 0.0)
            special = LaneDef("exit", "exit", w, *edge)
        if "entry" in ev and ev["entry"] < mid < ev["entry"] + rp + rt:
            w = (w_link, 0.0, 0.0, 0.0) if mid < ev["entry"] + rp else _smooth(w_link, 0.0, length)
            special = LaneDef("entry", "entry", w, *edge)
        lanes: list[LaneDef] = []
        for k in range(1, n + 1):
            last = k == n and taper is None
            style = (edge if special is None else ramp_line) if last else sep
            lanes.append(LaneDef(f"d{k}", "driving", (width_of(k), 0.0, 0.0, 0.0), *style))
        if taper is not None:
            style = edge if special is None else ramp_line
            lanes.append(LaneDef("taper", "driving", taper, *style))
        if special is not None:
            lanes.append(special)
        elif w_shoulder > 0:
            lanes.append(LaneDef("shoulder", "shoulder", (w_shoulder, 0.0, 0.0, 0.0), "none"))
        out.append(Interval(s0, s1, tuple(lanes)))
    return tuple(out)


# --------------------------------------------------------------------------- markings
def _stripes(
    spec: RoadSpec, profile: Profile, intervals: Sequence[Interval], rng: np.random.Generator
) -> tuple[StripeTruth, ...]:
    """Painted lines per border, merged across sections with the same style; dashes with a
    random phase, a share missing and a share worn."""
    runs: list[
        tuple[int, str, float, float, float, float, float]
    ] = []  # border, kind, w, dash, gap, s0, s1
    for iv in intervals:
        styles = [(0, _SOLID, profile.markings.edge_width_m, 0.0, 0.0)]
        styles += [
            (j, lane.mark, lane.mark_width_m, lane.dash_m, lane.gap_m)
            for j, lane in enumerate(iv.lanes, start=1)
            if lane.mark != "none"
        ]
        for border, kind, width, dash, gap in styles:
            prev = next((r for r in reversed(runs) if r[0] == border and r[6] == iv.s0_m), None)
            if prev is not None and prev[1:5] == (kind, width, dash, gap):
                runs[runs.index(prev)] = (*prev[:6], iv.s1_m)
            else:
                runs.append((border, kind, width, dash, gap, iv.s0_m, iv.s1_m))
    stripes = []
    for border, kind, width, dash, gap, s0, s1 in sorted(runs, key=lambda r: (r[5], r[0])):
        if kind == _SOLID:
            dashes = np.array([[s0, s1]])
        else:
            period = dash + gap
            first = s0 + float(rng.uniform(0.0, period)) - period
            starts = first + period * np.arange(int((s1 - first) / period) + 2)
            dashes = np.column_stack([np.maximum(starts, s0), np.minimum(starts + dash, s1)])
            dashes = dashes[dashes[:, 1] - dashes[:, 0] >= 0.5]
        if kind != _SOLID and dashes.size:
            keep = rng.random(len(dashes)) >= spec.missing_fraction
            dashes = dashes[keep]
        worn = (
            (rng.random(len(dashes)) < spec.worn_fraction)
            if kind != _SOLID
            else np.zeros(len(dashes), bool)
        )
        refl = np.where(
            worn, rng.uniform(15.0, 30.0, len(dashes)), rng.uniform(35.0, 90.0, len(dashes))
        )
        stripes.append(
            StripeTruth(
                border,
                "solid" if kind == _SOLID else "dashed",
                width,
                s0,
                s1,
                dashes.reshape(-1, 2),
                worn.astype(np.bool_),
                refl,
            )
        )
    return tuple(stripes)


# --------------------------------------------------------------------------- ramps
def _ramps(road: SimRoad, spec: RoadSpec, profile: Profile) -> tuple[Ramp, ...]:
    ev = _event_s(spec)
    kinds: tuple[Literal["exit", "entry"], ...] = ("exit", "entry")
    return tuple(_ramp(road, kind, ev[kind], profile) for kind in kinds if kind in ev)


def _ramp(road: SimRoad, kind: Literal["exit", "entry"], s_j: float, profile: Profile) -> Ramp:
    """A one-lane motorway_link: spiral + arc turning right away from the main road (exit), or
    arc + spiral turning into it (entry); its reference line is its lane's middle."""
    spec = road.spec
    s_probe = s_j - 1.0 if kind == "exit" else s_j + 1.0
    lanes = road.intervals[int(road._interval_index(np.array([s_probe]))[0])].lanes
    j = next(i for i, lane in enumerate(lanes, start=1) if lane.kind == kind)
    t_c = float(road.lane_centre_t(np.array([s_j]), j)[0])
    x0, y0, z0 = road.from_st(np.array([s_j]), np.array([t_c]))[0]
    hdg0 = float(road.reference(np.array([s_j]))[3][0])
    grade = float(eval_cubics(road.elevation, np.array([s_j]), derivative=1)[0])
    phi = float(eval_cubics(road.superelevation, np.array([s_j]))[0])
    length, l1 = spec.ramp_length_m, spec.ramp_length_m / 2
    k = 1.0 / spec.ramp_radius_m
    w = profile.lanes.link_lane_width_m
    if kind == "exit":
        sp = Spiral(0.0, x0, y0, hdg0, l1, 0.0, -k)
        ex, ey, eh = sample_plan_view((sp,), np.array([l1]))
        plan: tuple[PlanGeometry, ...] = (
            sp,
            Arc(l1, float(ex[0]), float(ey[0]), float(eh[0]), length - l1, -k),
        )
        elevation = (Cubic(0.0, z0, grade, -0.01 / length),)
        road_id, link = "101", "predecessor"
    else:
        back: tuple[PlanGeometry, ...] = (Spiral(0.0, x0, y0, hdg0 + math.pi, l1, 0.0, k),)
        bx, by, bh = sample_plan_view(back, np.array([l1]))
        back = (*back, Arc(l1, float(bx[0]), float(by[0]), float(bh[0]), length - l1, k))
        ex, ey, eh = sample_plan_view(back, np.array([length]))
        plan = (
            Arc(0.0, float(ex[0]), float(ey[0]), float(eh[0]) - math.pi, length - l1, -k),
            Spiral(length - l1, float(bx[0]), float(by[0]), float(bh[0]) - math.pi, l1, -k, 0.0),
        )
        c = -0.01 / length
        elevation = (Cubic(0.0, z0 - grade * length + c * length**2, grade - 2 * c * length, c),)
        road_id, link = "102", "successor"
    marks = profile.markings
    section = LaneSection(
        0.0,
        Lane(0, "none", road_marks=(RoadMark(0.0, "solid", marks.edge_width_m),)),
        right=(
            Lane(-1, "driving", (Cubic(0.0, w),), (RoadMark(0.0, "solid", marks.edge_width_m),)),
        ),
    )
    junction = RoadLink("junction", "1000" if kind == "exit" else "1001")
    ramp = Road(
        id=road_id,
        name=f"{spec.ref} {'exit' if kind == 'exit' else 'entry'} {spec.exit_name}",
        length_m=length,
        plan_view=plan,
        lane_sections=(section,),
        elevation=elevation,
        superelevation=(Cubic(0.0, phi),),
        lane_offset=(Cubic(0.0, w / 2),),
        road_type="motorway",
        speed_kmh=80.0,
        **{link: junction},  # type: ignore[arg-type]
    )
    return Ramp(ramp, kind, s_j)


# =========================================================================== document
def _shift(records: Sequence[Cubic], a: float, b: float) -> tuple[Cubic, ...]:
    """Records of [a, b) re-based to local s = s - a (Taylor shift of the first one)."""
    starts = [r.s_m for r in records]
    first = max((i for i, s in enumerate(starts) if s <= a + 1e-9), default=0)
    out = []
    for i in range(first, len(records)):
        r = records[i]
        if r.s_m >= b - 1e-9 and i != first:
            break
        d0 = max(a - r.s_m, 0.0)
        out.append(
            Cubic(
                max(r.s_m - a, 0.0),
                r.a + d0 * (r.b + d0 * (r.c + d0 * r.d)),
                r.b + 2 * r.c * d0 + 3 * r.d * d0 * d0,
                r.c + 3 * r.d * d0,
                r.d,
            )
        )
    return tuple(out)


def _dedupe(records: tuple[Cubic, ...]) -> tuple[Cubic, ...]:
    """Drop a record that continues the previous polynomial unchanged (the ASAM checker warns
    about redundant declarations)."""
    out: list[Cubic] = []
    for r in records:
        if out:
            p = out[-1]
            ds = r.s_m - p.s_m
            cont = _shift((p,), ds, ds + 1.0)[0]
            same = (cont.a, cont.b, cont.c, cont.d)
            if np.allclose(same, (r.a, r.b, r.c, r.d), rtol=0.0, atol=1e-12):
                continue
        out.append(r)
    return tuple(out)


def _cut_plan_view(
    plan_view: Sequence[PlanGeometry], a: float, b: float
) -> tuple[PlanGeometry, ...]:
    out: list[PlanGeometry] = []
    for g in plan_view:
        g0, g1 = max(g.s_m, a), min(g.s_m + g.length_m, b)
        if g1 - g0 <= 1e-9:
            continue
        x, y, h = sample_plan_view((g,), np.array([g0]))
        pose = (g0 - a, float(x[0]), float(y[0]), float(h[0]), g1 - g0)
        if g0 == g.s_m:
            pose = (g0 - a, g.x_m, g.y_m, g.hdg_rad, g1 - g0)
        if isinstance(g, Spiral):
            rate = (g.curv_end_per_m - g.curv_start_per_m) / g.length_m
            k0 = g.curv_start_per_m + rate * (g0 - g.s_m)
            k1 = g.curv_start_per_m + rate * (g1 - g.s_m)
            k1 = g.curv_end_per_m if g1 == g.s_m + g.length_m else k1
            out.append(Spiral(*pose, k0, k1))
        elif isinstance(g, Arc):
            out.append(Arc(*pose, g.curvature_per_m))
        else:
            out.append(Line(*pose))
    return tuple(out)


def _road_mark(kind: MarkKind, width: float) -> tuple[RoadMark, ...]:
    if kind == "none":
        return (RoadMark(0.0, "none", 0.0),)
    return (RoadMark(0.0, kind, width),)


def _lane_sections(road: SimRoad, a: float, b: float) -> tuple[LaneSection, ...]:
    ivs = [iv for iv in road.intervals if iv.s0_m >= a - 1e-9 and iv.s1_m <= b + 1e-9]
    edge = road.profile.markings.edge_width_m
    sections = []
    for n, iv in enumerate(ivs):
        prev = ivs[n - 1].lanes if n > 0 else ()
        nxt = ivs[n + 1].lanes if n + 1 < len(ivs) else ()
        lanes = []
        for j, lane in enumerate(iv.lanes, start=1):
            pred = next((-i for i, p in enumerate(prev, start=1) if p.key == lane.key), None)
            succ = next((-i for i, p in enumerate(nxt, start=1) if p.key == lane.key), None)
            lanes.append(
                Lane(
                    -j,
                    lane.kind,
                    (Cubic(0.0, *lane.width),),
                    _road_mark(lane.mark, lane.mark_width_m),
                    pred,
                    succ,
                )
            )
        centre = Lane(0, "none", road_marks=(RoadMark(0.0, "solid", edge),))
        sections.append(LaneSection(iv.s0_m - a, centre, right=tuple(lanes)))
    return tuple(sections)


def main_road_ranges(road: SimRoad) -> list[tuple[str, float, float]]:
    """(road id, s0, s1) of the main carriageway's roads: split at each ramp junction."""
    cuts = sorted({0.0, road.length_m, *(r.s_m for r in road.ramps)})
    return [(str(k + 1), a, b) for k, (a, b) in enumerate(itertools.pairwise(cuts))]


def build_document(road: SimRoad) -> OpenDrive:
    """The ground-truth OpenDRIVE 1.7 document: main roads split at the ramp junctions (direct
    junctions, paper III-H), ramps as motorway_link roads, header with geoReference and the
    true bounds."""
    spec = road.spec
    ranges = main_road_ranges(road)
    junction_at = {r.s_m: ("1000" if r.kind == "exit" else "1001") for r in road.ramps}
    roads: list[Road] = []
    for n, (rid, a, b) in enumerate(ranges):
        pred = RoadLink("junction", junction_at[a]) if n > 0 else None
        succ = RoadLink("junction", junction_at[b]) if n + 1 < len(ranges) else None
        roads.append(
            Road(
                id=rid,
                name=spec.ref,
                length_m=b - a,
                plan_view=_cut_plan_view(road.plan_view, a, b),
                lane_sections=_lane_sections(road, a, b),
                elevation=_dedupe(_shift(road.elevation, a, b)),
                superelevation=_dedupe(_shift(road.superelevation, a, b)),
                lane_offset=(Cubic(0.0, road._lane1_half_m),),
                predecessor=pred,
                successor=succ,
                road_type="motorway",
                speed_kmh=float(spec.maxspeed) if spec.maxspeed.isdigit() else None,
            )
        )
    junctions = []
    for ramp in road.ramps:
        k = next(i for i, (_, a, _) in enumerate(ranges) if abs(a - ramp.s_m) < 1e-9)
        before, after = ranges[k - 1][0], ranges[k][0]
        n_drive = road.intervals[int(road._interval_index(np.array([ramp.s_m + 1.0]))[0])].driving
        through = tuple(LaneLink(-i, -i) for i in range(1, n_drive + 1))
        lanes_before = road.intervals[
            int(road._interval_index(np.array([ramp.s_m - 1.0]))[0])
        ].lanes
        lanes_after = road.intervals[int(road._interval_index(np.array([ramp.s_m + 1.0]))[0])].lanes
        if ramp.kind == "exit":
            j = next(i for i, ln in enumerate(lanes_before, start=1) if ln.kind == "exit")
            conns = (
                Connection("0", before, "", "start", through, linked_road=after),
                Connection("1", before, "", "start", (LaneLink(-j, -1),), linked_road=ramp.road.id),
            )
        else:
            j = next(i for i, ln in enumerate(lanes_after, start=1) if ln.kind == "entry")
            conns = (
                Connection("0", before, "", "start", through, linked_road=after),
                Connection("1", ramp.road.id, "", "start", (LaneLink(-1, -j),), linked_road=after),
            )
        junctions.append(
            Junction(
                junction_at[ramp.s_m], conns, name=f"{ramp.kind} {spec.exit_name}", type="direct"
            )
        )
    roads += [r.road for r in road.ramps]
    return OpenDrive(_header(road, roads), tuple(roads), tuple(junctions))


def _header(road: SimRoad, roads: Sequence[Road]) -> Header:
    s = road.dense_s_m[::10]
    borders = road.border_t(s)
    xs, ys = [], []
    for col in range(borders.shape[1]):
        ok = ~np.isnan(borders[:, col])
        p = road.from_st(s[ok], borders[ok, col])
        xs.append(p[:, 0])
        ys.append(p[:, 1])
    for r in roads[len(roads) - len(road.ramps) :]:
        x, y, _ = sample_plan_view(r.plan_view, np.linspace(0.0, r.length_m, 50))
        xs.append(x)
        ys.append(y)
    x_all, y_all = np.concatenate(xs), np.concatenate(ys)
    return Header(
        name=f"lidar2xodr simulation {road.spec.ref} seed {road.spec.seed}",
        date="2024-01-01T00:00:00",
        north=round(float(y_all.max()), 3),
        south=round(float(y_all.min()), 3),
        east=round(float(x_all.max()), 3),
        west=round(float(x_all.min()), 3),
        geo_reference=road.frame.proj_string,
    )


def with_length(spec: RoadSpec, length_m: float) -> RoadSpec:
    """``spec`` for another length (events stay at their fractions)."""
    return replace(spec, length_m=float(length_m))


__all__ = [
    "GuardrailTruth",
    "Interval",
    "LaneDef",
    "OsmTruth",
    "Ramp",
    "RoadSpec",
    "SimRoad",
    "StripeTruth",
    "build_document",
    "build_road",
    "main_road_ranges",
    "with_length",
]
