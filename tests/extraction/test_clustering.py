"""Step 4: DBSCAN, fragment merge, solid split (paper III-D)."""

from __future__ import annotations

import numpy as np
import pytest

from lidar2xodr.config import ExtractionConfig
from lidar2xodr.extraction.clustering import cluster_markings

PARAMS = ExtractionConfig()


def _line(rng: np.random.Generator, x0: float, x1: float, y: float, n: int) -> np.ndarray:
    x = rng.uniform(x0, x1, n)
    return np.stack([x, y + rng.uniform(-0.07, 0.07, n), rng.normal(0, 0.01, n)], axis=1)


def _run(points: np.ndarray) -> tuple:  # type: ignore[type-arg]
    return cluster_markings(
        xyz_m=points,
        eps_m=0.35,
        min_samples=4,
        solid_min_length_m=12.0,
        part_length_m=6.0,
        max_width_m=0.8,
        merge_gap_m=2.0,
        merge_lateral_m=0.4,
        end_m=PARAMS.merge_end_m,
        end_axis_m=PARAMS.merge_end_axis_m,
        axis_min_m=PARAMS.merge_axis_min_m,
        leaf_size=PARAMS.dbscan_leaf_size,
    )


def test_dashes_stay_apart_and_a_long_line_is_split_into_solid_parts() -> None:
    rng = np.random.default_rng(1)
    dashes = [_line(rng, x, x + 6, 0.0, 150) for x in (0.0, 18.0, 36.0)]
    solid = _line(rng, 0.0, 30.0, -3.75, 900)
    markings, chains = _run(np.concatenate([*dashes, solid]))
    dash = [m for m in markings if not m.solid]
    parts = [m for m in markings if m.solid]
    assert len(dash) == 3
    assert all(abs(m.length_m - 6.0) < 0.3 for m in dash)
    assert len(parts) == 5
    assert len(chains) == 1
    assert len(chains[0]) == 5
    assert all(abs(m.direction[0]) > 0.99 for m in markings)


def test_fragments_of_one_dash_are_merged_and_blobs_dropped() -> None:
    rng = np.random.default_rng(2)
    pieces = [_line(rng, x, x + 1.4, 0.0, 30) for x in (0.0, 2.2, 4.5)]
    blob = np.stack([rng.uniform(20, 22, 300), rng.uniform(3, 5, 300), np.zeros(300)], axis=1)
    markings, _ = _run(np.concatenate([*pieces, blob]))
    assert len(markings) == 1
    assert 5.5 < markings[0].length_m < 6.1


def test_a_chain_of_fragments_takes_its_lowest_label() -> None:
    """Fragments of one line, each within the merge gap of the next only, are joined
    transitively and take the lowest of their labels, whatever the order of the labels; a
    parallel line 3 m aside keeps its own."""
    from lidar2xodr.extraction.clustering import merge_collinear

    rng = np.random.default_rng(11)
    pieces = [_line(rng, x0, x0 + 2.0, 0.0, 80) for x0 in (0.0, 3.0, 6.0)]
    xyz = np.concatenate([*pieces, _line(rng, 0.0, 8.0, 3.0, 240)])
    labels = np.repeat(np.array([3, 1, 2, 0], dtype=np.int64), [80, 80, 80, 240])
    merged = merge_collinear(
        xyz_m=xyz,
        labels=labels,
        gap_m=2.0,
        lateral_m=0.4,
        end_m=PARAMS.merge_end_m,
        end_axis_m=PARAMS.merge_end_axis_m,
        axis_min_m=PARAMS.merge_axis_min_m,
    )
    np.testing.assert_array_equal(merged, np.repeat([1, 1, 1, 0], [80, 80, 80, 240]))


