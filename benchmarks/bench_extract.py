"""Extraction time per step and real-time factor; ground window choice (paper III-C to III-G).

Synthetic 3-lane segments (tests/extraction/synth.py) of known driving time at the point
rates of a Livox Mid-70 (100 k points/s) and a Horizon (240 k points/s), a curved and hilly
road. Writes ``benchmarks/results/extract.md``. Run: ``python benchmarks/bench_extract.py``.
"""

from __future__ import annotations

import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from tests.extraction.synth import (  # noqa: E402
    BORDER_T,
    SPEED_MPS,
    Road,
    Scenario,
    make_segment,
    reference_error,
)

from lidar2xodr.config import ExtractionConfig, load_profile  # noqa: E402
from lidar2xodr.extraction import run_extraction  # noqa: E402
from lidar2xodr.extraction.accumulate import accumulate  # noqa: E402
from lidar2xodr.extraction.ground import GroundPlanes, fit_ground, fit_plane_ransac  # noqa: E402

FRAME_WINDOW = 5  # frames per plane in the per-frame-window alternative that was measured

STEPS = (
    "accumulate",
    "ground",
    "markings",
    "clustering",
    "linking",
    "refinement",
    "classify",
    "reference_line",
)
SENSORS = {"Mid-70": 100_000.0, "Horizon": 240_000.0}
ROAD = Road(curvature_per_m=1 / 800, vertical_curvature_per_m=1 / 5000, grade=0.02)
HILLY = Road(curvature_per_m=1 / 800, vertical_curvature_per_m=1 / 2000, grade=0.02)
LENGTH_M = 150.0
REPEAT = 9
FAR_M = 20.0


def time_sensor(points_per_s: float) -> tuple[dict[str, float], float, float, int, float]:
    """Step times (s) of the best of REPEAT runs, its total (s), the median total (s),
    points, reference RMSE (m)."""
    profile = load_profile("de_motorway")
    params = ExtractionConfig()
    sc = Scenario(road=ROAD, length_m=LENGTH_M, points_per_s=points_per_s, seed=11)
    data = make_segment(sc, "bench")
    best: dict[str, float] = {}
    best_total = np.inf
    rmse = np.nan
    totals = []
    for _ in range(REPEAT):
        start = time.perf_counter()
        result, _ = run_extraction(data, profile=profile, params=params)
        total = time.perf_counter() - start
        totals.append(total)
        if total < best_total:
            best_total = total
            best = {k: float(result.quality.get(f"time_{k}_s", 0.0)) for k in STEPS}
            rmse = float(np.sqrt(np.mean(reference_error(ROAD, result.reference_m) ** 2)))
    median = float(np.median(totals))
    return best, float(best_total), median, int(data.xyz_sensor_m.shape[0]), rmse


