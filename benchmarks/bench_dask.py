"""What the executors gain on the per-segment stage (issue 18 item 5).

Simulates one drive (``--scenario``, ``--length-km``), segments it once, then runs the
extraction of every segment (paper III-C to III-G, the stage the executors parallelise) with
each executor in turn: in-process, a process pool of 2, a local Dask cluster of 1 and of 2
workers (one thread each). Wall time of the stage (best of ``--repeat``), speed-up against
in-process, and the SHA-256 of every segment result written, which must be the same for all.
Writes ``benchmarks/results/dask.md``. Run on an idle machine:
``python benchmarks/bench_dask.py [--scenario gentle] [--length-km 2] [--repeat 2]
[--sim DIR]``; drives are kept in ``benchmarks/work/dask/SCENARIO-Lkm``; ``--sim`` takes
one simulated already (``benchmarks/work/scale/gentle-50km``: the stage long against the
executors' start-up). The report gives the length of the drive used.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import platform
import time
from pathlib import Path
from typing import Any

from commit import head_commit
from lidar2xodr.config import load_config
from lidar2xodr.pipeline import segment_drive
from lidar2xodr.pipeline.executor import run_segments
from lidar2xodr.pipeline.tasks import extract_task
from lidar2xodr.segmentation.workspace import Workspace
from lidar2xodr.simulation.simulate import simulate

HERE = Path(__file__).resolve().parent
EXECUTORS: dict[str, dict[str, int]] = {
    "in-process": {"jobs": 1},
    "process pool, 2": {"jobs": 2},
    "Dask, 1 worker": {"dask_workers": 1},
    "Dask, 2 workers": {"dask_workers": 2},
}


def _results_sha256(workspace: Workspace) -> str:
    """One hash over every result file of the workspace, in name order, without the step
    times each result records (``time_*_s``: the only values that may differ)."""
    digest = hashlib.sha256()
    for path in sorted((workspace.path / "results").iterdir()):
        digest.update(path.name.encode())
        if path.suffix == ".json":
            digest.update(
                json.dumps(_timeless(json.loads(path.read_text())), sort_keys=True).encode()
            )
        else:
            digest.update(path.read_bytes())
    return digest.hexdigest()


def _timeless(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _timeless(v) for k, v in value.items() if not k.startswith("time_")}
    if isinstance(value, list):
        return [_timeless(v) for v in value]
    return value


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="gentle")
    parser.add_argument("--length-km", type=float, default=2.0)
    parser.add_argument("--repeat", type=int, default=2)
    parser.add_argument(
        "--sim",
        type=Path,
        help="A simulated drive to use (e.g. bench_scale's) instead of one made.",
    )
    args = parser.parse_args()
    work = HERE / "work" / "dask"
    sim = args.sim or work / f"{args.scenario}-{args.length_km:g}km"
    if not (sim / "map.osm").exists():
        if args.sim is not None:
            raise SystemExit(f"{sim}: no simulated drive there")
        simulate(args.scenario, sim, length_km=args.length_km)
    workspace = segment_drive(
        [sim / "drive"], sim / "map.osm", work / "ws", config=load_config(), force=True
    )
    segments = len(workspace.segment_ids())
    rows = []
    for name, options in EXECUTORS.items():
        times = []
        for _ in range(args.repeat):
            start = time.perf_counter()
            run_segments(workspace, extract_task, force=True, **options)  # type: ignore[arg-type]
            times.append(time.perf_counter() - start)
        rows.append((name, min(times), _results_sha256(workspace)))
        print(rows[-1], flush=True)
    _report(args, segments, rows)


def _report(args: argparse.Namespace, segments: int, rows: list[tuple[str, float, str]]) -> None:
    commit = head_commit()
    base = rows[0][1]
    drive = f"`{args.scenario}` {args.length_km:g} km"
    command = f"--scenario {args.scenario} --length-km {args.length_km:g}"
    if args.sim is not None:
        drive, command = f"`{args.sim.name}`", f"--sim {args.sim}"
    lines = [
        "# Executors on the per-segment stage (`benchmarks/bench_dask.py`)",
        "",
        f"Commit `{commit}`, {platform.node()}, {os.cpu_count()} cores; {drive}, "
        f"{segments} segments; extraction of every segment, best of {args.repeat}; "
        f"`python benchmarks/bench_dask.py {command} --repeat {args.repeat}`.",
        "",
        "| executor | stage time (s) | speed-up | results SHA-256 |",
        "| --- | ---: | ---: | --- |",
    ]
    lines += [f"| {n} | {t:.1f} | {base / t:.2f} | `{h[:16]}` |" for n, t, h in rows]
    same = len({h for _, _, h in rows}) == 1
    dask = {n: t for n, t, _ in rows if n.startswith("Dask")}
    lines += ["", f"Same results from every executor: {'yes' if same else 'NO'}."]
    if len(dask) == 2:
        lines += [
            f"Dask 2 workers against 1: {dask['Dask, 1 worker'] / dask['Dask, 2 workers']:.2f}x."
        ]
    (HERE / "results" / "dask.md").write_text("\n".join(lines) + "\n", encoding="utf-8")


if __name__ == "__main__":
    main()
