"""LiDAR-aided poses (issue 17 item 2): the road markings seen from consecutive windows of
the drive, aligned across the road, give the car's lateral motion relative to the road.

Why markings and not scan matching: on a straight motorway, sparse rosette returns of a flat
road constrain nothing along it (KISS-ICP measured degenerate there:
``benchmarks/results/kiss_icp.md``); across it, every painted line is a sharp constraint.

Model. A point seen at time t, placed with the current estimate ``q(t)`` of the vehicle
position (map frame), lies at ``P + e(t)``, where P is where it really is and ``e`` the
estimate's error. Two windows A and B that saw the same stretch of a line therefore place
it ``e_B - e_A`` apart: the shift ``s`` across the road (unit normal ``n``) that moves B's
marking points onto A's is a measurement of ``n · (e_A - e_B)``, independent of the GNSS;
the corrections ``c = -e`` obey ``n · (c_B - c_A) = s``.

1. :func:`marking_windows`: per LiDAR frame, the road-surface points (a plane fitted in
   base_link, robust to cars) brighter than the paint threshold (paper III-C step 6), placed
   in the map frame at their own time (de-skewed, as III-C); grouped into windows.
2. :func:`lateral_shift`: each window against its next ones, both measured across and along
   the estimated path (:class:`RoadFrame`: its own errors cancel, curves and lane changes do
   not matter): over the stretch both saw, the peak of the cross-correlation of their lateral
   paint profiles. Its sigma (``shift_sigma_m`` at ``reference_points`` common points) was
   measured against the simulator's true poses: 0.012-0.015 m per shift, with a bias of
   2-5 mm that does not average out along the drive.
3. :func:`refine_lateral`: over an episode's window, corrections ``c_i`` (2-D) to the
   estimate's positions: priors ``c_i = 0`` (the good fixes at their reported sigma, the
   episode's poses at their estimated sigma, counted as one), smoothness (the INS shape:
   second differences of ``c`` within ``accel_sigma_mps2`` x dt²) and the shifts; robust
   (Huber) sparse least squares. Along the road only the priors speak, so ``c`` is lateral.

Measured (issue 17 closing note): a smooth 0.25 m lateral error of the poses over 18 s is
brought to 0.2 m; through a 60 s outage the dead reckoning's 0.032 m lateral RMSE becomes
0.05 m: the shifts' slow bias, summed over hundreds of windows, outweighs what a good INS
drifts. With ten times the simulated INS errors (``benchmarks/results/poses.md``) it does
not help either: the paint is placed with the estimate's heading, so a drift caused by a
heading error moves the paint with the car and the windows line up all the same; the shifts
see only position errors the heading did not cause, which the smoother already removes with
the INS. Hence ``trajectory.lidar_markings`` is off by default.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass

import numpy as np
from scipy import sparse
from scipy.sparse.linalg import spsolve

from lidar2xodr.geo import interpolate_poses
from lidar2xodr.geometry import Polyline
from lidar2xodr.model import FloatArray, IntArray, LidarFrame, PoseSeries, Transform, quat_to_matrix
from lidar2xodr.trajectory.smoother import MIN_SIGMA_M


@dataclass(frozen=True, slots=True)
class LidarSource:
    """The LiDAR of one recording as the estimator reads it: ``frames(start_ns, end_ns)``
    its frames of that time range in time order; ``extrinsic`` base_link <- sensor;
    ``paint_intensity`` the paint threshold (paper III-C step 6, Livox 0-255)."""

    frames: Callable[[int, int], Iterable[LidarFrame]]
    extrinsic: Transform
    paint_intensity: float


@dataclass(frozen=True, slots=True)
class MarkingParams:
    """What a window is, which points are paint, and how shifts are solved and weighed."""

    window_s: float
    pair_windows: int
    min_range_m: float
    max_range_m: float
    max_lateral_m: float
    ground_band_m: float
    paint_intensity: float
    profile_bin_m: float
    profile_smooth_m: float
    max_shift_m: float
    min_peak_ratio: float
    min_matches: int
    shift_sigma_m: float
    reference_points: int
    huber_sigmas: float
    iterations: int
    accel_sigma_mps2: float


@dataclass(frozen=True, slots=True)
class MarkingWindow:
    """The paint points (M, 2, map frame, placed with the estimate) of one window and the
    mean time of their observation."""

    time_ns: int
    xy_m: FloatArray


@dataclass(frozen=True, slots=True)
class Shift:
    """``n · (c(b_ns) - c(a_ns)) = shift_m`` for the corrections ``c`` (minus the errors),
    ``n`` = ``normal`` (2,), 1-sigma ``sigma_m``."""

    a_ns: int
    b_ns: int
    normal: FloatArray
    shift_m: float
    sigma_m: float


def paint_points(
    frame: LidarFrame, extrinsic: Transform, poses: PoseSeries, params: MarkingParams
) -> tuple[FloatArray, IntArray]:
    """The frame's road-surface paint points (M, 2, map frame) and their times (M,)."""
    xyz = extrinsic.apply(frame.xyz_sensor_m.astype(np.float64))
    x, y = xyz[:, 0], xyz[:, 1]
    near = (x >= params.min_range_m) & (x <= params.max_range_m)
    near &= np.abs(y) <= params.max_lateral_m
    if np.count_nonzero(near) < 3 * params.min_matches:
        return np.empty((0, 2)), np.empty(0, dtype=np.int64)
    ground = _ground(xyz[near], params.ground_band_m)
    keep = np.flatnonzero(near)[ground]
    keep = keep[frame.intensity[keep] >= params.paint_intensity]
    if keep.size == 0:
        return np.empty((0, 2)), np.empty(0, dtype=np.int64)
    time_ns = np.asarray(frame.time_ns[keep], dtype=np.int64)
    position, rotation = interpolate_poses(poses, time_ns)
    placed = position + np.einsum("nij,nj->ni", quat_to_matrix(rotation), xyz[keep])
    return placed[:, :2], time_ns


