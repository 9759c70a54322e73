"""QGIS round trip (issue 9 item 3): export the map and the segments, move one segment's
reference line 0.5 m to the left in the GeoJSON, import, export again.

The new map must differ from the old one by 0.5 m on the moved segment (+-2 cm), by less than
1 mm elsewhere, and stay continuous and valid.

Exclusion zone: ``JOINT_ZONE_M`` = 50 m on both sides of each joint of the moved segment. The
edit puts a 0.5 m lateral step at both joints (the neighbours keep their lines). The export fit
(paper III-H, ``export/fit.py``) is a C1 spline, which cannot follow a step: it splits pieces
down to ``min_piece_length_m`` (5 m) around it and the step rings out through the least-squares
coupling of shared knot values and slopes. Measured on this road: beside the joints the
difference falls 11.7, 3.3, 0.93, 0.25 mm in the 10 m bins 20-60 m past a joint and exceeds
0.5 m +- 2 cm up to 20 m inside the segment (the overshoot peaks at 0.67 m). 50 m covers both
with a margin of one bin. Because the fit of a chain is global, a curve the spline fits less
well than this R = 5 km arc (R = 1.5 km: 1.9 mm fit residual) moves by up to the fit residual
everywhere, as the knots are chosen anew (see the note of issue 9).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import shapely

from lidar2xodr.evaluation.checks import check_continuity
from lidar2xodr.geometry import sample_plan_view
from lidar2xodr.io.opendrive import read_opendrive
from lidar2xodr.model import FloatArray, SegmentStatus
from lidar2xodr.model.opendrive import OpenDrive
from lidar2xodr.review.segments_geojson import export_geojson, import_geojson
from tests.qc import qc_issues
from tests.review import fixture as fx

MOVED = 1  # the second of four segments: neighbours on both sides
OFFSET_M = 0.5
JOINT_ZONE_M = 50.0
SAMPLE_M = 0.1


def _samples(doc: OpenDrive) -> list[FloatArray]:
    lines = []
    for road in doc.roads:
        s = np.linspace(0.0, road.length_m, int(road.length_m / SAMPLE_M) + 1)
        x, y, _ = sample_plan_view(road.plan_view, s)
        lines.append(np.column_stack([x, y]))
    return lines


@pytest.fixture(scope="module")
def maps(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, list[str]]:
    """(old map, new map, ids changed by the import)."""
    tmp = tmp_path_factory.mktemp("roundtrip")
    ws = fx.make_workspace(tmp / "ws")
    old = fx.export_xodr(ws, tmp / "old.xodr")
    geojson = tmp / "segments.geojson"
    export_geojson(ws, geojson)
    data = json.loads(geojson.read_text(encoding="utf-8"))
    sid = fx.segment_ids()[MOVED]
    for feature in data["features"]:
        props = feature["properties"]
        if props["kind"] == "reference_line" and props["segment_id"] == sid:
            c = np.array(feature["geometry"]["coordinates"])
            x, y = ws.frame.to_xy(c[:, 1], c[:, 0])  # into the metric map frame
            moved = fx.turned_left(np.column_stack([x, y, c[:, 2]]), OFFSET_M)
            lat, lon = ws.frame.to_latlon(moved[:, 0], moved[:, 1])  # back to WGS84
            feature["geometry"]["coordinates"] = np.column_stack([lon, lat, c[:, 2]]).tolist()
    edited = tmp / "edited.geojson"
    edited.write_text(json.dumps(data), encoding="utf-8")
    changed = import_geojson(ws, edited)
    assert ws.manifest()[sid].status == SegmentStatus.MANUAL
    new = fx.export_xodr(ws, tmp / "new.xodr")
    return old, new, changed


def test_only_the_moved_segment_is_taken(maps: tuple[Path, Path, list[str]]) -> None:
    assert maps[2] == [fx.segment_ids()[MOVED]]


def test_new_map_moved_there_and_unchanged_elsewhere(maps: tuple[Path, Path, list[str]]) -> None:
    old = shapely.MultiLineString(_samples(read_opendrive(maps[0])))
    new = np.vstack(_samples(read_opendrive(maps[1])))
    distance_m = shapely.distance(old, shapely.points(new))
    s_m = fx.arc_angle(new[:, 0], new[:, 1])  # position along the way
    start_m, end_m = MOVED * fx.EDGE_M, (MOVED + 1) * fx.EDGE_M
    inside = (s_m > start_m + JOINT_ZONE_M) & (s_m < end_m - JOINT_ZONE_M)
    outside = (s_m < start_m - JOINT_ZONE_M) | (s_m > end_m + JOINT_ZONE_M)
    assert inside.sum() > 400 and outside.sum() > 3000
    assert np.max(np.abs(distance_m[inside] - OFFSET_M)) < 0.02
    assert np.max(distance_m[outside]) < 0.001
    assert s_m.min() < 1.0 and s_m.max() > fx.EDGES * fx.EDGE_M - 1.0  # still the whole road


def test_new_map_is_continuous(maps: tuple[Path, Path, list[str]]) -> None:
    assert check_continuity(read_opendrive(maps[1])) == []


def test_new_map_passes_the_asam_checker(maps: tuple[Path, Path, list[str]]) -> None:
    from lidar2xodr.evaluation.asam_qc import QcError, qc_executable

    try:
        qc_executable()
    except QcError as err:
        pytest.skip(str(err))
    errors = qc_issues(maps[1], levels=("error",))
    assert errors == []
