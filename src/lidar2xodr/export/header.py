"""OpenDRIVE header: geoReference, true bounds, fixed date, data quality (paper III-H).

- ``geoReference``: the PROJ string of our local transverse Mercator (the writer puts it
  in CDATA), so every consumer projects exactly as we did; no ``<offset>`` (map = projected).
- north / south / east / west: the extent of the reference lines (map metres), sampled
  every ``bounds_step_m`` plus every geometry end.
- ``date``: the configured fixed date (reproducible output), never the clock.
- accuracy: OpenDRIVE 1.6/1.7 ``t_dataQuality`` with ``<error xyAbsolute xyRelative zAbsolute
  zRelative/>`` (all four attributes required). The schema allows it in the additional data
  of any element; we write it as a child of ``<header>`` (after ``geoReference``, before
  ``userData``). Our ``Header`` type has no field for it, so the values travel in
  ``user_data`` under ``dataQuality.error.*``; the writer turns a complete set of the four
  into the ``<dataQuality>`` element and the reader reads it back into the same keys.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from lidar2xodr.export.profile import sample_sorted
from lidar2xodr.geo import LocalFrame
from lidar2xodr.model.opendrive import Header, Road


def make_header(
    roads: Sequence[Road],
    *,
    frame: LocalFrame,
    date: str,
    rev_minor: int,
    bounds_step_m: float,
    name: str = "",
    accuracy_m: float | None = None,
) -> Header:
    """Header for a map of ``roads`` in ``frame`` (paper III-H); bounds rounded to the
    millimetre from the reference lines sampled every ``bounds_step_m``."""
    north, south, east, west = _bounds(roads, bounds_step_m)
    user_data: dict[str, str] = {}
    if accuracy_m is not None:
        user_data = {
            "dataQuality.error.xyAbsolute": f"{accuracy_m:.3f}",
            "dataQuality.error.xyRelative": f"{accuracy_m:.3f}",
            "dataQuality.error.zAbsolute": f"{accuracy_m:.3f}",
            "dataQuality.error.zRelative": f"{accuracy_m:.3f}",
        }
    return Header(
        rev_major=1,
        rev_minor=rev_minor,
        name=name,
        date=date,
        north=north,
        south=south,
        east=east,
        west=west,
        geo_reference=frame.proj_string,
        user_data=user_data,
    )


def _bounds(roads: Sequence[Road], step_m: float) -> tuple[float, float, float, float]:
    xs: list[np.ndarray] = []
    ys: list[np.ndarray] = []
    for road in roads:
        ends = [g.s_m + g.length_m for g in road.plan_view]
        count = max(int(np.ceil(road.length_m / step_m)), 1) + 1
        s = np.unique(np.concatenate([np.linspace(0.0, road.length_m, count), ends]))
        x, y, _ = sample_sorted(road.plan_view, s)
        xs.append(x)
        ys.append(y)
    if not xs:
        return 0.0, 0.0, 0.0, 0.0
    x_all, y_all = np.concatenate(xs), np.concatenate(ys)
    return (
        round(float(y_all.max()), 3),
        round(float(y_all.min()), 3),
        round(float(x_all.max()), 3),
        round(float(x_all.min()), 3),
    )
