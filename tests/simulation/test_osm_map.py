"""The simulated OSM map: tags, splits, node spacing and noise, true edges along s."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from lidar2xodr.errors import InputError
from lidar2xodr.geometry import sample_plan_view
from lidar2xodr.io.osm import read_osm
from lidar2xodr.simulation.osm_map import centre_line_t, write_map
from lidar2xodr.simulation.road import RoadSpec, build_road

from .roads import ramps_spec

SPEC = ramps_spec(seed=7)


@pytest.fixture(scope="module")
def road_and_net(tmp_path_factory: pytest.TempPathFactory):  # type: ignore[no-untyped-def]
    road = build_road(SPEC)
    path = tmp_path_factory.mktemp("osm") / "map.osm"
    write_map(road, path)
    return road, read_osm(path)


def test_tags_and_ways(road_and_net) -> None:  # type: ignore[no-untyped-def]
    _road, net = road_and_net
    main = [w for w in net.ways.values() if w.tags["highway"] == "motorway"]
    links = [w for w in net.ways.values() if w.tags["highway"] == "motorway_link"]
    assert len(links) == 2
    for way in main:
        assert way.tags["oneway"] == "yes"
        assert way.tags["ref"] == "A 81"
        assert way.tags["maxspeed"] == "130"
        assert way.tags["shoulder"] in ("right", "no")
    for link in links:
        assert link.tags["lanes"] == "1"
        assert link.tags["oneway"] == "yes"
    lanes = {w.tags["lanes"] for w in main}
    shoulders = {w.tags["shoulder"] for w in main}
    assert lanes == {"3", "2"}
    assert shoulders == {"right", "no"}
    junction = list(net.junction_nodes.values())
    assert len(junction) == 1
    assert junction[0]["ref"] == SPEC.exit_ref
    assert junction[0]["name"] == SPEC.exit_name
    exit_link = next(w for w in links if "destination" in w.tags)
    assert exit_link.node_ids[0] in net.junction_nodes
    assert net.edges[0].country == "DE"


def test_ways_split_where_attributes_change(road_and_net) -> None:  # type: ignore[no-untyped-def]
    road, net = road_and_net
    for way in net.ways.values():
        if way.tags["highway"] != "motorway":
            continue
        lat = np.array([net.nodes[n][0] for n in way.node_ids])
        lon = np.array([net.nodes[n][1] for n in way.node_ids])
        x, y = road.frame.to_xy(lat, lon)
        s, _ = road.to_st(x, y)
        inner = np.linspace(s[0] + 5.0, s[-1] - 5.0, 50)
        counts = road.lane_count(inner)
        assert (counts == int(way.tags["lanes"])).all(), way.id
        has_shoulder = np.array(["shoulder" in road.lane_kinds(v) for v in inner])
        assert (has_shoulder == (way.tags["shoulder"] == "right")).all(), way.id


def test_nodes_sparse_noisy_on_the_centre_line(road_and_net) -> None:  # type: ignore[no-untyped-def]
    road, net = road_and_net
    main_nodes = sorted(
        {n for w in net.ways.values() if w.tags["highway"] == "motorway" for n in w.node_ids}
    )
    lat = np.array([net.nodes[n][0] for n in main_nodes])
    lon = np.array([net.nodes[n][1] for n in main_nodes])
    x, y = road.frame.to_xy(lat, lon)
    s, t = road.to_st(x, y)
    order = np.argsort(s)
    gaps = np.diff(s[order])
    assert gaps.max() <= 155.0
    assert np.median(gaps) >= 25.0
    lateral = np.abs(t - centre_line_t(road, s))
    assert lateral.max() <= 3.05
    assert np.median(lateral) > 0.3  # noise is there


def test_osm_noise_is_the_spec_s(tmp_path: Path) -> None:
    """``RoadSpec.osm_noise_m`` (issue 14: a map whose OSM is within 0.5 m): every node of
    the main way and of the link ways within 0.5 m of the line it was traced from."""
    road = build_road(replace(SPEC, osm_noise_m=(0.0, 0.5)))
    write_map(road, tmp_path / "map.osm")
    net = read_osm(tmp_path / "map.osm")
    ids = {n for w in net.ways.values() if w.tags["highway"] == "motorway" for n in w.node_ids}
    lat, lon = np.array([net.nodes[n][:2] for n in sorted(ids)]).T
    s, t = road.to_st(*road.frame.to_xy(lat, lon))
    assert np.abs(t - centre_line_t(road, s)).max() <= 0.5
    assert road.ramps
    for ramp in road.ramps:
        way = next(w for w in net.ways.values() if w.tags["highway"] == "motorway_link" and (
            ramp.kind == "exit") == (w.tags.get("destination") is not None))  # fmt: skip
        off = way.node_ids[1:] if ramp.kind == "exit" else way.node_ids[:-1]
        lat, lon = np.array([net.nodes[n][:2] for n in off]).T
        x, y = road.frame.to_xy(lat, lon)
        rx, ry, _ = sample_plan_view(
            ramp.road.plan_view, np.arange(0.0, ramp.road.length_m + 0.05, 0.05)
        )
        d = np.hypot(x[:, None] - rx[None], y[:, None] - ry[None]).min(axis=1)
        assert d.max() <= 0.5


def test_edge_at_matches_node_projections(road_and_net) -> None:  # type: ignore[no-untyped-def]
    road, net = road_and_net
    edges = [e for e in net.edges if e.highway == "motorway"]
    assert [e.id for e in edges] == list(road.osm.edge_ids)
    for edge in edges:
        x, y = road.frame.to_xy(
            np.array([edge.from_lat_deg, edge.to_lat_deg]),
            np.array([edge.from_lon_deg, edge.to_lon_deg]),
        )
        s, _ = road.to_st(x, y)
        mid = np.array([(s[0] + s[1]) / 2])
        assert road.edge_at(mid) == [edge.id]


def test_write_map_needs_osm(tmp_path: Path) -> None:
    road = build_road(RoadSpec(seed=8, length_m=600.0))
    road.osm = None
    with pytest.raises(InputError, match="has no OSM map"):
        write_map(road, tmp_path / "m.osm")
