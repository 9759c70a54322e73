"""All-points figures (issue 14 item 5): a stretch a lane off cannot hide behind the 1 m
protocol of paper IV."""

from __future__ import annotations

import json
import math
from dataclasses import replace

import pytest

from lidar2xodr.evaluation.metrics import evaluate_maps, pool_evaluations
from lidar2xodr.model.opendrive import Line
from tests.evaluation.crafted import LANE_W, chain_doc, lane_off_doc
from tests.evaluation.test_metrics import curve_doc

REFERENCE = chain_doc([(300.0, 0.0)])


def test_a_lane_off_stretch_is_hidden_by_the_paper_figures_only() -> None:
    e = evaluate_maps(lane_off_doc(70.0), REFERENCE)
    # paper IV: the 70 m stretch is farther than 1 m, so it is dropped, not counted
    assert e.rmse_m < 1e-9
    assert e.evaluated_length_m == pytest.approx(230.0)
    assert e.max_matched_m < 1e-9
    # all points: it is there
    assert e.length_over_0_5_m == pytest.approx(70.0, abs=0.5)
    assert e.length_over_1_m == pytest.approx(70.0, abs=0.5)
    assert e.max_m == pytest.approx(LANE_W, abs=1e-6)
    assert e.p99_m == pytest.approx(LANE_W, abs=1e-6)
    assert e.rmse_all_m == pytest.approx(LANE_W * math.sqrt(70.0 / 300.0), abs=1e-3)
    assert e.all_length_m == pytest.approx(300.0)
    assert e.n_samples_all == 600
    assert e.worst_stretch_road == "2"
    assert e.worst_stretch_s_m == pytest.approx((0.0, 70.0))
    assert e.worst_stretch_length_m == pytest.approx(70.0)
    assert e.lane_border_rmse_m < 1e-9
    assert e.lane_border_rmse_all_m == pytest.approx(e.rmse_all_m, abs=1e-3)
    # and a simulated car following the lanes jumps at both joints, in both lanes
    assert e.drivability_problems == 4
    assert e.drivability_issues[0] == "road 1 lane -1 s=115.0 m: jumps 4.25 m into road 2 lane -1"


def test_a_map_equal_to_the_reference_gives_zero() -> None:
    e = evaluate_maps(lane_off_doc(70.0, shift_m=0.0), REFERENCE)
    assert e.rmse_all_m < 1e-9
    assert e.max_m < 1e-9
    assert e.p99_m < 1e-9
    assert (e.length_over_0_5_m, e.length_over_1_m) == (0.0, 0.0)
    assert e.worst_stretch_road is None
    assert e.worst_stretch_s_m == ()
    assert e.lane_border_rmse_all_m < 1e-9
    assert e.drivability_problems == 0
    assert e.rmse_m == evaluate_maps(REFERENCE, REFERENCE).rmse_m


def test_small_offsets_below_the_limits() -> None:
    e = evaluate_maps(curve_doc(shift_t_m=0.3), curve_doc())
    assert e.rmse_all_m == pytest.approx(0.3, abs=1e-4)
    assert e.max_m == pytest.approx(0.3, abs=1e-4)
    assert e.length_over_0_5_m == 0.0
    e = evaluate_maps(curve_doc(shift_t_m=0.7), curve_doc())
    assert e.length_over_0_5_m == pytest.approx(e.all_length_m)  # all of it
    assert e.length_over_1_m == 0.0
    assert e.rmse_m == pytest.approx(0.7, abs=1e-4)  # within 1 m: the paper counts it too


def test_roads_the_reference_lacks_count() -> None:
    """A road of ours with no counterpart (a ramp the reference lacks, a misplaced copy)
    counts with its distance to the nearest reference line; junction roads count too."""
    reference = curve_doc()
    road = reference.roads[0]
    ramp = replace(
        road,
        id="ramp",
        junction="7",
        length_m=100.0,
        plan_view=(Line(0.0, 0.0, -20.0, 0.0, 100.0),),
    )
    e = evaluate_maps(replace(reference, roads=(road, ramp)), reference)
    assert e.rmse_m < 1e-9  # the paper's figures see neither junction roads nor far ones
    assert e.candidate_length_m == pytest.approx(300.0)
    assert e.all_length_m == pytest.approx(400.0)
    assert e.length_over_1_m == pytest.approx(100.0)
    assert e.max_m == pytest.approx(20.0, abs=1e-6)
    assert e.worst_stretch_road == "ramp"


def test_pool_and_json() -> None:
    results = [evaluate_maps(lane_off_doc(70.0), REFERENCE), evaluate_maps(REFERENCE, REFERENCE)]
    pooled = pool_evaluations(results)
    assert pooled.length_over_0_5_m == pytest.approx(70.0, abs=0.5)
    assert pooled.max_m == pytest.approx(LANE_W)
    assert pooled.rmse_all_m == pytest.approx(results[0].rmse_all_m / math.sqrt(2), abs=1e-3)
    assert pooled.worst_stretch_road == "2"
    assert pooled.drivability_problems == 4
    data = json.loads(json.dumps(results[0].as_dict()))
    assert data["worst_stretch_s_m"] == pytest.approx([0.0, 70.0])
    assert data["drivability_issues"][0].startswith("road 1 lane -1")
    assert json.loads(json.dumps(results[1].as_dict()))["worst_stretch_road"] is None


def test_one_border_off_shows_as_itself_per_border() -> None:
    """Sweep seed 0, curvy 1: the right edge taken from the verge made the lane-border RMSE
    0.115 m while the other borders were at 0.048 m; per border, the right edge shows."""
    section = REFERENCE.roads[0].lane_sections[0]
    inner, outer = section.right
    wider = replace(outer, widths=(replace(outer.widths[0], a=outer.widths[0].a + 0.3),))
    road = replace(REFERENCE.roads[0], lane_sections=(replace(section, right=(inner, wider)),))
    e = evaluate_maps(replace(REFERENCE, roads=(road,)), REFERENCE)
    assert e.lane_border_rmse_by_border_m == pytest.approx((0.0, 0.0, 0.3), abs=1e-6)
    assert e.lane_border_pairs_by_border == (600, 600, 600)
    assert e.lane_border_rmse_all_m == pytest.approx(0.3 / math.sqrt(3), abs=1e-6)
    pooled = pool_evaluations([e, evaluate_maps(REFERENCE, REFERENCE)])
    assert pooled.lane_border_rmse_by_border_m == pytest.approx(
        (0.0, 0.0, 0.3 / math.sqrt(2)), abs=1e-6
    )
    assert pooled.lane_border_pairs_by_border == (1200, 1200, 1200)
    assert json.loads(json.dumps(e.as_dict()))["lane_border_rmse_by_border_m"][2] == pytest.approx(
        0.3, abs=1e-6
    )
