import json
from pathlib import Path

import pytest

from lidar2xodr.errors import InputError
from lidar2xodr.io.geojson import Feature, read_geojson, write_geojson


def test_round_trip_keeps_sub_millimetre_positions(tmp_path: Path) -> None:
    line = [[9.123456789, 48.987654321, 301.23456], [9.2, 48.9, 300.0]]
    features = [Feature("LineString", line, {"segment_id": "w1-e0-f", "kind": "reference"})]
    path = tmp_path / "a.geojson"
    write_geojson(path, features)
    (back,) = read_geojson(path)
    assert back.properties == {"segment_id": "w1-e0-f", "kind": "reference"}
    assert back.coordinates[0][:2] == pytest.approx(line[0][:2], abs=1e-9)
    assert back.coordinates[0][2] == pytest.approx(line[0][2], abs=1e-4)
    # deterministic bytes
    write_geojson(tmp_path / "b.geojson", features)
    assert path.read_bytes() == (tmp_path / "b.geojson").read_bytes()


@pytest.mark.parametrize(
    ("content", "message"),
    [
        ("{oops", "not JSON"),
        ('{"type": "Feature"}', "not a GeoJSON FeatureCollection"),
        (
            json.dumps(
                {
                    "type": "FeatureCollection",
                    "crs": {"type": "name", "properties": {"name": "EPSG:25832"}},
                    "features": [],
                }
            ),
            "CRS EPSG:25832 is not WGS84",
        ),
        (
            json.dumps(
                {
                    "type": "FeatureCollection",
                    "features": [
                        {"type": "Feature", "properties": {}, "geometry": {"type": "Curve"}}
                    ],
                }
            ),
            "feature 0: unsupported geometry 'Curve'",
        ),
        (
            json.dumps(
                {
                    "type": "FeatureCollection",
                    "features": [
                        {
                            "type": "Feature",
                            "properties": {},
                            "geometry": {
                                "type": "LineString",
                                "coordinates": [[512000.0, 5400000.0]],
                            },
                        }
                    ],
                }
            ),
            "not longitude, latitude",
        ),
    ],
)
def test_bad_files_are_named(tmp_path: Path, content: str, message: str) -> None:
    path = tmp_path / "bad.geojson"
    path.write_text(content)
    with pytest.raises(InputError, match=message):
        read_geojson(path)
    with pytest.raises(InputError, match="cannot read"):
        read_geojson(tmp_path / "missing.geojson")
