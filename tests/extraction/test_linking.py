"""Step 5: RANSAC line directions and the directed search (paper III-D)."""

from __future__ import annotations

import numpy as np

from lidar2xodr.config import ExtractionConfig
from lidar2xodr.extraction.linking import (
    chains_from_successors,
    fit_line_ransac,
    link_markings,
)

PARAMS = ExtractionConfig()
SCORE_POINTS = PARAMS.line_score_points


def test_ransac_direction_ignores_outliers() -> None:
    rng = np.random.default_rng(0)
    t = rng.uniform(-3, 3, 100)
    line = np.stack([t * np.cos(0.1), t * np.sin(0.1), 0.01 * t], axis=1)
    outliers = rng.uniform(-3, 3, (30, 3))
    d = fit_line_ransac(
        np.concatenate([line, outliers]),
        iterations=60,
        inlier_m=0.05,
        score_points=SCORE_POINTS,
        rng=rng,
    )
    assert d[0] > 0
    np.testing.assert_allclose(d, [np.cos(0.1), np.sin(0.1), 0.01], atol=0.01)


def _stripes(direction_error_rad: float) -> tuple[np.ndarray, np.ndarray]:
    x = np.arange(0.0, 150.0, 18.0)
    centres = np.concatenate(
        [np.stack([x, np.full_like(x, y), np.zeros_like(x)], axis=1) for y in (1.875, -1.875)]
    )
    d = np.array([np.cos(direction_error_rad), np.sin(direction_error_rad), 0.0])
    return centres, np.tile(d, (centres.shape[0], 1))


def _link(centres: np.ndarray, dirs: np.ndarray) -> list[list[int]]:
    succ = link_markings(
        centres_m=centres,
        directions=dirs,
        successor=np.full(centres.shape[0], -1, dtype=np.int64),
        step_m=3.0,
        max_distance_m=27.0,
        radius_m=1.875,
        gamma=0.5,
        lateral_m=0.5,
        max_lateral_m=1.0,
        min_ahead_m=PARAMS.link_min_ahead_m,
        min_step_m=PARAMS.link_min_step_m,
    )
    return chains_from_successors(succ)


def test_two_parallel_dashed_stripes_give_two_chains() -> None:
    centres, dirs = _stripes(0.0)
    chains = sorted(_link(centres, dirs), key=len)
    assert [len(c) for c in chains] == [9, 9]
    for chain in chains:
        assert np.ptp(centres[chain, 1]) == 0.0


def test_a_skewed_direction_still_prefers_the_own_stripe() -> None:
    """Five degrees off: the neighbour's dash comes near the ball, the lateral rule keeps
    the chain on its own stripe."""
    centres, dirs = _stripes(np.radians(-5.0))
    for chain in _link(centres, dirs):
        assert np.ptp(centres[chain, 1]) == 0.0


def test_a_missing_dash_breaks_the_chain() -> None:
    centres, dirs = _stripes(0.0)
    keep = np.ones(centres.shape[0], dtype=bool)
    keep[4] = False
    assert len(_link(centres[keep], dirs[keep])) == 3


def test_batched_ransac_matches_one_by_one() -> None:
    """ransac_directions draws and scores like fit_line_ransac called per set in order."""
    from lidar2xodr.extraction.linking import fit_line_ransac, ransac_directions

    rng = np.random.default_rng(4)
    sets = [rng.normal(size=(n, 3)) * np.array([2.0, 0.05, 0.01]) for n in (2, 3, 30, 200)]
    batched = ransac_directions(
        sets,
        iterations=40,
        inlier_m=0.05,
        score_points=SCORE_POINTS,
        rng=np.random.default_rng(0),
    )
    one_rng = np.random.default_rng(0)
    for points, d in zip(sets, batched, strict=True):
        one = fit_line_ransac(
            points, iterations=40, inlier_m=0.05, score_points=SCORE_POINTS, rng=one_rng
        )
        np.testing.assert_allclose(d, one, atol=1e-9)
