"""Cost per km and memory against the length of a drive (issue 18 item 2).

For each ``--lengths-km``: simulates a ``--scenario`` drive of that length (the simulator's
roads have OSM ways of a few hundred metres), then runs ``lidar2xodr build`` on it in a fresh
process (``--jobs``, default all cores), timing it from process start to map written and
taking the peak resident memory of that process and its workers (``ru_maxrss`` of the
process and of its children, and the workers' own peaks from ``run_stats.json``). Writes
``benchmarks/results/scale.md`` and a plot of time per km and peak memory against km
(``scale.png``). Drives are kept in ``benchmarks/work/scale``.
The simulator makes drives of up to 120 km. ``--repeat N`` builds every length N times, the
lengths taken in turn (so a slow spell of the machine falls on all of them), and reports the
medians; besides the wall time, the machine's busy CPU seconds over each build (all cores,
from ``/proc/stat``: the workers of a fork server are not the build's children). Each round
also times two fresh processes that only import (the libraries every build needs before its
first segment, and the command's own modules): the floor of the fixed part, against the
largest fixed part that item 2's 15 % allows at the shortest length.
Run: ``python benchmarks/bench_scale.py [--lengths-km 5 20 50] [--jobs 2] [--repeat 3]``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from commit import build_env, head_commit

HERE = Path(__file__).resolve().parent

#: runs the ``lidar2xodr`` command (``cli.run``) in this process and prints its peak memory
#: (self and waited-for workers)
_CHILD = """
import resource, sys
from lidar2xodr.cli import run
try:
    run()
finally:
    peak = max(resource.getrusage(who).ru_maxrss for who in
               (resource.RUSAGE_SELF, resource.RUSAGE_CHILDREN))
    print("PEAK_KB", peak, file=sys.stderr)
