"""Poses that survive bad GNSS (beyond the paper, issue 17): run by the conductor between
reading the poses and map matching.

Recipe (:func:`estimate_trajectory`):

1. Quality per timestep (:mod:`.quality`): degraded fixes (status below the drive's usual one,
   reported sigma above the threshold) and outages (no fix) -> episodes.
2. For each degraded episode, a window: the episode padded by ``episode_pad_s`` (its fixes
   are distrusted) plus ``anchor_s`` of good fixes on each side.
3. Smoothing over the window (:mod:`.smoother`): GNSS priors weighted by their covariance,
   the INS attitude's non-holonomic steps and the IMU's speed change; robust (Huber) least
   squares.
4. The corrections replace the GNSS positions inside the padded episode and fade out over
   the anchors; the attitude stays the INS's. Poses outside every window are returned as
   read, so a drive without episode is unchanged to the bit.

5. Outages (no fix): dead-reckoned from the IMU samples inside the gap, at the IMU's own
   times (:mod:`.dead_reckoning`: speed from the GNSS speeds at both ends and the forward
   acceleration, heading and pitch from the INS attitude, closed to the fix after the gap
   by a heading correction and a speed scale, the rest spread linearly); sigma grows with
   ``dead_reckoning_drift`` x length and the misclosure left. Without an IMU sample in the
   gap: bridged at the drive's fix rate by a cubic Hermite curve between the poses at both
   ends, its tangents the INS heading times the GNSS speed there (a constant-curvature arc
   to millimetres over 200 m, where the chord the interpolation would draw is metres off,
   but metres off itself over 30 s of a winding road); the attitude slerped; sigma grows
   with ``outage_drift`` x length.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from lidar2xodr.config import TrajectoryConfig
from lidar2xodr.model import (
    FloatArray,
    ImuSamples,
    IntArray,
    PoseEpisode,
    PoseSeries,
    quat_to_matrix,
)
from lidar2xodr.trajectory.dead_reckoning import (
    GRAVITY_MPS2,
    DeadReckoning,
    dead_reckon,
    imu_in_map,
)
from lidar2xodr.trajectory.markings import (
    LidarSource,
    MarkingParams,
    RoadFrame,
    marking_windows,
    refine_lateral,
    window_shifts,
)
from lidar2xodr.trajectory.quality import Stretch, degraded_fixes, find_stretches
from lidar2xodr.trajectory.smoother import UNKNOWN_SIGMA_M, SmootherParams, smooth_window

__all__ = [
    "GRAVITY_MPS2",
    "LidarSource",
    "TrajectoryEstimate",
    "estimate_trajectory",
    "imu_in_map",
]

log = logging.getLogger(__name__)


@dataclass(frozen=True, slots=True)
class TrajectoryEstimate:
    """The poses to use downstream and the episodes found (with what was done to them)."""

    poses: PoseSeries
    episodes: tuple[PoseEpisode, ...]


def estimate_trajectory(
    poses: PoseSeries,
    sigma_m: FloatArray,
    status: IntArray | None,
    acceleration_mps2: FloatArray | None = None,
    *,
    bag: str,
    params: TrajectoryConfig,
    outage_imu: ImuSamples | None = None,
    lidar: LidarSource | None = None,
) -> TrajectoryEstimate:
    """Episodes of ``poses`` (map frame; ``sigma_m`` (N,) reported horizontal 1-sigma,
    ``status`` (N,) NavSatStatus or None, ``acceleration_mps2`` (N, 3) IMU specific force in
    base_link or None) and, unless ``params.poses == "raw"``, the poses with every degraded
    episode replaced by the GNSS + INS smoother's and every outage bridged: dead-reckoned
    from ``outage_imu`` (the IMU samples inside the gaps, map frame: :func:`imu_in_map`) at
    their times, or without a sample there by a Hermite curve at the drive's step; then,
    with ``lidar``, refined by the road markings it saw (recipe step 6)."""
    degraded = degraded_fixes(sigma_m, status, degraded_sigma_m=params.degraded_sigma_m)
    stretches = find_stretches(
        poses.time_ns,
        degraded,
        merge_gap_s=params.merge_gap_s,
        min_episode_s=params.min_episode_s,
        outage_gap_s=params.outage_gap_s,
    )
    if not stretches:
        return TrajectoryEstimate(poses, ())
    position = poses.position_m
    corrected = np.array(position, dtype=np.float64, copy=True)
    shift = np.zeros(len(poses))
    estimated = np.full(len(poses), np.nan)
    degraded_stretches = [s for s in stretches if s.kind == "degraded"]
    forward = None
    if acceleration_mps2 is not None:  # along body x, gravity removed (map z is up)
        body_x_up = quat_to_matrix(poses.rotation_xyzw)[:, 2, 0]
        forward = acceleration_mps2[:, 0] - GRAVITY_MPS2 * body_x_up
    if params.poses == "corrected" and degraded_stretches:
        for first, last, window in _windows(poses.time_ns, degraded_stretches, params):
            span = (first, last, window)
            _smooth(poses, sigma_m, forward, span, params, (corrected, estimated))
        shift = np.linalg.norm((corrected - position)[:, :2], axis=1)
    outages = [s for s in stretches if s.kind == "outage"]
    fused = replace(poses, position_m=corrected)
    reckoned: dict[int, DeadReckoning] = {}
    if params.poses == "corrected" and outage_imu is not None:
        for s in outages:
            found = dead_reckon(
                fused,
                s.first,
                s.last,
                outage_imu,
                forward,
                speed_window_s=params.speed_window_s,
                heading=params.outage_heading,
                iterations=params.closure_iterations,
            )
            if found is not None:
                reckoned[s.first] = found
    episodes = tuple(
        _episode(bag, s, poses, sigma_m, status, shift, estimated, params, reckoned.get(s.first))
        for s in stretches
    )
    reckoned_ns = {int(poses.time_ns[first]) for first in reckoned}
    for e in episodes:
        done = ""
        if e.corrected:
            done = f", estimated sigma {e.estimated_sigma_m:.2f} m"
            if e.kind == "degraded":
                done = f": corrected by up to {e.max_shift_m:.2f} m" + done
            elif e.start_ns in reckoned_ns:
                done = ": dead-reckoned by the INS" + done
            else:
                done = ": bridged by a Hermite curve (no IMU sample in it)" + done
        log.warning(
            "%s: GNSS %s %.1f s (%.0f m, reported sigma up to %.2f m, status down to %d)%s",
            bag,
            e.kind,
            e.duration_s,
            e.length_m,
            e.max_sigma_m,
            e.min_status,
            done,
        )
    if params.poses == "raw" or not (degraded_stretches or outages):
        return TrajectoryEstimate(poses, episodes)
    bridged = _bridge(fused, outages, reckoned) if outages else fused
    if lidar is not None and params.lidar_markings:
        sigma_at = _sigma_at(poses.time_ns, sigma_m)
        bridged, episodes = _with_markings(bridged, episodes, sigma_at, lidar, params)
    return TrajectoryEstimate(bridged, episodes)


def _sigma_at(time_ns: IntArray, sigma_m: FloatArray) -> Callable[[IntArray], FloatArray]:
    """The reported sigma of the fix at or after each time (unknown: the smoother's)."""
    known = np.where(np.isfinite(sigma_m), sigma_m, UNKNOWN_SIGMA_M)

    def at(query_ns: IntArray) -> FloatArray:
        index = np.clip(np.searchsorted(time_ns, query_ns), 0, len(time_ns) - 1)
        return np.asarray(known[index], dtype=np.float64)

    return at


def _with_markings(
    poses: PoseSeries,
    episodes: tuple[PoseEpisode, ...],
    sigma_at: Callable[[IntArray], FloatArray],
    lidar: LidarSource,
    params: TrajectoryConfig,
) -> tuple[PoseSeries, tuple[PoseEpisode, ...]]:
    """Recipe step 6 over each corrected episode and ``anchor_s`` of good fixes around it:
    the good fixes are priors at their reported sigma, the episode's poses together one
    prior at its estimated sigma (they carry the smoother's or the dead reckoning's shape)."""
    marking = _marking_params(params, lidar.paint_intensity)
    position = np.array(poses.position_m, dtype=np.float64, copy=True)
    anchor_ns = round(params.anchor_s * 1e9)
    out = []
    for e in episodes:
        if not e.corrected:
            out.append(e)
            continue
        start_ns, end_ns = e.start_ns - anchor_ns, e.end_ns + anchor_ns
        index = np.flatnonzero((poses.time_ns >= start_ns) & (poses.time_ns <= end_ns))
        window = PoseSeries(poses.time_ns[index], position[index], poses.rotation_xyzw[index])
        frames = lidar.frames(start_ns, end_ns + 1)
        shifts = window_shifts(
            marking_windows(frames, lidar.extrinsic, window, marking),
            window,
            RoadFrame(window.position_m),
            marking,
        )
        inside = (window.time_ns >= e.start_ns) & (window.time_ns <= e.end_ns)
        count = max(int(np.count_nonzero(inside)), 1)
        sigma = float(e.estimated_sigma_m) if np.isfinite(e.estimated_sigma_m) else 1.0
        one = max(sigma, 0.01) * float(np.sqrt(count))
        prior = np.where(inside, one, sigma_at(window.time_ns))
        refined = refine_lateral(window.time_ns, window.position_m, prior, shifts, marking)
        change = np.linalg.norm((refined - window.position_m)[:, :2], axis=1)
        log.info(
            "%s: GNSS %s at %.1f s refined by %d LiDAR marking alignments (up to %.3f m)",
            e.bag,
            e.kind,
            (e.start_ns - int(poses.time_ns[0])) / 1e9,
            len(shifts),
            float(change.max()) if change.size else 0.0,
        )
        position[index] = refined
        out.append(replace(e, lidar_shifts=len(shifts)))
    return replace(poses, position_m=position), tuple(out)


def _marking_params(params: TrajectoryConfig, paint_intensity: float) -> MarkingParams:
    return MarkingParams(
        window_s=params.marking_window_s,
        pair_windows=params.marking_pairs,
        min_range_m=params.marking_min_range_m,
        max_range_m=params.marking_max_range_m,
        max_lateral_m=params.marking_max_lateral_m,
        ground_band_m=params.marking_ground_band_m,
        paint_intensity=paint_intensity,
        profile_bin_m=params.marking_bin_m,
        profile_smooth_m=params.marking_smooth_m,
        max_shift_m=params.marking_max_shift_m,
        min_peak_ratio=params.marking_min_peak_ratio,
        min_matches=params.marking_min_points,
        shift_sigma_m=params.marking_shift_sigma_m,
        reference_points=params.marking_reference_points,
        huber_sigmas=params.huber_sigmas,
        iterations=params.irls_iterations,
        accel_sigma_mps2=params.accel_sigma_mps2,
    )


def _bridge(
    poses: PoseSeries, outages: list[Stretch], reckoned: dict[int, DeadReckoning]
) -> PoseSeries:
    """``poses`` with every outage filled: by its dead reckoning in ``reckoned`` (keyed by
    the outage's first index), else at the drive's median step (see the recipe)."""
    from scipy.spatial.transform import Rotation, Slerp

    step_ns = int(np.median(np.diff(poses.time_ns)))
    times, positions, rotations = [poses.time_ns], [poses.position_m], [poses.rotation_xyzw]
    forward = quat_to_matrix(poses.rotation_xyzw)[:, :, 0]
    for s in outages:
        found = reckoned.get(s.first)
        if found is not None:
            times.append(found.time_ns)
            positions.append(found.position_m)
            rotations.append(found.rotation_xyzw)
            continue
        t0, t1 = int(poses.time_ns[s.first]), int(poses.time_ns[s.last])
        inner = np.arange(t0 + step_ns, t1 - step_ns // 2, step_ns, dtype=np.int64)
        if inner.size == 0:
            continue
        span_s = (t1 - t0) / 1e9
        u = (inner - t0) / (t1 - t0)
        p0, p1 = poses.position_m[s.first], poses.position_m[s.last]
        v0 = forward[s.first] * _speed(poses, s.first, -1)
        v1 = forward[s.last] * _speed(poses, s.last, +1)
        h00, h10 = 2 * u**3 - 3 * u**2 + 1, u**3 - 2 * u**2 + u
        h01, h11 = -2 * u**3 + 3 * u**2, u**3 - u**2
        curve = (
            h00[:, None] * p0
            + h10[:, None] * span_s * v0
            + h01[:, None] * p1
            + h11[:, None] * span_s * v1
        )
        ends = Rotation.from_quat(poses.rotation_xyzw[[s.first, s.last]])
        times.append(inner)
        positions.append(curve)
        rotations.append(Slerp([0.0, 1.0], ends)(u).as_quat())
    time_ns = np.concatenate(times)
    order = np.argsort(time_ns, kind="stable")
    return PoseSeries(
        time_ns[order], np.concatenate(positions)[order], np.concatenate(rotations)[order]
    )


def _speed(poses: PoseSeries, at: int, side: int, window_s: float = 0.5) -> float:
    """GNSS speed (m/s) over ``window_s`` before (``side`` -1) or after (+1) pose ``at``."""
    target = poses.time_ns[at] + side * round(window_s * 1e9)
    other = int(np.clip(np.searchsorted(poses.time_ns, target), 0, len(poses) - 1))
    if other == at:
        return 0.0
    dt_s = abs(int(poses.time_ns[other]) - int(poses.time_ns[at])) / 1e9
    return float(np.linalg.norm(poses.position_m[other] - poses.position_m[at]) / dt_s)


def _windows(
    time_ns: IntArray, stretches: list[Stretch], params: TrajectoryConfig
) -> list[tuple[int, int, tuple[int, int]]]:
    """(first, last distrusted index, (window start, window end) exclusive end) per
    window; episodes whose windows overlap share one."""
    pad_ns = round(params.episode_pad_s * 1e9)
    anchor_ns = round(params.anchor_s * 1e9)
    out: list[tuple[int, int, tuple[int, int]]] = []
    for s in stretches:
        first = int(np.searchsorted(time_ns, time_ns[s.first] - pad_ns, side="left"))
        last = int(np.searchsorted(time_ns, time_ns[s.last] + pad_ns, side="right")) - 1
        start = int(np.searchsorted(time_ns, time_ns[first] - anchor_ns, side="left"))
        end = int(np.searchsorted(time_ns, time_ns[last] + anchor_ns, side="right"))
        if out and start <= out[-1][2][1]:
            prev_first, _, (prev_start, _) = out[-1]
            out[-1] = (prev_first, last, (prev_start, end))
        else:
            out.append((first, last, (start, end)))
    return out


def _smooth(  # noqa: PLR0917  (the drive's arrays, one window, the outputs)
    poses: PoseSeries,
    sigma_m: FloatArray,
    forward_accel_mps2: FloatArray | None,
    span: tuple[int, int, tuple[int, int]],
    params: TrajectoryConfig,
    out: tuple[FloatArray, FloatArray],
) -> None:
    """Smooth one window into ``corrected`` (faded over the anchors) and its estimated
    sigma into ``estimated``; a window without any good fix is left as it is."""
    corrected, estimated = out
    first, last, (start, end) = span
    index = np.arange(start, end)
    distrusted = (index >= first) & (index <= last)
    if distrusted.all():
        log.warning("no good GNSS fix around an episode: its poses are left as read")
        return
    smoother = SmootherParams(
        lateral_sigma_m=params.lateral_sigma_m,
        vertical_sigma_m=params.vertical_sigma_m,
        accel_sigma_mps2=params.accel_sigma_mps2,
        correlation_s=params.correlation_s,
        huber_sigmas=params.huber_sigmas,
        irls_iterations=params.irls_iterations,
    )
    gnss = poses.position_m[index]
    accel = None if forward_accel_mps2 is None else forward_accel_mps2[index]
    smoothed = smooth_window(
        poses.time_ns[index],
        gnss,
        poses.rotation_xyzw[index],
        sigma_m[index],
        distrusted,
        smoother,
        accel,
    )
    time_s = (poses.time_ns[index] - poses.time_ns[first]) / 1e9
    end_s = (poses.time_ns[last] - poses.time_ns[first]) / 1e9
    before = np.clip(1.0 + time_s / params.anchor_s, 0.0, 1.0)
    after = np.clip(1.0 - (time_s - end_s) / params.anchor_s, 0.0, 1.0)
    fade = np.where(distrusted, 1.0, np.minimum(before, after))
    corrected[index] = gnss + fade[:, None] * (smoothed - gnss)
    # dead-reckoning growth from the nearest good fix: sigma² = anchor² + steps x step²
    good = np.flatnonzero(~distrusted)
    steps = np.min(np.abs(np.arange(index.size)[:, None] - good[None, :]), axis=1)
    anchor = float(np.nanmedian(np.where(distrusted, np.nan, sigma_m[index])))
    anchor = anchor if np.isfinite(anchor) else UNKNOWN_SIGMA_M
    est = np.sqrt(anchor**2 + steps * params.lateral_sigma_m**2)
    estimated[index] = np.where(np.isnan(estimated[index]), est, np.fmax(estimated[index], est))


def _episode(  # noqa: PLR0917  (one stretch and the drive's arrays)
    bag: str,
    stretch: Stretch,
    poses: PoseSeries,
    sigma_m: FloatArray,
    status: IntArray | None,
    shift: FloatArray,
    estimated: FloatArray,
    params: TrajectoryConfig,
    reckoned: DeadReckoning | None = None,
) -> PoseEpisode:
    sl = slice(stretch.first, stretch.last + 1)
    steps = np.diff(poses.position_m[sl, :2], axis=0)
    length = float(np.sum(np.linalg.norm(steps, axis=1)))
    sig = sigma_m[sl]
    max_sigma = float(np.nanmax(sig)) if np.isfinite(sig).any() else float("nan")
    min_status = int(np.min(status[sl])) if status is not None else -1
    est_values = estimated[sl]
    corrected = stretch.kind == "degraded" and bool(np.isfinite(est_values).any())
    if stretch.kind == "outage":
        # no fix in between: dead reckoning over the gap at the drive's fix rate
        dt_s = np.diff(poses.time_ns).astype(np.float64) / 1e9
        gap_s = (poses.time_ns[stretch.last] - poses.time_ns[stretch.first]) / 1e9
        step_m = float(np.median(np.linalg.norm(np.diff(poses.position_m, axis=0), axis=1)))
        length = gap_s * step_m / float(np.median(dt_s))
        corrected = params.poses == "corrected"  # bridged
        good = float(np.nanmedian(sigma_m)) if np.isfinite(sigma_m).any() else UNKNOWN_SIGMA_M
        if reckoned is not None:
            # the closure takes the drift up to its shape; what it left is spread linearly
            drift = params.dead_reckoning_drift * length / 2
            est = float(np.sqrt(good**2 + drift**2 + (reckoned.residual_m / 2) ** 2))
        else:  # half way through the gap, the farthest from both ends
            est = float(np.hypot(good, params.outage_drift * length / 2))
    elif corrected:
        est = float(np.nanmax(est_values))
    else:
        est = max_sigma
    return PoseEpisode(
        bag=bag,
        kind=stretch.kind,
        start_ns=int(poses.time_ns[stretch.first]),
        end_ns=int(poses.time_ns[stretch.last]),
        length_m=length,
        max_sigma_m=max_sigma,
        min_status=min_status,
        corrected=corrected,
        max_shift_m=float(np.max(shift[sl])) if corrected else 0.0,
        estimated_sigma_m=est,
        flagged=bool(est > params.flag_sigma_m) if np.isfinite(est) else True,
    )
