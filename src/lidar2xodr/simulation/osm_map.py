"""The OpenStreetMap of a simulated road, as mappers draw German motorways (issue 3).

Ways run on the carriageway's centre line (the middle of the driving lanes, not our
reference line), are split where ``lanes`` or ``shoulder`` change and at junctions, and carry
``highway=motorway``, ``oneway=yes``, ``lanes``, ``maxspeed``, ``ref`` and ``shoulder``;
ramps are ``motorway_link`` (``lanes=1``, ``oneway=yes``) and the exit's diverge node is a
``highway=motorway_junction`` with ``ref`` and ``name``. Nodes are 30-150 m apart (denser in
curves) with 1-3 m of position noise by default (``RoadSpec.osm_noise_m``), as traced from
aerial imagery. WGS84 via the road's frame. The true edge of every s (paper III-B segments)
comes from projecting the nodes.
"""

from __future__ import annotations

import itertools
import logging
import math
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from lidar2xodr.geometry import sample_plan_view
from lidar2xodr.io.osm import write_osm
from lidar2xodr.model import FloatArray, OsmWay

if TYPE_CHECKING:
    from lidar2xodr.simulation.road import OsmTruth, Ramp, SimRoad

log = logging.getLogger(__name__)

NODE_ID_BASE = 1_000_001
WAY_ID_BASE = 2_000_001
_SPACING_M = (30.0, 150.0)
_SAGITTA_M = 0.6  # chord-to-arc deviation a mapper tolerates: spacing sqrt(8 R sagitta)


def _spacing(curvature: float, rng: np.random.Generator) -> float:
    lo, hi = _SPACING_M
    limit = math.sqrt(8.0 / max(abs(curvature), 1e-9) * _SAGITTA_M)
    return float(np.clip(rng.uniform(0.7, 1.0) * min(limit, hi), lo, hi))


def _noise(rng: np.random.Generator, range_m: tuple[float, float]) -> tuple[float, float]:
    r = float(rng.uniform(*range_m))
    a = float(rng.uniform(0.0, 2 * math.pi))
    return r * math.cos(a), r * math.sin(a)


def centre_line_t(road: SimRoad, s_m: FloatArray) -> FloatArray:
    """t of the middle of the driving lanes (what OSM maps) at s."""
    borders = road.border_t(s_m)
    count = road.lane_count(s_m)
    right = borders[np.arange(borders.shape[0]), count]
    return np.asarray((borders[:, 0] + right) / 2)


def _split_points(road: SimRoad) -> list[float]:
    """s where a way ends: lanes or shoulder change, ramps join or leave."""
    s = road.dense_s_m[::5]
    count = road.lane_count(s)
    shoulder = np.array([iv_has_shoulder(road, v) for v in s])
    cuts = {0.0, road.length_m, *(r.s_m for r in road.ramps)}
    for k in np.flatnonzero((np.diff(count) != 0) | (np.diff(shoulder.astype(int)) != 0)):
        cuts.add(round(float(s[k + 1]), 1))
    return sorted(cuts)


def iv_has_shoulder(road: SimRoad, s_m: float) -> bool:
    return "shoulder" in road.lane_kinds(s_m)


def _main_tags(road: SimRoad, s_mid: float) -> dict[str, str]:
    spec = road.spec
    return {
        "highway": "motorway",
        "oneway": "yes",
        "lanes": str(int(road.lane_count(np.array([s_mid]))[0])),
        "maxspeed": spec.maxspeed,
        "ref": spec.ref,
        "shoulder": "right" if iv_has_shoulder(road, s_mid) else "no",
        "surface": "asphalt",
    }


