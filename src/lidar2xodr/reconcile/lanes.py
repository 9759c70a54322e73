"""Joint lane assignment along each chain of segments (issue 14, beyond the paper).

Paper III-G matches every segment's stripes to the lane borders alone. Where the evidence of
one segment is weak (worn dashes, traffic hiding the edge line, a lane more or less than OSM
says), it can place the whole segment a lane off: its reference line (the middle of the
leftmost lane) is then a lane width beside its neighbours' at both joints. This module
decides the lane index of every segment of a chain together.

Model. A chain is a run of segments that follow each other through shared OSM nodes
(:func:`lidar2xodr.model.segment_runs`). Each segment ``j`` gets a state ``k_j``: the number
of lanes by which its own best border assignment is moved (border index ``b -> b + k``; the
reference line then lies ``k`` lane widths further left). The cost of a state sequence is

- per segment, what the shift costs the segment's own evidence: the score its assignment
  loses (``lane_shift_cost_k`` of the first-pass quality, paper III-G scores: classes that
  fit their borders, paint widths, road edges on the asphalt, OSM lane count), times
  ``shift_weight``; a shift that no placement of the segment's stripes allows is impossible
  (the quality leaves it out); a result without shift costs (older, or edited by hand)
  costs ``unknown_shift_cost`` per lane;
- per joint between consecutive measured segments, the lateral offset ``o`` of the next
  reference line's start from the end of the current one: after the shifts it is
  ``o + (k_next - k_current) * w``, costing ``min((r / joint_sigma_m)^2, joint_cap)``. The
  leftmost lane continues through a joint (motorways add and drop lanes on the right), so
  the reference lines meet; only where the OSM lane count changes at the joint the cap is
  ``lane_change_cap`` (a lane added on the left moves the reference line by a lane).

The ego's lane track is in this already: both reference lines are in the map frame the
ego's poses give, so a continuous ego path and meeting reference lines are one condition.
The minimum over all sequences is found by dynamic programming (Viterbi) per chain; a failed
segment splits the chain (its bridge carries no evidence). A segment is only moved when it
then meets its neighbours at both joints within ``accept_offset_m``: an error that is not a
whole number of lanes is left to the second pass with the neighbours' votes. The result is
deterministic: a function of the first-pass results alone, ties broken towards no shift.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from lidar2xodr.geometry import lateral_offset_m
from lidar2xodr.model import FloatArray, Segment, SegmentResult, SegmentStatus, segment_runs


@dataclass(frozen=True, slots=True)
class JointLaneParams:
    """The costs of :mod:`lidar2xodr.reconcile.lanes` (config section ``reconcile``)."""

    lane_width_m: float
    max_shift: int
    joint_sigma_m: float
    joint_cap: float
    lane_change_cap: float
    shift_weight: float
    unknown_shift_cost: float
    heading_points: int
    accept_offset_m: float


@dataclass(frozen=True, slots=True)
class JointDecision:
    """A segment moved by the chain: ``shift`` lanes; ``gain``: the cost saved."""

    segment_id: str
    shift: int
    gain: float


def joint_lane_shifts(
    segments: Sequence[Segment],
    results: Mapping[str, SegmentResult | None],
    *,
    params: JointLaneParams,
) -> list[JointDecision]:
    """The segments whose lane index the joint assignment of their chain moves, in chain
    order (segments without a usable result stay as they are)."""
    decisions = []
    for run in segment_runs(segments):
        for part in _measured_parts(run, results):
            decisions.extend(_solve(part, params))
    return decisions


def _measured_parts(
    run: Sequence[Segment], results: Mapping[str, SegmentResult | None]
) -> list[list[tuple[Segment, SegmentResult]]]:
    """The run split at segments without a usable first-pass result."""
    parts: list[list[tuple[Segment, SegmentResult]]] = [[]]
    for segment in run:
        result = results.get(segment.id)
        if result is None or result.status is SegmentStatus.FAILED or len(result.reference_m) < 2:
            parts.append([])
        else:
            parts[-1].append((segment, result))
    return [p for p in parts if len(p) >= 2]


def _solve(
    part: Sequence[tuple[Segment, SegmentResult]], params: JointLaneParams
) -> list[JointDecision]:
    """Viterbi over one measured part of a chain: the shifts of least total cost."""
    shifts = np.arange(-params.max_shift, params.max_shift + 1, dtype=np.float64)
    unary = np.array([[_shift_cost(r, round(k), params) for k in shifts] for _, r in part])
    total = unary[0].copy()
    back = np.zeros((len(part), shifts.size), dtype=np.int64)
    for j in range(1, len(part)):
        pair = _pair_costs(part[j - 1], part[j], shifts, params)  # (previous k, next k)
        options = total[:, None] + pair
        back[j] = np.argmin(options + _tie_break(shifts)[:, None], axis=0)
        total = options[back[j], np.arange(shifts.size)] + unary[j]
    state = int(np.argmin(total + _tie_break(shifts)))
    states = [state]
    for j in range(len(part) - 1, 0, -1):
        state = int(back[j, state])
        states.append(state)
    states.reverse()
    zero = params.max_shift
    cost_zero = float(unary[:, zero].sum())
    for j in range(1, len(part)):
        cost_zero += float(_pair_costs(part[j - 1], part[j], shifts, params)[zero, zero])
    gain = cost_zero - float(total.min())
    joints = [
        lateral_offset_m(
            part[j - 1][1].reference_m, part[j][1].reference_m[0], points=params.heading_points
        )
        + (shifts[states[j]] - shifts[states[j - 1]]) * params.lane_width_m
        for j in range(1, len(part))
    ]
    return [
        JointDecision(segment.id, round(shifts[s]), gain)
        for j, ((segment, _), s) in enumerate(zip(part, states, strict=True))
        if shifts[s] != 0 and _meets(joints, j, params.accept_offset_m)
    ]


def _meets(joints: Sequence[float], j: int, accept_offset_m: float) -> bool:
    """Whether segment ``j`` meets its measured neighbours after the shifts: a shift that
    leaves a joint more than ``accept_offset_m`` off did not find the segment's lane (its
    error is not a whole number of lanes) and is not made."""
    around = [joints[i] for i in (j - 1, j) if 0 <= i < len(joints)]
    return all(abs(offset) <= accept_offset_m for offset in around)


def _tie_break(shifts: FloatArray) -> FloatArray:
    """A negligible cost per lane of shift: equal costs are decided towards no shift."""
    return np.abs(shifts).astype(np.float64) * 1e-9


def _shift_cost(result: SegmentResult, k: int, params: JointLaneParams) -> float:
    """What moving the segment by ``k`` lanes costs its own evidence (inf: impossible)."""
    if k == 0:
        return 0.0
    value = result.quality.get(f"lane_shift_cost_{k:+d}")
    if isinstance(value, int | float):
        return params.shift_weight * float(value)
    if "border_shift" in result.quality:  # it reports its shift costs: this one is impossible
        return math.inf
    return params.unknown_shift_cost * abs(k)  # an older or hand-made result


def _pair_costs(
    current: tuple[Segment, SegmentResult],
    following: tuple[Segment, SegmentResult],
    shifts: FloatArray,
    params: JointLaneParams,
) -> FloatArray:
    """(K, K) cost of the joint for every (current shift, next shift)."""
    offset_m = lateral_offset_m(
        current[1].reference_m, following[1].reference_m[0], points=params.heading_points
    )
    moved = offset_m + (shifts[None, :] - shifts[:, None]) * params.lane_width_m
    lanes_change = current[0].edge.lanes != following[0].edge.lanes
    cap = params.lane_change_cap if lanes_change else params.joint_cap
    return np.minimum((moved / params.joint_sigma_m) ** 2, cap)