def _ground(xyz_m: FloatArray, band_m: float) -> np.ndarray[tuple[int], np.dtype[np.bool_]]:
    """Points within ``band_m`` of the road plane ``z = a + b x + c y``: started at the
    lower third of the heights (cars and verges lie above), refitted twice on the band."""
    design = np.column_stack([np.ones(len(xyz_m)), xyz_m[:, 0], xyz_m[:, 1]])
    z = xyz_m[:, 2]
    inside = np.abs(z - np.percentile(z, 30)) <= 2 * band_m
    for _ in range(2):
        if np.count_nonzero(inside) < 3:
            break
        coef, *_ = np.linalg.lstsq(design[inside], z[inside], rcond=None)
        inside = np.abs(z - design @ coef) <= band_m
    return inside


def marking_windows(
    frames: Iterable[LidarFrame],
    extrinsic: Transform,
    poses: PoseSeries,
    params: MarkingParams,
) -> list[MarkingWindow]:
    """Paint points of ``frames`` (time order) placed with ``poses``, per ``window_s``."""
    window_ns = round(params.window_s * 1e9)
    out: list[MarkingWindow] = []
    xy: list[FloatArray] = []
    times: list[IntArray] = []
    start_ns: int | None = None
    for frame in frames:
        if start_ns is None:
            start_ns = frame.stamp_ns
        if frame.stamp_ns - start_ns >= window_ns:
            _close(out, xy, times)
            xy, times, start_ns = [], [], frame.stamp_ns
        points, time_ns = paint_points(frame, extrinsic, poses, params)
        xy.append(points)
        times.append(time_ns)
    _close(out, xy, times)
    return out


def _close(out: list[MarkingWindow], xy: list[FloatArray], times: list[IntArray]) -> None:
    if not times:
        return
    time_ns = np.concatenate(times)
    if time_ns.size:
        mean_ns = int(time_ns[0] + np.mean(time_ns - time_ns[0]))
        out.append(MarkingWindow(mean_ns, np.concatenate(xy)))


