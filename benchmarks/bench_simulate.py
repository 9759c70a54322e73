"""Benchmark: simulate a 4 km Mid-70 drive (issue 3 target: under 2 minutes here).

Run: ``python benchmarks/bench_simulate.py [--length-km 4] [--scenario gentle]``; writes
``benchmarks/results/simulate.md``.
"""

from __future__ import annotations

import argparse
import os
import platform
import tempfile
import time
from pathlib import Path

from lidar2xodr.simulation.simulate import simulate

RESULT = Path(__file__).parent / "results" / "simulate.md"
TARGET_S = 120.0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--length-km", type=float, default=4.0)
    parser.add_argument("--scenario", default="gentle")
    parser.add_argument("--sensor", default="mid70")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="bench-simulate-") as tmp:
        start, cpu_start = time.perf_counter(), time.process_time()
        result = simulate(
            args.scenario, Path(tmp) / "out", length_km=args.length_km, sensor=args.sensor
        )
        elapsed = time.perf_counter() - start
        cpu = time.process_time() - cpu_start
        bag_mb = sum(p.stat().st_size for p in (result.out_dir / "drive").iterdir()) / 1e6
    stats = result.stats
    verdict = "meets" if elapsed < TARGET_S else "MISSES"
    lines = [
        "# simulate benchmark",
        "",
        f"`python benchmarks/bench_simulate.py --length-km {args.length_km} "
        f"--scenario {args.scenario} --sensor {args.sensor}`",
        "",
        "| figure | value |",
        "| --- | --- |",
        f"| road length | {args.length_km:.1f} km |",
        f"| drive duration | {stats.duration_s:.1f} s ({stats.distance_m:.0f} m driven) |",
        f"| LiDAR frames / points / rays | {stats.frames} / {stats.points} / {stats.rays} |",
        f"| bag size | {bag_mb:.0f} MB (sqlite3) |",
        f"| wall time | {elapsed:.1f} s ({verdict} the {TARGET_S:.0f} s target) |",
        f"| CPU time of the process | {cpu:.1f} s |",
        f"| load average (1 min) at the end | {os.getloadavg()[0]:.1f} |",
        f"| machine | {platform.machine()}, {os.cpu_count()} cores, Python "
        f"{platform.python_version()}, shared with other jobs |",
        "",
    ]
    RESULT.parent.mkdir(parents=True, exist_ok=True)
    RESULT.write_text("\n".join(lines), encoding="utf-8")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
