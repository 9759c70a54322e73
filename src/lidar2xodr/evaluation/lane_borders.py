"""Lane borders of two maps paired at matched samples (paper IV, Table I "lane" figures).

At each sample (a road and s on each map), the borders of the driving lanes (wider than
``MIN_LANE_WIDTH_M``) of both maps, ordered from the left and paired in that order (reversed
where our road runs against theirs); lateral distance measured along the reference's normal.
Lane-count agreement: share of samples with the same number of driving lanes. RoadMark
agreement: share of paired borders with the same type. Per border (the k-th paired border
from the left): its own RMSE and pairs, so that one border off (a right edge taken from the
verge) shows as itself and not as a slightly worse average.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from lidar2xodr.evaluation.drivability import DRIVING_LANE_TYPES
from lidar2xodr.evaluation.frames import XYTransform
from lidar2xodr.geometry import lane_borders_t, lane_section_at, road_xyz
from lidar2xodr.model import FloatArray, IntArray
from lidar2xodr.model.opendrive import Road

MIN_LANE_WIDTH_M = 0.5
_SAME_BORDER_M = 0.01


@dataclass(frozen=True, slots=True)
class _CrossSections:
    """Per sample: driving-lane borders from the left (NaN-padded), their marks, lane count."""

    xy: FloatArray  # (N, K, 2) border points in the common frame
    marks: IntArray  # (N, K) mark type codes
    count: IntArray  # (N,) driving lanes
    normal: FloatArray  # (N, 2) unit left normal of the reference line
    tangent: FloatArray  # (N, 2)


@dataclass(frozen=True, slots=True)
class Side:
    """One map's matched samples: roads, transform, road index and s per sample."""

    roads: Sequence[Road]
    transform: XYTransform
    road: IntArray
    s: FloatArray


@dataclass(frozen=True, slots=True)
class LaneFigures:
    """Border RMSE (m) and pairs, lane-count and roadMark agreement (shares), and per border
    from the left its RMSE (m) and pairs."""

    rmse_m: float
    pairs: int
    count_agreement: float
    mark_agreement: float
    rmse_by_border_m: tuple[float, ...]
    pairs_by_border: tuple[int, ...]


def lane_figures(cand_side: Side, ref_side: Side) -> LaneFigures:
    """The lane figures over the samples (``cand_side`` and ``ref_side`` row by row: the
    same sample on each map)."""
    if len(cand_side.s) == 0:
        return LaneFigures(math.nan, 0, math.nan, math.nan, (), ())
    vocab: dict[str, int] = {"none": 0}
    cand = _cross_sections(cand_side, vocab)
    ref = _cross_sections(ref_side, vocab)
    opposite = (cand.tangent * ref.tangent).sum(-1) < 0
    cand_xy, cand_marks = cand.xy.copy(), cand.marks.copy()
    for i in np.flatnonzero(opposite):  # our left is their right: reverse the order
        k = int(np.sum(~np.isnan(cand.xy[i, :, 0])))
        cand_xy[i, :k] = cand.xy[i, :k][::-1]
        cand_marks[i, :k] = cand.marks[i, :k][::-1]
    width = min(cand_xy.shape[1], ref.xy.shape[1])
    diff = cand_xy[:, :width] - ref.xy[:, :width]
    lateral = np.abs((diff * ref.normal[:, None, :]).sum(-1))
    paired = ~np.isnan(lateral)
    pairs = int(paired.sum())
    rmse = float(np.sqrt(np.mean(lateral[paired] ** 2))) if pairs else math.nan
    same_mark = cand_marks[:, :width] == ref.marks[:, :width]
    mark_agreement = float(same_mark[paired].mean()) if pairs else math.nan
    count_agreement = float(np.mean(cand.count == ref.count))
    per_pairs = paired.sum(axis=0)
    squares = np.where(paired, lateral, 0.0) ** 2
    per_rmse = np.sqrt(squares.sum(axis=0) / np.maximum(per_pairs, 1))
    used = per_pairs > 0
    return LaneFigures(
        rmse,
        pairs,
        count_agreement,
        mark_agreement,
        tuple(float(v) for v in per_rmse[used]),
        tuple(int(v) for v in per_pairs[used]),
    )