class RoadFrame:
    """Coordinates along (``v``) and across (``u``, left positive) a reference polyline:
    the estimated path of the episode's window. Both windows of a pair are measured in
    it, so its own errors cancel; curves and lane changes do not matter."""

    def __init__(self, position_m: FloatArray) -> None:
        xy = np.asarray(position_m, dtype=np.float64)[:, :2]
        moving = np.concatenate([[True], np.hypot(*np.diff(xy, axis=0).T) > 1e-3])
        self._line = Polyline.of(xy[moving])  # standstill: repeated points, no tangent

    def uv(self, xy_m: FloatArray) -> tuple[FloatArray, FloatArray]:
        """(u, v) of points (M, 2)."""
        v, u, _ = self._line.station_offset(xy_m)
        return u, v


def lateral_shift(
    a: tuple[FloatArray, FloatArray],
    b: tuple[FloatArray, FloatArray],
    params: MarkingParams,
) -> tuple[float, float] | None:
    """Shift (m, across the road) that moves window ``b``'s paint onto ``a``'s, each given
    as (u, v) in one :class:`RoadFrame`, and its 1-sigma; None where the stretch both saw
    holds too few paint points or no clear match. Cross-correlation of the two lateral
    profiles (histograms of ``u``, smoothed) over the stretch seen by both: every line
    along the road is a peak, and scattered bright points (worn paint, verges) are a floor
    that does not move the peak."""
    from scipy.ndimage import gaussian_filter1d  # here: the option is off by default (55 ms)

    (ua, va), (ub, vb) = a, b
    if ua.size == 0 or ub.size == 0:
        return None
    lo, hi = max(va.min(), vb.min()), min(va.max(), vb.max())
    in_a, in_b = (va >= lo) & (va <= hi), (vb >= lo) & (vb <= hi)
    count = min(int(np.count_nonzero(in_a)), int(np.count_nonzero(in_b)))
    if count < params.min_matches:
        return None
    bin_m = params.profile_bin_m
    edges = np.arange(-params.max_lateral_m, params.max_lateral_m + bin_m, bin_m)
    smooth = params.profile_smooth_m / bin_m
    pa = gaussian_filter1d(np.histogram(ua[in_a], edges)[0].astype(np.float64), smooth)
    pb = gaussian_filter1d(np.histogram(ub[in_b], edges)[0].astype(np.float64), smooth)
    lags = round(params.max_shift_m / bin_m)
    full = np.correlate(pa, pb, mode="full")  # index len(pb) - 1 is lag 0
    centre = len(pb) - 1
    corr = full[centre - lags : centre + lags + 1]
    best = int(np.argmax(corr))
    if not 0 < best < len(corr) - 1 or corr[best] < params.min_peak_ratio * np.mean(corr):
        return None
    curvature = corr[best - 1] - 2 * corr[best] + corr[best + 1]
    frac = 0.5 * (corr[best - 1] - corr[best + 1]) / curvature if curvature < 0 else 0.0
    shift = (best - lags + frac) * bin_m
    sigma = params.shift_sigma_m * max(1.0, np.sqrt(params.reference_points / count))
    return float(shift), float(sigma)


def window_shifts(
    windows: Sequence[MarkingWindow], poses: PoseSeries, road: RoadFrame, params: MarkingParams
) -> list[Shift]:
    """Every window against its next ``pair_windows``, across the road at their middle."""
    times = np.array([w.time_ns for w in windows], dtype=np.int64)
    if times.size < 2:
        return []
    _, rotation = interpolate_poses(poses, times)
    forward = quat_to_matrix(rotation)[:, :2, 0]
    placed = [road.uv(w.xy_m) if len(w.xy_m) else (np.empty(0), np.empty(0)) for w in windows]
    out: list[Shift] = []
    for i in range(len(windows)):
        for j in range(i + 1, min(i + 1 + params.pair_windows, len(windows))):
            found = lateral_shift(placed[i], placed[j], params)
            if found is None:
                continue
            mid = forward[i] + forward[j]
            normal = np.array([-mid[1], mid[0]]) / np.linalg.norm(mid)
            out.append(Shift(int(times[i]), int(times[j]), normal, *found))
    return out


