"""Step 2: RANSAC ground planes per distance window (paper III-C)."""

from __future__ import annotations

import numpy as np
import pytest

from lidar2xodr.config import ExtractionConfig
from lidar2xodr.extraction.ground import fit_ground, fit_plane_ransac, ground_mask

PARAMS = ExtractionConfig()


def _crest(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    x = rng.uniform(0, 150, 30_000)
    y = rng.uniform(-8, 8, x.size)
    z = -((x - 75) ** 2) / 3000 + 0.025 * y + rng.normal(0, 0.01, x.size)
    road = np.stack([x, y, z], axis=1)
    rail = road[:800].copy()
    rail[:, 2] += 0.6
    return road, rail


def _kwargs() -> dict[str, float | int]:
    return {
        "iterations": 100,
        "inlier_m": 0.08,
        "subsample": 1500,
        "max_tilt_deg": 15.0,
        "refine_max_deg": PARAMS.ground_refine_max_deg,
    }


def _windows() -> dict[str, float | int]:
    return {
        **_kwargs(),
        "min_window_points": PARAMS.ground_min_window_points,
        "sparse_share": PARAMS.ground_sparse_share,
        "kink_deg": PARAMS.ground_kink_deg,
        "kink_neighbours": PARAMS.ground_kink_neighbours,
    }


def test_windows_follow_a_crest_where_one_plane_cannot() -> None:
    rng = np.random.default_rng(2)
    road, rail = _crest(rng)
    pts = np.concatenate([road, rail])
    axis = np.array([1.0, 0.0, 0.0])
    planes = fit_ground(xyz_m=pts, axis=axis, window_m=10.0, seed=0, **_windows())  # type: ignore[arg-type]
    mask = ground_mask(xyz_m=pts, planes=planes, inlier_m=0.08)
    assert mask[: road.shape[0]].mean() > 0.99
    assert mask[road.shape[0] :].mean() < 0.01
    single = fit_ground(xyz_m=pts, axis=axis, window_m=1000.0, seed=0, **_windows())  # type: ignore[arg-type]
    assert np.sqrt(np.mean(single.height_above(road) ** 2)) > 0.3
    assert np.sqrt(np.mean(planes.height_above(road) ** 2)) < 0.02


def test_points_below_the_plane_are_kept() -> None:
    rng = np.random.default_rng(3)
    road, _ = _crest(rng)
    ditch = road[:500] - np.array([0.0, 0.0, 1.0])
    pts = np.concatenate([road, ditch])
    planes = fit_ground(xyz_m=pts, axis=np.array([1.0, 0, 0]), window_m=10.0, seed=0, **_windows())  # type: ignore[arg-type]
    assert ground_mask(xyz_m=ditch, planes=planes, inlier_m=0.08).all()


def test_no_level_plane_raises() -> None:
    rng = np.random.default_rng(4)
    wall = np.stack([np.zeros(500), rng.uniform(0, 10, 500), rng.uniform(0, 3, 500)], axis=1)
    assert (
        fit_plane_ransac(
            wall,
            rng=rng,
            **_kwargs(),  # type: ignore[arg-type]
        )
        is None
    )
    with pytest.raises(ValueError, match="no level ground plane"):
        fit_ground(xyz_m=wall, axis=np.array([0.0, 1.0, 0.0]), window_m=10.0, seed=0, **_windows())  # type: ignore[arg-type]


def test_window_index_equals_searchsorted_also_on_the_edges() -> None:
    from lidar2xodr.extraction.ground import window_index

    rng = np.random.default_rng(5)
    edges = -3.7 + 10.0 * np.arange(16, dtype=np.float64)
    along = np.concatenate(
        [rng.uniform(-10.0, 160.0, 20_000), edges, np.nextafter(edges, -np.inf), [np.inf]]
    )
    expected = np.clip(np.searchsorted(edges, along, side="right") - 1, 0, edges.size - 2)
    np.testing.assert_array_equal(window_index(along, edges), expected)


def test_window_index_equals_clipped_searchsorted_at_the_edges() -> None:
    """The integer division is checked exactly next to every edge, also one ulp off it."""
    from lidar2xodr.extraction.ground import window_index

    rng = np.random.default_rng(0)
    for width_m in (0.1, 5.0, 7.3, 10.0):
        count = int(rng.integers(1, 60))
        edges = rng.uniform(-100, 100) + width_m * np.arange(count + 1, dtype=np.float64)
        along = np.concatenate(
            [
                rng.uniform(edges[0] - 5.0, edges[-1] + 5.0, 5000),
                edges,
                np.nextafter(edges, -np.inf),
                np.nextafter(edges, np.inf),
            ]
        )
        expected = np.clip(np.searchsorted(edges, along, side="right") - 1, 0, count - 1)
        np.testing.assert_array_equal(window_index(along, edges), expected)
