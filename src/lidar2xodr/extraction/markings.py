"""Step 3 (paper III-C): marking candidates by reflectivity, then radius outlier removal.

Thresholds are fractions of *diffuse* reflectance. Livox reports reflectivity 0-255 where
0-150 maps linearly to 0-100 % diffuse reflectance and 151-255 are retro-reflectors, so a
fraction f is the value ``f x 150`` (``diffuse_scale``): 25 % -> 37.5, 20 % -> 30.
The paper's 25 % and its retry at 20 % (25 % - 5 %) are config defaults; the retry itself
is decided by :func:`lidar2xodr.extraction.extract_segment`.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from lidar2xodr.model import FloatArray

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


def remove_radius_outliers(*, xyz_m: FloatArray, radius_m: float, min_neighbours: int) -> BoolArray:
    """Keep points with at least ``min_neighbours`` other points within ``radius_m`` (3D).

    Neighbours are counted from one k-d tree pair query (3x faster here than a ball query
    per point).
    """
    if xyz_m.shape[0] == 0:
        return np.zeros(0, dtype=bool)
    pairs = cKDTree(xyz_m).query_pairs(radius_m, output_type="ndarray")
    mask: BoolArray = np.bincount(pairs.ravel(), minlength=xyz_m.shape[0]) >= min_neighbours
    return mask
