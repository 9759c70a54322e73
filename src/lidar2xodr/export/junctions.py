"""Exits and entries as OpenDRIVE junctions with ramps along their OSM link ways (paper III-H).

Known from OSM (a ``*_link`` way starting / ending at a node of the driven carriageway),
each one becomes a *default* junction (OpenDRIVE 1.7; 1.6 readers read the same elements):

- the main carriageway is cut at the node: incoming road A ends there, a short connecting
  road M (``junction_length_m`` of the fitted reference line, same lanes) leads to the
  outgoing road B;
- the ramp follows the link way (:mod:`.ramps`: a clothoid spline from the branch pose
  through the way's nodes, G2 where it leaves / joins the main road; the nodes weighed by
  how far the carriageway's own OSM nodes lie from the measured carriageway,
  :func:`osm_node_sigma_m`): a connecting road K
  (its first ``ramp_length_m``, at most half of it, for an exit; its last for an entry) in
  the junction, and the rest of the way as a road P of its own, linked to the junction;
- lanes: OSM ``lanes`` of the link way (else the profile's link lanes), each the profile's
  link lane width; in K, lane -1 takes over the width of the main road's lane it continues
  and changes to the link width, further lanes open from (close to) zero width; lane type
  ``driving``, not ``offRamp`` / ``onRamp``: CARLA's waypoints and routing cover driving
  lanes only (the test says so); lane links in the junction connections. The ramp's
  reference line is the middle of its lanes (what OSM maps; a laneOffset of half their
  width);
- height and banking are not in OSM: K continues the main road's grade and superelevation
  at the branch, P lets the grade fade out. Both roads say so:
  ``<userData code="lidar2xodr:source" value="osm 0 LENGTH"/>``.

Where K meets the main carriageway (its contact road: A's end for an exit, B's start for an
entry) the *linked lanes* are continuous, not the reference lines: K's lane -1 inner border
starts / ends on the contact road's end cross-section at the inner border of the lane it
links to (:func:`lidar2xodr.geometry.road_xyz` of that border, so superelevation and height
are taken over), with the contact road's heading there. This is the rule
:func:`lidar2xodr.evaluation.checks.check_continuity` applies to every road link (the
innermost linked lane pair; reference lines where no lane is linked).

Links to driven link ways are not made (those ways are exported as roads of their own), and
no junction is made at a node whose link ways are all driven; a node whose link way the
network lacks (only the edges' ``connects_exit`` / ``connects_entry`` flags) gets no ramp:
there is nothing to place it by.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from lidar2xodr.export.ramps import BranchPose, RampFitSettings, fit_ramp_path, split_plan
from lidar2xodr.export.stitch import Chain
from lidar2xodr.geo import LocalFrame
from lidar2xodr.geometry import (
    Polyline,
    lane_borders_t,
    lane_section_at,
    road_xyz,
    sample_plan_view,
)
from lidar2xodr.model import FloatArray, OsmNetwork
from lidar2xodr.model.opendrive import (
    SOURCE_USER_DATA,
    Connection,
    Cubic,
    Lane,
    LaneLink,
    LaneSection,
    Road,
    RoadLink,
    RoadMark,
)

RampKind = Literal["exit", "entry"]
_CURVATURE_BASE_M = 2.0  # numerical: the contact road's curvature from headings this far apart


@dataclass(frozen=True, slots=True)
class RampSite:
    """An exit or entry at the node between chain pieces ``boundary - 1`` and ``boundary``:
    link way ``way_id`` with ``lanes`` lanes; ``path_xy`` (M, 2) its nodes off the main road
    in driving order (map frame, m)."""

    boundary: int
    kind: RampKind
    node: int
    lanes: int
    way_id: int
    path_xy: FloatArray = field(compare=False)


@dataclass(frozen=True, slots=True)
class RampGeometry:
    """Sizes of a ramp (``ExportConfig`` ramp_*, the profile's link lane and edge mark
    widths): ``length_m`` of the connecting road K at most; ``open_width_m``: a contact lane
    narrower than this is faded out; ``fit``: of the path (:mod:`.ramps`)."""

    length_m: float
    lane_width_m: float
    edge_width_m: float
    open_width_m: float
    fit: RampFitSettings


def find_ramps(
    chain: Chain,
    network: OsmNetwork,
    driven_ways: set[int],
    *,
    frame: LocalFrame,
) -> list[RampSite]:
    """Exits and entries at interior nodes of a chain: OSM link ways that start (an exit) or
    end (an entry) at a node between two pieces, unless driven (``driven_ways``: exported as
    a road of their own). Lanes as the network's edges of the way have them (OSM ``lanes``,
    else the segmentation's default for links)."""
    lanes_of = {e.way_id: e.lanes for e in network.edges}
    starts: dict[int, list[int]] = {}
    ends: dict[int, list[int]] = {}
    for way in sorted(network.ways.values(), key=lambda w: w.id):
        if not way.tags.get("highway", "").endswith("_link") or len(way.node_ids) < 2:
            continue
        if way.id not in driven_ways:
            starts.setdefault(way.node_ids[0], []).append(way.id)
            ends.setdefault(way.node_ids[-1], []).append(way.id)
    sites: list[RampSite] = []
    for k in range(1, len(chain.pieces)):
        node = chain.pieces[k - 1].edge.to_node
        tables: tuple[tuple[RampKind, dict[int, list[int]]], ...] = (
            ("exit", starts),
            ("entry", ends),
        )
        for kind, table in tables:
            if node not in table:
                continue
            way = network.ways[table[node][0]]
            off = way.node_ids[1:] if kind == "exit" else way.node_ids[:-1]
            lat, lon = zip(*(network.nodes[n] for n in off), strict=True)
            x, y = frame.to_xy(np.asarray(lat), np.asarray(lon))
            lanes = max(1, lanes_of.get(way.id) or 1)
            sites.append(RampSite(k, kind, node, lanes, way.id, np.stack([x, y], axis=1)))
            break
    return sites


