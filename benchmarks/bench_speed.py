"""Whole-pipeline speed on 4 km drives, Mid-70 and Horizon (issue 18 item 1).

For each ``--sensors`` entry: simulates a ``gentle`` drive of ``--length-km`` with that
sensor (kept in ``benchmarks/work/speed``), then runs ``lidar2xodr build`` on it
``--repeat`` times in a fresh process (``--jobs``), from process start to map written, and
reports the median wall time against the driving time, with the stage times of
``run_stats.json``. With ``--before SRC`` (the ``src`` folder of another checkout) the same
builds run with that code too, in turns with this commit's, for a before / after. Writes
``benchmarks/results/speed.md``.
Run on an idle machine: ``python benchmarks/bench_speed.py [--sensors mid70 horizon]
[--length-km 4] [--repeat 3] [--jobs 2] [--before ../old/src]``.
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

from commit import build_env, head_commit

HERE = Path(__file__).resolve().parent


def _simulate(sensor: str, length_km: float, out: Path) -> None:
    if (out / "map.osm").exists():
        return
    cmd = [sys.executable, "-m", "lidar2xodr", "-q", "simulate", "--scenario", "gentle"]
    cmd += ["--sensor", sensor, "--length-km", str(length_km), "--out", str(out)]
    subprocess.run(cmd, check=True, capture_output=True)


def _build(sim: Path, jobs: int, src: Path | None) -> dict[str, Any]:
    env = build_env(src)
    args = [sys.executable, "-m", "lidar2xodr", "-q", "build", str(sim / "drive")]
    args += ["--osm", str(sim / "map.osm"), "--out", str(sim / "map.xodr")]
    args += ["--workspace", str(sim / "ws"), "--force", "--jobs", str(jobs)]
    start = time.perf_counter()
    subprocess.run(args, check=True, capture_output=True, env=env)
    wall_s = time.perf_counter() - start
    stats = json.loads((sim / "ws" / "run_stats.json").read_text(encoding="utf-8"))
    return {"wall_s": wall_s, "stats": stats}


def _row(sensor: str, code: str, runs: list[dict[str, Any]]) -> str:
    wall = statistics.median(r["wall_s"] for r in runs)
    stats = runs[0]["stats"]
    driving = stats["driving_time_s"]
    stages = stats.get("stage_time_s", {})
    split = " / ".join(
        f"{stages.get(k, float('nan')):.1f}" for k in ("segment", "extract", "export")
    )
    return f"| {sensor} | {code} | {driving:.0f} | {wall:.1f} | {wall / driving:.3f} | {split} |"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sensors", nargs="+", default=["mid70", "horizon"])
    parser.add_argument("--length-km", type=float, default=4.0)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--before", type=Path, help="src folder of the code to compare with")
    args = parser.parse_args()
    rows, walls = [], []
    for sensor in args.sensors:
        sim = HERE / "work" / "speed" / f"gentle-{sensor}-{args.length_km:g}km"
        _simulate(sensor, args.length_km, sim)
        codes: list[tuple[str, Path | None]] = [("this commit", None)]
        if args.before is not None:
            codes.insert(0, (f"before ({args.before})", args.before))
        # in turns, not one code after the other: this machine's speed drifts by up to
        # 1.5 x within minutes, which would show as a difference between the codes
        runs: dict[str, list[dict[str, Any]]] = {name: [] for name, _ in codes}
        for _ in range(args.repeat):
            for name, src in codes:
                runs[name].append(_build(sim, args.jobs, src))
        for name, _ in codes:
            rows.append(_row(sensor, name, runs[name]))
            print(rows[-1], flush=True)
            each = ", ".join(f"{r['wall_s']:.2f}" for r in runs[name])
            walls.append(f"- {sensor}, {name}: {each}")
    commit = head_commit()
    before = f" --before {args.before}" if args.before is not None else ""
    lines = [
        "# Whole-pipeline speed (`benchmarks/bench_speed.py`, issue 18 item 1)",
        "",
        f"Commit `{commit}`, {platform.node()}, {os.cpu_count()} cores; `gentle` "
        f"{args.length_km:g} km; `python benchmarks/bench_speed.py --length-km "
        f"{args.length_km:g} --repeat {args.repeat} --jobs {args.jobs}{before}`. Wall: "
        "`lidar2xodr build` from process start to its exit (the map written), median of "
        "the repeats, our modules compiled to bytecode as installed; "
        "stages from `run_stats.json` of the first.",
        "",
        "| sensor | code | driving (s) | build (s) | x driving time "
        "| segment / extract / export (s) |",
        "| --- | --- | ---: | ---: | ---: | --- |",
        *rows,
        "",
        "Every build's wall time (s), in the order they ran:",
        "",
        *walls,
    ]
    (HERE / "results" / "speed.md").write_text("\n".join(lines) + "\n", encoding="utf-8")


if __name__ == "__main__":
    main()