def ground_windows() -> list[tuple[str, float, float, float]]:
    """RMS (m) of asphalt points to their plane and share outside the inlier band."""
    hilly = HILLY
    sc = Scenario(road=hilly, length_m=LENGTH_M, points_per_s=60_000.0, seed=12)
    data = make_segment(sc, "ground")
    params = ExtractionConfig()
    xyz = accumulate(
        xyz_sensor_m=data.xyz_sensor_m,
        time_ns=data.time_ns,
        poses=data.poses,
        extrinsic=data.extrinsic,
        origin=data.segment.origin,
        grid_ns=params.deskew_grid_ns,
        grid_min_points=params.deskew_grid_min_points,
    )
    in_map = data.segment.origin.apply(xyz)
    s, t = hilly.st(in_map[:, 0], in_map[:, 1])
    surface = np.abs(in_map[:, 2] - hilly.z(s, t)) < 0.05
    asphalt = surface & (t < BORDER_T[0] + 0.5) & (t > BORDER_T[-1] - 2.5)
    far = np.linalg.norm(data.xyz_sensor_m, axis=1) > FAR_M
    axis = np.array([1.0, 0.0, 0.0])
    rows = []
    for window in (1000.0, 40.0, 20.0, 10.0, 5.0):
        planes = _fit_ground(xyz, axis, window, params)
        h = planes.height_above(xyz)
        name = "one plane per segment" if window > LENGTH_M else f"distance window {window:.0f} m"
        rows.append((name, *_stats(h, asphalt, far)))
    # what extraction does: planes fitted to an even stride of ground_sample_points
    stride = max(1, -(-xyz.shape[0] // params.ground_sample_points))
    planes = _fit_ground(xyz[::stride], axis, params.ground_window_m, params)
    name = (
        f"distance window {params.ground_window_m:.0f} m, fitted to every {stride}th point "
        f"({params.ground_sample_points // 1000} k, the default)"
    )
    rows.append((name, *_stats(planes.height_above(xyz), asphalt, far)))
    rows.append(_frame_windows(xyz, data.time_ns, asphalt, far, params))
    return rows


def _fit_ground(
    xyz: np.ndarray, axis: np.ndarray, window_m: float, params: ExtractionConfig
) -> GroundPlanes:
    """Ground planes per ``window_m`` with the config's other settings (seed 0)."""
    return fit_ground(
        xyz_m=xyz,
        axis=axis,
        window_m=window_m,
        iterations=params.ground_ransac_iterations,
        inlier_m=params.ground_inlier_m,
        subsample=params.ground_subsample,
        max_tilt_deg=params.ground_max_tilt_deg,
        refine_max_deg=params.ground_refine_max_deg,
        min_window_points=params.ground_min_window_points,
        sparse_share=params.ground_sparse_share,
        kink_deg=params.ground_kink_deg,
        kink_neighbours=params.ground_kink_neighbours,
        seed=0,
    )


def _stats(h: np.ndarray, asphalt: np.ndarray, far: np.ndarray) -> tuple[float, float, float]:
    """RMS on all asphalt points, RMS on the far ones, share outside the inlier band."""
    a, f = h[asphalt], h[asphalt & far]
    return (
        float(np.sqrt(np.mean(a**2))),
        float(np.sqrt(np.mean(f**2))),
        float(np.mean(np.abs(a) > 0.08)),
    )


def _frame_windows(
    xyz: np.ndarray,
    time_ns: np.ndarray,
    asphalt: np.ndarray,
    far: np.ndarray,
    params: ExtractionConfig,
) -> tuple[str, float, float, float]:
    """One plane per 0.5 s of frames (FRAME_WINDOW frames of 100 ms)."""
    rng = np.random.default_rng(0)
    window_ns = FRAME_WINDOW * 100_000_000
    group = (time_ns - time_ns[0]) // window_ns
    h = np.full(xyz.shape[0], np.nan)
    for g in np.unique(group):
        members = group == g
        fit = fit_plane_ransac(
            xyz[members],
            iterations=params.ground_ransac_iterations,
            inlier_m=params.ground_inlier_m,
            subsample=params.ground_subsample,
            max_tilt_deg=params.ground_max_tilt_deg,
            refine_max_deg=params.ground_refine_max_deg,
            rng=rng,
        )
        if fit is not None:
            h[members] = np.einsum("nj,j->n", xyz[members], fit[0]) - fit[1]
    name = f"frame window {FRAME_WINDOW} frames"
    ok = np.isfinite(h)
    return (name, *_stats(h[ok], asphalt[ok], far[ok]))


def main() -> None:
    drive_s = LENGTH_M / SPEED_MPS
    lines = [
        "# Extraction benchmark (paper III-C to III-G)",
        "",
        f"Machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores "
        f"(shared), Python {platform.python_version()}; one core, best of {REPEAT}.",
        f"Segment: {LENGTH_M:.0f} m, curved (R 800 m) and hilly (crest R 5000 m), "
        f"3 lanes, driven at {SPEED_MPS:.0f} m/s = {drive_s:.1f} s driving time.",
        "Target: total <= 0.02 x driving time per core.",
        "",
        "Steps and total of the fastest run; the median total shows the spread of this",
        "shared machine.",
        "",
        "| sensor | points | " + " | ".join(STEPS) + " | total (s) | real-time factor | "
        "median total (s) | ref. RMSE (m) |",
        "|---|---|" + "---|" * len(STEPS) + "---|---|---|---|",
    ]
    for name, rate in SENSORS.items():
        steps, total, median, points, rmse = time_sensor(rate)
        cells = " | ".join(f"{steps[k]:.3f}" for k in STEPS)
        lines.append(
            f"| {name} | {points} | {cells} | {total:.3f} | {total / drive_s:.3f} | "
            f"{median:.3f} | {rmse:.3f} |"
        )
        print(name, f"{total:.3f} s", f"RTF {total / drive_s:.3f}")
    lines += [
        "",
        "## Ground plane: window choice (ground.py)",
        "",
        "RMS distance of the true asphalt points to their RANSAC plane, the same for points",
        f"seen beyond {FAR_M:.0f} m, and the share outside the 0.08 m inlier band (lost or kept",
        "with a wrong height). Synthetic noise is 0.015 m per axis.",
        "",
        f"| windows | RMS (m) | RMS beyond {FAR_M:.0f} m (m) | outside band |",
        "|---|---|---|---|",
    ]
    for name, rms, rms_far, outside in ground_windows():
        lines.append(f"| {name} | {rms:.3f} | {rms_far:.3f} | {outside:.1%} |")
    out = ROOT / "benchmarks" / "results" / "extract.md"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text("\n".join(lines) + "\n", encoding="utf-8")
    print(out.read_text(encoding="utf-8"))


if __name__ == "__main__":
    main()
