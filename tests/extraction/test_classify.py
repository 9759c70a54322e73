"""Step 7: solid / dashed / unknown (paper III-F)."""

from __future__ import annotations

import numpy as np

from lidar2xodr.config import ExtractionConfig
from lidar2xodr.extraction.classify import classify_stripe

PARAMS = ExtractionConfig()


def _classify(lengths: list[float], x: list[float], solid_parts: int = 0) -> str:
    centres = np.stack([np.array(x), np.zeros(len(x)), np.zeros(len(x))], axis=1)
    return classify_stripe(
        lengths_m=np.array(lengths),
        centres_m=centres,
        solid_parts=solid_parts,
        dash_length_m=6.0,
        gap_length_m=12.0,
        solid_min_length_m=12.0,
        tolerance=0.1,
        dashed_share=0.5,
        min_markings=4,
        solid_coverage=0.7,
        paint_gap_share=PARAMS.paint_gap_share,
        period_tolerance_factor=PARAMS.period_tolerance_factor,
        coverage_min_dashes=PARAMS.solid_coverage_min_dashes,
    )


def test_size_rule() -> None:
    assert _classify([6.0, 5.8, 6.2, 3.0], [0, 18, 36, 54]) == "dashed"


def test_distance_rule_with_undersampled_dashes_and_a_missing_one() -> None:
    lengths = [3.0, 2.5, 4.0, 2.0, 3.5, 2.0]
    assert _classify(lengths, [0, 18, 36, 72, 90, 108]) == "dashed"


def test_split_solid_and_fragmented_solid() -> None:
    assert _classify([6.0] * 4, [3, 9, 15, 21], solid_parts=4) == "solid"
    assert _classify([1.0] * 12, [float(k) * 1.5 for k in range(12)]) == "solid"


def test_too_few_markings_is_unknown() -> None:
    assert _classify([3.0, 2.0], [0, 18]) == "unknown"
    assert _classify([], []) == "unknown"


def test_unknown_stripes_take_the_rule_of_their_border() -> None:
    from lidar2xodr.extraction.classify import resolve_by_rules

    assert resolve_by_rules("unknown", 0, lanes=3, edges_solid=True) == "solid"
    assert resolve_by_rules("unknown", 3, lanes=3, edges_solid=True) == "solid"
    assert resolve_by_rules("unknown", 2, lanes=3, edges_solid=True) == "dashed"
    assert resolve_by_rules("unknown", None, lanes=3, edges_solid=True) == "unknown"
    assert resolve_by_rules("unknown", 0, lanes=3, edges_solid=False) == "unknown"
    # a measured class is never overridden, even when it contradicts the rule
    assert resolve_by_rules("dashed", 0, lanes=3, edges_solid=True) == "dashed"