def _cross_sections(side: Side, vocab: dict[str, int]) -> _CrossSections:
    roads, transform, road_index, s_m = side.roads, side.transform, side.road, side.s
    n = len(s_m)
    per_road: list[tuple[IntArray, FloatArray, IntArray]] = []
    count = np.zeros(n, dtype=np.int64)
    width = 1
    for index in np.unique(road_index):
        rows = np.flatnonzero(road_index == index)
        t, marks, lanes = _border_t(roads[int(index)], s_m[rows], vocab)
        per_road.append((rows, t, marks))
        count[rows] = lanes
        width = max(width, t.shape[1])
    border_t = np.full((n, width), np.nan)
    mark = np.zeros((n, width), dtype=np.int64)
    for rows, t, marks in per_road:
        border_t[rows, : t.shape[1]] = t
        mark[rows, : t.shape[1]] = marks
    xy = np.full((n, width, 2), np.nan)
    normal = np.zeros((n, 2))
    tangent = np.zeros((n, 2))
    for index in np.unique(road_index):
        rows = np.flatnonzero(road_index == index)
        road = roads[int(index)]
        s = s_m[rows]
        base = _xy(road, s, np.zeros_like(s), transform)
        normal[rows] = _unit(_xy(road, s, np.ones_like(s), transform) - base)
        ahead = _xy(road, s + 0.1, np.zeros_like(s), transform)
        tangent[rows] = _unit(ahead - base)
        t = border_t[rows]
        ok = ~np.isnan(t)
        s_rep = np.broadcast_to(s[:, None], t.shape)
        pts = _xy(road, s_rep[ok], t[ok], transform)
        block = np.full((len(rows), width, 2), np.nan)
        block[ok] = pts
        xy[rows] = block
    return _CrossSections(xy, mark, count, normal, tangent)


def _xy(road: Road, s: FloatArray, t: FloatArray, transform: XYTransform) -> FloatArray:
    p = road_xyz(road, s, t)
    x, y = transform(p[:, 0], p[:, 1])
    return np.stack([x, y], axis=-1)


def _unit(v: FloatArray) -> FloatArray:
    return np.asarray(v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-12))


def _border_t(
    road: Road, s: FloatArray, vocab: dict[str, int]
) -> tuple[FloatArray, IntArray, IntArray]:
    """Borders (t, descending, NaN-padded) of the driving lanes at s, the mark on each, and
    the number of driving lanes."""
    borders = lane_borders_t(road, s)
    section = lane_section_at(road, s)
    ids = sorted(borders)
    outer = np.stack([borders[i] for i in ids], axis=1)  # (N, L)
    missing = np.full_like(s, np.nan)
    inner = np.stack([borders.get(_inner_id(i), missing) for i in ids], axis=1)
    driving = np.zeros_like(outer, dtype=bool)
    mark = np.zeros_like(outer, dtype=np.int64)
    for k, sec in enumerate(road.lane_sections):
        rows = section == k
        local = s[rows] - sec.s_m
        for lane in (*sec.left, sec.center, *sec.right):
            col = ids.index(lane.id)
            if lane.id != 0:
                driving[rows, col] = lane.type in DRIVING_LANE_TYPES
            mark[rows, col] = _mark_codes(lane.road_marks, local, vocab)
    wide = np.abs(outer - inner) > MIN_LANE_WIDTH_M
    use = driving & wide & (np.array(ids) != 0)
    candidates = np.concatenate([np.where(use, outer, np.nan), np.where(use, inner, np.nan)], 1)
    t = -np.sort(-candidates, axis=1)  # descending, NaN last
    dup = np.zeros_like(t, dtype=bool)
    dup[:, 1:] = np.abs(np.diff(t, axis=1)) < _SAME_BORDER_M
    t = np.where(dup, np.nan, t)
    t = -np.sort(-t, axis=1)
    keep = max(1, int(np.sum(~np.isnan(t), axis=1).max(initial=0)))
    t = t[:, :keep]
    match = np.abs(t[:, :, None] - outer[:, None, :]) < _SAME_BORDER_M
    has = match.any(-1)
    first = np.argmax(match, axis=-1)
    marks = np.where(has, np.take_along_axis(mark, first, axis=1), 0)
    return t, marks.astype(np.int64), use.sum(axis=1).astype(np.int64)


def _inner_id(lane_id: int) -> int:
    if lane_id == 0:
        return 0
    return lane_id - 1 if lane_id > 0 else lane_id + 1


def _mark_codes(marks: Sequence[Any], local_s: FloatArray, vocab: dict[str, int]) -> IntArray:
    if not marks:
        return np.zeros(len(local_s), dtype=np.int64)
    ordered = sorted(marks, key=lambda m: m.s_offset_m)
    codes = np.array([vocab.setdefault(m.type, len(vocab)) for m in ordered], dtype=np.int64)
    starts = np.array([m.s_offset_m for m in ordered])
    index = np.searchsorted(starts, local_s, side="right") - 1
    return np.where(index >= 0, codes[np.clip(index, 0, None)], 0).astype(np.int64)