def refine_lateral(
    time_ns: IntArray,
    position_m: FloatArray,
    prior_sigma_m: FloatArray,
    shifts: Sequence[Shift],
    params: MarkingParams,
) -> FloatArray:
    """``position_m`` (n, 3) corrected in the horizontal by the shifts (see the module
    docstring); ``prior_sigma_m`` (n,) the 1-sigma of each position's prior."""
    n = len(time_ns)
    if n < 3 or not shifts:
        return np.asarray(position_m, dtype=np.float64).copy()
    smooth, smooth_w = _smoothness_rows(time_ns, params.accel_sigma_mps2)
    lidar, rhs, sigma = _shift_rows(time_ns, shifts)
    prior_w = np.repeat(1.0 / np.maximum(prior_sigma_m, MIN_SIGMA_M) ** 2, 2)
    base = sparse.diags(prior_w) + smooth.T @ sparse.diags(smooth_w) @ smooth
    robust = np.ones(len(shifts))
    correction = np.zeros(2 * n)
    for _ in range(max(params.iterations, 1)):
        w = robust / sigma**2
        normal = (base + lidar.T @ sparse.diags(w) @ lidar).tocsc()
        correction = np.asarray(spsolve(normal, lidar.T @ (w * rhs)), dtype=np.float64)
        z = np.abs(lidar @ correction - rhs) / (params.huber_sigmas * sigma)
        robust = np.where(z <= 1.0, 1.0, 1.0 / np.maximum(z, 1e-12))
    out = np.asarray(position_m, dtype=np.float64).copy()
    out[:, :2] += correction.reshape(n, 2)
    return out


def _smoothness_rows(
    time_ns: IntArray, accel_sigma_mps2: float
) -> tuple[sparse.csr_matrix, FloatArray]:
    """Second differences of the corrections, per axis, and their weights."""
    n = len(time_ns)
    dt = np.diff(time_ns).astype(np.float64) / 1e9
    i = np.arange(n - 2)
    rows, cols, vals = [], [], []
    for axis in range(2):
        r = 2 * i + axis
        middle = -1.0 / dt[:-1] - 1.0 / dt[1:]
        for offset, value in ((0, 1.0 / dt[:-1]), (1, middle), (2, 1.0 / dt[1:])):
            rows.append(r)
            cols.append(2 * (i + offset) + axis)
            vals.append(value)
    matrix = sparse.csr_matrix(
        (np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
        shape=(2 * (n - 2), 2 * n),
    )
    dt_mid = (dt[:-1] + dt[1:]) / 2
    return matrix, np.repeat(1.0 / (accel_sigma_mps2 * dt_mid) ** 2, 2)


def _shift_rows(
    time_ns: IntArray, shifts: Sequence[Shift]
) -> tuple[sparse.csr_matrix, FloatArray, FloatArray]:
    """``n · (c(b) - c(a)) = shift`` (``c`` = minus the error), each end interpolated
    between its two poses."""
    rel = (time_ns - time_ns[0]).astype(np.float64)
    rows, cols, vals = [], [], []
    for k, s in enumerate(shifts):
        for at_ns, sign in ((s.b_ns, 1.0), (s.a_ns, -1.0)):
            t = float(np.clip(at_ns - time_ns[0], rel[0], rel[-1]))
            right = int(np.clip(np.searchsorted(rel, t, side="right"), 1, len(rel) - 1))
            w = (t - rel[right - 1]) / max(rel[right] - rel[right - 1], 1.0)
            for index, share in ((right - 1, 1.0 - w), (right, w)):
                for axis in range(2):
                    rows.append(k)
                    cols.append(2 * index + axis)
                    vals.append(sign * share * s.normal[axis])
    matrix = sparse.csr_matrix((vals, (rows, cols)), shape=(len(shifts), 2 * len(time_ns)))
    rhs = np.array([s.shift_m for s in shifts])
    sigma = np.array([s.sigma_m for s in shifts])
    return matrix, rhs, sigma