_MAD_TO_SIGMA = 1.4826  # not tuning: a normal distribution's sigma per median absolute deviation
_CENTRE_STEP_M = 1.0  # numerical: sample step of the lanes' middle the OSM nodes are put on


def osm_node_sigma_m(
    chain: Chain,
    roads: Sequence[Road],
    network: OsmNetwork,
    *,
    frame: LocalFrame,
    max_offset_m: float,
) -> tuple[float, int]:
    """How far the OSM nodes of the chain's own ways lie from the carriageway we measured
    (robust sigma of their lateral offsets, m), and how many nodes that rests on.

    A link way is traced by the same mappers, from the same imagery, as the carriageway it
    leaves, so its nodes are as far off the real ramp as the carriageway's nodes are off the
    real carriageway, which the LiDAR measured to centimetres. The ramp fit (:mod:`.ramps`)
    weighs the link way's nodes by this sigma: it follows a well drawn way and smooths a
    rough one. OSM ways run on the middle of the driving lanes; the offsets are taken from
    that line of ``roads`` (the chain's pieces), without the nodes where link ways start or
    end (the diverge and merge points, drawn on the carriageway's centre before the lanes
    split) and without nodes more than ``max_offset_m`` off (another road). The median
    offset is taken out first: a mapper who draws the whole way a little aside is not
    noisy. NaN with no node.
    """
    links = {
        n
        for way in network.ways.values()
        if way.tags.get("highway", "").endswith("_link") and way.node_ids
        for n in (way.node_ids[0], way.node_ids[-1])
    }
    ways = {p.segment.edge.way_id for p in chain.pieces}
    on_ways = {n for w in ways if w in network.ways for n in network.ways[w].node_ids}
    ids = sorted((on_ways - links) & set(network.nodes))
    if not ids:
        return math.nan, 0
    centre = np.concatenate([_lanes_middle(road, _CENTRE_STEP_M) for road in roads])
    lat, lon = np.array([network.nodes[n] for n in ids], dtype=np.float64).T
    x, y = frame.to_xy(lat, lon)
    return lateral_sigma_m(centre, np.stack([x, y], axis=1), max_offset_m=max_offset_m)


def lateral_sigma_m(
    line_xy: FloatArray, points_xy: FloatArray, *, max_offset_m: float
) -> tuple[float, int]:
    """Robust sigma (1.4826 MAD about their median, m) of the lateral offsets of
    ``points_xy`` (N, 2) from the polyline ``line_xy`` (K, 2), over the points beside its
    interior and within ``max_offset_m`` of it, and their count (NaN, 0 with none)."""
    if len(line_xy) < 3 or len(points_xy) == 0:
        return math.nan, 0
    _, offset, at = Polyline.of(line_xy).station_offset(points_xy)
    inside = (at > 0) & (at < len(line_xy) - 1) & (np.abs(offset) <= max_offset_m)
    d = offset[inside]
    if d.size == 0:
        return math.nan, 0
    return float(np.median(np.abs(d - np.median(d)))) * _MAD_TO_SIGMA, int(d.size)


