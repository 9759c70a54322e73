"""extract_segment on synthetic segments (paper III-C to III-G, issue 5)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from lidar2xodr.config import ExtractionConfig, Profile, load_profile
from lidar2xodr.errors import SegmentError
from lidar2xodr.extraction import extract_segment, run_extraction
from lidar2xodr.model import PoseSeries, SegmentData, SegmentResult, SegmentStatus
from tests.extraction.synth import (
    BORDER_SOLID,
    LANE_W,
    Road,
    Scenario,
    lane_change,
    make_segment,
    reference_error,
)

PARAMS = ExtractionConfig()
STRAIGHT = Scenario()
CURVED = Scenario(road=Road(curvature_per_m=1 / 500, vertical_curvature_per_m=1 / 4000), seed=2)
CHANGE = Scenario(
    road=Road(curvature_per_m=-1 / 800), lane_t=lane_change(40, 120, -LANE_W, -2 * LANE_W), seed=3
)
WORN = Scenario(worn_share=0.3, missing_share=0.1, truck_ahead=True, seed=4)


@pytest.fixture(scope="module")
def profile() -> Profile:
    return load_profile("de_motorway")


@pytest.fixture(scope="module")
def results(profile: Profile) -> dict[str, SegmentResult]:
    return {
        name: extract_segment(make_segment(sc, name), profile=profile, params=PARAMS)
        for name, sc in (("straight", STRAIGHT), ("curved", CURVED), ("change", CHANGE))
    }


def _truth_kind(border: int | None) -> str:
    return "none" if border is None else "solid" if BORDER_SOLID[border] else "dashed"


def _rmse(sc: Scenario, result: SegmentResult) -> float:
    return float(np.sqrt(np.mean(reference_error(sc.road, result.reference_m) ** 2)))


def test_stripe_classes_and_borders(results: dict[str, SegmentResult]) -> None:
    stripes = [s for r in results.values() for s in r.stripes]
    right = sum(
        s.border_index is not None and s.kind == _truth_kind(s.border_index) for s in stripes
    )
    assert right / len(stripes) >= 0.98
    for result in results.values():
        assert {s.border_index for s in result.stripes} == {0, 1, 2, 3}
        assert result.quality["ambiguous"] == 0
        assert result.status is SegmentStatus.DONE


def test_reference_line_accuracy(results: dict[str, SegmentResult]) -> None:
    assert _rmse(STRAIGHT, results["straight"]) < 0.05  # floor of issue 5: 0.10 m
    assert _rmse(CURVED, results["curved"]) < 0.10
    assert _rmse(CHANGE, results["change"]) < 0.10
    for result in results.values():
        assert float(result.quality["residual_m"]) < 0.10
        steps = np.linalg.norm(np.diff(result.reference_m, axis=0), axis=1)
        np.testing.assert_allclose(steps, PARAMS.reference_spacing_m, rtol=0.05)


def test_borders_and_lane_widths(results: dict[str, SegmentResult]) -> None:
    result = results["straight"]
    assert sorted(result.borders_m) == [0, 1, 2, 3]
    np.testing.assert_allclose(result.lane_widths_m, LANE_W, atol=0.1)
    for b, line in result.borders_m.items():
        _, t = STRAIGHT.road.st(line[:, 0], line[:, 1])
        assert np.sqrt(np.mean((t - (LANE_W / 2 - LANE_W * b)) ** 2)) < 0.05
    widths = {s.border_index: s.width_m for s in result.stripes}
    assert widths[0] > 0.22 > widths[1]


def test_worn_missing_and_hidden_dashes_still_convert(profile: Profile) -> None:
    data = make_segment(WORN, "worn")
    result = extract_segment(data, profile=profile, params=PARAMS)
    assert _rmse(WORN, result) < 0.10
    s, _ = WORN.road.st(result.reference_m[:, 0], result.reference_m[:, 1])
    assert (s.max() - s.min()) >= 0.99 * WORN.length_m
    assert {s.border_index for s in result.stripes} == {0, 1, 2, 3}


def test_a_segment_without_markings_fails_with_its_reason(profile: Profile) -> None:
    data = make_segment(Scenario(no_markings=True, length_m=60.0), "7:3:f")
    with pytest.raises(SegmentError, match=r"7:3:f: no marking cluster after retry at 20 %"):
        extract_segment(data, profile=profile, params=PARAMS)


def test_short_segment_uses_its_neighbour(
    profile: Profile, results: dict[str, SegmentResult]
) -> None:
    short = Scenario(s_start_m=150.0, length_m=25.0, range_max_m=40.0, hidden_borders=(0, 2, 3))
    data = make_segment(short, "short")
    alone = extract_segment(data, profile=profile, params=PARAMS)
    assert alone.quality["ambiguous"] == 1
    assert alone.reason.startswith("ambiguous: border assignment")
    helped = extract_segment(data, profile=profile, params=PARAMS, neighbours=[results["straight"]])
    assert helped.quality["ambiguous"] == 0
    assert helped.quality["used_neighbours"] == 1
    assert [s.border_index for s in helped.stripes] == [1] * len(helped.stripes)
    assert _rmse(short, helped) < 0.10


def test_empty_inputs_fail(profile: Profile) -> None:
    data = make_segment(Scenario(length_m=30.0), "9:0:f")
    empty = dataclasses.replace(
        data,
        xyz_sensor_m=data.xyz_sensor_m[:0],
        intensity=data.intensity[:0],
        time_ns=data.time_ns[:0],
    )
    with pytest.raises(SegmentError, match="9:0:f: no LiDAR points"):
        extract_segment(empty, profile=profile, params=PARAMS)
    no_poses = dataclasses.replace(
        data,
        poses=PoseSeries(
            data.poses.time_ns[:0], data.poses.position_m[:0], data.poses.rotation_xyzw[:0]
        ),
    )
    with pytest.raises(SegmentError, match="9:0:f: no poses"):
        extract_segment(no_poses, profile=profile, params=PARAMS)


def test_no_ground_fails(profile: Profile) -> None:
    data = make_segment(Scenario(length_m=30.0), "9:1:f")
    rng = np.random.default_rng(0)
    n = data.xyz_sensor_m.shape[0]
    wall = np.stack([np.full(n, 5.0), rng.uniform(-5, 5, n), rng.uniform(-1.5, -0.1, n)], 1)
    walled: SegmentData = dataclasses.replace(
        data, xyz_sensor_m=wall.astype(np.float32), time_ns=np.full(n, data.time_ns[0])
    )
    with pytest.raises(SegmentError, match="9:1:f: no level ground plane"):
        extract_segment(walled, profile=profile, params=PARAMS)


def test_trace_and_quality(profile: Profile) -> None:
    result, trace = run_extraction(
        make_segment(Scenario(length_m=60.0), "q"), profile=profile, params=PARAMS
    )
    for key in (
        "points_used",
        "marking_points",
        "markings",
        "stripes",
        "threshold_used",
        "residual_m",
        "ambiguous",
        "time_accumulate_s",
        "time_reference_line_s",
    ):
        assert key in result.quality
    assert result.quality["threshold_used"] == 0.25
    assert trace.marking_points_m.shape[0] == result.quality["marking_points"]
    assert len(trace.markings) == result.quality["markings"]


def test_only_candidates_and_an_even_ground_sample_are_accumulated() -> None:
    from lidar2xodr.extraction.accumulate import points_to_accumulate

    def pick(intensity: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return points_to_accumulate(
            intensity,
            sample_points=1000,
            threshold=PARAMS.reflectivity_retry_threshold,  # the lower one
            diffuse_scale=PARAMS.diffuse_scale,
        )

    intensity = np.full(10_000, 10.0, dtype=np.float32)
    intensity[[7, 501, 9999]] = 31.0  # above the 20 % retry threshold (30), below 25 %
    keep, sampled = pick(intensity)
    assert set(keep.tolist()) == set(range(0, 10_000, 10)) | {7, 501, 9999}
    assert keep[sampled].tolist() == list(range(0, 10_000, 10))
    small, every = pick(intensity[:900])
    assert small.tolist() == list(range(900)) and every.all()
