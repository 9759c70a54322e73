"""The ground-truth OpenDRIVE 1.7 document of a simulated carriageway: the main road cut at
the ramp junctions into roads (plan view, re-based elevation and superelevation records, lane
sections with widths, marks and links), the ramps, the direct junctions between them, and the
header with geoReference and the true bounds.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

from lidar2xodr.geometry import sample_plan_view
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
from lidar2xodr.simulation.road import main_road_ranges

if TYPE_CHECKING:
    from lidar2xodr.simulation.road import SimRoad
    from lidar2xodr.simulation.road_lanes import MarkKind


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
                lane_offset=(Cubic(0.0, road.lane_offset_m),),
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
        n_drive = road.interval_at(ramp.s_m + 1.0).driving
        through = tuple(LaneLink(-i, -i) for i in range(1, n_drive + 1))
        lanes_before = road.interval_at(ramp.s_m - 1.0).lanes
        lanes_after = road.interval_at(ramp.s_m + 1.0).lanes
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
