"""Link and continuity checks find what the ASAM checker misses."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from lidar2xodr.evaluation.checks import check_continuity, check_links
from lidar2xodr.geometry import sample_plan_view
from lidar2xodr.model.opendrive import (
    Connection,
    Cubic,
    Junction,
    LaneLink,
    Line,
    OpenDrive,
    ParamPoly3,
    RoadLink,
)
from tests.io.test_opendrive import two_road_doc


def _with_road(doc: OpenDrive, index: int, **changes: object) -> OpenDrive:
    roads = list(doc.roads)
    roads[index] = replace(roads[index], **changes)  # type: ignore[arg-type]
    return replace(doc, roads=tuple(roads))


def test_valid_doc_has_no_problems() -> None:
    doc = two_road_doc()
    assert check_links(doc) == []
    assert check_continuity(doc) == []


def test_dangling_road_link() -> None:
    doc = _with_road(two_road_doc(), 0, successor=RoadLink("road", "99", "start"))
    assert check_links(doc) == [
        "road 1: successor: road 99 does not exist",
        "road 2: predecessor: road 1 does not link back at its end",
    ]


def test_link_problems() -> None:
    doc = two_road_doc()
    cases = {
        "road 1: successor: junction 4 does not exist": _with_road(
            doc, 0, successor=RoadLink("junction", "4")
        ),
        "road 2: predecessor: road 1 without contactPoint": _with_road(
            doc, 1, predecessor=RoadLink("road", "1")
        ),
        "road 1: successor: road 2 does not link back at its start": _with_road(
            doc, 1, predecessor=None
        ),
        "road 1: successor: road 2 links back to the start, not the end": _with_road(
            doc, 1, predecessor=RoadLink("road", "1", "start")
        ),
        "road id '1' is used more than once": replace(doc, roads=(doc.roads[0], doc.roads[0])),
    }
    for message, bad in cases.items():
        assert message in check_links(bad), message


def test_dangling_lane_link() -> None:
    doc = two_road_doc()
    section = doc.roads[0].lane_sections[0]
    lane = replace(section.right[1], successor=-3)
    bad = _with_road(doc, 0, lane_sections=(replace(section, right=(section.right[0], lane)),))
    assert check_links(bad) == [
        "road 1: successor: lane -2 links to lane -3, missing at the start of road 2"
    ]
    no_link = _with_road(doc, 0, successor=None)
    assert "road 1: successor: lane -1 links to lane -1 but the road has no successor" in (
        check_links(no_link)
    )


def test_lane_links_between_sections() -> None:
    doc = two_road_doc()
    section = doc.roads[0].lane_sections[0]
    first = replace(section, right=(replace(section.right[0], successor=-5), section.right[1]))
    second = replace(section, s_m=50.0, right=(replace(section.right[0], predecessor=-7),))
    bad = _with_road(doc, 0, lane_sections=(first, second))
    problems = check_links(bad)
    assert "road 1: laneSection s=0: lane -1: successor lane -5 missing" in problems
    assert "road 1: laneSection s=50: lane -1: predecessor lane -7 missing" in problems


def test_junction_links() -> None:
    doc = two_road_doc()
    conn = Connection("0", "1", "2", "start", (LaneLink(-1, -1), LaneLink(-4, -9)))
    ghost = Connection("1", "8", "9", "start", ())
    doc = replace(doc, junctions=(Junction("5", (conn, ghost)),))
    problems = check_links(doc)
    assert "junction 5: connection 0: incoming road 1 does not link to it" in problems
    assert "junction 5: connection 0: road 2 is not in the junction" in problems
    assert "junction 5: connection 0: laneLink from lane -4 missing in road 1" in problems
    assert "junction 5: connection 0: laneLink to lane -9 missing at the start of road 2" in (
        problems
    )
    assert "junction 5: connection 1: incoming road '8' does not exist" in problems
    assert "junction 5: connection 1: road '9' does not exist" in problems
    end = replace(conn, contact_point="end", lane_links=())
    problems = check_links(replace(doc, junctions=(Junction("5", (end,)),)))
    assert "junction 5: connection 0: road 2 successor is not the incoming road 1" in problems


def test_continuity_problems() -> None:
    doc = two_road_doc()
    line, arc = doc.roads[0].plan_view
    moved = replace(arc, x_m=arc.x_m + 0.01)
    assert check_continuity(_with_road(doc, 0, plan_view=(line, moved))) == [
        "road 1: geometry s=0.000: gap of 10.0 mm to the next geometry",
        "road 1 end -> road 2 start: gap of 10.0 mm to the next geometry",
    ]
    turned = replace(arc, hdg_rad=math.radians(0.5))
    assert check_continuity(_with_road(doc, 0, plan_view=(line, turned)))[0] == (
        "road 1: geometry s=0.000: kink of -0.500 deg to the next geometry"
    )
    late = replace(arc, s_m=101.0)
    assert (
        "road 1: geometry s=0.000: s + length = 100.0000 but the next geometry starts at "
        "s=101.0000" in check_continuity(_with_road(doc, 0, plan_view=(line, late)))
    )
    assert check_continuity(_with_road(doc, 0, length_m=10.0))[0].startswith(
        "road 1: length 10.0000 but the geometries end at s=150.0000"
    )
    shifted = _with_road(doc, 0, plan_view=(replace(line, s_m=0.5), arc))
    assert "road 1: first geometry starts at s=0.5, not 0" in check_continuity(shifted)
    # exactly 0, whatever the tolerance: CARLA's parser segfaults on a road starting at 1e-14
    tiny = _with_road(doc, 0, plan_view=(replace(line, s_m=1.4e-14), arc))
    assert "road 1: first geometry starts at s=1.4e-14, not 0" in check_continuity(tiny)


def test_param_poly3_length_and_road_joints() -> None:
    doc = two_road_doc()
    spiral, pp = doc.roads[1].plan_view
    assert isinstance(pp, ParamPoly3)
    longer = replace(pp, u=(0.0, pp.u[1] * 1.001, 0.0, 0.0))
    problems = check_continuity(_with_road(doc, 1, plan_view=(spiral, longer)))
    assert len(problems) == 1
    assert problems[0].startswith("road 2: geometry s=60.000: paramPoly3 length 80.0000 m but arc")
    away = replace(spiral, y_m=spiral.y_m + 0.5)
    problems = check_continuity(_with_road(doc, 1, plan_view=(away, pp)))
    assert problems[0] == "road 1 end -> road 2 start: gap of 500.0 mm to the next geometry"


@pytest.mark.parametrize("tol", [0.0001, 0.02])
def test_tolerances_apply(tol: float) -> None:
    doc = two_road_doc()
    line, arc = doc.roads[0].plan_view
    moved = replace(arc, x_m=arc.x_m + 0.005)
    problems = check_continuity(_with_road(doc, 0, plan_view=(line, moved)), position_tol_m=tol)
    assert bool(problems) == (tol < 0.005)


def test_reversed_contact_is_continuous() -> None:
    """Road 2 drawn backwards, linked end to end, is continuous (heading turned by pi)."""
    doc = two_road_doc()
    one = replace(
        doc.roads[0],
        plan_view=(Line(0.0, 0.0, 0.0, 0.0, 100.0),),
        length_m=100.0,
        successor=RoadLink("road", "2", "end"),
    )
    two = replace(
        doc.roads[1],
        plan_view=(Line(0.0, 150.0, 0.0, math.pi, 50.0),),
        length_m=50.0,
        predecessor=None,
        successor=RoadLink("road", "1", "end"),
    )
    assert check_continuity(replace(doc, roads=(one, two))) == []
    off = replace(two, plan_view=(Line(0.0, 150.0, 1.0, math.pi, 50.0),))
    assert check_continuity(replace(doc, roads=(one, off))) == [
        "road 1 end -> road 2 end: gap of 1000.0 mm to the next geometry"
    ]


def _sideways_doc(ramp_id: str, t_m: float) -> OpenDrive:
    """Road 1 ends at junction 9; connecting road ``ramp_id`` continues its lane -2 and
    starts ``t_m`` to the left of road 1's end (the inner border of lane -2 is at -3.75)."""
    doc = two_road_doc()
    one = replace(doc.roads[0], successor=RoadLink("junction", "9"))
    x, y, hdg = (float(v[0]) for v in sample_plan_view(one.plan_view, np.array([one.length_m])))
    section = one.lane_sections[0]
    lane = replace(section.right[0], predecessor=-2, successor=None)
    ramp = replace(
        doc.roads[1],
        id=ramp_id,
        junction="9",
        plan_view=(Line(0.0, x - math.sin(hdg) * t_m, y + math.cos(hdg) * t_m, hdg, 40.0),),
        length_m=40.0,
        lane_sections=(replace(section, right=(lane,)),),
        predecessor=RoadLink("road", "1", "end"),
    )
    conn = Connection("0", "1", ramp_id, "start", (LaneLink(-2, -1),))
    return replace(doc, roads=(one, ramp), junctions=(Junction("9", (conn,)),))


@pytest.mark.parametrize("ramp_id", ["0", "2"])
def test_sideways_connecting_road_is_checked_at_the_lane_it_continues(ramp_id: str) -> None:
    """A ramp continuing lane -2 starts on the inner border of lane -2, not on road 1's
    reference line; the link is checked whatever the ids (road 1 links to the junction)."""
    assert check_links(_sideways_doc(ramp_id, -3.75)) == []
    assert check_continuity(_sideways_doc(ramp_id, -3.75)) == []
    assert check_continuity(_sideways_doc(ramp_id, 0.0)) == [
        f"road {ramp_id} start -> road 1 end: gap of 3750.0 mm to the next geometry"
    ]


def test_lane_offset_jump_between_linked_roads_is_a_gap() -> None:
    """Reference lines that meet but lanes that jump (laneOffset 0 -> 0.2 m) are a gap."""
    doc = _with_road(two_road_doc(), 1, lane_offset=(Cubic(0.0, 0.2),))
    assert check_continuity(doc) == [
        "road 1 end -> road 2 start: gap of 200.0 mm to the next geometry"
    ]
