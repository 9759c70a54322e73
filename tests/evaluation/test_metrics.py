"""Evaluation figures (paper IV): known values on maps made to measure."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from pyproj import CRS, Transformer

from lidar2xodr.errors import InputError, OpenDriveError
from lidar2xodr.evaluation.metrics import (
    evaluate_many,
    evaluate_maps,
    evaluation_samples,
    pool_evaluations,
)
from lidar2xodr.geo import LocalFrame
from lidar2xodr.io.opendrive import read_opendrive, write_opendrive
from lidar2xodr.model.opendrive import (
    Arc,
    Cubic,
    Header,
    Lane,
    LaneSection,
    Line,
    OpenDrive,
    Road,
    RoadMark,
)

FRAME = LocalFrame(48.7, 9.1)
RADIUS_M = 300.0


def _section(n_lanes: int = 2, width_m: float = 3.75, mark: str = "broken") -> LaneSection:
    right = tuple(
        Lane(
            -i,
            "driving",
            (Cubic(0.0, width_m),),
            (RoadMark(0.0, mark if i < n_lanes else "solid", 0.15),),
        )
        for i in range(1, n_lanes + 1)
    )
    return LaneSection(0.0, Lane(0, "none", road_marks=(RoadMark(0.0, "solid", 0.3),)), right)


def curve_doc(
    *,
    shift_t_m: float = 0.0,
    n_lanes: int = 2,
    mark: str = "broken",
    first_length_m: float = 120.0,
) -> OpenDrive:
    """Line, arc (radius 300 m, 100 m), line; shifted left by ``shift_t_m`` exactly (the
    offset curves of lines and arcs are lines and arcs)."""
    k = 1 / RADIUS_M
    ratio = 1 - k * shift_t_m
    arc_len = 100.0 * ratio
    line1 = Line(0.0, 0.0, shift_t_m, 0.0, first_length_m)
    start = first_length_m
    if first_length_m < 120.0:  # a shorter first line starts later, so it ends at x = 120
        line1 = Line(0.0, 120.0 - first_length_m, shift_t_m, 0.0, first_length_m)
    arc = Arc(start, 120.0, shift_t_m, 0.0, arc_len, k / ratio)
    phi = 100.0 * k
    x2 = 120.0 + (RADIUS_M - shift_t_m) * math.sin(phi)
    y2 = RADIUS_M - (RADIUS_M - shift_t_m) * math.cos(phi)
    line2 = Line(start + arc_len, x2, y2, phi, 80.0)
    road = Road(
        id="1",
        length_m=start + arc_len + 80.0,
        plan_view=(line1, arc, line2),
        lane_sections=(_section(n_lanes, mark=mark),),
    )
    return OpenDrive(Header(geo_reference=FRAME.proj_string), (road,))


def reproject_to_utm(doc: OpenDrive, offset_xy_m: tuple[float, float]) -> OpenDrive:
    """The same roads written in UTM 32N with a header offset (map = UTM - offset)."""
    utm = CRS.from_epsg(32632)
    to_utm = Transformer.from_crs(CRS.from_proj4(doc.header.geo_reference), utm, always_xy=True)

    def point(x: float, y: float) -> tuple[float, float]:
        e, n = to_utm.transform(x, y)
        return float(e), float(n)

    roads = []
    for road in doc.roads:
        geoms = []
        s = 0.0
        for g in road.plan_view:
            e0, n0 = point(g.x_m, g.y_m)
            step = 1e-2
            e1, n1 = point(g.x_m + step * math.cos(g.hdg_rad), g.y_m + step * math.sin(g.hdg_rad))
            scale = math.hypot(e1 - e0, n1 - n0) / step
            common = {
                "s_m": s,
                "x_m": e0 - offset_xy_m[0],
                "y_m": n0 - offset_xy_m[1],
                "hdg_rad": math.atan2(n1 - n0, e1 - e0),
                "length_m": g.length_m * scale,
            }
            if isinstance(g, Arc):
                geoms.append(Arc(**common, curvature_per_m=g.curvature_per_m / scale))
            else:
                geoms.append(Line(**common))
            s += common["length_m"]
        roads.append(replace(road, plan_view=tuple(geoms), length_m=s))
    header = replace(
        doc.header,
        geo_reference="+proj=utm +zone=32 +datum=WGS84 +units=m +no_defs",
        offset_x_m=offset_xy_m[0],
        offset_y_m=offset_xy_m[1],
    )
    return OpenDrive(header, tuple(roads))


def test_map_against_itself_is_zero() -> None:
    doc = curve_doc()
    e = evaluate_maps(doc, doc)
    assert e.rmse_m < 1e-9
    assert e.max_m < 1e-9
    assert e.coverage == 1.0
    assert e.evaluated_length_m == pytest.approx(300.0)
    assert e.n_samples == 600
    assert e.lane_border_rmse_m < 1e-9
    assert e.lane_border_pairs == 600 * 3
    assert (e.lane_count_agreement, e.road_mark_agreement) == (1.0, 1.0)
    assert (e.gaps, e.kinks, e.length_errors) == (0, 0, 0)


def test_shifted_copy_gives_the_shift() -> None:
    reference = curve_doc()
    shifted = curve_doc(shift_t_m=0.3)
    e = evaluate_maps(shifted, reference, step_m=0.5)
    assert e.rmse_m == pytest.approx(0.3, abs=1e-4)
    assert e.mean_m == pytest.approx(0.3, abs=1e-4)
    assert e.std_m < 1e-4
    assert e.lane_border_rmse_m == pytest.approx(0.3, abs=1e-4)
    assert e.coverage == 1.0


def test_same_figures_in_another_projection(tmp_path: Path) -> None:
    reference = curve_doc()
    shifted = curve_doc(shift_t_m=0.3)
    utm_path = tmp_path / "utm.xodr"
    write_opendrive(reproject_to_utm(shifted, (500000.0, 5390000.0)), utm_path)
    utm = read_opendrive(utm_path)
    assert utm.header.offset_x_m == 500000.0
    same = evaluate_maps(shifted, reference)
    other = evaluate_maps(utm, reference)
    assert other.rmse_m == pytest.approx(same.rmse_m, abs=1e-3)
    assert other.lane_border_rmse_m == pytest.approx(same.lane_border_rmse_m, abs=2e-3)
    assert other.evaluated_length_m == pytest.approx(same.evaluated_length_m, rel=1e-3)
    assert evaluate_maps(reproject_to_utm(reference, (0.0, 0.0)), reference).rmse_m < 1e-3


def test_coverage_and_rule_for_unmatched_samples() -> None:
    reference = curve_doc()
    partial = curve_doc(first_length_m=60.0)  # misses the first 60 m of the reference
    far = replace(partial.roads[0], id="far", plan_view=(Line(0.0, 0.0, 50.0, 0.0, 100.0),))
    candidate = replace(partial, roads=(partial.roads[0], replace(far, length_m=100.0)))
    e = evaluate_maps(candidate, reference, coverage_radius_m=1.0)
    assert e.coverage == pytest.approx(240.0 / 300.0, abs=0.01)
    assert e.evaluated_length_m == pytest.approx(240.0, abs=0.5)  # the far road does not count
    assert e.candidate_length_m == pytest.approx(340.0)
    assert e.rmse_m < 1e-9


def test_lane_count_and_marks_disagree() -> None:
    reference = curve_doc()
    e = evaluate_maps(curve_doc(n_lanes=3), reference)
    assert e.lane_count_agreement == 0.0
    e = evaluate_maps(curve_doc(mark="solid"), reference)
    assert e.lane_count_agreement == 1.0
    assert e.road_mark_agreement == pytest.approx(2 / 3)  # centre and edge agree, middle not


def test_reversed_road_borders_pair_from_the_left() -> None:
    """A candidate drawn against the driving direction still pairs the right borders."""
    reference = curve_doc()
    road = reference.roads[0]
    line = Line(0.0, 300.0, 0.0, math.pi, 300.0)
    straight = replace(road, plan_view=(Line(0.0, 0.0, 0.0, 0.0, 300.0),), length_m=300.0)
    left = replace(
        road,
        plan_view=(line,),
        length_m=300.0,
        lane_sections=(
            LaneSection(
                0.0,
                Lane(0, "none"),
                left=tuple(Lane(i, "driving", (Cubic(0.0, 3.75),)) for i in (1, 2)),
            ),
        ),
    )
    e = evaluate_maps(replace(reference, roads=(left,)), replace(reference, roads=(straight,)))
    assert e.rmse_m < 1e-9
    # heading west, our left lanes lie south, where their right lanes are
    assert e.lane_border_rmse_m < 1e-9
    assert e.lane_count_agreement == 1.0


def test_evaluate_many_and_pool() -> None:
    maps = [curve_doc(), curve_doc(shift_t_m=0.3), curve_doc(shift_t_m=-0.1)]
    results = evaluate_many(maps, 0)
    assert [round(e.rmse_m, 3) for e in results] == [0.3, 0.1]
    pooled = pool_evaluations(results)
    assert pooled.rmse_m == pytest.approx(math.sqrt((0.09 + 0.01) / 2), abs=1e-4)
    assert pooled.mean_m == pytest.approx(0.2, abs=1e-4)
    assert pooled.std_m == pytest.approx(0.1, abs=1e-3)
    assert pooled.n_samples == sum(e.n_samples for e in results)
    with pytest.raises(InputError, match=r"reference index 3 not in 0\.\.2"):
        evaluate_many(maps, 3)
    with pytest.raises(InputError, match="no evaluations to pool"):
        pool_evaluations([])


def test_samples_for_plots() -> None:
    samples = evaluation_samples(curve_doc(shift_t_m=0.3), curve_doc())
    assert samples.candidate_xy.shape == (600, 2)
    np.testing.assert_allclose(samples.distance_m, 0.3, atol=1e-4)
    assert samples.matched.all()
    assert len(samples.reference_lines) == 1


def test_errors() -> None:
    doc = curve_doc()
    bare = replace(doc, header=Header())
    with pytest.raises(OpenDriveError, match="candidate map has no geoReference"):
        evaluate_maps(bare, doc)
    bad = replace(doc, header=Header(geo_reference="+proj=nonsense"))
    with pytest.raises(OpenDriveError, match=r"geoReference '\+proj=nonsense' is not a CRS"):
        evaluate_maps(bad, doc)
    with pytest.raises(InputError, match=r"step_m \(0\.0\) and coverage_radius_m"):
        evaluate_maps(doc, doc, step_m=0.0)
    in_junction = replace(doc, roads=(replace(doc.roads[0], junction="5"),))
    with pytest.raises(OpenDriveError, match="reference map has no road outside junctions"):
        evaluate_maps(doc, in_junction)


def test_maps_without_georeference_compare_in_file_frames() -> None:
    a = replace(curve_doc(), header=Header())
    b = replace(curve_doc(shift_t_m=0.3), header=Header())
    assert evaluate_maps(b, a).rmse_m == pytest.approx(0.3, abs=1e-4)
