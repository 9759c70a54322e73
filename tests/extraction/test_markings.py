"""Step 3: reflectivity threshold and radius outlier removal (paper III-C)."""

from __future__ import annotations

import numpy as np

from lidar2xodr.extraction.markings import (
    reflectivity_value,
    remove_radius_outliers,
    select_markings,
)


def test_thresholds_are_fractions_of_the_livox_diffuse_scale() -> None:
    assert reflectivity_value(0.25, diffuse_scale=150.0) == 37.5
    assert reflectivity_value(0.20, diffuse_scale=150.0) == 30.0
    intensity = np.array([10.0, 30.0, 37.4, 37.5, 200.0], dtype=np.float32)
    assert select_markings(intensity=intensity, threshold=0.25, diffuse_scale=150.0).tolist() == [
        False,
        False,
        False,
        True,
        True,
    ]


def test_isolated_points_are_removed() -> None:
    rng = np.random.default_rng(0)
    dash = np.stack([rng.uniform(0, 6, 200), rng.uniform(0, 0.15, 200), np.zeros(200)], axis=1)
    lone = np.array([[20.0, 3.0, 0.0], [40.0, -2.0, 0.0]])
    keep = remove_radius_outliers(
        xyz_m=np.concatenate([dash, lone]), radius_m=0.3, min_neighbours=3
    )
    assert keep[:200].all()
    assert not keep[200:].any()
    assert remove_radius_outliers(xyz_m=np.zeros((0, 3)), radius_m=0.3, min_neighbours=3).size == 0


def test_outlier_removal_equals_counting_every_pair() -> None:
    from scipy.spatial import cKDTree

    rng = np.random.default_rng(3)
    dense = np.stack([rng.uniform(0, 6, 3000), rng.uniform(0, 0.15, 3000), np.zeros(3000)], 1)
    sparse = rng.uniform([-20.0, -5.0, -0.1], [20.0, 5.0, 0.1], (400, 3))
    xyz = np.concatenate([dense, sparse, sparse[:50] + 0.2])
    pairs = cKDTree(xyz).query_pairs(0.3, output_type="ndarray")
    expected = np.bincount(pairs.ravel(), minlength=xyz.shape[0]) >= 3
    keep = remove_radius_outliers(xyz_m=xyz, radius_m=0.3, min_neighbours=3)
    assert keep.tolist() == expected.tolist()
    assert 0 < (~keep).sum() < 450  # both kinds of points occur
