"""The OSM-only baseline (evaluation/baseline.py): lane-offset rule, geometry, simulated map."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from lidar2xodr.config import ExportConfig, Profile, load_profile
from lidar2xodr.errors import OsmError
from lidar2xodr.evaluation.baseline import (
    baseline_segments,
    lane_widths_m,
    left_lane_shift_m,
)
from lidar2xodr.evaluation.metrics import evaluate_maps
from lidar2xodr.geo import LocalFrame
from lidar2xodr.geometry import sample_plan_view
from lidar2xodr.io.opendrive import read_opendrive, write_opendrive
from lidar2xodr.io.osm import read_osm, write_osm
from lidar2xodr.model import FloatArray, OsmNetwork, OsmWay
from lidar2xodr.model.opendrive import OpenDrive
from lidar2xodr.pipeline.baseline import osm_baseline

FRAME = LocalFrame(48.7, 9.1)
DE = load_profile("de_motorway")
PARAMS = ExportConfig()
SHIFT_3_LANES_M = (3.75 + 3.75 + 3.50) / 2 - 3.75 / 2  # carriageway centre -> left lane middle


def _network(
    tmp_path: Path, ways: list[tuple[list[tuple[float, float]], dict[str, str]]]
) -> OsmNetwork:
    """Write ways given as map-frame (x, y) node lists with tags, read them back."""
    nodes: dict[int, tuple[float, float, dict[str, str]]] = {}
    out: list[OsmWay] = []
    ids: dict[tuple[float, float], int] = {}
    for k, (points, tags) in enumerate(ways):
        node_ids = []
        for x, y in points:
            if (x, y) not in ids:
                ids[(x, y)] = len(ids) + 1
                lat, lon = FRAME.to_latlon(np.array([x]), np.array([y]))
                nodes[ids[(x, y)]] = (float(lat[0]), float(lon[0]), {})
            node_ids.append(ids[(x, y)])
        out.append(OsmWay(100 + k, tuple(node_ids), {"highway": "motorway", **tags}))
    path = tmp_path / "map.osm"
    write_osm(path, nodes=nodes, ways=tuple(out))
    return read_osm(path, country="DE")


def _line_points(doc: OpenDrive, step_m: float = 1.0) -> FloatArray:
    parts = []
    for road in doc.roads:
        if road.junction not in (None, "-1", ""):
            continue
        s = np.arange(0.0, road.length_m, step_m)
        x, y, _ = sample_plan_view(road.plan_view, s)
        parts.append(np.column_stack([x, y]))
    return np.vstack(parts)


def _lateral(points: FloatArray, origin: FloatArray, heading_rad: float) -> FloatArray:
    """Signed distance (left positive) of points from the line through origin."""
    d = points - origin
    return np.asarray(math.cos(heading_rad) * d[:, 1] - math.sin(heading_rad) * d[:, 0])


# --------------------------------------------------------------------------- the offset rule
def test_left_lane_shift_follows_lanes_and_profile(tmp_path: Path) -> None:
    net = _network(
        tmp_path,
        [
            ([(0.0, 0.0), (100.0, 0.0)], {"oneway": "yes", "lanes": "3", "shoulder": "right"}),
            ([(100.0, 0.0), (200.0, 0.0)], {"oneway": "yes", "lanes": "1"}),
            ([(200.0, 0.0), (300.0, 0.0)], {"highway": "motorway_link", "oneway": "yes"}),
            ([(0.0, 50.0), (100.0, 50.0)], {"lanes": "4"}),
        ],
    )
    by_way = {e.way_id: e for e in net.edges}
    assert left_lane_shift_m(by_way[100], DE) == pytest.approx(SHIFT_3_LANES_M)  # 3.625 m
    assert left_lane_shift_m(by_way[101], DE) == 0.0
    assert left_lane_shift_m(by_way[102], DE) == 0.0
    assert lane_widths_m(by_way[102], DE).tolist() == [DE.lanes.link_lane_width_m]
    # a two-way road: its line is the centre, the left lane of each direction is right of it
    assert left_lane_shift_m(by_way[103], DE, two_way=True) == pytest.approx(-3.75 / 2)
    assert lane_widths_m(by_way[100], DE).tolist() == [3.75, 3.75, 3.50]


# --------------------------------------------------------------------------- geometry
def test_straight_way_gives_the_left_lane_middle(tmp_path: Path) -> None:
    hdg = math.radians(30.0)
    pts = [(k * 100 * math.cos(hdg), k * 100 * math.sin(hdg)) for k in range(6)]
    net = _network(tmp_path, [(pts, {"oneway": "yes", "lanes": "3"})])
    doc = osm_baseline(net, frame=FRAME, profile=DE, params=PARAMS)
    line = _line_points(doc)
    offset = _lateral(line, np.zeros(2), hdg)
    assert np.abs(offset - SHIFT_3_LANES_M).max() < 0.01
    assert sum(r.length_m for r in doc.roads) == pytest.approx(500.0, abs=0.5)
    assert doc.header.geo_reference is not None
    assert "+lat_0=48.7" in doc.header.geo_reference


def test_arc_is_smooth_without_overshoot(tmp_path: Path) -> None:
    """Noise-free nodes on a left curve R = 800 m: the line keeps to R - shift."""
    radius = 800.0
    angles = np.arange(0, 11) * 90.0 / radius  # nodes 90 m apart
    pts = [(radius * math.sin(a), radius * (1 - math.cos(a))) for a in angles]
    net = _network(tmp_path, [(pts, {"oneway": "yes", "lanes": "3"})])
    doc = osm_baseline(net, frame=FRAME, profile=DE, params=PARAMS)
    line = _line_points(doc)
    r = np.hypot(line[:, 0], line[:, 1] - radius)
    assert np.abs(r - (radius - SHIFT_3_LANES_M)).max() < 0.05


def test_lane_drop_keeps_the_line_continuous(tmp_path: Path) -> None:
    """OSM's centre line jumps where the right lane ends; the left lane middle does not."""
    three = [(x, 0.0) for x in (0.0, 100.0, 200.0, 300.0)]
    centre_2 = SHIFT_3_LANES_M - (3.75 + 3.50) / 2 + 3.75 / 2  # y of the 2-lane centre line
    # the split node lies on the centre line of the way that starts there (osm_map.py)
    three[-1] = (300.0, centre_2)
    two = [(300.0, centre_2), *((x, centre_2) for x in (400.0, 500.0, 600.0))]
    net = _network(
        tmp_path,
        [(three, {"oneway": "yes", "lanes": "3"}), (two, {"oneway": "yes", "lanes": "2"})],
    )
    results, segments = baseline_segments(net, frame=FRAME, profile=DE)
    assert [s.id for s in segments] == [f"w100-e{k}-f" for k in range(3)] + [
        f"w101-e{k}-f" for k in range(3)
    ]
    starts = [s.passes[0].start_ns for s in segments]
    assert starts == sorted(starts)
    points = np.vstack([r.reference_m for r in results])
    assert np.abs(points[:, 1] - SHIFT_3_LANES_M).max() < 0.01
    assert np.abs(np.diff(points[:, 1])).max() < 0.01  # no jump between points 0.5 m apart
    doc = osm_baseline(net, frame=FRAME, profile=DE, params=PARAMS)
    assert len(doc.roads) == 2
    assert doc.roads[0].successor is not None
    assert [len(sec.right) for sec in doc.roads[1].lane_sections][-1] == 2