def test_batched_markings_match_one_by_one() -> None:
    """The batched principal axes and markings equal the per-cluster functions."""
    from lidar2xodr.extraction.clustering import (
        PointGroups,
        marking_from_points,
        markings_from_groups,
        principal_direction,
        principal_directions,
    )

    rng = np.random.default_rng(3)
    sets = [
        rng.normal(size=(n, 3)) * np.array([3.0, 0.1, 0.02]) + rng.normal(size=3) * 10
        for n in (1, 2, 5, 40, 300)
    ]
    groups = PointGroups.of(sets)
    dirs = principal_directions(groups)
    batched = markings_from_groups(groups, dirs, [True] * len(sets))
    for points, d, m in zip(sets, dirs, batched, strict=True):
        np.testing.assert_allclose(d, principal_direction(points), atol=1e-9)
        one = marking_from_points(points, d, solid=True)
        np.testing.assert_allclose(m.centre_m, one.centre_m, atol=1e-9)
        assert m.length_m == pytest.approx(one.length_m, abs=1e-9)
        assert m.width_m == pytest.approx(one.width_m, abs=1e-9)


def test_dbscan_on_voxel_representatives_keeps_the_clusters() -> None:
    from lidar2xodr.extraction.clustering import dbscan_labels

    rng = np.random.default_rng(5)
    dense = [_line(rng, x, x + 6, y, 600) for x in (0.0, 18.0) for y in (0.0, 3.75)]
    sparse = _line(rng, 40.0, 46.0, 0.0, 25)  # a far dash: every point is its own voxel
    xyz = np.concatenate([*dense, sparse])
    leaf = PARAMS.dbscan_leaf_size
    full = dbscan_labels(xyz, eps_m=0.35, min_samples=4, voxel_m=0.0, leaf_size=leaf)
    thin = dbscan_labels(xyz, eps_m=0.35, min_samples=4, voxel_m=0.08, leaf_size=leaf)
    # the same partition (labels may be numbered differently)
    pairs = {(int(a), int(b)) for a, b in zip(full, thin, strict=True)}
    assert len(pairs) == len(set(full.tolist())) == len(set(thin.tolist()))
    assert len(set(full[:2400].tolist())) == 4


@pytest.mark.parametrize("seed", range(12))
def test_dbscan_labels_are_scikit_learns(seed: int) -> None:
    """Our DBSCAN gives scikit-learn's labels point for point: the core points' clusters,
    their numbering, noise, and each border point's cluster (the lowest-numbered one it
    touches), on clouds of dense blobs, sparse chains between them and noise."""
    from sklearn.cluster import DBSCAN

    from lidar2xodr.extraction.clustering import dbscan

    rng = np.random.default_rng(seed)
    blobs = [rng.normal(rng.uniform(-5, 5, 3), 0.15, (rng.integers(5, 80), 3)) for _ in range(8)]
    chain = np.linspace(rng.uniform(-5, 5, 3), rng.uniform(-5, 5, 3), 40)
    noise = rng.uniform(-6, 6, (60, 3))
    xyz = rng.permutation(np.concatenate([*blobs, chain, noise]))
    for eps_m, min_samples in ((0.35, 4), (0.2, 3), (0.5, 10), (0.3, 1)):
        want = DBSCAN(eps=eps_m, min_samples=min_samples).fit_predict(xyz)
        got = dbscan(xyz, eps_m=eps_m, min_samples=min_samples, leaf_size=PARAMS.dbscan_leaf_size)
        np.testing.assert_array_equal(got, want)


def test_a_border_point_between_two_clusters_joins_the_first() -> None:
    """A point 0.3 m from two clusters, core of neither, goes to the one numbered first (that
    of the lowest point index), wherever the point itself comes in the order."""
    from lidar2xodr.extraction.clustering import dbscan

    left = np.array([[-0.4 - 0.05 * k, 0.0, 0.0] for k in range(4)])
    right = np.array([[0.4 + 0.05 * k, 0.0, 0.0] for k in range(4)])
    between = np.zeros((1, 3))
    for xyz in (np.concatenate([left, right, between]), np.concatenate([between, right, left])):
        labels = dbscan(xyz, eps_m=0.41, min_samples=4, leaf_size=PARAMS.dbscan_leaf_size)
        first = labels[0] if xyz[0, 0] != 0 else labels[1]
        assert labels[np.flatnonzero(xyz[:, 0] == 0)[0]] == first
        assert sorted(set(labels.tolist())) == [0, 1]
