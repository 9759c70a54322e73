"""Crafted OpenDRIVE documents for the all-points figures and the drivability check: straight
roads in a chain, one of them optionally placed a lane off (issue 14's failure)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace

from lidar2xodr.model.opendrive import (
    LaneSection,
    Line,
    OpenDrive,
    Road,
    RoadLink,
)
from tests.evaluation.test_metrics import curve_doc

LANE_W = 3.75
#: Two driving lanes right of the reference line, marks as in test_metrics.
SECTION: LaneSection = curve_doc().roads[0].lane_sections[0]


def linked_section(*, predecessor: bool, successor: bool) -> LaneSection:
    """``SECTION`` with every lane linked to the same id before and / or after."""
    lanes = tuple(
        replace(
            lane,
            predecessor=lane.id if predecessor else None,
            successor=lane.id if successor else None,
        )
        for lane in SECTION.right
    )
    return replace(SECTION, right=lanes)


def chain_doc(pieces: Sequence[tuple[float, float]]) -> OpenDrive:
    """Straight roads heading east, one per (length_m, y_m): road k+1 starts where road k
    ends in x, its reference line at y = ``y_m``; linked end to start, lane -i to lane -i.
    Georeferenced like :func:`tests.evaluation.test_metrics.curve_doc`."""
    roads = []
    x_m = 0.0
    last = len(pieces) - 1
    for k, (length_m, y_m) in enumerate(pieces):
        roads.append(
            Road(
                id=str(k + 1),
                length_m=length_m,
                plan_view=(Line(0.0, x_m, y_m, 0.0, length_m),),
                lane_sections=(linked_section(predecessor=k > 0, successor=k < last),),
                predecessor=RoadLink("road", str(k), "end") if k > 0 else None,
                successor=RoadLink("road", str(k + 2), "start") if k < last else None,
            )
        )
        x_m += length_m
    return replace(curve_doc(), roads=tuple(roads))


def lane_off_doc(stretch_m: float = 70.0, *, shift_m: float = -LANE_W) -> OpenDrive:
    """300 m in three roads, the middle one (``stretch_m`` long, from x = 115 m) placed
    ``shift_m`` to the side (default: a lane to the right)."""
    rest_m = 300.0 - 115.0 - stretch_m
    return chain_doc([(115.0, 0.0), (stretch_m, shift_m), (rest_m, 0.0)])