def test_round_trip_through_the_writer(tmp_path: Path) -> None:
    pts = [(k * 120.0, 0.02 * k * k) for k in range(5)]
    net = _network(tmp_path, [(pts, {"oneway": "yes", "lanes": "2"})])
    doc = osm_baseline(net, frame=FRAME, profile=DE, params=PARAMS)
    path = tmp_path / "baseline.xodr"
    write_opendrive(doc, path)
    again = read_opendrive(path)
    ev = evaluate_maps(again, doc, step_m=1.0, coverage_radius_m=1.0)
    assert ev.rmse_m < 1e-3
    assert ev.coverage > 0.99


# --------------------------------------------------------------------------- errors
def test_unknown_way_ids_raise(tmp_path: Path) -> None:
    net = _network(tmp_path, [([(0.0, 0.0), (100.0, 0.0)], {"oneway": "yes"})])
    with pytest.raises(OsmError, match=r"ways \[999\] not in the network"):
        osm_baseline(net, frame=FRAME, profile=DE, params=PARAMS, way_ids=[999])


def test_no_edges_raise(tmp_path: Path) -> None:
    net = _network(tmp_path, [([(0.0, 0.0), (100.0, 0.0)], {"oneway": "yes"})])
    with pytest.raises(OsmError, match="no edge to build a baseline from"):
        osm_baseline(net, frame=FRAME, profile=DE, params=PARAMS, way_ids=[])


def test_bad_smoothing_raises(tmp_path: Path) -> None:
    net = _network(tmp_path, [([(0.0, 0.0), (100.0, 0.0)], {"oneway": "yes"})])
    with pytest.raises(OsmError, match=r"nodes_per_knot \(0\) must be >= 1"):
        baseline_segments(net, frame=FRAME, profile=DE, nodes_per_knot=0)


def test_dense_knots_still_fit(tmp_path: Path) -> None:
    """A knot at every node would leave more coefficients than nodes: thinned, not failed."""
    pts = [(k * 50.0, 0.0) for k in range(8)]
    net = _network(tmp_path, [(pts, {"oneway": "yes", "lanes": "1"})])
    results, _ = baseline_segments(net, frame=FRAME, profile=DE, nodes_per_knot=1)
    assert (
        np.abs(np.vstack([r.reference_m for r in results])[:, 1]).max() < 0.02
    )  # OSM stores 7 decimals (1 cm)


# --------------------------------------------------------------------------- simulated map
@pytest.fixture(scope="module")
def simulated(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, Profile]:
    """map.osm and ground_truth.xodr of a 1 km 'ramps' road (the simulator's files)."""
    from lidar2xodr.simulation.osm_map import write_map
    from lidar2xodr.simulation.road import build_road
    from lidar2xodr.simulation.scenarios import get_scenario

    scenario = get_scenario("ramps", length_km=1.0)
    road = build_road(scenario.road)
    out = tmp_path_factory.mktemp("sim")
    write_map(road, out / "map.osm")
    write_opendrive(road.odr, out / "ground_truth.xodr")
    return out / "map.osm", out / "ground_truth.xodr", load_profile(scenario.road.profile)


def test_baseline_of_a_simulated_map_is_worse_than_lidar_but_sane(
    simulated: tuple[Path, Path, Profile],
) -> None:
    osm, truth, profile = simulated
    net = read_osm(osm)
    lat, lon = zip(*net.nodes.values(), strict=True)
    frame = LocalFrame.around(lat, lon)
    doc = osm_baseline(net, frame=frame, profile=profile, params=PARAMS)
    reference = read_opendrive(truth)
    # a wide radius so that every baseline sample counts (1 m would hide its errors)
    ev = evaluate_maps(doc, reference, step_m=0.5, coverage_radius_m=5.0)
    assert 0.3 < ev.rmse_m < 5.0
    assert ev.coverage > 0.8
    assert ev.evaluated_length_m > 800.0
    assert sum(r.name.startswith("way ") for r in doc.roads) >= 3  # carriageway and ramps