def generate_osm(road: SimRoad, rng: np.random.Generator) -> OsmTruth:
    """Nodes and ways of the road's OSM map, and the true edge spans along s."""
    from lidar2xodr.simulation.road import OsmTruth

    nodes: dict[int, tuple[float, float, dict[str, str]]] = {}
    xy: dict[int, tuple[float, float]] = {}
    next_id = [NODE_ID_BASE]

    def add_node(x: float, y: float, tags: dict[str, str] | None = None) -> int:
        nid = next_id[0]
        next_id[0] += 1
        dx, dy = _noise(rng, road.spec.osm_noise_m)
        lat, lon = road.frame.to_latlon(np.array([x + dx]), np.array([y + dy]))
        nodes[nid] = (float(lat[0]), float(lon[0]), tags or {})
        xy[nid] = (x + dx, y + dy)
        return nid

    def main_point(s: float) -> tuple[float, float]:
        t = centre_line_t(road, np.array([s]))
        p = road.from_st(np.array([s]), t)[0]
        return float(p[0]), float(p[1])

    cuts = _split_points(road)
    junction_nodes: dict[float, int] = {}
    for s in cuts:
        tags: dict[str, str] = {}
        ramp = next((r for r in road.ramps if abs(r.s_m - s) < 1e-6), None)
        if ramp is not None and ramp.kind == "exit":
            tags = {
                "highway": "motorway_junction",
                "ref": road.spec.exit_ref,
                "name": road.spec.exit_name,
            }
        junction_nodes[s] = add_node(*main_point(s), tags)
    ways: list[OsmWay] = []
    edge_nodes: list[int] = []
    edge_ids: list[str] = []
    for a, b in itertools.pairwise(cuts):
        way_id = WAY_ID_BASE + len(ways)
        ids = [junction_nodes[a]]
        s = a
        while True:
            s += _spacing(float(road.curvature(np.array([s]))[0]), rng)
            if s > b - _SPACING_M[0] * 0.5:
                break
            ids.append(add_node(*main_point(s)))
        ids.append(junction_nodes[b])
        ways.append(OsmWay(way_id, tuple(ids), _main_tags(road, (a + b) / 2)))
        edge_nodes += ids[:-1]
        edge_ids += [f"{way_id}:{i}:f" for i in range(len(ids) - 1)]
    edge_nodes.append(junction_nodes[cuts[-1]])
    for ramp in road.ramps:
        ways.append(
            _ramp_way(
                road,
                ramp,
                way_id=WAY_ID_BASE + len(ways),
                junction_node=junction_nodes[ramp.s_m],
                add_node=add_node,
                rng=rng,
            )
        )
    pts = np.array([xy[n] for n in edge_nodes])
    edge_s, _ = road.to_st(pts[:, 0], pts[:, 1])
    edge_s[0], edge_s[-1] = -np.inf, np.inf
    return OsmTruth(nodes, tuple(ways), np.asarray(edge_s), tuple(edge_ids))


def _ramp_way(
    road: SimRoad,
    ramp: Ramp,
    *,
    way_id: int,
    junction_node: int,
    add_node: Callable[[float, float], int],
    rng: np.random.Generator,
) -> OsmWay:
    """motorway_link along the ramp road's reference line (its lane middle)."""
    length = ramp.road.length_m
    s_list = [0.0]
    while s_list[-1] + 60.0 < length:
        s_list.append(s_list[-1] + float(rng.uniform(35.0, 60.0)))
    s_arr = np.array([*s_list[1:], length]) if ramp.kind == "exit" else np.array(s_list)
    x, y, _ = sample_plan_view(ramp.road.plan_view, s_arr)
    ids = [add_node(float(px), float(py)) for px, py in zip(x, y, strict=True)]
    ids = [junction_node, *ids] if ramp.kind == "exit" else [*ids, junction_node]
    tags = {
        "highway": "motorway_link",
        "oneway": "yes",
        "lanes": "1",
        "maxspeed": "80",
        "surface": "asphalt",
    }
    if ramp.kind == "exit":
        tags["destination"] = road.spec.exit_name
    return OsmWay(way_id, tuple(ids), tags)


def write_map(road: SimRoad, path: Path) -> None:
    """Write the road's OSM map (generated by :func:`generate_osm`) as OSM XML."""
    if road.osm is None:
        from lidar2xodr.errors import InputError

        raise InputError(f"{path}: road has no OSM map")
    write_osm(path, nodes=road.osm.nodes, ways=road.osm.ways)
