"""Map queries: which road and lane a map-frame position is on, and where in it.

Used to check that replayed vehicles land in the right lane (OpenSCENARIO, paper IV) and to
compare maps lane by lane. Works on any :class:`~lidar2xodr.io.opendrive.OpenDrive`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike
from scipy.spatial import cKDTree

from lidar2xodr.geometry import lane_borders_t, sample_plan_view
from lidar2xodr.model import FloatArray, IntArray
from lidar2xodr.model.opendrive import OpenDrive, Road

_END_TOLERANCE_M = 0.05


@dataclass(frozen=True, slots=True)
class LanePositions:
    """Per query point: road id ("" when off every road), lane id (0 when off the lanes),
    s and t on that road, and the offset from the lane's centre line (m, left positive)."""

    road_id: tuple[str, ...]
    lane_id: IntArray
    s_m: FloatArray
    t_m: FloatArray
    offset_in_lane_m: FloatArray


class LaneLocator:
    """Nearest-reference-line lookup over all roads, sampled every ``step_m``."""

    def __init__(self, doc: OpenDrive, *, step_m: float = 0.5) -> None:
        self._roads: list[Road] = list(doc.roads)
        xs, ys, ss, owners = [], [], [], []
        for n, road in enumerate(self._roads):
            s = np.append(np.arange(0.0, road.length_m, step_m), road.length_m)
            x, y, _ = sample_plan_view(road.plan_view, s)
            xs.append(x)
            ys.append(y)
            ss.append(s)
            owners.append(np.full(len(s), n))
        self._xy = np.column_stack([np.concatenate(xs), np.concatenate(ys)])
        self._s = np.concatenate(ss)
        self._owner = np.concatenate(owners)
        self._tree = cKDTree(self._xy)

    def locate(self, x_m: ArrayLike, y_m: ArrayLike, *, candidates: int = 8) -> LanePositions:
        """Road and lane of each point; among nearby roads the one whose lanes contain it."""
        query = np.column_stack([np.asarray(x_m, float).ravel(), np.asarray(y_m, float).ravel()])
        _, nearest = self._tree.query(query, k=min(candidates, len(self._s)))
        nearest = np.atleast_2d(nearest)
        n = len(query)
        road_ids = [""] * n
        lane_id = np.zeros(n, dtype=np.int64)
        s_out, t_out, off_out = (np.full(n, np.nan) for _ in range(3))
        for i in range(n):
            best: tuple[float, str, int, float, float, float] | None = None
            for road_index in dict.fromkeys(self._owner[nearest[i]]):
                hit = self._on_road(int(road_index), query[i], nearest[i])
                if hit is not None and (best is None or hit[0] < best[0]):
                    best = hit
            if best is not None:
                _, road_ids[i], lane_id[i], s_out[i], t_out[i], off_out[i] = best
        return LanePositions(tuple(road_ids), lane_id, s_out, t_out, off_out)

    def _on_road(
        self, road_index: int, point: FloatArray, nearest: IntArray
    ) -> tuple[float, str, int, float, float, float] | None:
        road = self._roads[road_index]
        s0 = float(self._s[nearest[self._owner[nearest] == road_index][0]])
        s, t = _project(road, point, s0)
        if not -_END_TOLERANCE_M <= s <= road.length_m + _END_TOLERANCE_M:
            return None  # beyond the road's ends: not on this road
        s = min(max(s, 0.0), road.length_m)
        lane, offset = _lane_at(road, s, t)
        if lane == 0:
            return None
        return (abs(offset), road.id, lane, s, t, offset)


def _project(road: Road, point: FloatArray, s0: float) -> tuple[float, float]:
    """Foot point of ``point`` on the reference line by Newton steps from s0.

    The returned s may lie outside [0, length] (the point is beyond an end of the road);
    t is then measured from the end's cross-section.
    """
    s = s0
    end = s0
    for _ in range(6):
        end = float(np.clip(s, 0.0, road.length_m))
        x, y, hdg = sample_plan_view(road.plan_view, np.array([end]))
        dx, dy = point[0] - x[0], point[1] - y[0]
        along = dx * np.cos(hdg[0]) + dy * np.sin(hdg[0])
        s = end + along
        if abs(along) < 1e-4 or not 0.0 <= s <= road.length_m:
            break
    x, y, hdg = sample_plan_view(road.plan_view, np.array([end]))
    t = -(point[0] - x[0]) * np.sin(hdg[0]) + (point[1] - y[0]) * np.cos(hdg[0])
    return s, float(t)


def _lane_at(road: Road, s: float, t: float) -> tuple[int, float]:
    """Lane id containing t at s and the offset from its centre (0, nan when outside)."""
    borders = {k: float(v[0]) for k, v in lane_borders_t(road, np.array([s])).items()}
    for lane_id in sorted(borders, key=abs):
        if lane_id == 0 or np.isnan(borders[lane_id]):
            continue
        inner = borders[lane_id - 1] if lane_id > 0 else borders[lane_id + 1]
        outer = borders[lane_id]
        low, high = min(inner, outer), max(inner, outer)
        if low <= t <= high and high - low > 1e-3:
            return lane_id, t - (low + high) / 2
    return 0, float("nan")
