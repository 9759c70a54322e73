"""Cost per km and memory against the length of a drive (issue 18 item 2).

For each ``--lengths-km``: simulates a ``--scenario`` drive of that length (the simulator's
roads have OSM ways of a few hundred metres), then runs ``lidar2xodr build`` on it in a fresh
process (``--jobs``, default all cores), timing it from process start to map written and
taking the peak resident memory of that process and its workers (``ru_maxrss`` of the
process and of its children, and the workers' own peaks from ``run_stats.json``). Writes
``benchmarks/results/scale.md`` and a plot of time per km and peak memory against km
(``scale.png``). Drives are kept in ``benchmarks/work/scale``.
The simulator makes drives of up to 120 km.
Run: ``python benchmarks/bench_scale.py [--lengths-km 5 20 50] [--jobs 2]``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

from commit import head_commit

HERE = Path(__file__).resolve().parent

#: runs ``build`` in this process and prints its peak memory (self and waited-for workers)
_CHILD = """
import resource, sys
from lidar2xodr.cli import main
try:
    main(sys.argv[1:], standalone_mode=False)
finally:
    peak = max(resource.getrusage(who).ru_maxrss for who in
               (resource.RUSAGE_SELF, resource.RUSAGE_CHILDREN))
    print("PEAK_KB", peak, file=sys.stderr)
"""


def _simulate(scenario: str, length_km: float, out: Path) -> float:
    """Simulate the drive unless it is there; its simulation time (s, 0 when reused)."""
    if (out / "map.osm").exists():
        return 0.0
    start = time.perf_counter()
    cmd = [sys.executable, "-m", "lidar2xodr", "-q", "simulate", "--scenario", scenario]
    done = subprocess.run(
        [*cmd, "--out", str(out), "--length-km", str(length_km)],
        capture_output=True,
        text=True,
        check=False,
    )
    if done.returncode != 0:
        raise SystemExit(f"simulate {length_km:g} km failed: {done.stderr.strip()}")
    return time.perf_counter() - start


def _build(sim: Path, jobs: int) -> dict[str, Any]:
    """Wall time, peak memory and the run summary of one ``build`` in a fresh process."""
    args = ["-q", "build", str(sim / "drive"), "--osm", str(sim / "map.osm")]
    args += ["--out", str(sim / "map.xodr"), "--workspace", str(sim / "ws"), "--force"]
    start = time.perf_counter()
    done = subprocess.run(
        [sys.executable, "-c", _CHILD, *args, "--jobs", str(jobs)],
        capture_output=True,
        text=True,
        check=False,
    )
    wall_s = time.perf_counter() - start
    if done.returncode != 0:
        raise SystemExit(f"build of {sim} failed: {done.stderr[-2000:]}")
    peak_kb = next(
        int(line.split()[1]) for line in done.stderr.splitlines() if line.startswith("PEAK_KB")
    )
    stats = json.loads((sim / "ws" / "run_stats.json").read_text(encoding="utf-8"))
    # a fork server's workers are not this process's children: their own peaks are in the
    # run summary, which each task reports
    peak_mb = max(peak_kb / 1024, float(stats.get("peak_memory_mb", 0.0)))
    return {"wall_s": wall_s, "peak_mb": peak_mb, "stats": stats}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--lengths-km", type=float, nargs="+", default=[5.0, 20.0, 50.0])
    parser.add_argument("--scenario", default="gentle")
    parser.add_argument("--jobs", type=int, default=os.cpu_count() or 1)
    args = parser.parse_args()
    rows = []
    for km in args.lengths_km:
        sim = HERE / "work" / "scale" / f"{args.scenario}-{km:g}km"
        sim_s = _simulate(args.scenario, km, sim)
        run = _build(sim, args.jobs)
        rows.append((km, sim_s, run))
        print(km, round(run["wall_s"], 1), round(run["peak_mb"]), flush=True)
    _report(args, rows)


def _report(args: argparse.Namespace, rows: list[tuple[float, float, dict[str, Any]]]) -> None:
    commit = head_commit()
    lengths = " ".join(f"{km:g}" for km, _, _ in rows)
    lines = [
        "# Cost per km and memory against drive length (`benchmarks/bench_scale.py`)",
        "",
        f"Commit `{commit}`, {platform.node()}, {os.cpu_count()} cores, `--jobs {args.jobs}`; "
        f"`{args.scenario}` drives; `python benchmarks/bench_scale.py --lengths-km {lengths} "
        f"--jobs {args.jobs}`. Time: `lidar2xodr build` from process start to map written; "
        "peak: resident memory of the build process and its workers.",
        "",
        "| km | driving (s) | segments | build (s) | s per km | x driving time | segment / "
        "extract / export (s) | peak memory (MB) |",
        "| ---: | ---: | ---: | ---: | ---: | ---: | --- | ---: |",
    ]
    for km, _, run in rows:
        stats, wall = run["stats"], run["wall_s"]
        stages = stats.get("stage_time_s", {})
        parts = " / ".join(f"{stages.get(k, 0.0):.1f}" for k in ("segment", "extract", "export"))
        driving = float(stats.get("driving_time_s", 0.0))
        lines.append(
            f"| {km:g} | {driving:.0f} | {stats.get('segments', '-')} | {wall:.1f} | "
            f"{wall / km:.2f} | {wall / driving:.3f} | {parts} | {run['peak_mb']:.0f} |"
        )
    per_km = [run["wall_s"] / km for km, _, run in rows]
    spread = (max(per_km) - min(per_km)) / min(per_km) if per_km else 0.0
    lines += [
        "",
        f"Time per km from {min(per_km):.2f} to {max(per_km):.2f} s ({spread:.0%} apart).",
    ]
    (HERE / "results" / "scale.md").write_text("\n".join(lines) + "\n", encoding="utf-8")
    _plot([km for km, _, _ in rows], per_km, [run["peak_mb"] for _, _, run in rows])


def _plot(km: list[float], per_km_s: list[float], peak_mb: list[float]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, left = plt.subplots(figsize=(6, 3.5))
    left.plot(km, per_km_s, "o-", color="tab:blue")
    left.set_xlabel("drive length (km)")
    left.set_ylabel("build time per km (s)", color="tab:blue")
    left.set_ylim(bottom=0)
    right = left.twinx()
    right.plot(km, peak_mb, "s--", color="tab:red")
    right.set_ylabel("peak memory (MB)", color="tab:red")
    right.set_ylim(bottom=0)
    fig.tight_layout()
    fig.savefig(HERE / "results" / "scale.png", dpi=100)


if __name__ == "__main__":
    main()
