"""Our own OpenDRIVE checks: links that resolve, and continuous geometry (paper III-H).

The ASAM checker does not detect road or lane links to missing elements, and tools disagree
on paramPoly3 curves whose ``length`` is not their arc length; these checks cover both. Each
returns human-readable problems ("road 3: ..."), empty when the map is fine.

Continuity of a road link means that the *linked lanes* meet. At the road's contact end the
innermost lane that links to the other road (smallest |id|) is taken with the lane it links
to; the point compared on each road is that lane's inner border (the border towards the
centre lane: laneOffset plus the widths of the lanes inside it) on the end cross-section,
placed in the map with :func:`lidar2xodr.geometry.road_xyz` (superelevation included), and
compared in plan (x, y) and heading. Between roads whose lanes keep their ids and whose
laneOffset is continuous this is the joint of the reference lines; a connecting road that
branches off sideways (a ramp whose lane -1 continues lane -3 of the main road) must start on
the main road's end cross-section at the inner border of the lane it branches from. Without
lane links the reference lines are compared. A link is checked from the road that holds it;
a pair of roads linked both ways is reported once.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Iterator

import numpy as np

from lidar2xodr.geometry import (
    lane_borders_t,
    paramPoly3_arc_length,
    road_xyz,
    sample_geometry,
    sample_plan_view,
)
from lidar2xodr.model.opendrive import (
    ContactPoint,
    Junction,
    Lane,
    LaneLink,
    LaneSection,
    OpenDrive,
    ParamPoly3,
    Road,
    RoadLink,
)

GAP = "gap"
KINK = "kink"
LENGTH = "length"


# --------------------------------------------------------------------------- links
def check_links(doc: OpenDrive) -> list[str]:
    """Every road, lane and junction link resolves to an existing element at the right end."""
    roads = {road.id: road for road in doc.roads}
    junctions = {j.id: j for j in doc.junctions}
    problems = _duplicates("road", [r.id for r in doc.roads])
    problems += _duplicates("junction", [j.id for j in doc.junctions])
    for road in doc.roads:
        problems += _road_links(road, roads, junctions)
        problems += _section_links(road)
    for junction in doc.junctions:
        problems += _junction_links(junction, roads)
    return problems


def _duplicates(kind: str, ids: list[str]) -> list[str]:
    counts = Counter(ids)
    return [f"{kind} id {i!r} is used more than once" for i in sorted(counts) if counts[i] > 1]


def _end_section(road: Road, contact: ContactPoint) -> LaneSection:
    return road.lane_sections[0] if contact == "start" else road.lane_sections[-1]


def _road_links(road: Road, roads: dict[str, Road], junctions: dict[str, Junction]) -> list[str]:
    problems: list[str] = []
    for side, link in (("predecessor", road.predecessor), ("successor", road.successor)):
        own_end: ContactPoint = "start" if side == "predecessor" else "end"
        where = f"road {road.id}: {side}"
        lane_targets: dict[int, int] = {}
        for lane in _lanes(road, own_end):
            to = lane.predecessor if side == "predecessor" else lane.successor
            if to is not None:
                lane_targets[lane.id] = to
        if link is None:
            problems += [
                f"{where}: lane {k} links to lane {v} but the road has no {side}"
                for k, v in lane_targets.items()
            ]
            continue
        if link.element_type == "junction":
            if link.element_id not in junctions:
                problems.append(f"{where}: junction {link.element_id} does not exist")
            continue
        problems += _road_to_road(
            road, side=side, own_end=own_end, link=link, lane_targets=lane_targets, roads=roads
        )
    return problems


def _lanes(road: Road, end: ContactPoint) -> tuple[Lane, ...]:
    if not road.lane_sections:
        return ()
    section = _end_section(road, end)
    return (*section.left, *section.right)


def _road_to_road(
    road: Road,
    *,
    side: str,
    own_end: ContactPoint,
    link: RoadLink,
    lane_targets: dict[int, int],
    roads: dict[str, Road],
) -> list[str]:
    where = f"road {road.id}: {side}"
    target = roads.get(link.element_id)
    if target is None:
        return [f"{where}: road {link.element_id} does not exist"]
    if link.contact_point is None:
        return [f"{where}: road {link.element_id} without contactPoint"]
    problems: list[str] = []
    if target.lane_sections:
        section = _end_section(target, link.contact_point)
        ids = {lane.id for lane in (*section.left, *section.right)}
        problems += [
            f"{where}: lane {k} links to lane {v}, missing at the {link.contact_point} of "
            f"road {target.id}"
            for k, v in lane_targets.items()
            if v not in ids
        ]
    if road.junction == "-1" and target.junction == "-1":
        back = target.predecessor if link.contact_point == "start" else target.successor
        if back is None or back.element_type != "road" or back.element_id != road.id:
            problems.append(
                f"{where}: road {target.id} does not link back at its {link.contact_point}"
            )
        elif back.contact_point not in (None, own_end):
            problems.append(
                f"{where}: road {target.id} links back to the {back.contact_point}, "
                f"not the {own_end}"
            )
    return problems


def _section_links(road: Road) -> list[str]:
    """Lane links between consecutive lane sections of one road."""
    problems: list[str] = []
    sections = road.lane_sections
    for k, section in enumerate(sections):
        for lane in (*section.left, *section.right):
            where = f"road {road.id}: laneSection s={section.s_m:g}: lane {lane.id}"
            if k > 0 and lane.predecessor is not None:
                ids = {ln.id for ln in (*sections[k - 1].left, *sections[k - 1].right)}
                if lane.predecessor not in ids:
                    problems.append(f"{where}: predecessor lane {lane.predecessor} missing")
            if k + 1 < len(sections) and lane.successor is not None:
                ids = {ln.id for ln in (*sections[k + 1].left, *sections[k + 1].right)}
                if lane.successor not in ids:
                    problems.append(f"{where}: successor lane {lane.successor} missing")
    return problems


def _junction_links(junction: Junction, roads: dict[str, Road]) -> list[str]:
    problems: list[str] = []
    for conn in junction.connections:
        where = f"junction {junction.id}: connection {conn.id}"
        incoming = roads.get(conn.incoming_road)
        target_id = conn.linked_road if junction.type == "direct" else conn.connecting_road
        target = roads.get(target_id or "")
        if incoming is None:
            problems.append(f"{where}: incoming road {conn.incoming_road!r} does not exist")
        if target is None:
            problems.append(f"{where}: road {target_id!r} does not exist")
        if incoming is None or target is None:
            continue
        incoming_end = _end_at_junction(incoming, junction.id)
        if incoming_end is None:
            problems.append(f"{where}: incoming road {incoming.id} does not link to it")
        if junction.type == "default" and target.junction != junction.id:
            problems.append(f"{where}: road {target.id} is not in the junction")
        problems += _junction_lane_links(
            where,
            lane_links=conn.lane_links,
            incoming=incoming,
            incoming_end=incoming_end,
            target=target,
            contact=conn.contact_point,
        )
        if junction.type == "default":
            problems += _connecting_end(where, target, conn.contact_point, incoming.id)
    return problems


def _end_at_junction(road: Road, junction_id: str) -> ContactPoint | None:
    ends: tuple[tuple[ContactPoint, RoadLink | None], ...] = (
        ("start", road.predecessor),
        ("end", road.successor),
    )
    for end, link in ends:
        if link is not None and link.element_type == "junction" and link.element_id == junction_id:
            return end
    return None


def _junction_lane_links(
    where: str,
    *,
    lane_links: tuple[LaneLink, ...],
    incoming: Road,
    incoming_end: ContactPoint | None,
    target: Road,
    contact: ContactPoint,
) -> list[str]:
    problems: list[str] = []
    from_ids = {ln.id for ln in _lanes(incoming, incoming_end or "end")}
    to_ids = {ln.id for ln in _lanes(target, contact)}
    for ll in lane_links:
        if ll.from_lane not in from_ids:
            problems.append(
                f"{where}: laneLink from lane {ll.from_lane} missing in road {incoming.id}"
            )
        if ll.to_lane not in to_ids:
            problems.append(
                f"{where}: laneLink to lane {ll.to_lane} missing at the {contact} of road "
                f"{target.id}"
            )
    return problems


def _connecting_end(where: str, target: Road, contact: ContactPoint, incoming_id: str) -> list[str]:
    link = target.predecessor if contact == "start" else target.successor
    if link is None or link.element_type != "road" or link.element_id != incoming_id:
        side = "predecessor" if contact == "start" else "successor"
        return [f"{where}: road {target.id} {side} is not the incoming road {incoming_id}"]
    return []


# --------------------------------------------------------------------------- continuity
def check_continuity(
    doc: OpenDrive,
    *,
    position_tol_m: float = 0.001,
    heading_tol_rad: float = math.radians(0.1),
) -> list[str]:
    """Gaps and kinks between consecutive geometries and at road links; paramPoly3 lengths
    equal to the true arc length; s values and road lengths consistent (paper III-H)."""
    return [message for _, message in continuity_problems(doc, position_tol_m, heading_tol_rad)]


def continuity_problems(
    doc: OpenDrive, position_tol_m: float, heading_tol_rad: float
) -> Iterator[tuple[str, str]]:
    """(kind, message) with kind ``gap``, ``kink`` or ``length``."""
    roads = {road.id: road for road in doc.roads}
    for road in doc.roads:
        yield from _road_continuity(road, position_tol_m, heading_tol_rad)
        for link, end in ((road.successor, "end"), (road.predecessor, "start")):
            if link is not None and link.element_type == "road" and link.element_id in roads:
                yield from _link_continuity(
                    road,
                    end,
                    roads[link.element_id],
                    link,
                    pos_tol=position_tol_m,
                    hdg_tol=heading_tol_rad,
                )


def _road_continuity(road: Road, pos_tol: float, hdg_tol: float) -> Iterator[tuple[str, str]]:
    geoms = road.plan_view
    if geoms and geoms[0].s_m != 0.0:  # exactly: CARLA's parser crashes on s = 1e-14
        yield LENGTH, f"road {road.id}: first geometry starts at s={geoms[0].s_m:g}, not 0"
    for k, geom in enumerate(geoms):
        where = f"road {road.id}: geometry s={geom.s_m:.3f}"
        if isinstance(geom, ParamPoly3):
            p_end = geom.length_m if geom.p_range == "arcLength" else 1.0
            true_length = paramPoly3_arc_length(geom.u, geom.v, p_end)
            if abs(true_length - geom.length_m) > pos_tol:
                yield (
                    LENGTH,
                    (
                        f"{where}: paramPoly3 length {geom.length_m:.4f} m but arc length "
                        f"{true_length:.4f} m ({geom.p_range})"
                    ),
                )
        if k + 1 == len(geoms):
            break
        nxt = geoms[k + 1]
        if abs(geom.s_m + geom.length_m - nxt.s_m) > pos_tol:
            yield (
                LENGTH,
                (
                    f"{where}: s + length = {geom.s_m + geom.length_m:.4f} but the next geometry "
                    f"starts at s={nxt.s_m:.4f}"
                ),
            )
        x, y, h = (float(v[0]) for v in sample_geometry(geom, np.array([geom.length_m])))
        yield from _joint(where, (x, y, h), (nxt.x_m, nxt.y_m, nxt.hdg_rad), pos_tol, hdg_tol)
    if geoms:
        last = geoms[-1]
        if abs(last.s_m + last.length_m - road.length_m) > pos_tol:
            yield (
                LENGTH,
                (
                    f"road {road.id}: length {road.length_m:.4f} but the geometries end at "
                    f"s={last.s_m + last.length_m:.4f}"
                ),
            )


def _joint(
    where: str,
    end: tuple[float, float, float],
    start: tuple[float, float, float],
    pos_tol: float,
    hdg_tol: float,
    *,
    reverse: bool = False,
) -> Iterator[tuple[str, str]]:
    gap = math.hypot(end[0] - start[0], end[1] - start[1])
    if gap > pos_tol:
        yield GAP, f"{where}: gap of {gap * 1000:.1f} mm to the next geometry"
    turn = end[2] - start[2] + (math.pi if reverse else 0.0)
    turn = (turn + math.pi) % (2 * math.pi) - math.pi
    if abs(turn) > hdg_tol:
        yield KINK, f"{where}: kink of {math.degrees(turn):.3f} deg to the next geometry"


def _link_continuity(
    road: Road, end: str, target: Road, link: RoadLink, *, pos_tol: float, hdg_tol: float
) -> Iterator[tuple[str, str]]:
    """Road end vs the linked road's contact point, at the linked lanes (module docstring);
    a pair of roads that link each other is reported once."""
    contact: ContactPoint = link.contact_point or ("start" if end == "end" else "end")
    own_end: ContactPoint = "start" if end == "start" else "end"
    back = target.predecessor if contact == "start" else target.successor
    mutual = (
        back is not None
        and back.element_type == "road"
        and back.element_id == road.id
        and back.contact_point in (None, own_end)
    )
    if mutual and (road.id, end) > (target.id, contact):
        return  # the other road reports this joint
    own_lane, other_lane = _linked_lane_pair(road, own_end)
    a = _contact_pose(road, own_end, own_lane)
    b = _contact_pose(target, contact, other_lane if own_lane is not None else None)
    where = f"road {road.id} {end} -> road {target.id} {contact}"
    yield from _joint(where, a, b, pos_tol, hdg_tol, reverse=end == contact)


def _linked_lane_pair(road: Road, end: ContactPoint) -> tuple[int | None, int | None]:
    """(own lane id, linked lane id) of the innermost lane linked at ``end``, or Nones."""
    pairs = [
        (lane.id, to)
        for lane in _lanes(road, end)
        if (to := lane.predecessor if end == "start" else lane.successor) is not None
    ]
    if not pairs:
        return None, None
    return min(pairs, key=lambda p: (abs(p[0]), p[0]))


def _contact_pose(road: Road, end: ContactPoint, lane_id: int | None) -> tuple[float, float, float]:
    """(x, y, hdg) at the road's end: the inner border of ``lane_id`` (None: reference line)."""
    s = np.array([0.0 if end == "start" else road.length_m])
    t = 0.0
    if lane_id is not None and road.lane_sections:
        borders = lane_borders_t(road, s)
        inner = lane_id + 1 if lane_id < 0 else lane_id - 1
        value = float(borders.get(inner, np.array([math.nan]))[0])
        t = value if math.isfinite(value) else 0.0
    xyz = road_xyz(road, s, np.array([t]))[0]
    hdg = float(sample_plan_view(road.plan_view, s)[2][0])
    return float(xyz[0]), float(xyz[1]), hdg