"""


#: what a fresh process imports for the import floors: the libraries a build needs before
#: its first segment (bags, poses, map matching, config), and the command's own modules
_IMPORTS = {
    "libraries": "import numpy, scipy.spatial, pyproj, rosbags.highlevel, pydantic",
    "command": "import lidar2xodr.cli, lidar2xodr.pipeline",
}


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


def _busy_s() -> float:
    """Busy CPU seconds of the whole machine since boot (``/proc/stat``; 0 elsewhere)."""
    try:
        fields = Path("/proc/stat").read_text(encoding="ascii").splitlines()[0].split()[1:]
    except OSError:
        return 0.0
    ticks = [int(f) for f in fields]
    idle = ticks[3] + ticks[4]  # idle, iowait
    return (sum(ticks[:8]) - idle) / os.sysconf("SC_CLK_TCK")


def _build(sim: Path, jobs: int) -> dict[str, Any]:
    """Wall time, busy CPU, peak memory and the run summary of one ``build`` in a fresh
    process."""
    args = ["-q", "build", str(sim / "drive"), "--osm", str(sim / "map.osm")]
    args += ["--out", str(sim / "map.xodr"), "--workspace", str(sim / "ws"), "--force"]
    env = build_env()  # before the clock: compiling the sources is not the build's
    busy = _busy_s()
    start = time.perf_counter()
    done = subprocess.run(
        [sys.executable, "-c", _CHILD, *args, "--jobs", str(jobs)],
        capture_output=True,
        text=True,
        check=False,
        env=env,
    )
    wall_s = time.perf_counter() - start
    cpu_s = _busy_s() - busy
    if done.returncode != 0:
        raise SystemExit(f"build of {sim} failed: {done.stderr[-2000:]}")
    peak_kb = next(
        int(line.split()[1]) for line in done.stderr.splitlines() if line.startswith("PEAK_KB")
    )
    stats = json.loads((sim / "ws" / "run_stats.json").read_text(encoding="utf-8"))
    # a fork server's workers are not this process's children: their own peaks are in the
    # run summary, which each task reports
    peak_mb = max(peak_kb / 1024, float(stats.get("peak_memory_mb", 0.0)))
    return {"wall_s": wall_s, "cpu_s": cpu_s, "peak_mb": peak_mb, "stats": stats}


def _import_s(code: str) -> float:
    """Wall time of a fresh Python process that runs ``code`` (imports) and exits."""
    env = build_env()
    start = time.perf_counter()
    subprocess.run([sys.executable, "-c", code], check=True, env=env)
    return time.perf_counter() - start


def _median(runs: list[dict[str, Any]]) -> dict[str, Any]:
    """The run summary of the first build with the medians of time and CPU, the largest
    peak, and every wall time."""
    return {
        **runs[0],
        "wall_s": statistics.median(r["wall_s"] for r in runs),
        "cpu_s": statistics.median(r["cpu_s"] for r in runs),
        "peak_mb": max(r["peak_mb"] for r in runs),
        "walls_s": [r["wall_s"] for r in runs],
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--lengths-km", type=float, nargs="+", default=[5.0, 20.0, 50.0])
    parser.add_argument("--scenario", default="gentle")
    parser.add_argument("--jobs", type=int, default=os.cpu_count() or 1)
    parser.add_argument("--repeat", type=int, default=1)
    args = parser.parse_args()
    sims = {km: HERE / "work" / "scale" / f"{args.scenario}-{km:g}km" for km in args.lengths_km}
    sim_s = {km: _simulate(args.scenario, km, sim) for km, sim in sims.items()}
    runs: dict[float, list[dict[str, Any]]] = {km: [] for km in sims}
    floors: dict[str, list[float]] = {name: [] for name in _IMPORTS}
    for _ in range(max(args.repeat, 1)):
        for km, sim in sims.items():
            run = _build(sim, args.jobs)
            runs[km].append(run)
            print(km, round(run["wall_s"], 1), round(run["cpu_s"], 1), round(run["peak_mb"]))
        for name, code in _IMPORTS.items():
            floors[name].append(_import_s(code))
    medians = {name: statistics.median(times) for name, times in floors.items()}
    _report(args, [(km, sim_s[km], _median(runs[km])) for km in sims], medians)


def _report(
    args: argparse.Namespace,
    rows: list[tuple[float, float, dict[str, Any]]],
    floors_s: dict[str, float],
) -> None:
    commit = head_commit()
    lengths = " ".join(f"{km:g}" for km, _, _ in rows)
    lines = [
        "# Cost per km and memory against drive length (`benchmarks/bench_scale.py`)",
        "",
        f"Commit `{commit}`, {platform.node()}, {os.cpu_count()} cores, `--jobs {args.jobs}`; "
        f"`{args.scenario}` drives; `python benchmarks/bench_scale.py --lengths-km {lengths} "
        f"--jobs {args.jobs} --repeat {args.repeat}`. Time: `lidar2xodr build` from process "
        "start to map written, median of the repeats (the lengths in turn); CPU: the "
        "machine's busy CPU seconds over the build, median; peak: resident memory of the "
        "build process and its workers, the largest of the repeats.",
        "",
        "| km | driving (s) | segments | build (s) | s per km | x driving time | CPU s per km "
        "| segment / extract / export (s) | peak memory (MB) |",
        "| ---: | ---: | ---: | ---: | ---: | ---: | ---: | --- | ---: |",
    ]
    for km, _, run in rows:
        stats, wall = run["stats"], run["wall_s"]
        stages = stats.get("stage_time_s", {})
        parts = " / ".join(f"{stages.get(k, 0.0):.1f}" for k in ("segment", "extract", "export"))
        driving = float(stats.get("driving_time_s", 0.0))
        lines.append(
            f"| {km:g} | {driving:.0f} | {stats.get('segments', '-')} | {wall:.1f} | "
            f"{wall / km:.2f} | {wall / driving:.3f} | {run['cpu_s'] / km:.2f} | {parts} | "
            f"{run['peak_mb']:.0f} |"
        )
    per_km = [run["wall_s"] / km for km, _, run in rows]
    cpu_km = [run["cpu_s"] / km for km, _, run in rows]
    lines += ["", f"Time per km {_range(per_km)}; CPU seconds per km {_range(cpu_km)}."]
    if len(rows) > 1:
        slope, fixed = np.polyfit([km for km, _, _ in rows], [r["wall_s"] for _, _, r in rows], 1)
        lines.append(
            f"The least-squares line through the build times: {fixed:.1f} s + {slope:.2f} s "
            "per km (the fixed part: the process's start, the first segment, the exit)."
        )
        lines += _fixed_part_lines([km for km, _, _ in rows], slope, floors_s)
        mb_slope, mb_fixed = np.polyfit(
            [km for km, _, _ in rows], [r["peak_mb"] for _, _, r in rows], 1
        )
        lines.append(f"Peak memory, least squares: {mb_fixed:.0f} MB + {mb_slope:.2f} MB per km.")
    if any(len(run.get("walls_s", ())) > 1 for _, _, run in rows):
        lines.append(
            "Every build's wall time (s): "
            + "; ".join(
                f"{km:g} km: " + ", ".join(f"{w:.1f}" for w in run["walls_s"])
                for km, _, run in rows
            )
            + "."
        )
    (HERE / "results" / "scale.md").write_text("\n".join(lines) + "\n", encoding="utf-8")
    _plot([km for km, _, _ in rows], per_km, [run["peak_mb"] for _, _, run in rows])


def _fixed_part_lines(km: list[float], slope_s: float, floors_s: dict[str, float]) -> list[str]:
    """The largest fixed part that keeps time per km within 15 % from the shortest to the
    longest length at this marginal cost: F / short + m <= 1.15 (F / long + m), against the
    measured import floors (medians over the rounds)."""
    short, long = min(km), max(km)
    per_fixed_s = 1 / short - 1.15 / long  # F's share of the two sides' difference
    if per_fixed_s <= 0:  # lengths this close: any fixed part stays within 15 %
        return []
    allowed = 0.15 * slope_s / per_fixed_s
    libraries, command = floors_s["libraries"], floors_s["command"]
    return [
        f"At {slope_s:.2f} s per km, time per km stays within 15 % from {short:g} to "
        f"{long:g} km only with a fixed part of at most {allowed:.2f} s. A fresh process that "
        f"only imports the libraries a build needs before its first segment takes "
        f"{libraries:.2f} s (`{_IMPORTS['libraries']}`); one that imports the command's "
        f"modules, {command:.2f} s (`{_IMPORTS['command']}`); medians over the rounds."
    ]


def _range(values: list[float]) -> str:
    spread = (max(values) - min(values)) / min(values) if values and min(values) > 0 else 0.0
    return f"from {min(values):.2f} to {max(values):.2f} s ({spread:.0%} apart)"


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
