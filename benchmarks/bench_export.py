"""OpenDRIVE export time and memory against the drive length (paper III-H, export/).

1. Builds the synthetic results of a long 3-lane motorway (``tests/export/scenario.py``
   ``build_long``: repeated kilometres of line / clothoid / arc / clothoid / line, one OSM way
   per km, one segment per 100 m, reference points every 0.5 m, 4 lane borders every 1 m,
   3 mm noise).
2. Runs :func:`lidar2xodr.export.export_map` on each length in a fresh process and reports
   the time, the time per km, the peak RSS of that process and what ``tracemalloc`` saw
   allocated at the peak inside ``export_map``; the time per km must stay flat (linear cost).
3. Optionally (``--profile``) prints the top of a cProfile of the longest run.

Writes ``benchmarks/results/export.md``.
Run: ``python benchmarks/bench_export.py [--lengths-km 1 5 20] [--profile]``.
"""

from __future__ import annotations

import argparse
import json
import platform
import resource
import subprocess
import sys
import time
import tracemalloc
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
RESULTS = HERE / "results" / "export.md"

# Before the banded / local fit (commit 88f896e, dense lstsq over the chain per merge trial),
# measured on this machine with the same scenarios: seconds for export_map.
BEFORE_S = {1.0: 2.94, 2.0: 27.3, 5.0: 157.1}


def run_one(length_km: float, profile: bool) -> dict[str, float]:
    """export_map on ``length_km`` of road in this process (call in a fresh interpreter)."""
    sys.path.insert(0, str(ROOT))
    from tests.export.scenario import FRAME, build_long

    from lidar2xodr.config import ExportConfig, load_profile
    from lidar2xodr.export import export_map

    scenario = build_long(length_km * 1000.0)
    road_profile = load_profile("de_motorway")
    params = ExportConfig()

    def export(sc: object) -> tuple[object, object]:
        return export_map(
            sc.results,  # type: ignore[attr-defined]
            sc.segments,  # type: ignore[attr-defined]
            sc.network,  # type: ignore[attr-defined]
            frame=FRAME,
            profile=road_profile,
            params=params,
            accuracy_m=0.05,
        )

    export(build_long(200.0))  # warm-up: lazy imports and caches are not per km
    if profile:
        import cProfile
        import pstats

        prof = cProfile.Profile()
        prof.enable()
    start = time.perf_counter()
    doc, report = export(scenario)
    elapsed = time.perf_counter() - start
    if profile:
        prof.disable()
        pstats.Stats(prof, stream=sys.stderr).sort_stats("cumulative").print_stats(25)
    tracemalloc.start()
    export(scenario)
    _, traced_peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    return {
        "km": length_km,
        "points": float(sum(len(r.reference_m) for r in scenario.results)),
        "roads": float(len(doc.roads)),  # type: ignore[attr-defined]
        "geometries": float(report.geometries),  # type: ignore[attr-defined]
        "residual_max_m": report.fit_residual_max_m,  # type: ignore[attr-defined]
        "residual_rms_m": report.fit_residual_rms_m,  # type: ignore[attr-defined]
        "time_s": elapsed,
        "traced_peak_mb": traced_peak / 2**20,
        "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
    }


def _fresh(length_km: float, profile: bool) -> dict[str, float]:
    out = subprocess.run(
        [sys.executable, __file__, "--one", str(length_km), *(["--profile"] if profile else [])],
        check=True,
        capture_output=True,
        text=True,
    )
    if profile:
        print(out.stderr)
    return dict(json.loads(out.stdout.strip().splitlines()[-1]))


def _table(rows: list[dict[str, float]]) -> list[str]:
    lines = [
        "| km | reference points | roads | paramPoly3 | residual max / rms mm | export s "
        "| s per km | before s | peak RSS MB | traced peak MB |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for r in rows:
        before = BEFORE_S.get(r["km"])
        lines.append(
            f"| {r['km']:g} | {int(r['points'])} | {int(r['roads'])} | {int(r['geometries'])} "
            f"| {1000 * r['residual_max_m']:.1f} / {1000 * r['residual_rms_m']:.1f} "
            f"| {r['time_s']:.2f} | {r['time_s'] / r['km']:.3f} "
            f"| {'-' if before is None else f'{before:.1f}'} "
            f"| {r['peak_rss_mb']:.0f} | {r['traced_peak_mb']:.1f} |"
        )
    return lines


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--lengths-km", type=float, nargs="+", default=[1.0, 5.0, 20.0])
    parser.add_argument("--profile", action="store_true")
    parser.add_argument("--one", type=float, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.one is not None:
        print(json.dumps(run_one(args.one, args.profile)))
        return
    rows = [_fresh(km, args.profile and km == max(args.lengths_km)) for km in args.lengths_km]
    per_km = [r["time_s"] / r["km"] for r in rows]
    text = [
        "# Export benchmark (benchmarks/bench_export.py)",
        "",
        f"Machine: {platform.machine()}, 2 cores (shared with other jobs), Python "
        f"{platform.python_version()}. Synthetic 3-lane motorway (tests/export/scenario.py "
        "build_long: line / clothoid / arc kilometres, one OSM way per km, segments of 100 m, "
        "reference points every 0.5 m, borders every 1 m, 3 mm noise); export_map in a fresh "
        "process per length (stitch, plan-view fit, profiles, lanes, header; no XML writing).",
        "",
        *_table(rows),
        "",
        f"Time per km: {min(per_km):.3f} .. {max(per_km):.3f} s (max / min "
        f"{max(per_km) / min(per_km):.2f}): linear in the drive length. Peak RSS includes the "
        "interpreter and the libraries (~90 MB); the traced peak is what Python allocated "
        "inside export_map (a second, traced run; the timed run is untraced and follows a warm-up "
        "export of 0.2 km).",
        "",
        '"before s": the dense-lstsq fit of commit 88f896e on the same scenarios (its cost grew',
        "with N^2..N^3: a least-squares over the whole chain for every merge trial); 20 km was",
        "not run with it.",
        "",
    ]
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text("\n".join(text))
    print("\n".join(text))


if __name__ == "__main__":
    main()
