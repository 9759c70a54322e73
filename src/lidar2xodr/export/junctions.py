"""Exits and entries as OpenDRIVE junctions with a placeholder ramp (paper III-H).

Known from OSM (a ``*_link`` way starting / ending at a node of the driven carriageway, or
the edges' ``connects_exit`` / ``connects_entry``), each one becomes a *default* junction
(OpenDRIVE 1.7; 1.6 readers read the same elements):

- the main carriageway is cut at the node: incoming road A ends there, a short connecting
  road M (``junction_length_m`` of the fitted reference line, same lanes) leads to the
  outgoing road B;
- the ramp branches off sideways from the rightmost driving lane (the reference line, the
  road width measured by the lanes, and the ramp size from the config): a connecting road K
  with *spiral* geometry (curvature 0 -> -1/R for an exit, +1/R -> 0 for an entry,
  R = ``ramp_radius_m``, length ``ramp_length_m``) whose one lane takes over the rightmost
  lane's width and changes to the link lane width, and a placeholder ramp road P (arc of
  radius R, ``ramp_tail_length_m``) outside the junction, linked to it;
- lane types: ``offRamp`` (exit) / ``onRamp`` (entry), which exist since OpenDRIVE 1.4, so a
  1.6 consumer reads the file unchanged; lane links in the junction connections.

Where K meets the main carriageway (its contact road: A's end for an exit, B's start for an
entry) the *linked lanes* are continuous, not the reference lines: K's reference line (the
inner border of its lane -1) starts / ends on the contact road's end cross-section at the
inner border of the lane it links to (:func:`lidar2xodr.geometry.road_xyz` of that border,
so superelevation and height are taken over), with the contact road's heading there. This is
the rule :func:`lidar2xodr.evaluation.checks.check_continuity` applies to every road link
(the innermost linked lane pair; reference lines where no lane is linked).

Links to driven link ways are not made (those ways are exported as roads of their own), and
no junction is made at a node whose link ways are all driven: the OSM edge flags
``connects_exit`` / ``connects_entry`` only count at nodes where the network has no link way.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Literal

import numpy as np

from lidar2xodr.export.stitch import Chain
from lidar2xodr.geometry import lane_borders_t, road_xyz, sample_geometry, sample_plan_view
from lidar2xodr.model import FloatArray, OsmNetwork
from lidar2xodr.model.opendrive import (
    Arc,
    Connection,
    Cubic,
    Lane,
    LaneLink,
    LaneSection,
    Road,
    RoadLink,
    RoadMark,
    Spiral,
)

RampKind = Literal["exit", "entry"]


@dataclass(frozen=True, slots=True)
class RampSite:
    """An exit or entry at the node between chain pieces ``boundary - 1`` and ``boundary``."""

    boundary: int
    kind: RampKind
    node: int
    lanes: int


@dataclass(frozen=True, slots=True)
class RampGeometry:
    """Sizes of a placeholder ramp (``ExportConfig`` ramp_* and the profile's link lane and
    edge mark widths); ``open_width_m``: a contact lane narrower than this is faded out."""

    radius_m: float
    length_m: float
    tail_length_m: float
    lane_width_m: float
    edge_width_m: float
    open_width_m: float


def find_ramps(chain: Chain, network: OsmNetwork, driven_ways: set[int]) -> list[RampSite]:
    """Exits and entries at interior nodes of a chain (OSM link ways, edge flags).

    A link way that starts (ends) at a node between two pieces makes an exit (entry) there,
    unless it is driven (``driven_ways``: exported as a road of its own). The edges'
    ``connects_exit`` / ``connects_entry`` flags only make a site at nodes that no link way of
    ``network`` touches (a network that lacks the link ways), so a driven link way never gets
    a placeholder junction as well.
    """
    starts: dict[int, list[int]] = {}
    ends: dict[int, list[int]] = {}
    known: set[int] = set()  # nodes of any link way in the network, driven or not
    for way in network.ways.values():
        if not way.tags.get("highway", "").endswith("_link") or len(way.node_ids) < 2:
            continue
        known.update(way.node_ids)
        if way.id not in driven_ways:
            starts.setdefault(way.node_ids[0], []).append(way.id)
            ends.setdefault(way.node_ids[-1], []).append(way.id)
    sites: list[RampSite] = []
    for k in range(1, len(chain.pieces)):
        prev, cur = chain.pieces[k - 1].edge, chain.pieces[k].edge
        node = prev.to_node
        flagged = node not in known
        if node in starts or (flagged and prev.connects_exit):
            sites.append(RampSite(k, "exit", node, _lanes(network, starts.get(node))))
        elif node in ends or (flagged and cur.connects_entry):
            sites.append(RampSite(k, "entry", node, _lanes(network, ends.get(node))))
    return sites


def _lanes(network: OsmNetwork, ways: list[int] | None) -> int:
    if not ways:
        return 1
    text = network.ways[ways[0]].tags.get("lanes", "1")
    return int(text) if text.isdigit() and int(text) > 0 else 1


def _rightmost(section: LaneSection, widths_m: Mapping[int, float], open_width_m: float) -> Lane:
    """The rightmost driving lane that is open (width > ``open_width_m``) at the contact."""
    driving = [ln for ln in section.right if ln.type == "driving"]
    open_lanes = [ln for ln in driving if widths_m.get(ln.id, 0.0) > open_width_m]
    return min(open_lanes or driving, key=lambda ln: ln.id)


@dataclass(frozen=True, slots=True)
class _Branch:
    """Where a ramp meets its contact road: the inner border of ``lane`` at the contact end,
    ``xyz`` (3,) map frame, ``hdg_rad`` the contact road's heading, ``width_m`` the lane's."""

    lane: Lane
    xyz: FloatArray
    hdg_rad: float
    width_m: float


def _branch(contact: Road, at_end: bool, open_width_m: float) -> _Branch:
    """The ramp's contact pose on ``contact`` (module docstring: lane continuity)."""
    s = np.array([contact.length_m if at_end else 0.0])
    section = contact.lane_sections[-1] if at_end else contact.lane_sections[0]
    borders = lane_borders_t(contact, s)
    widths = {
        ln.id: float(borders[ln.id + 1][0] - borders[ln.id][0])
        for ln in section.right
        if ln.id + 1 in borders
    }
    lane = _rightmost(section, widths, open_width_m)
    t_inner = float(borders[lane.id + 1][0])
    xyz = road_xyz(contact, s, np.array([t_inner]))[0]
    hdg = float(sample_plan_view(contact.plan_view, s)[2][0])
    return _Branch(lane, np.asarray(xyz, dtype=np.float64), hdg, widths[lane.id])


