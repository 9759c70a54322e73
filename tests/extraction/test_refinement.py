"""Step 6: fusing chains through their end points (paper III-E)."""

from __future__ import annotations

import numpy as np

from lidar2xodr.config import ExtractionConfig
from lidar2xodr.extraction.refinement import absorb_overlapping, refine_chains

PARAMS = ExtractionConfig()


def _arc(radius_m: float, s: np.ndarray, t: float) -> np.ndarray:
    r = radius_m - t
    return np.stack([r * np.sin(s / radius_m), radius_m - r * np.cos(s / radius_m), 0 * s], 1)


def _refine(chains: list[list[int]], centres: np.ndarray) -> list[list[int]]:
    return refine_chains(
        chains=chains,
        centres_m=centres,
        directions=np.tile([1.0, 0.0, 0.0], (centres.shape[0], 1)),
        step_m=3.0,
        max_distance_m=63.0,
        radius_m=1.875,
        absorb_lateral_m=0.4,
        max_lateral_m=1.0,
        curve_span_m=PARAMS.refine_curve_span_m,
        curve_fit_m=PARAMS.refine_curve_fit_m,
        curve_fit_rms_m=PARAMS.refine_curve_fit_rms_m,
        min_radius_m=PARAMS.refine_min_radius_m,
        min_ahead_m=PARAMS.refine_min_ahead_m,
        absorb_margin=PARAMS.absorb_margin,
        absorb_beyond_m=PARAMS.absorb_beyond_m,
    )


def test_two_missing_dashes_are_bridged_on_a_curve() -> None:
    s = np.arange(0.0, 200.0, 18.0)
    own = _arc(500.0, s, 0.0)
    other = _arc(500.0, s, -3.75)
    centres = np.concatenate([own, other])
    n = s.size
    gap = [0, 1, 2, 3, 4], [7, 8, 9, 10]  # dashes 5 and 6 missing: 54 m between centres
    chains = [gap[0], gap[1], [n + k for k in range(6)], [n + k for k in range(6, n)]]
    fused = sorted(_refine(chains, centres), key=lambda c: c[0])
    assert fused == [[0, 1, 2, 3, 4, 7, 8, 9, 10], list(range(n, 2 * n))]


def test_overlapping_fragments_of_one_line_are_absorbed() -> None:
    x = np.arange(0.0, 100.0, 6.0)
    line = np.stack([x, 0.02 * np.sin(x), 0 * x], axis=1)
    chains = [list(range(0, x.size, 2)), list(range(1, x.size, 2))]
    fused = _refine(chains, line)
    assert fused == [list(range(x.size))]


def test_a_fragment_is_absorbed_by_the_line_it_lies_on_only() -> None:
    x = np.arange(0.0, 100.0, 6.0)
    lines = [np.stack([x, np.full_like(x, y), 0 * x], axis=1) for y in (3.75, 0.0, -3.75)]
    fragment = np.stack([x[3:6] + 3.0, np.full(3, 0.1), np.zeros(3)], axis=1)  # middle line
    stray = np.array([[50.0, 1.9, 0.0], [56.0, 1.9, 0.0]])  # between two lines
    centres = np.concatenate([*lines, fragment, stray])
    n = x.size
    chains = [list(range(k * n, (k + 1) * n)) for k in range(3)]
    chains += [[3 * n, 3 * n + 1, 3 * n + 2], [3 * n + 3, 3 * n + 4]]
    fused = absorb_overlapping(
        chains=chains,
        centres_m=centres,
        lateral_m=0.4,
        margin=PARAMS.absorb_margin,
        beyond_m=PARAMS.absorb_beyond_m,
    )
    expected = [chains[0], chains[1] + chains[3], chains[2], chains[4]]
    assert sorted(sorted(c) for c in fused) == sorted(expected)
