"""Synthetic segment results from a known road: line + clothoid + arc, 3 lanes, a lane
drop, an exit (paper III-H test data). Everything in the map frame of ``FRAME``."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from lidar2xodr.geo import LocalFrame
from lidar2xodr.geometry import sample_geometry, sample_plan_view
from lidar2xodr.io.opendrive import Arc, Line, PlanGeometry, Spiral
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


def truth_xyz(s: FloatArray, t: float) -> FloatArray:
    """Point at (s, t) with superelevation PHI (t in the rolled surface)."""
    x, y, hdg = sample_plan_view(truth_plan_view(), s)
    h = t * np.cos(PHI)
    return np.stack([x - np.sin(hdg) * h, y + np.cos(hdg) * h, truth_z(s) + t * np.sin(PHI)], 1)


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
) -> Scenario:
    """Segments and results of the known road; ``drop``: segment ids without result;
    ``shift_m``: segment id -> lateral shift of its reference line (m, left positive)."""
    rng = np.random.default_rng(seed)
    shift_m = shift_m or {}
    boundary_s = np.array([e[2] for e in EDGES] + [EDGES[-1][3]])
    centre_t = [-(e[4] - 1) * LANE_W / 2 for e in EDGES]
    node_xyz = [
        truth_xyz(np.array([s]), centre_t[min(k, len(EDGES) - 1)])[0]
        for k, s in enumerate(boundary_s)
    ]
    nodes = {}
    for k, p in enumerate(node_xyz):
        lat, lon = FRAME.to_latlon(p[0], p[1])
        nodes[_node_id(k)] = (float(lat), float(lon))
    exit_far = truth_xyz(np.array([300.0]), -40.0)[0]
    lat, lon = FRAME.to_latlon(exit_far[0] + 50, exit_far[1] - 80)
    nodes[999] = (float(lat), float(lon))
    ways = {
        10: OsmWay(10, (100, 101, 102, 103), {"highway": "motorway", "lanes": "3"}),
        20: OsmWay(20, (103, 104, 105, 106, 107), {"highway": "motorway", "lanes": "3"}),
        30: OsmWay(30, (103, 999), {"highway": "motorway_link", "lanes": "1"}),
    }
    segments: list[Segment] = []
    results: list[SegmentResult] = []
    truth: dict[str, FloatArray] = {}
    edges = []
    for k, (way, index, s0, s1, lanes) in enumerate(EDGES):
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
            connects_exit=(k == 2),
        )
        edges.append(edge)
        origin_p = truth_xyz(np.array([s0]), 0.0)[0]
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
        ref = truth_xyz(s, shift_m.get(seg.id, 0.0))
        truth[seg.id] = truth_xyz(s, 0.0)
        ref = ref + rng.normal(0.0, noise_m, ref.shape) * np.array([1, 1, 0.3])
        sb = np.arange(s0 + 0.2, s1 - 0.2, 1.0)
        borders = {
            i: truth_xyz(sb, LANE_W / 2 - i * LANE_W) + rng.normal(0.0, noise_m, (len(sb), 3))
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
