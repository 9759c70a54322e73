"""GNSS + INS fused over one window of the drive: a sparse, robust least-squares smoother.

Unknowns: the corrections ``d_i`` (3,) to the GNSS positions ``g_i`` of the window (map
frame, metres), so the poses are ``p_i = g_i + d_i`` (solving for the small corrections
keeps the normal equations well scaled). Residuals, each divided by its sigma:

- *GNSS prior* ``d_i`` (p_i - g_i), sigma = the reported one; a distrusted fix (in an
  episode) has its error for ``correlation_s`` (a bias, not white noise), so its sigma is
  multiplied by sqrt(rate x correlation_s): its samples together weigh as one. Huber loss
  by iteratively reweighted least squares.
- *non-holonomic INS step*: a car does not slide sideways nor lift off: the step
  ``p_{i+1} - p_i`` along the body y and z axes of the INS attitude (mean of both poses) is
  zero (sigma ``lateral_sigma_m``, ``vertical_sigma_m``). The INS attitude stays smooth when
  GNSS positions jump, so this carries the shape of the path through an episode.
- *INS speed change*: the forward speed of consecutive steps changes by the IMU's forward
  acceleration x dt (sigma ``accel_sigma_mps2`` x dt); without an IMU by zero (a smooth
  speed, much weaker along the road).

Linear in ``d`` (the attitude is given), so each IRLS round is one sparse Cholesky-like
solve (SuperLU of the normal equations): deterministic, milliseconds for a few thousand poses.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import sparse
from scipy.sparse.linalg import spsolve

from lidar2xodr.model import FloatArray, quat_to_matrix

MIN_SIGMA_M = 1e-3  # a reported sigma of 0 would pin a fix infinitely hard
UNKNOWN_SIGMA_M = 0.05  # NaN (no covariance): an ADMA-class 1-sigma (paper III-A)


@dataclass(frozen=True, slots=True)
class SmootherParams:
    """Sigmas of the residuals (see the module docstring) and the robust loss."""

    lateral_sigma_m: float
    vertical_sigma_m: float
    accel_sigma_mps2: float
    correlation_s: float
    huber_sigmas: float
    irls_iterations: int


def smooth_window(  # noqa: PLR0917  (the window's arrays, all of one length)
    time_ns: np.ndarray[tuple[int], np.dtype[np.int64]],
    gnss_m: FloatArray,
    rotation_xyzw: FloatArray,
    sigma_m: FloatArray,
    distrusted: np.ndarray[tuple[int], np.dtype[np.bool_]],
    params: SmootherParams,
    forward_accel_mps2: FloatArray | None = None,
) -> FloatArray:
    """Smoothed positions (n, 3) of the window's GNSS positions ``gnss_m`` (n, 3), map frame.

    ``rotation_xyzw`` (n, 4) map <- base_link INS attitude; ``sigma_m`` (n,) reported
    horizontal 1-sigma (NaN: unknown); ``distrusted`` (n,) the fixes of an episode;
    ``forward_accel_mps2`` (n,) the IMU's acceleration along the body x axis, gravity removed.
    """
    n = len(time_ns)
    if n < 3:
        return np.asarray(gnss_m, dtype=np.float64).copy()
    dt_s = np.diff(time_ns).astype(np.float64) / 1e9
    rate_hz = 1.0 / float(np.median(dt_s))
    sigma = np.where(np.isfinite(sigma_m), sigma_m, UNKNOWN_SIGMA_M)
    sigma = np.maximum(sigma, MIN_SIGMA_M)
    sigma = np.where(distrusted, sigma * np.sqrt(rate_hz * params.correlation_s), sigma)
    axes = quat_to_matrix(rotation_xyzw)
    mid = axes[:-1] + axes[1:]
    forward = _unit(mid[:, :, 0])
    left = _unit(mid[:, :, 1])
    up = _unit(mid[:, :, 2])
    step_m = np.diff(gnss_m, axis=0)
    accel = np.zeros(n) if forward_accel_mps2 is None else forward_accel_mps2
    rows, rhs, weights = _motion_rows(n, step_m, dt_s, (forward, left, up), accel, params)
    prior = sparse.identity(3 * n, format="csr")
    robust = np.ones(n)
    correction = np.zeros(3 * n)
    for _ in range(max(params.irls_iterations, 1)):
        prior_w = np.repeat(robust / sigma**2, 3)
        normal = (prior.multiply(prior_w[:, None])).tocsc() + (
            rows.T @ sparse.diags(weights) @ rows
        ).tocsc()
        correction = np.asarray(spsolve(normal, rows.T @ (weights * rhs)), dtype=np.float64)
        residual = np.linalg.norm(correction.reshape(n, 3)[:, :2], axis=1) / sigma
        robust = np.where(
            residual <= params.huber_sigmas,
            1.0,
            params.huber_sigmas / np.maximum(residual, 1e-12),
        )
    return np.asarray(gnss_m + correction.reshape(n, 3), dtype=np.float64)


def _unit(v: FloatArray) -> FloatArray:
    return np.asarray(v / np.linalg.norm(v, axis=-1, keepdims=True), dtype=np.float64)


def _motion_rows(  # noqa: PLR0917  (the window's arrays, computed once by the caller)
    n: int,
    step_m: FloatArray,
    dt_s: FloatArray,
    axes: tuple[FloatArray, FloatArray, FloatArray],
    accel_mps2: FloatArray,
    params: SmootherParams,
) -> tuple[sparse.csr_matrix, FloatArray, FloatArray]:
    """Rows, right-hand sides and weights of the INS step and smooth-speed residuals in
    the corrections ``d``: ``a · (d_{i+1} - d_i) = -a · (g_{i+1} - g_i)``."""
    forward, left, up = axes
    steps = n - 1
    cols_i = 3 * np.arange(steps)[:, None] + np.arange(3)
    row_ids, col_ids, values = [], [], []
    rhs, weights = [], []
    for k, (axis, sigma) in enumerate(
        ((left, params.lateral_sigma_m), (up, params.vertical_sigma_m))
    ):
        r = k * steps + np.arange(steps)
        row_ids += [np.repeat(r, 3), np.repeat(r, 3)]
        col_ids += [(cols_i + 3).ravel(), cols_i.ravel()]
        values += [axis.ravel(), -axis.ravel()]
        rhs.append(-np.sum(axis * step_m, axis=1))
        weights.append(np.full(steps, 1.0 / sigma**2))
    # forward speed of step i: f_i · (p_{i+1} - p_i) / dt_i; its change over two steps
    pairs = steps - 1
    if pairs > 0:
        r = 2 * steps + np.arange(pairs)
        a = forward[1:] / dt_s[1:, None]
        b = forward[:-1] / dt_s[:-1, None]
        base = cols_i[:-1]  # d_i
        row_ids += [np.repeat(r, 3)] * 4
        col_ids += [(base + 6).ravel(), (base + 3).ravel(), (base + 3).ravel(), base.ravel()]
        values += [a.ravel(), -a.ravel(), -b.ravel(), b.ravel()]
        speed_change = np.sum(a * step_m[1:], axis=1) - np.sum(b * step_m[:-1], axis=1)
        dt_mid = (dt_s[1:] + dt_s[:-1]) / 2
        rhs.append(accel_mps2[1:-1] * dt_mid - speed_change)
        weights.append(1.0 / (params.accel_sigma_mps2 * dt_mid) ** 2)
    count = 2 * steps + max(pairs, 0)
    matrix = sparse.csr_matrix(
        (np.concatenate(values), (np.concatenate(row_ids), np.concatenate(col_ids))),
        shape=(count, 3 * n),
    )
    return matrix, np.concatenate(rhs), np.concatenate(weights)
