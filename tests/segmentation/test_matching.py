"""Map matching on the crafted network: parallel carriageway, overpasses, an exit (III-B)."""

from __future__ import annotations

import logging
from typing import TypedDict

import numpy as np
import pytest

from lidar2xodr.config import SegmentationConfig
from lidar2xodr.model import OsmNetwork, PoseSeries
from lidar2xodr.segmentation.matching import MatchResult, edge_level, match_trajectory
from tests.segmentation import synthetic
from tests.segmentation.synthetic import FRAME, edge_index

PARAMS = SegmentationConfig()


class _Own(TypedDict, total=False):
    """match_trajectory's keyword parameters that are not config fields."""

    along_weight: float
    branch_penalty_m: float


def match(poses: PoseSeries, net: OsmNetwork, **changes: float) -> MatchResult:
    """Match with the config defaults; ``changes`` to config fields or to ``_Own``."""
    own = _Own()
    if "along_weight" in changes:
        own["along_weight"] = changes.pop("along_weight")
    if "branch_penalty_m" in changes:
        own["branch_penalty_m"] = changes.pop("branch_penalty_m")
    p = PARAMS.model_copy(update=changes)
    return match_trajectory(
        poses,
        net,
        FRAME,
        radius_m=p.match_radius_m,
        heading_tolerance_deg=p.heading_tolerance_deg,
        distance_weight=p.distance_weight,
        heading_weight_m_per_rad=p.heading_weight_m_per_rad,
        continuity_penalty_m=p.continuity_penalty_m,
        layer_penalty_m=p.layer_penalty_m,
        continuity_gap_s=p.continuity_gap_s,
        **own,
    )