def _lanes_middle(road: Road, step_m: float) -> FloatArray:
    """(K, 2) points of the middle of the road's right driving lanes, every ``step_m``."""
    s = np.arange(0.0, road.length_m, step_m)
    if s.size == 0:
        return np.zeros((0, 2))
    borders = lane_borders_t(road, s)
    section = lane_section_at(road, s)
    t_mid = np.full(s.shape, np.nan)
    for k, sec in enumerate(road.lane_sections):
        driving = [ln.id for ln in sec.right if ln.type == "driving"]
        rows = section == k
        if driving and rows.any():
            inner, outer = borders[max(driving) + 1][rows], borders[min(driving)][rows]
            t_mid[rows] = (inner + outer) / 2
    keep = np.isfinite(t_mid)
    return np.asarray(road_xyz(road, s[keep], t_mid[keep])[:, :2])


def _rightmost(section: LaneSection, widths_m: Mapping[int, float], open_width_m: float) -> Lane:
    """The rightmost driving lane that is open (width > ``open_width_m``) at the contact."""
    driving = [ln for ln in section.right if ln.type == "driving"]
    open_lanes = [ln for ln in driving if widths_m.get(ln.id, 0.0) > open_width_m]
    return min(open_lanes or driving, key=lambda ln: ln.id)


@dataclass(frozen=True, slots=True)
class _Branch:
    """Where a ramp meets its contact road: ``pose`` of the middle of ``lane`` at the contact
    end (the contact road's heading), ``z_m`` its height, ``width_m`` the lane's,
    ``grade``/``superelevation_rad`` of the contact road there."""

    lane: Lane
    pose: BranchPose
    z_m: float
    width_m: float
    grade: float
    superelevation_rad: float


def _branch(contact: Road, at_end: bool, open_width_m: float) -> _Branch:
    """The ramp's contact pose on ``contact`` (module docstring: lane continuity)."""
    s_c = contact.length_m if at_end else 0.0
    s = np.array([s_c])
    section = contact.lane_sections[-1] if at_end else contact.lane_sections[0]
    borders = lane_borders_t(contact, s)
    widths = {
        ln.id: float(borders[ln.id + 1][0] - borders[ln.id][0])
        for ln in section.right
        if ln.id + 1 in borders
    }
    lane = _rightmost(section, widths, open_width_m)
    width = widths[lane.id]
    t_inner = float(borders[lane.id + 1][0])
    t_mid = t_inner - width / 2
    x, y, z_mid = (float(v) for v in road_xyz(contact, s, np.array([t_mid]))[0])
    hdg = float(sample_plan_view(contact.plan_view, s)[2][0])
    base = min(_CURVATURE_BASE_M, contact.length_m)
    s_pair = np.array([s_c - base, s_c] if at_end else [s_c, s_c + base])
    h_pair = sample_plan_view(contact.plan_view, s_pair)[2]
    kappa_ref = math.remainder(float(h_pair[1] - h_pair[0]), 2 * math.pi) / base
    kappa = kappa_ref / (1.0 - kappa_ref * t_mid)
    grade = float(_cubic_at(contact.elevation, s_c, derivative=True))
    phi = float(_cubic_at(contact.superelevation, s_c, derivative=False))
    return _Branch(lane, BranchPose(x, y, hdg, kappa), z_mid, width, grade, phi)


def _cubic_at(records: tuple[Cubic, ...], s_m: float, *, derivative: bool) -> float:
    if not records:
        return 0.0
    rec = [r for r in records if r.s_m <= s_m + 1e-9][-1] if records[0].s_m <= s_m else records[0]
    ds = s_m - rec.s_m
    if derivative:
        return rec.b + 2 * rec.c * ds + 3 * rec.d * ds**2
    return rec.a + rec.b * ds + rec.c * ds**2 + rec.d * ds**3