def ramp_roads(
    site: RampSite,
    contact: Road,
    *,
    ramp_id: str,
    tail_id: str,
    junction_id: str,
    geometry: RampGeometry,
) -> tuple[Road, Road, Connection]:
    """Connecting road K and placeholder road P of one ramp, and K's junction connection.

    ``contact``: the main carriageway road K links to: the incoming road A for an exit (K
    starts at its end), the outgoing road B for an entry (K ends at its start). K meets it at
    the inner border of its rightmost open driving lane (module docstring).
    """
    at_start = site.kind == "exit"
    branch = _branch(contact, at_end=at_start, open_width_m=geometry.open_width_m)
    lane = branch.lane
    x, y, z = (float(v) for v in branch.xyz)
    hdg = branch.hdg_rad
    curv = 1.0 / geometry.radius_m
    if at_start:
        spiral = Spiral(0.0, x, y, hdg, geometry.length_m, 0.0, -curv)
        ex, ey, eh = (float(v) for v in sample_geometry(spiral, np.array(geometry.length_m)))
        tail_geom = Arc(0.0, ex, ey, eh, geometry.tail_length_m, -curv)
        lane_type = "offRamp"
    else:
        rx, ry, rh = _reverse_end(Spiral(0.0, x, y, hdg + np.pi, geometry.length_m, 0.0, -curv))
        spiral = Spiral(0.0, rx, ry, rh, geometry.length_m, curv, 0.0)
        tx, ty, th = _reverse_end(Arc(0.0, rx, ry, rh + np.pi, geometry.tail_length_m, -curv))
        tail_geom = Arc(0.0, tx, ty, th, geometry.tail_length_m, curv)
        lane_type = "onRamp"
    w_main = branch.width_m
    w0, w1 = (w_main, geometry.lane_width_m) if at_start else (geometry.lane_width_m, w_main)
    edge = RoadMark(0.0, "solid", geometry.edge_width_m)
    k_lane = Lane(
        -1,
        lane_type,
        (_blend(w0, w1, geometry.length_m),),
        (edge,),
        lane.id if at_start else -1,
        -1 if at_start else lane.id,
    )
    k_section = LaneSection(
        0.0, Lane(0, "none", road_marks=(RoadMark(0.0, "none", 0.0),)), (k_lane,)
    )
    p_lane = Lane(-1, lane_type, (Cubic(0.0, geometry.lane_width_m),), (edge,))
    p_section = LaneSection(0.0, Lane(0, "none", road_marks=(edge,)), (p_lane,))
    elevation = (Cubic(0.0, z),)
    ramp = Road(
        ramp_id,
        spiral.length_m,
        (spiral,),
        (k_section,),
        name=f"{site.kind} ramp at node {site.node}",
        junction=junction_id,
        elevation=elevation,
        predecessor=RoadLink("road", contact.id, "end")
        if at_start
        else RoadLink("road", tail_id, "end"),
        successor=RoadLink("road", tail_id, "start")
        if at_start
        else RoadLink("road", contact.id, "start"),
        road_type=contact.road_type,
    )
    tail = Road(
        tail_id,
        tail_geom.length_m,
        (tail_geom,),
        (p_section,),
        name=f"{site.kind} ramp placeholder at node {site.node}",
        elevation=elevation,
        predecessor=RoadLink("junction", junction_id) if at_start else None,
        successor=None if at_start else RoadLink("junction", junction_id),
        road_type=contact.road_type,
    )
    incoming = contact.id if at_start else tail_id
    from_lane = lane.id if at_start else -1
    connection = Connection("", incoming, ramp_id, "start", (LaneLink(from_lane, -1),))
    return ramp, tail, connection


