"""The OpenSCENARIO document model of a replayed drive: entities and their timed tracks.

Shared by the export step that builds it (:mod:`lidar2xodr.export.scenario`) and
:mod:`lidar2xodr.io.openscenario` that writes it.
"""

from __future__ import annotations

from dataclasses import dataclass

from lidar2xodr.model import FloatArray


@dataclass(frozen=True, slots=True)
class EntityTrack:
    """One entity and its trajectory in the map frame.

    ``time_s``: (N,) seconds from the scenario start, increasing. ``xyz_m``: (N, 3) map frame,
    centre of the rear axle projected to the ground for the ego, box centre at ground height
    for objects. ``heading_rad``: (N,). ``size_m``: length, width, height.
    """

    name: str
    category: str
    size_m: tuple[float, float, float]
    time_s: FloatArray
    xyz_m: FloatArray
    heading_rad: FloatArray
    centre_x_m: float = 0.0


@dataclass(frozen=True, slots=True)
class Scenario:
    """A replayed drive: the map file (relative to the .xosc) and every entity's track."""

    xodr_path: str
    tracks: tuple[EntityTrack, ...]
    date: str = "2024-01-01T00:00:00"
    description: str = "drive replayed by lidar2xodr"
