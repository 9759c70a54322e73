"""GeoJSON export / import of segments for hand correction in QGIS (paper III-B, III-H)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from click.testing import CliRunner

from lidar2xodr.cli import main
from lidar2xodr.errors import InputError
from lidar2xodr.model import SegmentStatus
from lidar2xodr.review.segments_geojson import (
    MANUAL_REASON,
    export_geojson,
    import_geojson,
)
from lidar2xodr.segmentation.workspace import Workspace
from tests.review import fixture as fx

IDS = fx.segment_ids()


def _load(path: Path) -> dict[str, Any]:
    data: dict[str, Any] = json.loads(path.read_text(encoding="utf-8"))
    return data


def _save(path: Path, data: dict[str, Any]) -> Path:
    path.write_text(json.dumps(data), encoding="utf-8")
    return path


def _line_of(data: dict[str, Any], segment_id: str) -> dict[str, Any]:
    return next(
        f
        for f in data["features"]
        if f["properties"]["kind"] == "reference_line"
        and f["properties"]["segment_id"] == segment_id
    )


def _move_left(ws: Workspace, feature: dict[str, Any], offset_m: float) -> None:
    """Move a LineString feature to its left in the map frame and back to WGS84."""
    c = np.array(feature["geometry"]["coordinates"], dtype=np.float64)
    x, y = ws.frame.to_xy(c[:, 1], c[:, 0])
    moved = fx.turned_left(np.column_stack([x, y, c[:, 2]]), offset_m)
    lat, lon = ws.frame.to_latlon(moved[:, 0], moved[:, 1])
    feature["geometry"]["coordinates"] = np.column_stack([lon, lat, c[:, 2]]).tolist()


def _files(ws: Workspace) -> dict[str, bytes]:
    return {
        p.name: p.read_bytes()
        for folder in ("results", ".")
        for p in sorted((ws.path / folder).glob("*.*"))
        if p.is_file() and p.suffix in {".json", ".npz"}
    }


@pytest.fixture
def ws(tmp_path: Path) -> Workspace:
    return fx.make_workspace(tmp_path / "ws", failed=(3,), flagged=(2,))


def test_export_writes_lines_and_stripes_in_wgs84_that_map_back_exactly(
    ws: Workspace, tmp_path: Path
) -> None:
    out = tmp_path / "segments.geojson"
    count = export_geojson(ws, out)
    data = _load(out)
    assert data["type"] == "FeatureCollection"
    assert len(data["features"]) == count == 4 + 3 * 3  # 4 lines, 3 stripes x 3 results
    lines = [f for f in data["features"] if f["properties"]["kind"] == "reference_line"]
    assert [f["properties"]["segment_id"] for f in lines] == IDS
    flagged = _line_of(data, IDS[2])["properties"]
    assert flagged["status"] == "flagged"
    assert flagged["flags"] == "lateral offset +0.30 m to the next"
    assert flagged["way_id"] == fx.WAY_ID
    failed = _line_of(data, IDS[3])["properties"]
    assert (failed["status"], failed["suggested"]) == ("failed", True)
    assert "no marking" in failed["reason"]
    c = np.array(_line_of(data, IDS[1])["geometry"]["coordinates"])
    assert np.all(np.abs(c[:, 0] - 9.2) < 0.1) and np.all(np.abs(c[:, 1] - 48.5) < 0.1)
    x, y = ws.frame.to_xy(c[:, 1], c[:, 0])
    result = ws.read_result(IDS[1])
    assert result is not None
    back = np.column_stack([x, y, c[:, 2]])
    assert np.max(np.abs(back - result.reference_m)) < 2e-4  # file keeps ~0.1 mm
    stripes = [f for f in data["features"] if f["properties"]["kind"] == "stripe"]
    first = [f["properties"] for f in stripes if f["properties"]["segment_id"] == IDS[0]]
    assert [(p["class"], p["border_index"]) for p in first] == [
        ("solid", 0),
        ("dashed", 1),
        ("solid", 2),
    ]
    centre = np.array(stripes[1]["geometry"]["coordinates"])  # segment 0, border 1
    sx, sy = ws.frame.to_xy(centre[:, 1], centre[:, 0])
    expected = ws.read_result(IDS[0])
    assert expected is not None
    result_border = expected.borders_m[1][::12]
    assert np.max(np.hypot(sx - result_border[:, 0], sy - result_border[:, 1])) < 2e-4


def test_unchanged_file_changes_nothing(ws: Workspace, tmp_path: Path) -> None:
    out = tmp_path / "segments.geojson"
    export_geojson(ws, out)
    before = _files(ws)
    assert import_geojson(ws, out) == []
    assert _files(ws) == before


def test_moved_line_becomes_a_manual_result_keeping_the_stripes(
    ws: Workspace, tmp_path: Path
) -> None:
    out = tmp_path / "segments.geojson"
    export_geojson(ws, out)
    data = _load(out)
    _move_left(ws, _line_of(data, IDS[1]), 0.5)
    old = ws.read_result(IDS[1])
    assert import_geojson(ws, _save(tmp_path / "edited.geojson", data)) == [IDS[1]]
    new = ws.read_result(IDS[1])
    assert old is not None and new is not None
    assert new.status == SegmentStatus.MANUAL and new.reason == MANUAL_REASON
    shift = np.hypot(*(new.reference_m[:, :2] - old.reference_m[:, :2]).T)
    assert np.allclose(shift, 0.5, atol=1e-3)
    assert np.allclose(new.reference_m[:, 2], old.reference_m[:, 2], atol=2e-4)
    assert len(new.stripes) == 3 and np.array_equal(new.borders_m[1], old.borders_m[1])
    record = ws.manifest()[IDS[1]]
    assert (record.status, record.reason) == (SegmentStatus.MANUAL, MANUAL_REASON)
    others = {sid: r.status for sid, r in ws.manifest().items() if sid != IDS[1]}
    assert others == {
        IDS[0]: SegmentStatus.DONE,
        IDS[2]: SegmentStatus.FLAGGED,
        IDS[3]: SegmentStatus.FAILED,
    }
    assert import_geojson(ws, tmp_path / "edited.geojson") == []  # second import: no change


def test_missing_heights_come_from_the_old_line(ws: Workspace, tmp_path: Path) -> None:
    out = tmp_path / "segments.geojson"
    export_geojson(ws, out)
    data = _load(out)
    feature = _line_of(data, IDS[0])
    _move_left(ws, feature, 0.2)
    feature["geometry"]["coordinates"] = [p[:2] for p in feature["geometry"]["coordinates"]]
    assert import_geojson(ws, _save(tmp_path / "flat.geojson", data)) == [IDS[0]]
    new = ws.read_result(IDS[0])
    assert new is not None
    s = np.arange(len(new.reference_m)) * fx.STEP_M
    assert np.allclose(new.reference_m[:, 2], fx.Z0_M + fx.GRADE * s, atol=1e-3)


def test_a_failed_segment_takes_an_edited_suggestion(ws: Workspace, tmp_path: Path) -> None:
    out = tmp_path / "segments.geojson"
    export_geojson(ws, out)
    data = _load(out)
    _move_left(ws, _line_of(data, IDS[3]), fx.REF_OFFSET_M - fx.EGO_OFFSET_M)
    assert ws.read_result(IDS[3]) is None
    assert import_geojson(ws, _save(tmp_path / "edited.geojson", data)) == [IDS[3]]
    new = ws.read_result(IDS[3])
    assert new is not None and new.status == SegmentStatus.MANUAL and new.stripes == ()
    ref = new.reference_m
    radius_m = np.hypot(ref[:, 0], ref[:, 1] - fx.RADIUS_M)  # the way turns about (0, R)
    assert np.allclose(radius_m, fx.RADIUS_M - fx.REF_OFFSET_M, atol=1e-3)
    assert ws.manifest()[IDS[3]].status == SegmentStatus.MANUAL


def _feature(kind: str = "reference_line", **changes: Any) -> dict[str, Any]:
    feature: dict[str, Any] = {
        "type": "Feature",
        "properties": {"kind": kind, "segment_id": IDS[0]},
        "geometry": {"type": "LineString", "coordinates": [[9.2, 48.5], [9.201, 48.5]]},
    }
    for key, value in changes.items():
        if key in {"type", "coordinates"}:
            feature["geometry"][key] = value
        else:
            feature["properties"][key] = value
    return feature


@pytest.mark.parametrize(
    ("feature", "message"),
    [
        (
            _feature(type="Point", coordinates=[9.2, 48.5]),
            r"feature 1 \(segment 'w7-e0-f'\): geometry is Point, .* must be a LineString",
        ),
        (_feature(coordinates=[[9.2, 48.5]]), r"feature 1 .*needs at least 2 positions"),
        (_feature(segment_id="w9-e9-f"), r"feature 1 \(segment 'w9-e9-f'\): no such segment"),
        (_feature(segment_id=None), r"feature 1 \(segment None\): no segment_id property"),
        (_feature(), r"feature 1 .*a second reference line for the same segment"),
        (
            _feature(coordinates=[[500000.0, 5370000.0], [500010.0, 5370000.0]]),
            r"feature 1: position .* is not longitude, latitude in degrees",
        ),
    ],
)
def test_bad_features_are_rejected_naming_file_feature_and_problem(
    ws: Workspace, tmp_path: Path, feature: dict[str, Any], message: str
) -> None:
    path = _save(
        tmp_path / "bad.geojson",
        {"type": "FeatureCollection", "features": [_feature(), feature]},
    )
    before = _files(ws)
    with pytest.raises(InputError, match=r"bad\.geojson: .*" + message):
        import_geojson(ws, path)
    assert _files(ws) == before  # nothing taken when the file is wrong


def test_a_projected_crs_is_rejected(ws: Workspace, tmp_path: Path) -> None:
    crs = {"type": "name", "properties": {"name": "urn:ogc:def:crs:EPSG::25832"}}
    path = _save(
        tmp_path / "utm.geojson", {"type": "FeatureCollection", "crs": crs, "features": []}
    )
    with pytest.raises(InputError, match=r"utm\.geojson: CRS .*25832 is not WGS84"):
        import_geojson(ws, path)


def test_other_features_are_ignored(ws: Workspace, tmp_path: Path) -> None:
    stripe = _feature("stripe", type="Point", coordinates=[9.2, 48.5])
    path = _save(tmp_path / "s.geojson", {"type": "FeatureCollection", "features": [stripe]})
    assert import_geojson(ws, path) == []


def test_cli_round_trip_and_error(ws: Workspace, tmp_path: Path) -> None:
    runner = CliRunner()
    out = tmp_path / "cli.geojson"
    done = runner.invoke(main, ["export-geojson", str(ws.path), "--out", str(out)])
    assert done.exit_code == 0, done.output
    assert "13 features" in done.output
    data = _load(out)
    _move_left(ws, _line_of(data, IDS[0]), 0.5)
    _save(out, data)
    done = runner.invoke(main, ["import-geojson", str(ws.path), str(out)])
    assert done.exit_code == 0, done.output
    assert IDS[0] in done.output and "1 segment(s) changed" in done.output
    bad = _save(tmp_path / "bad.geojson", {"type": "FeatureCollection", "features": [1]})
    done = runner.invoke(main, ["import-geojson", str(ws.path), str(bad)])
    assert done.exit_code == 2
    assert "bad.geojson: feature 0: not a Feature" in done.output


def test_line_distance_handles_added_vertices() -> None:
    from lidar2xodr.review.segments_geojson import line_distance_m

    line = np.array([[0.0, 0.0, 0.0], [10.0, 0.0, 0.0]])
    denser = np.array([[0.0, 0.0, 0.0], [5.0, 0.0, 0.0], [10.0, 0.0, 0.0]])
    assert line_distance_m(denser, line) == pytest.approx(0.0)
    bent = np.array([[0.0, 0.0, 0.0], [5.0, 0.3, 0.0], [10.0, 0.0, 0.0]])
    assert line_distance_m(bent, line) == pytest.approx(0.3)
    assert line_distance_m(line + np.array([0, 0.002, 0]), line) == pytest.approx(0.002)
