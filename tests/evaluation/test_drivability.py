"""The CARLA-style drivability check (issue 14 item 5): crafted documents and a simulated map."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest

from lidar2xodr.errors import InputError
from lidar2xodr.evaluation.drivability import BROKEN, JOINT, JUMP, check_drivability
from lidar2xodr.model.opendrive import (
    Connection,
    Cubic,
    Junction,
    LaneLink,
    Line,
    OpenDrive,
    Road,
    RoadLink,
)
from tests.evaluation.crafted import LANE_W, chain_doc, lane_off_doc, linked_section


def test_clean_chain_has_nothing() -> None:
    result = check_drivability(chain_doc([(115.0, 0.0), (70.0, 0.0), (115.0, 0.0)]))
    assert result.problems == ()
    assert result.joints == 4  # two road joints, two lanes each, counted once
    assert result.lane_pieces == 6
    assert result.limit_m == pytest.approx(3.0)


def test_lane_wide_offset_at_the_joints_is_reported() -> None:
    result = check_drivability(lane_off_doc(70.0))
    found = [(p.kind, p.road_id, p.lane_id, p.s_m, p.to_road_id) for p in result.problems]
    assert found == [
        (JOINT, "1", -1, 115.0, "2"),
        (JOINT, "1", -2, 115.0, "2"),
        (JOINT, "2", -1, 70.0, "3"),
        (JOINT, "2", -2, 70.0, "3"),
    ]
    # samples a step apart across the joint: hypot(step, lane width)
    assert result.problems[0].jump_m == pytest.approx(math.hypot(2.0, LANE_W))


def test_an_offset_within_the_step_limit_passes() -> None:
    """1.5 x 2 m: a 2 m sideways step gives hypot(2, 2) = 2.83 m, below the limit."""
    assert check_drivability(lane_off_doc(70.0, shift_m=-2.0)).problems == ()
    assert len(check_drivability(lane_off_doc(70.0, shift_m=-2.0), step_m=1.0).problems) == 4


def test_s_bend_of_the_lane_offset_inside_a_road() -> None:
    """laneOffset moving a lane to the right within 2 m: every lane jumps there."""
    doc = chain_doc([(300.0, 0.0)])
    length = 2.0
    bend = (
        Cubic(0.0, 0.0),
        Cubic(100.0, 0.0, 0.0, -3 * LANE_W / length**2, 2 * LANE_W / length**3),
        Cubic(100.0 + length, -LANE_W),
    )
    road = replace(doc.roads[0], lane_offset=bend)
    result = check_drivability(replace(doc, roads=(road,)))
    assert [(p.kind, p.lane_id, p.s_m) for p in result.problems] == [
        (JUMP, -1, 100.0),
        (JUMP, -2, 100.0),
    ]
    assert result.problems[0].message() == (
        "road 1 lane -1 s=100.0 m: consecutive samples 4.25 m apart"
    )


def _junction_doc(connecting_y_m: float) -> OpenDrive:
    """Road 1 (100 m) -> junction 9 (connecting road 10, 20 m) -> road 2 (100 m)."""
    section = linked_section(predecessor=True, successor=True)
    first = Road(
        "1",
        100.0,
        (Line(0.0, 0.0, 0.0, 0.0, 100.0),),
        (linked_section(predecessor=False, successor=False),),
        successor=RoadLink("junction", "9"),
    )
    connecting = Road(
        "10",
        20.0,
        (Line(0.0, 100.0, connecting_y_m, 0.0, 20.0),),
        (section,),
        junction="9",
        predecessor=RoadLink("road", "1", "end"),
        successor=RoadLink("road", "2", "start"),
    )
    second = Road(
        "2",
        100.0,
        (Line(0.0, 120.0, 0.0, 0.0, 100.0),),
        (linked_section(predecessor=False, successor=False),),
        predecessor=RoadLink("junction", "9"),
    )
    links = (LaneLink(-1, -1), LaneLink(-2, -2))
    junction = Junction("9", (Connection("0", "1", "10", "start", links),))
    return replace(
        chain_doc([(1.0, 0.0)]), roads=(first, connecting, second), junctions=(junction,)
    )


def test_junction_connections_are_followed() -> None:
    assert check_drivability(_junction_doc(0.0)).problems == ()
    result = check_drivability(_junction_doc(-LANE_W))
    found = [(p.road_id, p.lane_id, p.to_road_id) for p in result.problems]
    assert found == [("1", -1, "10"), ("1", -2, "10"), ("10", -1, "2"), ("10", -2, "2")]


def test_broken_links() -> None:
    doc = chain_doc([(100.0, 0.0), (100.0, 0.0)])
    first, second = doc.roads
    lanes = (
        replace(first.lane_sections[0].right[0], successor=-5),
        first.lane_sections[0].right[1],
    )
    first = replace(first, lane_sections=(replace(first.lane_sections[0], right=lanes),))
    second = replace(second, successor=RoadLink("junction", "missing"))
    second_lanes = tuple(replace(ln, successor=ln.id) for ln in second.lane_sections[0].right)
    second = replace(second, lane_sections=(replace(second.lane_sections[0], right=second_lanes),))
    result = check_drivability(replace(doc, roads=(first, second)))
    assert [p.kind for p in result.problems] == [BROKEN, BROKEN, BROKEN]
    assert result.problems[0].message() == (
        "road 1 lane -1 s=100.0 m: link to lane -5 of road 2 does not resolve"
    )
    assert result.problems[1].message() == (
        "road 2 lane -1 s=100.0 m: link to lane -1 of junction missing does not resolve"
    )
    assert math.isnan(result.problems[0].jump_m)


def test_bad_parameters() -> None:
    doc = chain_doc([(100.0, 0.0)])
    with pytest.raises(InputError, match=r"drivability step_m \(0\.0\) must be > 0"):
        check_drivability(doc, step_m=0.0)
    with pytest.raises(InputError, match=r"and jump_factor \(1\.0\) > 1"):
        check_drivability(doc, jump_factor=1.0)


@pytest.fixture(scope="module")
def ramps_truth() -> OpenDrive:
    """The simulator's ground truth of its ramps scenario: lane sections, an exit and an
    entry as direct junctions."""
    from lidar2xodr.simulation.road import build_road
    from lidar2xodr.simulation.scenarios import get_scenario

    return build_road(get_scenario("ramps", length_km=1.4).road).odr


def test_simulated_map_is_drivable(ramps_truth: OpenDrive) -> None:
    result = check_drivability(ramps_truth)
    assert result.problems == ()
    assert result.joints > 10
    assert ramps_truth.junctions


def test_simulated_map_with_a_road_a_lane_off(ramps_truth: OpenDrive) -> None:
    """The main road between the two junctions moved a lane to the right (laneOffset): the
    check finds it at both junctions, in every lane that continues through them."""
    middle = next(r for r in ramps_truth.roads if r.predecessor and r.successor)
    offset = tuple(replace(c, a=c.a - LANE_W) for c in middle.lane_offset) or (Cubic(0.0, -LANE_W),)
    moved = replace(middle, lane_offset=offset)
    roads = tuple(moved if r.id == middle.id else r for r in ramps_truth.roads)
    doc = replace(ramps_truth, roads=roads)
    result = check_drivability(doc)
    assert {p.kind for p in result.problems} == {JOINT}
    assert len(result.problems) == 6  # three through lanes, at both junctions
    assert middle.predecessor is not None
    assert middle.successor is not None
    junctions = {j.id: j for j in ramps_truth.junctions}
    before = junctions[middle.predecessor.element_id].connections
    after = junctions[middle.successor.element_id].connections
    incoming = {c.incoming_road for c in before if c.linked_road == middle.id}
    outgoing = {c.linked_road for c in after if c.incoming_road == middle.id}
    expected = {(r, middle.id) for r in incoming} | {(middle.id, r) for r in outgoing}
    assert {(p.road_id, p.to_road_id) for p in result.problems} == expected
    assert len(expected) == 2
