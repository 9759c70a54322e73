"""Offline country lookup from coordinates, for OSM extracts that carry no country tag.

Method: point-in-polygon on a small bundled table of *coarse* country outlines (10-40
vertices each), written by hand from public geography (borders along the rivers, ridges and
parallels named in the comments) for the countries of our profiles (DE, US) and their
neighbours: NL, BE, LU, FR, CH, AT, CZ, PL, DK; CA, MX. Neighbours share the same border
vertices, so there are no gaps or overlaps along a shared border.

Limits: the outlines are coarse. Within roughly 10-20 km of a border (and on the Great
Lakes, the Bodensee, the Detroit and Niagara rivers) the answer can be wrong; islands such as
Corsica or Bornholm and countries outside the table give "". A point outside every outline
but within ``max_distance_km`` of one (a coastal motorway) gets that outline's country.
When in doubt, the caller's ``--country`` / profile country wins (:func:`io.osm.read_osm`).
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Iterable, Sequence

LonLat = tuple[float, float]

# Countries that drive on the left (Wikipedia "Left- and right-hand traffic"); the hard
# shoulder is then on the left of the carriageway.
LEFT_HAND_TRAFFIC = frozenset(
    ("GB", "IE", "MT", "CY", "JP", "IN", "PK", "BD", "LK", "NP", "BT", "TH", "MY", "SG", "ID",
     "BN", "TL", "HK", "MO", "AU", "NZ", "PG", "FJ", "ZA", "NA", "BW", "ZW", "ZM", "MW", "MZ",
     "TZ", "KE", "UG", "LS", "SZ", "MU", "SC", "JM", "TT", "BS", "BB", "GY", "SR")
)  # fmt: skip

# --------------------------------------------------------------------------- shared borders
# (lon_deg, lat_deg) vertices, WGS84.
_DE_NL: list[LonLat] = [  # Dollart, Ems, Bentheim, Gronau, Emmerich, Kleve, Venlo, Selfkant
    (7.21, 53.24), (7.08, 52.85), (7.05, 52.25), (6.82, 51.97), (6.10, 51.87), (5.96, 51.81),
    (6.08, 51.68), (6.22, 51.36), (6.08, 51.17), (5.87, 51.05), (6.02, 50.75),
]  # fmt: skip
_DE_BE: list[LonLat] = [(6.02, 50.75), (6.27, 50.50), (6.40, 50.32), (6.13, 50.13)]
_DE_LU: list[LonLat] = [
    (6.13, 50.13),
    (6.42, 49.81),
    (6.51, 49.72),
    (6.37, 49.47),
]  # Our/Sauer/Mosel
_DE_FR: list[LonLat] = [  # Saar, Lauter, Rhine down to Basel
    (6.37, 49.47), (6.85, 49.15), (7.37, 49.16), (7.94, 49.05), (8.23, 48.97), (7.80, 48.58),
    (7.58, 48.03), (7.59, 47.59),
]  # fmt: skip
_DE_CH: list[LonLat] = [  # High Rhine, around Schaffhausen, Bodensee
    (7.59, 47.59), (8.21, 47.62), (8.40, 47.58), (8.56, 47.80), (8.87, 47.70), (9.17, 47.66),
    (9.56, 47.54),
]  # fmt: skip
_DE_AT: list[LonLat] = [  # Allgäu, Wetterstein, Inn, Berchtesgaden, Salzach, Inn, Passau
    (9.56, 47.54), (9.97, 47.54), (10.18, 47.27), (10.47, 47.55), (10.98, 47.40),
    (11.26, 47.40), (12.20, 47.60), (12.75, 47.68), (13.00, 47.45), (13.08, 47.62),
    (12.97, 47.80), (12.95, 47.95), (13.03, 48.26), (13.44, 48.57), (13.84, 48.77),
]  # fmt: skip
_DE_CZ: list[LonLat] = [  # Bavarian Forest, Upper Palatinate, Ore Mountains, Elbe, Zittau
    (13.84, 48.77), (13.20, 49.12), (12.85, 49.33), (12.50, 49.64), (12.45, 49.98),
    (12.20, 50.10), (12.10, 50.32), (12.50, 50.40), (12.97, 50.42), (13.50, 50.60),
    (13.90, 50.78), (14.40, 50.93), (14.60, 50.85), (14.82, 50.87),
]  # fmt: skip
_DE_PL: list[LonLat] = [  # Neisse, Oder, west of Szczecin, Usedom
    (14.82, 50.87), (14.99, 51.15), (14.72, 51.55), (14.64, 51.73), (14.72, 51.95),
    (14.55, 52.35), (14.63, 52.58), (14.28, 53.06), (14.42, 53.30), (14.22, 53.93),
]  # fmt: skip
_DE_DK: list[LonLat] = [(9.62, 54.83), (9.00, 54.82), (8.66, 54.91), (8.42, 55.06)]
_NL_BE: list[LonLat] = [  # Zeeuws-Vlaanderen, Antwerp, Baarle, Kempen, Meuse to Vaalserberg
    (3.36, 51.37), (3.90, 51.20), (4.25, 51.37), (4.80, 51.45), (5.10, 51.42), (5.50, 51.28),
    (5.80, 51.15), (5.76, 50.95), (5.69, 50.75), (6.02, 50.75),
]  # fmt: skip
_LU_BE: list[LonLat] = [(5.82, 49.55), (5.75, 49.80), (5.95, 50.00), (6.03, 50.18), (6.13, 50.13)]
_LU_FR: list[LonLat] = [(6.37, 49.47), (6.00, 49.45), (5.82, 49.55)]
_BE_FR: list[LonLat] = [  # Ardennes, Givet, Maubeuge, Tournai, Lille, De Panne
    (5.82, 49.55), (4.85, 49.80), (4.85, 50.15), (4.10, 50.35), (3.60, 50.50), (3.20, 50.75),
    (2.85, 50.72), (2.55, 51.09),
]  # fmt: skip
_CH_FR: list[LonLat] = [  # Mont Dolent, Lake Geneva, Geneva, Jura crest, Basel
    (7.04, 45.92), (6.80, 46.39), (6.30, 46.35), (6.25, 46.18), (5.96, 46.14), (6.10, 46.30),
    (6.10, 46.45), (6.37, 46.70), (6.75, 47.05), (7.00, 47.50), (7.59, 47.59),
]  # fmt: skip
_CH_AT: list[LonLat] = [(9.56, 47.54), (9.53, 47.27), (9.60, 47.05), (9.90, 46.90), (10.47, 46.87)]
_AT_CZ: list[LonLat] = [
    (13.84, 48.77),
    (14.70, 48.58),
    (15.00, 49.00),
    (15.90, 48.80),
    (16.94, 48.62),
]
_CZ_PL: list[LonLat] = [  # Sudetes to the Olza (from the CZ-SK-PL tripoint west)
    (18.85, 49.50), (18.30, 49.95), (17.70, 50.30), (16.90, 50.45), (16.30, 50.65),
    (15.50, 50.80), (14.82, 50.87),
]  # fmt: skip
_US_CA: list[LonLat] = [  # Juan de Fuca, 49th parallel, Lake of the Woods, Great Lakes, Maine
    (-124.80, 48.45), (-123.20, 48.30), (-123.00, 48.78), (-123.05, 49.00), (-95.15, 49.00),
    (-95.15, 49.38), (-94.80, 48.80), (-93.30, 48.60), (-89.60, 48.00), (-88.40, 48.30),
    (-84.80, 46.90), (-84.50, 46.50), (-83.60, 46.10), (-82.50, 45.30), (-82.42, 43.00),
    (-82.50, 42.60), (-83.10, 42.30), (-83.10, 42.00), (-81.00, 42.20), (-79.05, 42.90),
    (-79.05, 43.20), (-79.20, 43.45), (-77.00, 43.60), (-76.30, 44.20), (-75.30, 44.90),
    (-74.70, 45.00), (-71.50, 45.01), (-71.10, 45.30), (-70.30, 45.90), (-70.00, 46.70),
    (-69.20, 47.45), (-68.30, 47.35), (-67.80, 47.07), (-67.80, 45.70), (-67.00, 44.80),
]  # fmt: skip
_US_MX: list[LonLat] = [  # Rio Grande from Brownsville, El Paso, the 1853 lines, Tijuana
    (-97.15, 25.95), (-99.10, 26.40), (-99.50, 27.50), (-100.90, 29.36), (-101.40, 29.77),
    (-102.40, 29.80), (-103.10, 29.00), (-104.50, 29.60), (-106.50, 31.78), (-108.20, 31.78),
    (-108.20, 31.33), (-111.00, 31.33), (-114.80, 32.50), (-114.72, 32.72), (-117.12, 32.53),
]  # fmt: skip
_AK_CA: list[LonLat] = [  # 141st meridian, then the panhandle along the Coast Mountains
    (-141.00, 69.65), (-141.00, 60.30), (-137.50, 59.00), (-133.40, 58.40), (-130.00, 56.00),
    (-130.60, 54.70),
]  # fmt: skip


def _ring(*parts: Sequence[LonLat]) -> list[LonLat]:
    """One closed ring (the last vertex joins the first) from consecutive border pieces."""
    return [vertex for part in parts for vertex in part]


# Each outline is composed of the shared borders above plus coarse coasts and borders with
# countries outside the table.
_OUTLINES: dict[str, list[list[LonLat]]] = {
    "DE": [_ring(
        _DE_NL, _DE_BE[1:], _DE_LU[1:], _DE_FR[1:], _DE_CH[1:], _DE_AT[1:], _DE_CZ[1:],
        _DE_PL[1:],
        [(13.90, 54.25), (13.60, 54.65), (13.00, 54.50), (12.40, 54.45), (11.10, 54.53),
         (10.90, 54.30), (10.20, 54.50), (9.95, 54.78)],  # Baltic coast
        _DE_DK,
        [(8.25, 55.00), (8.45, 54.30), (8.00, 53.75), (7.00, 53.75), (6.60, 53.62)],  # North Sea
    )],
    "NL": [_ring(
        _DE_NL[::-1],
        [(6.60, 53.62), (5.00, 53.45), (4.70, 53.20), (4.45, 52.40), (4.00, 51.95),
         (3.35, 51.75)],
        _NL_BE[:-1],
    )],
    "BE": [_ring(_NL_BE, _DE_BE[1:], _LU_BE[::-1][1:], _BE_FR[1:])],
    "LU": [_ring(_DE_LU, _LU_FR[1:], _LU_BE[1:-1])],
    "FR": [_ring(
        _BE_FR[::-1], _LU_FR[::-1][1:], _DE_FR[1:], _CH_FR[::-1][1:],
        [(7.00, 45.30), (6.60, 44.90), (7.60, 43.78), (6.00, 43.00), (4.50, 43.45),
         (3.17, 42.43), (1.70, 42.50), (-1.78, 43.35), (-1.20, 46.20), (-2.30, 47.10),
         (-4.80, 48.20), (-4.70, 48.60), (-1.90, 48.70), (-1.40, 49.70), (0.20, 49.50),
         (1.60, 50.20)],  # Alps, Mediterranean, Pyrenees, Atlantic, Channel
    )],
    "CH": [_ring(
        _DE_CH, _CH_AT[1:],
        [(10.45, 46.55), (10.05, 46.22), (9.00, 45.82), (8.45, 46.30), (7.85, 45.92)],  # Italy
        _CH_FR[:-1],
    )],
    "AT": [_ring(
        _DE_AT, _AT_CZ[1:],
        [(17.16, 48.00), (16.90, 47.70), (16.45, 47.40), (16.10, 46.85), (15.00, 46.60),
         (14.50, 46.42), (13.71, 46.52), (12.40, 46.70), (11.00, 46.76)],  # SK, HU, SI, IT
        _CH_AT[::-1][:-1],
    )],
    "CZ": [_ring(_DE_CZ[::-1], _AT_CZ[1:], [(17.50, 48.80)], _CZ_PL[:-1])],
    "PL": [_ring(
        _DE_PL[::-1], _CZ_PL[::-1][1:],
        [(22.50, 49.10), (24.10, 50.50), (23.60, 51.50), (23.90, 52.70), (23.50, 53.90),
         (22.80, 54.36), (19.60, 54.45), (18.50, 54.80), (16.50, 54.55)],  # east, Baltic
    )],
    "DK": [_ring(
        _DE_DK,
        [(8.10, 55.50), (8.10, 56.60), (8.60, 57.10), (10.60, 57.75), (10.50, 57.20),
         (10.30, 56.50), (10.90, 56.40), (12.60, 56.10), (12.70, 55.60), (12.20, 55.00),
         (12.10, 54.55), (11.30, 54.62), (10.00, 54.85)],  # Jutland and the islands
    )],
    "US": [
        _ring(
            _US_CA,
            [(-70.00, 43.70), (-69.90, 41.70), (-74.00, 40.40), (-75.50, 38.50),
             (-75.50, 35.20), (-81.00, 31.50), (-80.00, 26.80), (-80.05, 25.30),
             (-81.80, 24.50), (-82.70, 27.50), (-84.30, 30.00), (-89.00, 30.30),
             (-89.30, 29.00), (-94.00, 29.60), (-97.20, 27.60)],  # Atlantic, Gulf
            _US_MX,
            [(-118.50, 34.00), (-120.60, 34.50), (-122.50, 37.20), (-124.40, 40.40),
             (-124.60, 42.80), (-124.00, 46.30)],  # Pacific
        ),
        _ring(
            _AK_CA,
            [(-133.50, 54.60), (-136.50, 57.50), (-140.00, 59.70), (-146.00, 60.00),
             (-152.00, 57.00), (-165.00, 54.00), (-168.00, 65.50), (-156.00, 71.40)],
        ),  # Alaska
        [(-160.60, 18.80), (-154.70, 18.80), (-154.70, 22.30), (-160.60, 22.30)],  # Hawaii
    ],
    "CA": [_ring(
        _US_CA[::-1], [(-128.50, 50.80)], _AK_CA[::-1],
        [(-120.00, 70.00), (-95.00, 72.00), (-62.00, 82.00), (-60.00, 60.00),
         (-55.00, 52.00), (-52.60, 47.50), (-60.00, 45.50), (-66.00, 43.40)],
    )],
    "MX": [_ring(
        _US_MX,
        [(-116.00, 30.50), (-114.00, 27.50), (-109.50, 22.90), (-105.50, 20.50),
         (-104.00, 19.00), (-96.00, 15.70), (-92.20, 14.50), (-92.00, 17.80), (-89.00, 17.80),
         (-88.30, 18.50), (-87.50, 21.50), (-90.30, 21.10), (-91.50, 18.50), (-94.50, 18.20),
         (-97.40, 21.00)],
    )],
}  # fmt: skip

_KM_PER_DEG = 111.195
_BOXES: dict[str, list[tuple[float, float, float, float]]] = {
    code: [
        (min(x for x, _ in r), min(y for _, y in r), max(x for x, _ in r), max(y for _, y in r))
        for r in rings
    ]
    for code, rings in _OUTLINES.items()
}
"""(west, south, east, north) degrees of every ring, to skip far outlines quickly."""


def country_at(lat_deg: float, lon_deg: float, *, max_distance_km: float = 20.0) -> str:
    """ISO 3166-1 alpha-2 code of the table outline containing a WGS84 point, else "".

    Inside two outlines (coarse borders): the one the point is deeper inside. Outside all:
    the nearest outline within ``max_distance_km``.
    """
    best_code, best_score = "", -max_distance_km
    margin_lat_deg = max_distance_km / _KM_PER_DEG
    margin_lon_deg = margin_lat_deg / max(math.cos(math.radians(lat_deg)), 1e-6)
    for code, rings in _OUTLINES.items():
        for ring, (west, south, east, north) in zip(rings, _BOXES[code], strict=True):
            if not (
                south - margin_lat_deg <= lat_deg <= north + margin_lat_deg
                and west - margin_lon_deg <= lon_deg <= east + margin_lon_deg
            ):
                continue  # farther than max_distance_km from this outline
            distance_km = _boundary_distance_km(ring, lat_deg, lon_deg)
            score = distance_km if _contains(ring, lat_deg, lon_deg) else -distance_km
            if score > best_score:
                best_code, best_score = code, score
    return best_code


def country_of_points(points_deg: Iterable[tuple[float, float]]) -> str:
    """Most common :func:`country_at` of (lat_deg, lon_deg) points, "" when none is known."""
    votes = Counter(country_at(lat, lon) for lat, lon in points_deg)
    votes.pop("", None)
    if not votes:
        return ""
    return sorted(votes.items(), key=lambda kv: (-kv[1], kv[0]))[0][0]


def _contains(ring: Sequence[LonLat], lat_deg: float, lon_deg: float) -> bool:
    """Even-odd ray casting in lon/lat."""
    inside = False
    for (x1, y1), (x2, y2) in zip(ring, [*ring[1:], ring[0]], strict=True):
        if (y1 > lat_deg) != (y2 > lat_deg):
            x_cross = x1 + (lat_deg - y1) * (x2 - x1) / (y2 - y1)
            if lon_deg < x_cross:
                inside = not inside
    return inside


def _boundary_distance_km(ring: Sequence[LonLat], lat_deg: float, lon_deg: float) -> float:
    """Distance to the ring's edges on a local equirectangular projection."""
    kx = _KM_PER_DEG * math.cos(math.radians(lat_deg))
    best = math.inf
    for (x1, y1), (x2, y2) in zip(ring, [*ring[1:], ring[0]], strict=True):
        ax, ay = (x1 - lon_deg) * kx, (y1 - lat_deg) * _KM_PER_DEG
        dx, dy = (x2 - x1) * kx, (y2 - y1) * _KM_PER_DEG
        length2 = dx * dx + dy * dy
        t = 0.0 if length2 == 0.0 else min(1.0, max(0.0, -(ax * dx + ay * dy) / length2))
        best = min(best, math.hypot(ax + t * dx, ay + t * dy))
    return best
