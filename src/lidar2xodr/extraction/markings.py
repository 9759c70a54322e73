"""Step 3 (paper III-C): marking candidates by reflectivity, then radius outlier removal.

Thresholds are fractions of *diffuse* reflectance. Livox reports reflectivity 0-255 where
0-150 maps linearly to 0-100 % diffuse reflectance and 151-255 are retro-reflectors, so a
fraction f is the value ``f x 150`` (``diffuse_scale``): 25 % -> 37.5, 20 % -> 30.
The paper's 25 % and its retry at 20 % (25 % - 5 %) are config defaults; the retry itself
is decided by :func:`lidar2xodr.extraction.run_extraction`.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from lidar2xodr.model import FloatArray, IntArray

BoolArray = NDArray[np.bool_]


def reflectivity_value(fraction: float, *, diffuse_scale: float) -> float:
    """Livox reflectivity value of a diffuse-reflectance ``fraction`` (0.25 -> 37.5)."""
    return fraction * diffuse_scale


def select_markings(
    *, intensity: NDArray[np.float32], threshold: float, diffuse_scale: float
) -> BoolArray:
    """Points at or above the reflectivity threshold (a fraction, e.g. 0.25)."""
    mask: BoolArray = intensity >= reflectivity_value(threshold, diffuse_scale=diffuse_scale)
    return mask


def marking_points(
    *,
    xyz_m: FloatArray,
    ground: BoolArray,
    intensity: NDArray[np.float32],
    threshold: float,
    diffuse_scale: float,
    radius_m: float,
    min_neighbours: int,
) -> FloatArray:
    """Marking candidates (M, 3): ground points (mask (N,)) at or above ``threshold``, without
    radius outliers (:func:`remove_radius_outliers`)."""
    bright = select_markings(intensity=intensity, threshold=threshold, diffuse_scale=diffuse_scale)
    # indices instead of a boolean mask on the (N, 3) cloud: masks are 3x slower here
    cand = xyz_m[np.flatnonzero(np.logical_and(bright, ground, out=bright))]
    keep = remove_radius_outliers(xyz_m=cand, radius_m=radius_m, min_neighbours=min_neighbours)
    out: FloatArray = cand[np.flatnonzero(keep)]
    return out


def voxel_groups(xyz_m: FloatArray, size_m: float) -> tuple[IntArray, IntArray, IntArray]:
    """Cubic voxels of edge ``size_m``: voxel (N,) of each point, one member (its
    representative) and the count per voxel.

    Voxels are numbered in the order of their keys; one unstable sort (deterministic for
    given points, 2x faster than ``np.unique``'s stable one for the first index). The cells
    are computed column by column: reductions over axis 0 of an (N, 3) array are 4x slower.
    """
    cell = [np.floor((c - c.min()) / size_m).astype(np.int64) for c in xyz_m.T]
    span = [int(c.max()) + 1 for c in cell]
    key = (cell[0] * span[1] + cell[1]) * span[2] + cell[2]
    order = np.argsort(key)
    ordered = key[order]
    new = np.ones(key.shape[0], dtype=bool)
    new[1:] = ordered[1:] != ordered[:-1]
    starts = np.flatnonzero(new)
    voxel = np.empty(key.shape[0], dtype=np.int64)
    voxel[order] = np.cumsum(new) - 1
    counts = np.diff(np.append(starts, key.shape[0])).astype(np.int64)
    return voxel, order[starts].astype(np.int64), counts


def remove_radius_outliers(*, xyz_m: FloatArray, radius_m: float, min_neighbours: int) -> BoolArray:
    """Keep points with at least ``min_neighbours`` other points within ``radius_m`` (3D).

    Exact, and cheap on dense paint: two points in one voxel of edge ``radius_m / sqrt(3)``
    are closer than ``radius_m``, so every point of a voxel holding more than
    ``min_neighbours`` points is kept without a search. Only the others are looked up in a
    k-d tree (their ``min_neighbours + 1`` nearest, themselves included, bounded by the
    radius; built unbalanced, 20 % faster here): on a Horizon segment 29 % of the 24 000
    candidates.
    """
    if xyz_m.shape[0] == 0:
        return np.zeros(0, dtype=bool)
    voxel, _, counts = voxel_groups(xyz_m, radius_m / np.sqrt(3.0) * (1.0 - 1e-9))
    mask: BoolArray = counts.take(voxel) > min_neighbours
    doubt = np.flatnonzero(~mask)
    if doubt.size:
        dist, _ = cKDTree(xyz_m, balanced_tree=False).query(
            xyz_m[doubt],
            k=min_neighbours + 1,
            distance_upper_bound=float(np.nextafter(radius_m, np.inf)),
        )
        mask[doubt] = np.isfinite(dist.reshape(doubt.size, -1)[:, -1])
    return mask