def main_connection(incoming: Road, connecting: Road) -> Connection:
    """Connection of the main carriageway: lanes of the same id and type."""
    last = {ln.id: ln.type for ln in incoming.lane_sections[-1].right}
    first = connecting.lane_sections[0].right
    links = tuple(LaneLink(ln.id, ln.id) for ln in first if last.get(ln.id) == ln.type)
    return Connection("", incoming.id, connecting.id, "start", links)


def _reverse_end(geom: Spiral | Arc) -> tuple[float, float, float]:
    """End pose of a geometry driven backwards, turned forward again (heading in [-pi, pi])."""
    x, y, h = sample_geometry(geom, np.array(geom.length_m))
    return float(x), float(y), math.remainder(float(h) + math.pi, 2 * math.pi)


def _blend(w0: float, w1: float, length: float) -> Cubic:
    """Width w0 -> w1 over ``length`` with zero slope at both ends."""
    dw = w1 - w0
    return Cubic(0.0, w0, 0.0, 3 * dw / length**2, -2 * dw / length**3)


def numbered(connections: Mapping[int, Connection]) -> tuple[Connection, ...]:
    """Connections with ids "0", "1", ... in key order."""
    return tuple(
        Connection(
            str(i), c.incoming_road, c.connecting_road, c.contact_point, c.lane_links, c.linked_road
        )
        for i, (_, c) in enumerate(sorted(connections.items()))
    )
