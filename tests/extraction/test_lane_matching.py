"""Step 8: stripes matched to lane borders, neighbour votes (paper III-G)."""

from __future__ import annotations

import numpy as np

from lidar2xodr.config import ExtractionConfig
from lidar2xodr.extraction.lane_matching import (
    Assignment,
    BorderGroup,
    BorderScores,
    assign_borders,
    neighbour_votes,
)
from lidar2xodr.model import MarkingClass

PARAMS = ExtractionConfig()
SCORES = BorderScores(
    misfit_m=PARAMS.score_misfit_m,
    class_fit=PARAMS.score_class,
    class_wrong=PARAMS.score_class_wrong,
    width=PARAMS.score_width,
    vote=PARAMS.score_vote,
    unmatched=PARAMS.score_unmatched,
    no_ground=PARAMS.score_no_ground,
    per_lane=PARAMS.score_per_lane,
)


def _group(offset: float, kind: MarkingClass, wide: bool | None) -> BorderGroup:
    return BorderGroup((0,), offset, kind, wide, 10)


def _assign(
    groups: list[BorderGroup],
    lanes: int | None = 3,
    votes: list[int | None] | None = None,
    *,
    right_lane_width_m: float | None = None,
    shoulder_m: float = 2.5,
) -> Assignment:
    return assign_borders(
        groups=groups,
        lanes=lanes,
        max_lanes=5,
        lane_width_m=3.75,
        right_lane_width_m=right_lane_width_m,
        shoulder_m=shoulder_m,
        ground_extent_m=None,
        votes=votes or [None] * len(groups),
        max_misfit_m=0.8,
        margin=1.0,
        ground_margin_m=PARAMS.ground_extent_margin_m,
        scores=SCORES,
    )


def test_full_cross_section() -> None:
    groups = [
        _group(5.6, "solid", True),
        _group(1.9, "dashed", False),
        _group(-1.85, "dashed", False),
        _group(-5.6, "solid", True),
    ]
    result = _assign(groups)
    assert result.borders == (0, 1, 2, 3)
    assert not result.ambiguous
    inferred = _assign(groups, lanes=None)
    assert inferred.lanes == 3
    assert inferred.borders == (0, 1, 2, 3)


def test_right_edge_and_a_dashed_line_left_of_it() -> None:
    result = _assign([_group(1.9, "dashed", False), _group(-1.85, "solid", True)])
    assert result.borders == (2, 3)
    assert not result.ambiguous


def test_a_narrower_right_lane_keeps_the_edge_line_over_the_verge_beyond_it() -> None:
    # Sweep seed 0, curvy drive 1, segment e42 (no shoulder): the edge line 3.27 m right of
    # the separator (a 3.5 m right lane), and chains of verge clutter 0.84 m further out with
    # more markings. With every lane 3.75 m wide both fit the right edge about as badly, and
    # the clutter won: the right lane came out 0.85 m too wide for 150 m.
    groups = [
        BorderGroup((0,), 5.18, "solid", True, 82),
        BorderGroup((1,), 1.34, "dashed", False, 16),
        BorderGroup((2,), -1.93, "solid", True, 6),
        BorderGroup((3, 4, 5), -2.77, "solid", True, 29),
    ]
    uniform = _assign(groups, lanes=2, shoulder_m=0.0)
    assert uniform.borders == (0, 1, None, 2)
    narrower = _assign(groups, lanes=2, shoulder_m=0.0, right_lane_width_m=3.5)
    assert narrower.borders == (0, 1, 2, None)
    assert narrower.score > uniform.score


def test_one_separator_is_ambiguous_until_a_neighbour_votes() -> None:
    groups = [_group(0.0, "dashed", False)]
    guess = _assign(groups)
    assert guess.ambiguous
    assert "border assignment" in guess.reason
    decided = _assign(groups, votes=[2])
    assert decided.borders == (2,)
    assert not decided.ambiguous


def test_neighbour_votes_follow_the_continued_border() -> None:
    x = np.arange(0.0, 50.0, 0.5)
    borders = {b: np.stack([x, 1.875 - 3.75 * b + 0 * x, 0 * x], 1) for b in range(4)}
    ours = np.array([[60.0, -1.9, 0.0], [78.0, -1.85, 0.0]])
    far = np.array([[200.0, -1.9, 0.0]])
    votes = neighbour_votes(
        group_points_m=[ours, far],
        neighbour_borders_m=[borders],
        match_m=0.75,
        extend_m=25.0,
        extend_step_m=PARAMS.neighbour_extend_step_m,
        direction_points=PARAMS.neighbour_direction_points,
        vote_share=PARAMS.neighbour_vote_share,
    )
    assert votes == [1, None]


def test_shift_costs_and_a_shift_imposed_by_the_chain() -> None:
    """Two dashed separators on a 3-lane road: they fit borders (1, 2) best, (2, 3) at a
    cost (the shift the chain may impose)."""
    groups = [_group(1.9, "dashed", False), _group(-1.85, "dashed", False)]
    best = _assign(groups)
    assert best.borders == (1, 2)
    costs = dict(zip((-2, -1, 1, 2), best.shift_costs, strict=True))
    assert costs[1] is not None and costs[1] >= 0
    moved = assign_borders(
        groups=groups, lanes=3, max_lanes=5, lane_width_m=3.75, shoulder_m=2.5,
        ground_extent_m=None, votes=[None, None], max_misfit_m=0.8, margin=1.0,
        ground_margin_m=PARAMS.ground_extent_margin_m, scores=SCORES, shift=1,
    )  # fmt: skip
    assert moved.borders == (2, 3)
    assert not moved.ambiguous
    back = dict(zip((-2, -1, 1, 2), moved.shift_costs, strict=True))
    assert back[-1] is not None and back[-1] <= 0  # moving back gains what the shift cost
