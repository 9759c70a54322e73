"""GeoJSON (RFC 7946) reader and writer: WGS84 longitude, latitude[, height] only.

Used for the QGIS round trip of segments (export, hand edit, import). The reader is strict:
it names the file and the feature that is wrong.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from lidar2xodr.errors import InputError
from lidar2xodr.files import atomic_write_text

_WGS84_NAMES = {
    "urn:ogc:def:crs:OGC:1.3:CRS84",
    "urn:ogc:def:crs:OGC::CRS84",
    "urn:ogc:def:crs:EPSG::4326",
    "EPSG:4326",
    "CRS84",
}
_GEOMETRY_TYPES = {"Point", "LineString", "MultiLineString", "Polygon"}


@dataclass(frozen=True, slots=True)
class Feature:
    """One feature: ``coordinates`` as GeoJSON nests them (lon, lat[, height] in degrees/m)."""

    geometry_type: str
    coordinates: Any
    properties: Mapping[str, Any]


def features_to_text(features: Sequence[Feature]) -> str:
    """A FeatureCollection as deterministic JSON text."""
    collection = {
        "type": "FeatureCollection",
        "features": [
            {
                "type": "Feature",
                "properties": dict(feature.properties),
                "geometry": {
                    "type": feature.geometry_type,
                    "coordinates": _rounded(feature.coordinates),
                },
            }
            for feature in features
        ],
    }
    return json.dumps(collection, indent=1, sort_keys=True) + "\n"


def write_geojson(path: Path, features: Sequence[Feature]) -> None:
    """Write atomically (temporary file in the same folder, then rename)."""
    text = features_to_text(features)
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(path, text)


def read_geojson(path: Path) -> list[Feature]:
    """Features of a GeoJSON FeatureCollection in WGS84; InputError naming what is wrong."""
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except OSError as err:
        raise InputError(f"{path}: cannot read: {err.strerror}") from err
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise InputError(f"{path}: not JSON: {err}") from err
    if not isinstance(data, dict) or data.get("type") != "FeatureCollection":
        raise InputError(f"{path}: not a GeoJSON FeatureCollection")
    _check_crs(path, data.get("crs"))
    raw = data.get("features")
    if not isinstance(raw, list):
        raise InputError(f"{path}: 'features' is not a list")
    return [_feature(path, n, item) for n, item in enumerate(raw)]


def _check_crs(path: Path, crs: Any) -> None:
    if crs is None:
        return
    name = crs.get("properties", {}).get("name") if isinstance(crs, dict) else None
    if name not in _WGS84_NAMES:
        raise InputError(f"{path}: CRS {name or crs} is not WGS84; export the layer as EPSG:4326")


def _feature(path: Path, index: int, item: Any) -> Feature:
    where = f"{path}: feature {index}"
    if not isinstance(item, dict) or item.get("type") != "Feature":
        raise InputError(f"{where}: not a Feature")
    geometry = item.get("geometry")
    if not isinstance(geometry, dict) or geometry.get("type") not in _GEOMETRY_TYPES:
        kind = geometry.get("type") if isinstance(geometry, dict) else geometry
        raise InputError(f"{where}: unsupported geometry {kind!r}")
    coordinates = geometry.get("coordinates")
    _check_positions(where, coordinates)
    properties = item.get("properties") or {}
    if not isinstance(properties, dict):
        raise InputError(f"{where}: properties is not an object")
    return Feature(str(geometry["type"]), coordinates, properties)


def _check_positions(where: str, value: Any) -> None:
    if isinstance(value, list) and value and all(isinstance(v, int | float) for v in value):
        if len(value) not in (2, 3):
            raise InputError(f"{where}: position {value} needs 2 or 3 numbers")
        lon, lat = value[0], value[1]
        if not (-180 <= lon <= 180 and -90 <= lat <= 90):
            raise InputError(f"{where}: position {value} is not longitude, latitude in degrees")
        return
    if not isinstance(value, list) or not value:
        raise InputError(f"{where}: coordinates are empty or malformed")
    for inner in value:
        _check_positions(where, inner)


def _rounded(value: Any) -> Any:
    """Positions to 1e-9 degree (0.1 mm) and heights to 0.1 mm: the round trip stays exact."""
    if isinstance(value, list | tuple) and value and all(isinstance(v, float) for v in value):
        return [round(float(v), 9 if n < 2 else 4) for n, v in enumerate(value)]
    if isinstance(value, list | tuple):
        return [_rounded(v) for v in value]
    return value