def true_main_edges(net: OsmNetwork, x_m: np.ndarray) -> np.ndarray:
    return np.array([edge_index(net, 1, min(int(x // 200), 4)) for x in x_m])


def test_eastbound_matches_its_own_carriageway_under_both_overpasses() -> None:
    net = synthetic.network()
    poses, _ = synthetic.drive([(0.05, 0.0), (1000.0, 0.0)], noise_m=0.5, yaw_noise_deg=1.0, seed=1)
    result = match(poses, net)
    truth = true_main_edges(net, poses.position_m[:, 0])
    assert result.unmatched_count == 0
    np.testing.assert_array_equal(result.edge_index, truth)
    assert np.nanmax(result.distance_m) < 3.0


def test_westbound_four_metres_away_matches_the_opposite_carriageway() -> None:
    net = synthetic.network()
    poses, _ = synthetic.drive([(1000.0, 4.0), (0.0, 4.0)], noise_m=0.5, seed=2)
    result = match(poses, net)
    ways = {net.edges[i].way_id for i in result.edge_index}
    assert ways == {2}
    assert result.matched_share == 1.0


def test_shallow_overpass_is_not_taken_without_layer_and_continuity() -> None:
    """Without the continuity and layer terms the 20 degree bridge would win where it is
    closer; with them the main carriageway is kept (rule 4 of the module docstring)."""
    net = synthetic.network()
    # drive 1.5 m north of the main line: near x = 470 the bridge line is closer
    poses, _ = synthetic.drive([(300.0, 1.5), (650.0, 1.5)])
    loose = match(
        poses, net, continuity_penalty_m=0.0, layer_penalty_m=0.0, heading_weight_m_per_rad=0.0
    )
    strict = match(poses, net)
    bridge = {i for i, e in enumerate(net.edges) if e.way_id == 4}
    assert bridge & set(loose.edge_index.tolist())
    assert not bridge & set(strict.edge_index.tolist())
    assert {net.edges[i].way_id for i in strict.edge_index} == {1}


def test_exit_matched_to_the_link_and_exact_away_from_the_junction() -> None:
    net = synthetic.network()
    path = [(0.0, 0.0), (600.0, 0.0), (800.0, -30.0), (1000.0, -80.0)]
    poses, s = synthetic.drive(path, noise_m=0.3, yaw_noise_deg=0.5, seed=3)
    result = match(poses, net)
    x = poses.position_m[:, 0]
    truth = np.where(
        s < 600.0,
        true_main_edges(net, x),
        np.where(s < 600.0 + np.hypot(200.0, 30.0), edge_index(net, 5, 0), edge_index(net, 5, 1)),
    )
    junction = np.hypot(x - 600.0, poses.position_m[:, 1])
    far = junction > 30.0
    assert np.all(result.edge_index[far] == truth[far])
    assert np.mean(result.edge_index == truth) >= 0.995


def test_timesteps_without_candidates_are_unmatched_and_logged(
    caplog: pytest.LogCaptureFixture,
) -> None:
    net = synthetic.network()
    poses, _ = synthetic.drive([(0.0, 0.0), (300.0, 0.0), (300.0, 0.0001)])
    far = PoseSeries(
        poses.time_ns,
        poses.position_m
        + np.where(np.arange(len(poses)) % 100 < 10, 200.0, 0.0)[:, None]
        * np.array([0.0, 1.0, 0.0]),
        poses.rotation_xyzw,
    )
    with caplog.at_level(logging.WARNING):
        result = match(far, net)
    off = np.arange(len(poses)) % 100 < 10
    assert np.all(result.edge_index[off] == -1)
    assert np.all(np.isnan(result.distance_m[off]))
    assert np.all(result.edge_index[~off] >= 0)
    assert result.unmatched_count == int(off.sum())
    assert f"{int(off.sum())} of {len(poses)} timesteps unmatched" in caplog.text


def test_wrong_heading_everywhere_is_unmatched() -> None:
    """A vehicle heading north-east at 60 degrees fits no road within the tolerance."""
    net = synthetic.network()
    poses, _ = synthetic.drive([(100.0, 0.0), (110.0, 0.0)])
    yaw = np.radians(60.0)
    turned = PoseSeries(
        poses.time_ns,
        poses.position_m,
        np.tile([0.0, 0.0, np.sin(yaw / 2), np.cos(yaw / 2)], (len(poses), 1)),
    )
    assert match(turned, net).unmatched_count == len(poses)


def test_empty_inputs_give_an_empty_match() -> None:
    net = synthetic.network()
    poses, _ = synthetic.drive([(0.0, 0.0), (0.2, 0.0)])
    empty = PoseSeries(poses.time_ns[:0], poses.position_m[:0], poses.rotation_xyzw[:0])
    assert len(match(empty, net)) == 0
    assert match(empty, net).matched_share == 1.0
    no_roads = OsmNetwork({}, {}, ())
    assert match(poses, no_roads).unmatched_count == len(poses)


def test_edge_level_from_layer_bridge_and_tunnel() -> None:
    net = synthetic.network()
    assert edge_level(net.edges[edge_index(net, 1, 0)]) == 0
    assert edge_level(net.edges[edge_index(net, 3, 0)]) == 1
    tunnel = net.edges[0].__class__(**{**_fields(net.edges[0]), "tunnel": True})
    assert edge_level(tunnel) == -1


def _fields(obj: object) -> dict[str, object]:
    from dataclasses import asdict

    return asdict(obj)  # type: ignore[call-overload,no-any-return]


MOTORWAY = {"highway": "motorway", "oneway": "yes", "lanes": "3"}
LINK = {"highway": "motorway_link", "oneway": "yes", "lanes": "1"}
#: a straight motorway traced with node noise: nodes 2.5 m north and 1.5 m south of y = 0
TRACED = {
    1: (MOTORWAY, [(1, 0.0, 0.0), (2, 100.0, 2.5), (3, 160.0, -1.5), (4, 300.0, 0.0)]),
}


def test_edge_changes_where_the_vehicle_passes_the_shared_node() -> None:
    """A lane 5 m right of the traced centre line: the true edge changes where each node is
    abeam (its x), to the timestep; scores alone switch metres off (rule 3)."""
    net = synthetic.network(TRACED)
    poses, _ = synthetic.drive([(0.0, -5.0), (300.0, -5.0)], speed_mps=30.0)
    x = poses.position_m[:, 0]
    truth = np.select([x < 100.0, x < 160.0], [0, 1], 2)
    np.testing.assert_array_equal(match(poses, net).edge_index, truth)
    scores_only = match(poses, net, along_weight=0.0)
    assert np.count_nonzero(scores_only.edge_index != truth) > 3


DIVERGE = {
    1: (MOTORWAY, [(1, 0.0, 0.0), (2, 300.0, 0.0), (3, 600.0, 0.0)]),
    2: (LINK, [(2, 300.0, 0.0), (21, 360.0, -4.0), (22, 500.0, -40.0)]),
}
MERGE = {
    1: (MOTORWAY, [(1, 0.0, 0.0), (2, 300.0, 0.0), (3, 600.0, 0.0)]),
    2: (LINK, [(21, 100.0, -40.0), (22, 240.0, -4.0), (2, 300.0, 0.0)]),
}


@pytest.mark.parametrize("crafted", [DIVERGE, MERGE], ids=["exit", "entry"])
def test_main_road_kept_where_a_link_edge_is_nearer(crafted: synthetic.WayPoints) -> None:
    """Driving the right lane past an exit (or an entry), the link's first (last) edge runs
    nearer than the main centre line for ~40 m; a change between two branches of one node
    costs ``branch_penalty_m``, so the main road is kept (rule 4)."""
    net = synthetic.network(crafted)
    poses, _ = synthetic.drive([(0.0, -3.5), (600.0, -3.5)], noise_m=0.2, seed=4)
    main = {edge_index(net, 1, 0), edge_index(net, 1, 1)}
    strict = match(poses, net)
    assert set(strict.edge_index.tolist()) == main
    x = poses.position_m[:, 0]
    np.testing.assert_array_equal(strict.edge_index, np.where(x < 300.0, *sorted(main)))
    loose = match(poses, net, branch_penalty_m=PARAMS.continuity_penalty_m)
    assert not set(loose.edge_index.tolist()) <= main


def test_candidates_searched_in_blocks_give_the_same_match(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """The candidate search goes through the timesteps in blocks (issue 18 item 2: bounded
    memory on long drives): blocks of 13 timesteps give the match of one block, bit for bit."""
    net = synthetic.network()
    path = [(0.0, 0.0), (600.0, 0.0), (800.0, -30.0), (1000.0, -80.0)]
    poses, _ = synthetic.drive(path, noise_m=0.3, yaw_noise_deg=0.5, seed=3)
    whole = match(poses, net)
    monkeypatch.setattr("lidar2xodr.geometry._POINT_BLOCK", 13)
    blocked = match(poses, net)
    assert len(poses) > 10 * 13
    for name in ("time_ns", "edge_index", "distance_m", "heading_error_rad"):
        assert np.array_equal(getattr(blocked, name), getattr(whole, name), equal_nan=True)
