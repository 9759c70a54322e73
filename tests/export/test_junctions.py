"""Ramp junctions (paper III-H): the ramp meets the lane it branches from, and a driven link
way is a road of its own without a placeholder junction."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from lidar2xodr.config import ExportConfig, Profile, load_profile
from lidar2xodr.evaluation.checks import check_continuity, check_links
from lidar2xodr.export import export_map
from lidar2xodr.export.junctions import lateral_sigma_m
from lidar2xodr.geometry import eval_cubics, lane_borders_t, road_xyz, sample_plan_view
from lidar2xodr.io.opendrive import opendrive_to_bytes, write_opendrive
from lidar2xodr.model.opendrive import OpenDrive, Road
from tests.qc import qc_issues

from .scenario import FRAME, LANE_W, Scenario, build


@pytest.fixture(scope="module")
def profile() -> Profile:
    """German rules without the assumed exit / entry lane: the ramp leaves lane -3 here
    (test_aux_lanes.py has the lane)."""
    de = load_profile("de_motorway")
    return de.model_copy(update={"lanes": de.lanes.model_copy(update={"aux_lane_length_m": 0.0})})


def _export(sc: Scenario, profile: Profile) -> OpenDrive:
    return export_map(
        sc.results, sc.segments, sc.network, frame=FRAME, profile=profile, params=ExportConfig()
    )[0]


def _pose(road: Road, s: float, t: float) -> tuple[float, float, float]:
    xyz = road_xyz(road, np.array([s]), np.array([t]))[0]
    return (
        float(xyz[0]),
        float(xyz[1]),
        float(sample_plan_view(road.plan_view, np.array([s]))[2][0]),
    )


@pytest.mark.parametrize("kind", ["exit", "entry"])
def test_ramp_meets_the_inner_border_of_the_lane_it_links(
    kind: str, profile: Profile, tmp_path: Path
) -> None:
    doc = _export(build(ramp=kind), profile)
    roads = {r.id: r for r in doc.roads}
    (ramp,) = [r for r in doc.roads if r.name == f"{kind} ramp at node 103"]
    at_start = kind == "exit"
    link = ramp.predecessor if at_start else ramp.successor
    assert link is not None
    main = roads[link.element_id]
    lane = ramp.lane_sections[0].right[0]
    main_lane = lane.predecessor if at_start else lane.successor
    assert main_lane == -3  # the rightmost of three lanes
    s_main = main.length_m if at_start else 0.0
    t_inner = float(lane_borders_t(main, np.array([s_main]))[main_lane + 1][0])
    assert t_inner == pytest.approx(LANE_W / 2 - 2 * LANE_W, abs=0.05)
    want = _pose(main, s_main, t_inner)
    s_ramp = 0.0 if at_start else ramp.length_m
    ramp_inner = float(lane_borders_t(ramp, np.array([s_ramp]))[0][0])  # lane -1's inner
    got = _pose(ramp, s_ramp, ramp_inner)
    assert math.hypot(got[0] - want[0], got[1] - want[1]) < 1e-6
    assert abs(math.remainder(got[2] - want[2], 2 * math.pi)) < 1e-6
    # the ramp's reference line is its lane's middle: half the contact lane's width inside
    width = t_inner - float(lane_borders_t(main, np.array([s_main]))[main_lane][0])
    assert ramp_inner == pytest.approx(width / 2, abs=1e-9)
    # the ramp starts at the height of the lane's middle (superelevation included)
    z = road_xyz(main, np.array([s_main]), np.array([t_inner - width / 2]))[0][2]
    assert eval_cubics(ramp.elevation, np.array([s_ramp]))[0] == pytest.approx(z, abs=1e-9)
    assert check_links(doc) == []
    assert check_continuity(doc, position_tol_m=1e-5, heading_tol_rad=1e-6) == []
    path = tmp_path / f"{kind}.xodr"
    write_opendrive(doc, path)
    assert qc_issues(path) == []


def test_ramp_off_the_lane_border_fails_the_continuity_check(profile: Profile) -> None:
    doc = _export(build(ramp="entry"), profile)
    k = next(i for i, r in enumerate(doc.roads) if r.name == "entry ramp at node 103")
    ramp = doc.roads[k]
    moved = replace(ramp, plan_view=tuple(replace(g, x_m=g.x_m + 0.01) for g in ramp.plan_view))
    roads = (*doc.roads[:k], moved, *doc.roads[k + 1 :])
    assert ramp.successor is not None and ramp.predecessor is not None
    assert check_continuity(replace(doc, roads=roads)) == [
        f"road {ramp.id} end -> road {ramp.successor.element_id} start: gap of 10.0 mm to the "
        "next geometry",
        f"road {ramp.id} start -> road {ramp.predecessor.element_id} end: gap of 10.0 mm to the "
        "next geometry",
    ]


@pytest.mark.parametrize("kind", ["exit", "entry"])
def test_driven_link_way_is_a_road_without_placeholder_junction(
    kind: str, profile: Profile
) -> None:
    sc = build(ramp=kind, link_driven=True)
    assert any(s.edge.connects_exit or s.edge.connects_entry for s in sc.segments)
    doc = _export(sc, profile)
    assert doc.junctions == ()
    assert [r.name for r in doc.roads if "ramp" in r.name] == []
    assert "way 30" in [r.name for r in doc.roads]
    assert all(r.junction == "-1" for r in doc.roads)
    assert check_links(doc) == [] and check_continuity(doc) == []


def test_no_ramp_where_the_network_lacks_the_link_way(profile: Profile) -> None:
    """Edge flags alone say a ramp is there but not where it goes: no guessed ramp."""
    sc = build(ramp="entry")
    ways = {k: w for k, w in sc.network.ways.items() if k != 30}
    sc = replace(sc, network=replace(sc.network, ways=ways))
    assert any(s.edge.connects_entry for s in sc.segments)
    doc = _export(sc, profile)
    assert doc.junctions == ()
    assert [r.name for r in doc.roads if "ramp" in r.name] == []
    assert check_links(doc) == [] and check_continuity(doc) == []


@pytest.mark.parametrize("kind", ["exit", "entry"])
def test_carla_drives_onto_and_off_the_ramp(kind: str, profile: Profile) -> None:
    """CARLA's own OpenDRIVE parser (client side, no server) reads the junction, has no
    waypoint jumps, and routes from the main road's rightmost lane onto the exit ramp (from
    the entry ramp onto the main road)."""
    carla = pytest.importorskip("carla")
    doc = _export(build(ramp=kind), profile)
    xodr = opendrive_to_bytes(doc).decode()
    town = carla.Map(f"ramp_{kind}", xodr)
    waypoints = town.generate_waypoints(2.0)
    ramp_ids = {int(r.id) for r in doc.roads if "ramp" in r.name}
    assert {w.road_id for w in waypoints} >= ramp_ids
    for w in waypoints:
        for n in w.next(2.0):
            assert w.transform.location.distance(n.transform.location) < 3.0, (
                w.road_id,
                w.lane_id,
                w.s,
            )
    (k,) = [r for r in doc.roads if r.name == f"{kind} ramp at node 103"]
    link = k.predecessor if kind == "exit" else k.successor
    assert link is not None
    road_from = int(link.element_id) if kind == "exit" else next(iter(ramp_ids - {int(k.id)}))
    starts = [
        w
        for w in waypoints
        if w.road_id == road_from and w.lane_id == (-3 if kind == "exit" else -1)
    ]
    reached: set[int] = set()
    frontier = starts[-1:] if kind == "exit" else starts[:1]
    for _ in range(200):
        frontier = [n for w in frontier for n in w.next(2.0)]
        reached |= {w.road_id for w in frontier}
    assert int(k.id) in reached


def test_osm_node_noise_is_measured_on_the_carriageway() -> None:
    """The sigma the ramp fit weighs link way nodes by (issue 14): nodes traced 0.3 m (RMS)
    beside a curved carriageway, all 0.5 m to its left (a mapper's habit, not noise), a few
    on another road 12 m away and a few beyond the line's ends, which do not count."""
    rng = np.random.default_rng(4)
    a = np.linspace(0.0, 0.5, 501)  # 400 m of an 800 m radius
    line = np.stack([800.0 * np.sin(a), 800.0 - 800.0 * np.cos(a)], axis=1)
    on = rng.uniform(0.02, 0.48, 200)
    left = np.stack([-np.sin(on), np.cos(on)], axis=1)
    centre = np.stack([800.0 * np.sin(on), 800.0 - 800.0 * np.cos(on)], axis=1)
    nodes = centre + left * (0.5 + rng.normal(0.0, 0.3, on.size))[:, None]
    other = centre[:5] - left[:5] * 12.0
    beyond = np.array([[-30.0, 0.0], [-50.0, 1.0]])
    sigma, count = lateral_sigma_m(
        line, np.vstack([nodes, other, beyond]), max_offset_m=ExportConfig().ramp_osm_max_offset_m
    )
    assert count == 200
    assert sigma == pytest.approx(0.3, rel=0.15)
    assert lateral_sigma_m(line, np.zeros((0, 2)), max_offset_m=5.0) == (
        pytest.approx(math.nan, nan_ok=True),
        0,
    )
