"""Synthetic segment results from a known road: line + clothoid + arc, 3 lanes, a lane
drop, an exit (paper III-H test data). Everything in the map frame of ``FRAME``."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np

from lidar2xodr.geo import LocalFrame
from lidar2xodr.geometry import sample_geometry, sample_plan_view
from lidar2xodr.model import (
    FloatArray,
    OsmEdge,
    OsmNetwork,
    OsmWay,
    Pass,
    Segment,
    SegmentResult,
    Stripe,
    Transform,
)
from lidar2xodr.model.opendrive import Arc, Line, PlanGeometry, Spiral

FRAME = LocalFrame(48.1, 11.5)
LANE_W = 3.75
PHI = 0.015  # superelevation (rad), left side up
T0_NS = 1_700_000_000_000_000_000


def truth_plan_view() -> tuple[PlanGeometry, ...]:
    """Line 300 m, clothoid 150 m (0 -> 1/800), arc 300 m: 750 m."""
    line = Line(0.0, -300.0, -100.0, 0.2, 300.0)
    x, y, h = (float(v) for v in sample_geometry(line, np.array(300.0)))
    spiral = Spiral(300.0, x, y, h, 150.0, 0.0, 1 / 800)
    x, y, h = (float(v) for v in sample_geometry(spiral, np.array(150.0)))
    return (line, spiral, Arc(450.0, x, y, h, 300.0, 1 / 800))


def truth_z(s: FloatArray) -> FloatArray:
    return 500.0 + 0.02 * s - 1e-5 * s**2


def long_z(s: FloatArray) -> FloatArray:
    """Gently rolling profile of the long road (+-4 m over 2 km)."""
    return 500.0 + 4.0 * np.sin(2 * np.pi * s / 2000.0)


@dataclass(frozen=True)
class KnownRoad:
    """A known road: plan view and height profile."""

    plan_view: tuple[PlanGeometry, ...]
    z: Callable[[FloatArray], FloatArray]


def truth_xyz(s: FloatArray, t: float, road: KnownRoad | None = None) -> FloatArray:
    """Point at (s, t) with superelevation PHI (t in the rolled surface)."""
    road = road or KnownRoad(truth_plan_view(), truth_z)
    x, y, hdg = sample_plan_view(road.plan_view, s)
    h = t * np.cos(PHI)
    return np.stack([x - np.sin(hdg) * h, y + np.cos(hdg) * h, road.z(s) + t * np.sin(PHI)], 1)


def long_plan_view(length_m: float) -> tuple[PlanGeometry, ...]:
    """Repeated kilometre: line 250, clothoid 150 (0 -> k), arc 200, clothoid 150 (k -> 0),
    line 250, with k = +-1/1000 alternating per kilometre; cut at ``length_m``."""
    out: list[PlanGeometry] = []
    x, y, h, s = 0.0, 0.0, 0.0, 0.0
    km = 0
    while s < length_m:
        k = (1 if km % 2 == 0 else -1) / 1000.0
        for geom in (
            Line(s, x, y, h, 250.0),
            Spiral(s + 250.0, 0.0, 0.0, 0.0, 150.0, 0.0, k),
            Arc(s + 400.0, 0.0, 0.0, 0.0, 200.0, k),
            Spiral(s + 600.0, 0.0, 0.0, 0.0, 150.0, k, 0.0),
            Line(s + 750.0, 0.0, 0.0, 0.0, 250.0),
        ):
            placed = replace(geom, x_m=x, y_m=y, hdg_rad=h)
            out.append(placed)
            x, y, h = (float(v) for v in sample_geometry(placed, np.array(placed.length_m)))
        s += 1000.0
        km += 1
    return tuple(out)


# way, index, s0, s1, lanes
EDGES: tuple[tuple[int, int, float, float, int], ...] = (
    (10, 0, 0.0, 100.0, 3),
    (10, 1, 100.0, 200.0, 3),
    (10, 2, 200.0, 300.0, 3),
    (20, 0, 300.0, 400.0, 3),
    (20, 1, 400.0, 520.0, 3),
    (20, 2, 520.0, 640.0, 2),
    (20, 3, 640.0, 750.0, 2),
)
EXIT_NODE = 103  # node between way 10 and way 20


@dataclass
class Scenario:
    segments: list[Segment]
    results: list[SegmentResult]
    network: OsmNetwork
    truth_points: dict[str, FloatArray] = field(default_factory=dict)


def _node_id(k: int) -> int:
    return 100 + k


def build(
    *,
    noise_m: float = 0.003,
    drop: tuple[str, ...] = (),
    shift_m: dict[str, float] | None = None,
    seed: int = 7,
    ramp: str = "exit",
    link_driven: bool = False,
    edges: tuple[tuple[int, int, float, float, int], ...] = EDGES,
) -> Scenario:
    """Segments and results of the known road; ``drop``: segment ids without result;
    ``shift_m``: segment id -> lateral shift of its reference line (m, left positive).

    ``ramp``: link way 30 leaves ("exit") or joins ("entry") at node 103 (the edges carry the
    matching ``connects_exit`` / ``connects_entry`` flag). ``link_driven``: way 30 was driven
    too (one segment with a straight measured reference line of one lane). ``edges``: way,
    index, s range and lanes of each OSM edge (default :data:`EDGES`, a lane drop at 520 m)."""
    road = KnownRoad(truth_plan_view(), truth_z)
    nodes = _nodes(road, edges)
    exit_far = truth_xyz(np.array([300.0]), -40.0)[0]
    lat, lon = FRAME.to_latlon(exit_far[0] + 50, exit_far[1] - 80)
    nodes[999] = (float(lat), float(lon))
    link_nodes = (103, 999) if ramp == "exit" else (999, 103)
    ways = {
        10: OsmWay(10, (100, 101, 102, 103), {"highway": "motorway", "lanes": "3"}),
        20: OsmWay(20, (103, 104, 105, 106, 107), {"highway": "motorway", "lanes": "3"}),
        30: OsmWay(30, link_nodes, {"highway": "motorway_link", "lanes": "1"}),
    }
    sc = _assemble(
        road,
        edges,
        nodes,
        ways,
        rng=np.random.default_rng(seed),
        noise_m=noise_m,
        drop=drop,
        shift_m=shift_m or {},
        exit_edge=2 if ramp == "exit" else -1,
        entry_edge=3 if ramp == "entry" else -1,
    )
    if link_driven:
        _add_link_segment(sc, nodes, link_nodes)
    return sc


def _add_link_segment(
    sc: Scenario, nodes: dict[int, tuple[float, float]], link_nodes: tuple[int, int]
) -> None:
    """A measured segment on link way 30: a straight line between its two nodes."""
    (lat0, lon0), (lat1, lon1) = nodes[link_nodes[0]], nodes[link_nodes[1]]
    x, y = FRAME.to_xy([lat0, lat1], [lon0, lon1])
    length = float(np.hypot(x[1] - x[0], y[1] - y[0]))
    u = np.linspace(0.0, 1.0, int(length / 0.5) + 1)[:, None]
    z = float(truth_z(np.array([300.0]))[0])
    ref = np.hstack([(1 - u) * [x[0], y[0]] + u * [x[1], y[1]], np.full_like(u, z)])
    edge = OsmEdge(
        30, 0, True, *link_nodes, lat0, lon0, lat1, lon1, "motorway_link", 1, False, False, "DE"
    )
    t0 = T0_NS + int(800.0 * 3e7)
    seg = Segment(
        edge.id,
        edge,
        (Pass("drive.bag", t0, t0 + int(length * 3e7)),),
        length,
        Transform("map", "segment", ref[0], np.array([0.0, 0.0, 0.0, 1.0])),
        LANE_W + 2.0,
    )
    sc.segments.append(seg)
    sc.results.append(SegmentResult(seg.id, ref, {}, np.full(1, 3.5), (), {"points": 1}))


def build_long(
    length_m: float, *, way_length_m: float = 1000.0, segment_m: float = 100.0, seed: int = 7
) -> Scenario:
    """A long 3-lane motorway of repeated line / clothoid / arc kilometres (no ramps): one
    OSM way per ``way_length_m``, one segment per ``segment_m`` (benchmarks, scaling tests)."""
    road = KnownRoad(long_plan_view(length_m), long_z)
    count = round(length_m / segment_m)
    per_way = round(way_length_m / segment_m)
    edges = tuple(
        (10 + k // per_way, k % per_way, k * segment_m, (k + 1) * segment_m, 3)
        for k in range(count)
    )
    nodes = _nodes(road, edges)
    ways: dict[int, tuple[int, ...]] = {}
    for k, (way, *_rest) in enumerate(edges):
        ids = ways.get(way, (_node_id(k),))
        ways[way] = (*ids, _node_id(k + 1))
    osm_ways = {w: OsmWay(w, ids, {"highway": "motorway", "lanes": "3"}) for w, ids in ways.items()}
    return _assemble(
        road,
        edges,
        nodes,
        osm_ways,
        rng=np.random.default_rng(seed),
        noise_m=0.003,
        drop=(),
        shift_m={},
        exit_edge=-1,
        entry_edge=-1,
    )


def _nodes(
    road: KnownRoad, edges: tuple[tuple[int, int, float, float, int], ...]
) -> dict[int, tuple[float, float]]:
    """OSM nodes on the carriageway centre at every edge boundary."""
    boundary_s = np.array([e[2] for e in edges] + [edges[-1][3]])
    centre_t = [-(e[4] - 1) * LANE_W / 2 for e in edges]
    nodes = {}
    for k, s in enumerate(boundary_s):
        p = truth_xyz(np.array([s]), centre_t[min(k, len(edges) - 1)], road)[0]
        lat, lon = FRAME.to_latlon(p[0], p[1])
        nodes[_node_id(k)] = (float(lat), float(lon))
    return nodes


def _assemble(
    road: KnownRoad,
    edge_specs: tuple[tuple[int, int, float, float, int], ...],
    nodes: dict[int, tuple[float, float]],
    ways: dict[int, OsmWay],
    *,
    rng: np.random.Generator,
    noise_m: float,
    drop: tuple[str, ...],
    shift_m: dict[str, float],
    exit_edge: int,
    entry_edge: int = -1,
) -> Scenario:
    segments: list[Segment] = []
    results: list[SegmentResult] = []
    truth: dict[str, FloatArray] = {}
    edges = []
    for k, (way, index, s0, s1, lanes) in enumerate(edge_specs):
        a, b = nodes[_node_id(k)], nodes[_node_id(k + 1)]
        edge = OsmEdge(
            way,
            index,
            True,
            _node_id(k),
            _node_id(k + 1),
            a[0],
            a[1],
            b[0],
            b[1],
            "motorway",
            lanes,
            False,
            False,
            "DE",
            connects_entry=(k == entry_edge),
            connects_exit=(k == exit_edge),
        )
        edges.append(edge)
        origin_p = truth_xyz(np.array([s0]), 0.0, road)[0]
        seg = Segment(
            edge.id,
            edge,
            (Pass("drive.bag", T0_NS + int(s0 * 3e7), T0_NS + int(s1 * 3e7)),),
            s1 - s0,
            Transform("map", "segment", origin_p, np.array([0.0, 0.0, 0.0, 1.0])),
            lanes * LANE_W + 2.0,
        )
        segments.append(seg)
        s = np.arange(s0 + 0.3, s1 - 0.35, 0.5)
        ref = truth_xyz(s, shift_m.get(seg.id, 0.0), road)
        truth[seg.id] = truth_xyz(s, 0.0, road)
        ref = ref + rng.normal(0.0, noise_m, ref.shape) * np.array([1, 1, 0.3])
        sb = np.arange(s0 + 0.2, s1 - 0.2, 1.0)
        borders = {
            i: truth_xyz(sb, LANE_W / 2 - i * LANE_W, road) + rng.normal(0.0, noise_m, (len(sb), 3))
            for i in range(lanes + 1)
        }
        stripes = tuple(
            Stripe(
                np.zeros((2, 3)),
                (0, 1),
                "solid" if i in (0, lanes) else "dashed",
                i,
                0.30 if i in (0, lanes) else 0.15,
            )
            for i in range(lanes + 1)
        )
        if seg.id in drop:
            continue
        results.append(
            SegmentResult(seg.id, ref, borders, np.full(lanes, LANE_W), stripes, {"points": 1})
        )
    network = OsmNetwork(ways, nodes, tuple(edges))
    return Scenario(segments, results, network, truth)