def ramp_roads(
    site: RampSite,
    contact: Road,
    *,
    ramp_id: str,
    tail_id: str,
    junction_id: str,
    geometry: RampGeometry,
) -> tuple[Road, Road, Connection]:
    """Connecting road K and ramp road P of one ramp, and K's junction connection.

    ``contact``: the main carriageway road K links to: the incoming road A for an exit (K
    starts at its end), the outgoing road B for an entry (K ends at its start). K meets it at
    the inner border of its rightmost open driving lane (module docstring).
    """
    at_start = site.kind == "exit"
    branch = _branch(contact, at_end=at_start, open_width_m=geometry.open_width_m)
    path = fit_ramp_path(branch.pose, site.path_xy, at_start=at_start, settings=geometry.fit)
    total = sum(g.length_m for g in path)
    k_len = min(geometry.length_m, total / 2)
    first, second = split_plan(path, k_len if at_start else total - k_len)
    k_plan, p_plan = (first, second) if at_start else (second, first)
    p_len = total - k_len
    lane_type = "driving"  # not offRamp / onRamp: CARLA's and others' routing skip those
    k_section, k_offset = _ramp_lanes(
        site.lanes, branch, geometry, k_len, lane_type, link=branch.lane.id, at_start=at_start
    )
    p_section, p_offset = _ramp_lanes(site.lanes, None, geometry, p_len, lane_type)
    z0, g = branch.z_m, branch.grade
    if at_start:
        k_elev = Cubic(0.0, z0, g)
        p_elev = Cubic(0.0, z0 + g * k_len, g, -g / (2 * p_len))
    else:
        k_elev = Cubic(0.0, z0 - g * k_len, g)
        z_p = z0 - g * k_len  # P's end height, reached with grade g after a flat start
        p_elev = Cubic(0.0, z_p - g * p_len / 2, 0.0, g / (2 * p_len))
    banking = (Cubic(0.0, branch.superelevation_rad),)
    ramp = Road(
        ramp_id,
        k_len,
        k_plan,
        (k_section,),
        name=f"{site.kind} ramp at node {site.node}",
        junction=junction_id,
        elevation=(k_elev,),
        superelevation=banking,
        lane_offset=k_offset,
        predecessor=RoadLink("road", contact.id, "end")
        if at_start
        else RoadLink("road", tail_id, "end"),
        successor=RoadLink("road", tail_id, "start")
        if at_start
        else RoadLink("road", contact.id, "start"),
        road_type=contact.road_type,
        user_data=_osm_source(k_len),
    )
    tail = Road(
        tail_id,
        p_len,
        p_plan,
        (p_section,),
        name=f"{site.kind} ramp way {site.way_id}",
        elevation=(p_elev,),
        superelevation=banking,
        lane_offset=p_offset,
        predecessor=RoadLink("junction", junction_id) if at_start else None,
        successor=None if at_start else RoadLink("junction", junction_id),
        road_type=contact.road_type,
        user_data=_osm_source(p_len),
    )
    if at_start:
        links: tuple[LaneLink, ...] = (LaneLink(branch.lane.id, -1),)
        connection = Connection("", contact.id, ramp_id, "start", links)
    else:
        links = tuple(LaneLink(-i, -i) for i in range(1, site.lanes + 1))
        connection = Connection("", tail_id, ramp_id, "start", links)
    return ramp, tail, connection


def _osm_source(length_m: float) -> tuple[tuple[str, str], ...]:
    return ((SOURCE_USER_DATA, f"osm 0.000 {length_m:.3f}"),)


def _ramp_lanes(
    lanes: int,
    branch: _Branch | None,
    geometry: RampGeometry,
    length_m: float,
    lane_type: str,
    *,
    link: int = 0,
    at_start: bool = True,
) -> tuple[LaneSection, tuple[Cubic, ...]]:
    """The lane section and laneOffset of K (``branch`` given: lane -1 from / to the contact
    lane's width, the others from / to zero, linked to ``link`` at the contact end and to P's
    lanes at the other) or of P (every lane the link width)."""
    w = geometry.lane_width_m
    edge = RoadMark(0.0, "solid", geometry.edge_width_m)
    widths: list[Cubic] = []
    for i in range(1, lanes + 1):
        if branch is None:
            widths.append(Cubic(0.0, w))
            continue
        w_contact = branch.width_m if i == 1 else 0.0
        w0, w1 = (w_contact, w) if at_start else (w, w_contact)
        widths.append(_blend(w0, w1, length_m))
    right = []
    for i, width in enumerate(widths, start=1):
        pred: int | None
        succ: int | None
        if branch is None:  # P: its lanes meet K's in the junction's connections, or nothing
            pred = succ = None
        elif at_start:
            pred, succ = (link if i == 1 else None), -i
        else:
            pred, succ = -i, (link if i == 1 else None)
        right.append(Lane(-i, lane_type, (width,), (edge,), pred, succ))
    centre = Lane(0, "none", road_marks=(edge,))
    half = Cubic(
        0.0,
        sum(c.a for c in widths) / 2,
        sum(c.b for c in widths) / 2,
        sum(c.c for c in widths) / 2,
        sum(c.d for c in widths) / 2,
    )
    return LaneSection(0.0, centre, tuple(right)), (half,)


def main_connection(incoming: Road, connecting: Road) -> Connection:
    """Connection of the main carriageway: lanes of the same id and type."""
    last = {ln.id: ln.type for ln in incoming.lane_sections[-1].right}
    first = connecting.lane_sections[0].right
    links = tuple(LaneLink(ln.id, ln.id) for ln in first if last.get(ln.id) == ln.type)
    return Connection("", incoming.id, connecting.id, "start", links)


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
