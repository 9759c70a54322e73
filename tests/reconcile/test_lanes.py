"""Joint lane assignment along a chain (issue 14 item 1): crafted chains of segments."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from lidar2xodr.config import ReconcileConfig
from lidar2xodr.model import OsmEdge, Pass, Segment, SegmentResult, Transform
from lidar2xodr.reconcile.lanes import JointLaneParams, joint_lane_shifts

W = 3.75
DEFAULTS = ReconcileConfig()
PARAMS = JointLaneParams(
    lane_width_m=W,
    max_shift=DEFAULTS.max_shift,
    joint_sigma_m=DEFAULTS.joint_sigma_m,
    joint_cap=DEFAULTS.joint_cap,
    lane_change_cap=DEFAULTS.lane_change_cap,
    shift_weight=DEFAULTS.shift_weight,
    unknown_shift_cost=DEFAULTS.unknown_shift_cost,
    heading_points=DEFAULTS.heading_points,
    accept_offset_m=DEFAULTS.accept_offset_m,
)
IDENTITY = Transform("map", "segment", np.zeros(3), np.array([0.0, 0.0, 0.0, 1.0]))


def chain(
    offsets_m: Sequence[float], costs: Sequence[float], lanes: Sequence[int] | None = None
) -> tuple[list[Segment], dict[str, SegmentResult | None]]:
    """Segments of 100 m along one way; segment j's reference line at y = offsets_m[j];
    moving it by k lanes either way costs its own evidence |k| costs[j]."""
    segments, results = [], {}
    for j, (y, cost) in enumerate(zip(offsets_m, costs, strict=True)):
        edge = OsmEdge(
            way_id=1, index=j, forward=True, from_node=j, to_node=j + 1,
            from_lat_deg=0.0, from_lon_deg=0.0, to_lat_deg=0.0, to_lon_deg=0.0,
            highway="motorway", lanes=3 if lanes is None else lanes[j],
            shoulder_right=True, shoulder_left=False, country="DE",
        )  # fmt: skip
        sid = f"w1-e{j}-f"
        segments.append(Segment(sid, edge, (Pass("bag", j, j + 1),), 100.0, IDENTITY, 12.0))
        x = np.arange(100.0 * j, 100.0 * (j + 1), 0.5)
        line = np.stack([x, np.full_like(x, y), np.zeros_like(x)], axis=1)
        quality = {
            "border_shift": 0,
            **{f"lane_shift_cost_{k:+d}": abs(k) * cost for k in (-2, -1, 1, 2)},
        }
        results[sid] = SegmentResult(sid, line, {}, np.array([W] * 3), (), quality)
    return segments, results


def shifts_of(segments: list[Segment], results: dict[str, SegmentResult | None]) -> dict[str, int]:
    return {d.segment_id: d.shift for d in joint_lane_shifts(segments, results, params=PARAMS)}


def test_a_segment_a_lane_right_of_both_neighbours_is_moved_back_left() -> None:
    segments, results = chain([0, 0, 0, -W, 0, 0], [3.0] * 6)
    assert shifts_of(segments, results) == {"w1-e3-f": 1}


def test_a_stretch_further_off_than_the_largest_shift_is_left_as_it_is() -> None:
    """Three lanes is beyond ``max_shift`` (2): no guess; the export flags the joints."""
    segments, results = chain([0, 0, 3 * W, 3 * W, 3 * W, 0, 0], [50, 50, 2, 2, 2, 50, 50])
    assert shifts_of(segments, results) == {}


def test_a_stretch_of_segments_two_lanes_off_is_moved_as_one() -> None:
    segments, results = chain([0, 0, 2 * W, 2 * W, 2 * W, 0, 0], [5.0] * 7)
    assert shifts_of(segments, results) == {"w1-e2-f": -2, "w1-e3-f": -2, "w1-e4-f": -2}


def test_strong_own_evidence_is_not_overruled_by_the_chain() -> None:
    segments, results = chain([0, 0, -W, 0, 0], [50.0, 50.0, 200.0, 50.0, 50.0])
    assert shifts_of(segments, results) == {}


def test_a_consistent_chain_and_small_offsets_stay_as_they_are() -> None:
    segments, results = chain([0, 0.05, -0.08, 0.1, 0], [0.5] * 5)
    assert shifts_of(segments, results) == {}


def test_an_impossible_shift_is_never_chosen() -> None:
    segments, results = chain([0, 0, -W, 0, 0], [3.0] * 5)
    quality = dict(results["w1-e2-f"].quality)  # type: ignore[union-attr]
    del quality["lane_shift_cost_+1"]  # its stripes allow no placement one lane further left
    results["w1-e2-f"] = SegmentResult(
        "w1-e2-f",
        results["w1-e2-f"].reference_m,
        {},
        np.array([W] * 3),
        (),
        quality,  # type: ignore[union-attr]
    )
    assert "w1-e2-f" not in shifts_of(segments, results)


def test_a_failed_segment_splits_the_chain() -> None:
    segments, results = chain([0, 0, -W, -W, -W, -W], [3.0] * 6)
    results["w1-e1-f"] = None
    assert shifts_of(segments, results) == {}  # nothing measured beside the stretch


def test_an_error_of_no_whole_number_of_lanes_is_left_to_the_second_pass() -> None:
    """2.4 lanes off (a segment at a lane drop matched to the wrong borders and the wrong
    count): moving it two lanes would still leave both joints 1.5 m off: no shift."""
    segments, results = chain([0, 0, -2.4 * W, 0, 0], [3.0] * 5)
    assert shifts_of(segments, results) == {}
