"""The paper's Table I on simulated drives, beside an OSM-only baseline (issue 7 item 5).

Run by hand, not in CI (minutes per scenario)::

    python benchmarks/run_all.py [--scenarios gentle,curvy] [--length-km 3] [--jobs 2]

For every simulator scenario (or those given), into ``benchmarks/work/<scenario>/``
(gitignored):

1. simulate the drive (library call: bag, ``map.osm``, ``ground_truth.xodr``);
2. ``lidar2xodr build BAG --osm map.osm --out map.xodr --workspace ws --json`` (the command
   line, so the benchmark measures what users run); wall time, peak memory of the process
   tree (``wait4``) and its JSON summary (success rate, stage times) when it prints one;
3. the OSM-only baseline (:func:`lidar2xodr.pipeline.baseline.osm_baseline`: a smooth
   line through the OSM nodes shifted to the left-lane middle, through our own export) and,
   when SUMO is installed, netconvert's map of the same ``map.osm``;
4. ``lidar2xodr evaluate MAPS --reference ground_truth.xodr --json`` twice: with the paper's
   protocol (samples every 0.5 m, those within 1 m of the reference count) and with a 5 m
   radius, so that a map whose errors exceed 1 m is not flattered by dropped samples. Each
   also gives the figures over all points (no radius: RMSE, p99, max, metres beyond 0.5 m
   and 1 m, the worst stretch) and the CARLA-style drivability problems of the map (issue
   14 item 5); they are taken from the first.

Writes ``benchmarks/results/latest.md``: the paper's Table I beside ours per scenario and
pooled, the baselines, the all-points figures and drivability, success rate by distance,
real-time factor (processing time / driving time), peak memory, stage times, machine, date
and git commit. A step that fails is reported in the file and the run goes on with the next
scenario.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import os
import platform
import shutil
import subprocess
import sys
import time
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
REPO = HERE.parent
WORK = HERE / "work"
RESULT = HERE / "results" / "latest.md"
WIDE_RADIUS_M = 5.0
log = logging.getLogger("run_all")

# Eisemann & Maucher, IEEE IV 2024, Table I and section IV (METHOD.md "Evaluation").
PAPER = {
    "rmse_m": 0.337,
    "mean_m": 0.243,
    "std_m": 0.201,
    "evaluated_km": 44.8,
    "success_rate": 0.916,
    "real_time_factor": 1.0,
}
# Table I, "agst. self (ours)": one drive as reference, the others compared to it.
PAPER_SELF = {"rmse_m": 0.274, "mean_m": 0.213, "std_m": 0.166, "evaluated_km": 30.6}
#: Drives of the same road on different days (paper IV, reproducibility).
SAME_ROAD = ("gentle", "gentle_second_drive")


# --------------------------------------------------------------------------- records
@dataclass
class Run:
    """Everything measured for one scenario (None / empty where a step failed)."""

    scenario: str
    description: str = ""
    length_km: float = math.nan
    driving_s: float = math.nan
    simulate_s: float = math.nan
    build_s: float = math.nan
    build_peak_mb: float = math.nan
    build_summary: dict[str, Any] = field(default_factory=dict)
    ours: dict[str, Any] | None = None
    ours_wide: dict[str, Any] | None = None
    baseline: dict[str, Any] | None = None
    baseline_wide: dict[str, Any] | None = None
    sumo: dict[str, Any] | None = None
    sumo_wide: dict[str, Any] | None = None
    errors: list[str] = field(default_factory=list)


@dataclass(frozen=True)
class Command:
    """Outcome of one CLI call: exit code, stdout, stderr, wall time, peak RSS (MB)."""

    code: int
    stdout: str
    stderr: str
    wall_s: float
    peak_mb: float


# --------------------------------------------------------------------------- helpers
def cli_prefix() -> list[str]:
    """The ``lidar2xodr`` console script of this interpreter's environment."""
    script = Path(sys.executable).with_name("lidar2xodr")
    if script.is_file():
        return [str(script)]
    found = shutil.which("lidar2xodr")
    if found:
        return [found]
    return [sys.executable, "-c", "from lidar2xodr.cli import main; main()"]


def run_command(args: Sequence[str], *, cwd: Path = REPO) -> Command:
    """Run a command; peak memory from ``wait4`` (the child and the children it reaped)."""
    log.info("$ %s", " ".join(args))
    start = time.perf_counter()
    proc = subprocess.Popen(
        list(args), cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    out, err = _communicate(proc)
    _, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - start
    code = os.waitstatus_to_exitcode(status)
    proc.returncode = code  # reaped here; tell Popen so it does not wait again
    return Command(code, out, err, wall, usage.ru_maxrss / 1024)  # ru_maxrss: KiB on Linux


def _communicate(proc: subprocess.Popen[str]) -> tuple[str, str]:
    """Read both pipes to the end without reaping the child (so wait4 gets its usage)."""
    import threading

    chunks: dict[str, str] = {}

    def drain(name: str, stream: Any) -> None:
        chunks[name] = stream.read()

    threads = [
        threading.Thread(target=drain, args=("out", proc.stdout)),
        threading.Thread(target=drain, args=("err", proc.stderr)),
    ]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    return chunks.get("out", ""), chunks.get("err", "")


def first_line(text: str) -> str:
    lines = [ln for ln in text.strip().splitlines() if ln.strip()]
    errors = [ln for ln in lines if "error" in ln.lower()]
    return (errors or lines or ["(no message)"])[-1][:300]


def find_key(data: Any, *names: str) -> Any:
    """First value of any of ``names`` anywhere in nested dicts / lists (None if absent)."""
    if isinstance(data, Mapping):
        for name in names:
            if name in data and data[name] is not None:
                return data[name]
        for value in data.values():
            found = find_key(value, *names)
            if found is not None:
                return found
    elif isinstance(data, list):
        for value in data:
            found = find_key(value, *names)
            if found is not None:
                return found
    return None


def parse_json(text: str) -> Any:
    """The JSON document in a command's stdout (tolerates log lines before it)."""
    start = min((i for i in (text.find("{"), text.find("[")) if i >= 0), default=-1)
    if start < 0:
        raise ValueError("no JSON in the output")
    return json.loads(text[start:])


# --------------------------------------------------------------------------- steps
def simulate_step(run: Run, sim_dir: Path, length_km: float | None, *, reuse: bool) -> bool:
    from lidar2xodr.simulation.scenarios import get_scenario
    from lidar2xodr.simulation.simulate import simulate

    scenario = get_scenario(run.scenario, length_km=length_km)
    run.description = scenario.description
    run.length_km = scenario.length_m / 1000
    stats_file = sim_dir / "benchmark_drive.json"
    if reuse and stats_file.is_file() and (sim_dir / "ground_truth.xodr").is_file():
        stats = json.loads(stats_file.read_text(encoding="utf-8"))
        run.driving_s, run.simulate_s = stats["duration_s"], stats["simulate_s"]
        return True
    start = time.perf_counter()
    try:
        result = simulate(run.scenario, sim_dir, length_km=length_km)
    except Exception as err:
        run.errors.append(f"simulate: {type(err).__name__}: {err}")
        return False
    run.simulate_s = time.perf_counter() - start
    run.driving_s = result.stats.duration_s
    stats_file.write_text(
        json.dumps({"duration_s": run.driving_s, "simulate_s": run.simulate_s}), encoding="utf-8"
    )
    return True


def build_step(run: Run, sim_dir: Path, out_dir: Path, jobs: int | None) -> Path | None:
    from lidar2xodr.simulation.scenarios import get_scenario

    xodr = out_dir / "map.xodr"
    xodr.unlink(missing_ok=True)
    shutil.rmtree(out_dir / "workspace", ignore_errors=True)  # a fresh build is what we time
    args = [
        *cli_prefix(),
        "build",
        str(sim_dir / "drive"),
        "--osm",
        str(sim_dir / "map.osm"),
        "--out",
        str(xodr),
        "--workspace",
        str(out_dir / "workspace"),
        "--profile",
        get_scenario(run.scenario).road.profile,
    ]
    if jobs is not None:
        args += ["--jobs", str(jobs)]
    done = run_command([*args, "--json"])
    if done.code != 0 and "--json" in done.stderr and "no such option" in done.stderr.lower():
        done = run_command(args)
    (out_dir / "build.stdout").write_text(done.stdout, encoding="utf-8")
    (out_dir / "build.stderr").write_text(done.stderr, encoding="utf-8")
    run.build_s, run.build_peak_mb = done.wall_s, done.peak_mb
    if done.code != 0:
        run.errors.append(f"build: exit {done.code}: {first_line(done.stderr)}")
        return None
    try:
        summary = parse_json(done.stdout)
        run.build_summary = summary if isinstance(summary, dict) else {"value": summary}
    except ValueError:
        run.build_summary = {}
    return xodr if xodr.is_file() else None


def baseline_step(run: Run, sim_dir: Path, out_dir: Path) -> Path | None:
    from lidar2xodr.config import ExportConfig, load_profile
    from lidar2xodr.geo import LocalFrame
    from lidar2xodr.io.opendrive import write_opendrive
    from lidar2xodr.io.osm import read_osm
    from lidar2xodr.pipeline.baseline import osm_baseline
    from lidar2xodr.simulation.scenarios import get_scenario

    try:
        network = read_osm(sim_dir / "map.osm")
        lat, lon = zip(*network.nodes.values(), strict=True)
        profile = load_profile(get_scenario(run.scenario).road.profile)
        doc = osm_baseline(
            network, frame=LocalFrame.around(lat, lon), profile=profile, params=ExportConfig()
        )
        path = out_dir / "osm_baseline.xodr"
        write_opendrive(doc, path)
    except Exception as err:
        run.errors.append(f"OSM baseline: {type(err).__name__}: {err}")
        return None
    return path


def sumo_step(run: Run, sim_dir: Path, out_dir: Path, netconvert: Path | None) -> Path | None:
    from lidar2xodr.evaluation.baseline import netconvert_opendrive

    if netconvert is None:
        return None
    path = out_dir / "netconvert.xodr"
    try:
        netconvert_opendrive(sim_dir / "map.osm", path, netconvert=netconvert)
    except Exception as err:
        run.errors.append(f"netconvert: {err}")
        return None
    return path


def evaluate_step(
    run: Run, maps: Mapping[str, Path | None], reference: Path, radius_m: float
) -> dict[str, dict[str, Any]]:
    """Figures per map name via ``lidar2xodr evaluate --json`` (maps that exist)."""
    present = {name: path for name, path in maps.items() if path is not None}
    if not present:
        return {}
    args = [
        *cli_prefix(),
        "evaluate",
        *(str(p) for p in present.values()),
        "--reference",
        str(reference),
        "--coverage-radius-m",
        str(radius_m),
        "--json",
    ]
    done = run_command(args)
    if done.code != 0:
        run.errors.append(f"evaluate (radius {radius_m} m): {first_line(done.stderr)}")
        return {}
    data = parse_json(done.stdout)
    return {name: data[str(path)] for name, path in present.items() if str(path) in data}


def scenario_run(
    name: str,
    *,
    length_km: float | None,
    jobs: int | None,
    netconvert: Path | None,
    reuse: bool,
) -> Run:
    run = Run(name)
    out_dir = WORK / name
    sim_dir = out_dir / "sim"
    out_dir.mkdir(parents=True, exist_ok=True)
    if not simulate_step(run, sim_dir, length_km, reuse=reuse):
        return run
    maps = {
        "ours": build_step(run, sim_dir, out_dir, jobs),
        "baseline": baseline_step(run, sim_dir, out_dir),
        "sumo": sumo_step(run, sim_dir, out_dir, netconvert),
    }
    truth = sim_dir / "ground_truth.xodr"
    strict = evaluate_step(run, maps, truth, 1.0)
    wide = evaluate_step(run, maps, truth, WIDE_RADIUS_M)
    run.ours, run.ours_wide = strict.get("ours"), wide.get("ours")
    run.baseline, run.baseline_wide = strict.get("baseline"), wide.get("baseline")
    run.sumo, run.sumo_wide = strict.get("sumo"), wide.get("sumo")
    (out_dir / "figures.json").write_text(
        json.dumps({"strict": strict, "wide": wide, "build": run.build_summary}, indent=2),
        encoding="utf-8",
    )
    return run


# --------------------------------------------------------------------------- figures
def success_rate(run: Run) -> float:
    """Converted / driven distance from build's summary (NaN when it gives neither)."""
    direct = find_key(run.build_summary, "success_rate")
    if isinstance(direct, int | float):
        return float(direct) / (100.0 if direct > 1.0 else 1.0)
    driven = find_key(run.build_summary, "driven_length_m", "driven_m")
    converted = find_key(run.build_summary, "converted_length_m", "converted_m")
    if isinstance(driven, int | float) and isinstance(converted, int | float) and driven > 0:
        return float(converted) / float(driven)
    return math.nan


def real_time_factor(run: Run) -> float:
    """Processing time / driving time: build's own figure, else wall time / drive duration."""
    given = find_key(run.build_summary, "real_time_factor", "realtime_factor")
    if isinstance(given, int | float):
        return float(given)
    if run.driving_s > 0 and math.isfinite(run.build_s):
        return run.build_s / run.driving_s
    return math.nan


def peak_memory_mb(run: Run) -> float:
    given = find_key(run.build_summary, "peak_memory_mb", "peak_rss_mb")
    if isinstance(given, int | float):
        return float(given)
    given_b = find_key(run.build_summary, "peak_memory_bytes", "peak_rss_bytes")
    if isinstance(given_b, int | float):
        return float(given_b) / 2**20
    return run.build_peak_mb


def stage_times(run: Run) -> dict[str, float]:
    stages = find_key(run.build_summary, "stage_time_s", "time_per_stage_s", "stage_times_s")
    if isinstance(stages, Mapping):
        return {str(k): float(v) for k, v in stages.items() if isinstance(v, int | float)}
    return {}


def pooled(figures: Iterable[Mapping[str, Any] | None]) -> dict[str, float]:
    """Length-exact pooling of RMSE / mean / sigma over scenarios (by sample counts)."""
    n_total, sq, lin, length = 0, 0.0, 0.0, 0.0
    for f in figures:
        if not f or not f.get("n_samples") or f.get("rmse_m") is None:
            continue
        n = int(f["n_samples"])
        n_total += n
        sq += n * float(f["rmse_m"]) ** 2
        lin += n * float(f["mean_m"])
        length += float(f.get("evaluated_length_m") or 0.0)
    if n_total == 0:
        return {}
    mean = lin / n_total
    rmse = math.sqrt(sq / n_total)
    return {
        "rmse_m": rmse,
        "mean_m": mean,
        "std_m": math.sqrt(max(rmse**2 - mean**2, 0.0)),
        "evaluated_length_m": length,
    }


# --------------------------------------------------------------------------- markdown
def fmt(value: Any, digits: int = 3, scale: float = 1.0, suffix: str = "") -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "—"
    if isinstance(value, int | float):
        return f"{value * scale:.{digits}f}{suffix}"
    return str(value)


def _row(cells: Sequence[str]) -> str:
    return "| " + " | ".join(cells) + " |"


def table_one(runs: Sequence[Run]) -> list[str]:
    head = [
        "map",
        "RMSE m",
        "mean m",
        "σ m",
        "evaluated km",
        "coverage %",
        "success rate %",
        "real-time factor",
        "peak memory MB",
    ]
    lines = [_row(head), _row(["---"] + ["---:"] * (len(head) - 1))]
    p = PAPER
    lines.append(
        _row(
            [
                "paper, Table I (4 real drives)",
                fmt(p["rmse_m"]),
                fmt(p["mean_m"]),
                fmt(p["std_m"]),
                fmt(p["evaluated_km"], 1),
                "—",
                fmt(p["success_rate"], 1, 100),
                "≈ 1",
                "—",
            ]
        )
    )
    for run in runs:
        f = run.ours or {}
        lines.append(
            _row(
                [
                    f"ours: {run.scenario}",
                    fmt(f.get("rmse_m")),
                    fmt(f.get("mean_m")),
                    fmt(f.get("std_m")),
                    fmt(f.get("evaluated_length_m"), 2, 1e-3),
                    fmt(f.get("coverage"), 1, 100),
                    fmt(success_rate(run), 1, 100),
                    fmt(real_time_factor(run), 2),
                    fmt(peak_memory_mb(run), 0),
                ]
            )
        )
    pool = pooled(r.ours for r in runs)
    if len(runs) > 1 and pool:
        lines.append(
            _row(
                [
                    "**ours: all scenarios**",
                    fmt(pool["rmse_m"]),
                    fmt(pool["mean_m"]),
                    fmt(pool["std_m"]),
                    fmt(pool["evaluated_length_m"], 2, 1e-3),
                    "",
                    "",
                    "",
                    "",
                ]
            )
        )
    return lines


def table_baselines(runs: Sequence[Run]) -> list[str]:
    head = [
        "scenario",
        "map",
        "RMSE m",
        "mean m",
        "σ m",
        "coverage %",
        f"RMSE m (≤ {WIDE_RADIUS_M:g} m)",
        f"mean m (≤ {WIDE_RADIUS_M:g} m)",
        f"coverage % (≤ {WIDE_RADIUS_M:g} m)",
        "lane-border RMSE m",
        "lane count %",
    ]
    lines = [_row(head), _row(["---", "---"] + ["---:"] * (len(head) - 2))]
    for run in runs:
        for label, strict, wide in (
            ("ours (LiDAR)", run.ours, run.ours_wide),
            ("OSM-only baseline", run.baseline, run.baseline_wide),
            ("SUMO netconvert", run.sumo, run.sumo_wide),
        ):
            if strict is None and wide is None:
                continue
            s, w = strict or {}, wide or {}
            lines.append(
                _row(
                    [
                        run.scenario,
                        label,
                        fmt(s.get("rmse_m")),
                        fmt(s.get("mean_m")),
                        fmt(s.get("std_m")),
                        fmt(s.get("coverage"), 1, 100),
                        fmt(w.get("rmse_m")),
                        fmt(w.get("mean_m")),
                        fmt(w.get("coverage"), 1, 100),
                        fmt(w.get("lane_border_rmse_m")),
                        fmt(w.get("lane_count_agreement"), 1, 100),
                    ]
                )
            )
    return lines


def pooled_all_points(figures: Iterable[Mapping[str, Any] | None]) -> dict[str, float]:
    """All-points figures over scenarios: RMSE by sample counts, lengths added, max of max."""
    n_total, sq, found = 0, 0.0, []
    for f in figures:
        if not f or not f.get("n_samples_all") or f.get("rmse_all_m") is None:
            continue
        found.append(f)
        n_total += int(f["n_samples_all"])
        sq += int(f["n_samples_all"]) * float(f["rmse_all_m"]) ** 2
    if n_total == 0:
        return {}
    return {
        "rmse_all_m": math.sqrt(sq / n_total),
        "max_m": max(float(f.get("max_m") or 0.0) for f in found),
        "length_over_0_5_m": sum(float(f.get("length_over_0_5_m") or 0.0) for f in found),
        "length_over_1_m": sum(float(f.get("length_over_1_m") or 0.0) for f in found),
        "drivability_problems": sum(int(f.get("drivability_problems") or 0) for f in found),
    }


def worst_stretch(figures: Mapping[str, Any]) -> str:
    """Road and s range of the longest stretch more than 0.5 m off ("none", "—" if absent)."""
    if "worst_stretch_road" not in figures:
        return "—"
    road, span = figures["worst_stretch_road"], figures.get("worst_stretch_s_m") or []
    if road is None or len(span) != 2:
        return "none"
    return f"road {road} s {span[0]:.0f}–{span[1]:.0f}"


def table_all_points(runs: Sequence[Run]) -> list[str]:
    """Issue 14 item 5: every sample of every road, no radius, and the drivability check."""
    head = [
        "scenario",
        "map",
        "RMSE all m",
        "p99 m",
        "max m",
        "> 0.5 m (m)",
        "> 1 m (m)",
        "lane-border RMSE all m",
        "worst stretch > 0.5 m",
        "drivability problems",
    ]
    lines = [_row(head), _row(["---", "---"] + ["---:"] * (len(head) - 4) + ["---", "---:"])]
    for run in runs:
        for label, figures in (
            ("ours (LiDAR)", run.ours),
            ("OSM-only baseline", run.baseline),
            ("SUMO netconvert", run.sumo),
        ):
            if figures is None:
                continue
            lines.append(
                _row(
                    [
                        run.scenario,
                        label,
                        fmt(figures.get("rmse_all_m")),
                        fmt(figures.get("p99_m")),
                        fmt(figures.get("max_m")),
                        fmt(figures.get("length_over_0_5_m"), 1),
                        fmt(figures.get("length_over_1_m"), 1),
                        fmt(figures.get("lane_border_rmse_all_m")),
                        worst_stretch(figures),
                        fmt(figures.get("drivability_problems"), 0),
                    ]
                )
            )
    pool = pooled_all_points(r.ours for r in runs)
    if len(runs) > 1 and pool:
        lines.append(
            _row(
                [
                    "**all scenarios**",
                    "ours (LiDAR)",
                    fmt(pool["rmse_all_m"]),
                    "",
                    fmt(pool["max_m"]),
                    fmt(pool["length_over_0_5_m"], 1),
                    fmt(pool["length_over_1_m"], 1),
                    "",
                    "",
                    fmt(pool["drivability_problems"], 0),
                ]
            )
        )
    return lines


def drivability_list(runs: Sequence[Run], *, per_scenario: int = 10) -> list[str]:
    """Where a simulated car following our lanes would jump (the first few per scenario)."""
    out = []
    for run in runs:
        issues = (run.ours or {}).get("drivability_issues") or []
        out += [f"- {run.scenario}: {text}" for text in issues[:per_scenario]]
        if len(issues) > per_scenario:
            out.append(f"- {run.scenario}: … and {len(issues) - per_scenario} more")
    return out or ["(none in our maps)"]


def table_runs(runs: Sequence[Run]) -> list[str]:
    head = [
        "scenario",
        "road km",
        "driving s",
        "simulate s",
        "build s",
        "real-time factor",
        "peak memory MB",
        "time per stage s",
    ]
    lines = [_row(head), _row(["---"] + ["---:"] * (len(head) - 2) + ["---"])]
    for run in runs:
        stages = ", ".join(f"{k} {v:.1f}" for k, v in stage_times(run).items()) or "—"
        lines.append(
            _row(
                [
                    run.scenario,
                    fmt(run.length_km, 2),
                    fmt(run.driving_s, 1),
                    fmt(run.simulate_s, 1),
                    fmt(run.build_s, 1),
                    fmt(real_time_factor(run), 2),
                    fmt(peak_memory_mb(run), 0),
                    stages,
                ]
            )
        )
    return lines


def machine_info() -> list[str]:
    from lidar2xodr import __version__

    cpu = platform.processor() or platform.machine()
    cpuinfo = Path("/proc/cpuinfo")
    if cpuinfo.is_file():
        names = [
            ln.split(":", 1)[1].strip()
            for ln in cpuinfo.read_text(encoding="utf-8").splitlines()
            if ln.startswith("model name")
        ]
        cpu = names[0] if names else cpu
    mem = ""
    meminfo = Path("/proc/meminfo")
    if meminfo.is_file():
        first = meminfo.read_text(encoding="utf-8").splitlines()[0].split()
        mem = f", {int(first[1]) / 2**20:.1f} GB RAM"
    return [
        f"- machine: {cpu}, {os.cpu_count()} logical CPUs{mem}, {platform.system()} "
        f"{platform.release()}",
        f"- Python {platform.python_version()}, lidar2xodr {__version__}",
    ]


def git_commit() -> str:
    """HEAD and whether the tree has changes (read-only git commands)."""
    try:
        head = subprocess.run(
            ["git", "rev-parse", "--short=12", "HEAD"],
            cwd=REPO,
            capture_output=True,
            text=True,
            check=True,
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no"],
            cwd=REPO,
            capture_output=True,
            text=True,
            check=True,
        ).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
    return head + (" (with uncommitted changes)" if dirty else "")


def scenario_line(runs: Sequence[Run]) -> str:
    """Which scenarios ran, at which length, out of how many the simulator has."""
    from lidar2xodr.simulation.scenarios import scenario_names

    done = ", ".join(f"{r.scenario} ({fmt(r.length_km, 1)} km)" for r in runs)
    total = len(scenario_names())
    return done + ("" if len(runs) == total else f" — {len(runs)} of {total} scenarios")


def render(runs: Sequence[Run], *, argv: Sequence[str], netconvert_version: str) -> str:
    now = datetime.now(UTC).strftime("%Y-%m-%d %H:%M UTC")
    out = [
        "# Benchmark: the paper's Table I on simulated drives",
        "",
        f"`python benchmarks/run_all.py {' '.join(argv)}`".replace(" `", "`"),
        "",
        f"- date: {now}",
        f"- git commit: {git_commit()}",
        *machine_info(),
        f"- SUMO netconvert: {netconvert_version}",
        f"- scenarios: {scenario_line(runs)}",
        "",
        "## Table I: accuracy against the reference map",
        "",
        "Paper protocol (IV): samples every 0.5 m along our reference lines, nearest-neighbour "
        "distance to the reference's; samples within 1 m of the reference count toward RMSE, "
        "mean and σ. The paper's reference is a surveyed HD map of real drives; ours is the "
        "simulator's exact ground truth. Coverage: share of the reference's length within 1 m "
        "of our map. Success rate: converted / driven distance. Real-time factor: build time / "
        "driving time (paper: ≈ 1).",
        "",
        *table_one(runs),
        "",
        "## Baselines: maps from OSM alone",
        "",
        "OSM-only baseline: a least-squares cubic spline through the OSM nodes, shifted from "
        "the carriageway centre (where OSM draws a oneway carriageway) to the middle of the "
        "left lane with the OSM lane count and the profile's lane widths, exported by our own "
        "writer (`lidar2xodr.evaluation.baseline`). SUMO netconvert: `netconvert --osm-files "
        "map.osm --opendrive-output x.xodr` with its defaults (reference line on the "
        "carriageway's left edge, SUMO lane widths, UTM). The 1 m radius hides errors above "
        f"1 m, so every map is also evaluated with a {WIDE_RADIUS_M:g} m radius.",
        "",
        *table_baselines(runs),
        "",
        "## All points: what the 1 m protocol hides",
        "",
        "Every sample (0.5 m) of every road of the map, junction roads included, and its "
        "distance to the nearest reference line of any reference road, with no radius: a "
        "stretch placed a lane off, a road the reference lacks, a misplaced ramp all count. "
        "p99: 99th percentile; > 0.5 m / > 1 m: metres of the map's reference lines farther "
        "than that; worst stretch: the longest run farther than 0.5 m (road id, s range). "
        "Lane borders paired from the left at every sample. Drivability (CARLA-style, "
        "`lidar2xodr.evaluation.drivability`): every driving lane sampled along its centre "
        "every 2 m and followed through lane, road and junction links; a problem is two "
        "consecutive samples more than 3 m apart (or a link that does not resolve).",
        "",
        *table_all_points(runs),
        "",
        "Drivability problems of our maps:",
        "",
        *drivability_list(runs),
        "",
        "## Reproducibility: our maps of two drives of the same road",
        "",
        *reproducibility(runs),
        "",
        "## Runs",
        "",
        *table_runs(runs),
    ]
    problems = [(r.scenario, e) for r in runs for e in r.errors]
    if problems:
        out += ["", "## Problems", ""]
        out += [f"- {name}: {text}" for name, text in problems]
    return "\n".join(out) + "\n"


def reproducibility(runs: Sequence[Run]) -> list[str]:
    """Paper IV: the map of one drive as reference, the other drive's map against it."""
    names = {r.scenario for r in runs}
    maps = [WORK / name / "map.xodr" for name in SAME_ROAD]
    if not set(SAME_ROAD) <= names or not all(m.is_file() for m in maps):
        return [f"(needs the scenarios {' and '.join(SAME_ROAD)})"]
    done = run_command(
        [*cli_prefix(), "evaluate", *(str(m) for m in maps), "--reference-index", "0", "--json"]
    )
    if done.code != 0:
        return [f"evaluate failed: {first_line(done.stderr)}"]
    figures = parse_json(done.stdout).get(str(maps[1]), {})
    return [
        "| comparison | RMSE m | mean m | σ m | evaluated km |",
        "| --- | ---: | ---: | ---: | ---: |",
        _row(
            [
                "paper, agst. self (3 drives vs 1)",
                *(fmt(PAPER_SELF[k]) for k in ("rmse_m", "mean_m", "std_m")),
                fmt(PAPER_SELF["evaluated_km"], 1),
            ]
        ),
        _row(
            [
                f"ours: {SAME_ROAD[1]} vs {SAME_ROAD[0]} (another day, another lane)",
                *(fmt(figures.get(k)) for k in ("rmse_m", "mean_m", "std_m")),
                fmt(figures.get("evaluated_length_m"), 2, 1e-3),
            ]
        ),
    ]


# --------------------------------------------------------------------------- main
def netconvert_version(netconvert: Path | None) -> str:
    if netconvert is None:
        return "not installed (baseline from OSM nodes only)"
    done = subprocess.run(
        [str(netconvert), "--version"], capture_output=True, text=True, check=False
    )
    return (done.stdout.strip().splitlines() or ["unknown version"])[0]


def parse_args(argv: Sequence[str]) -> argparse.Namespace:
    from lidar2xodr.simulation.scenarios import scenario_names

    parser = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    parser.add_argument(
        "--scenarios",
        default=",".join(scenario_names()),
        help="comma-separated scenario names (default: all)",
    )
    parser.add_argument("--length-km", type=float, help="road length (default: the scenario's)")
    parser.add_argument("--jobs", type=int, help="passed to lidar2xodr build --jobs")
    parser.add_argument("--out", type=Path, default=RESULT, help="results file (markdown)")
    parser.add_argument(
        "--reuse", action="store_true", help="keep simulated drives already in benchmarks/work"
    )
    parser.add_argument("--no-netconvert", action="store_true", help="skip SUMO netconvert")
    args = parser.parse_args(list(argv))
    known = set(scenario_names())
    args.scenario_list = [s.strip() for s in args.scenarios.split(",") if s.strip()]
    unknown = [s for s in args.scenario_list if s not in known]
    if unknown:
        parser.error(f"unknown scenarios {unknown}; known: {', '.join(sorted(known))}")
    return args


def main(argv: Sequence[str] | None = None) -> int:
    from lidar2xodr.evaluation.baseline import find_netconvert

    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(message)s")
    argv = list(sys.argv[1:] if argv is None else argv)
    args = parse_args(argv)
    netconvert = None if args.no_netconvert else find_netconvert()
    runs = []
    for name in args.scenario_list:
        log.info("scenario %s", name)
        runs.append(
            scenario_run(
                name,
                length_km=args.length_km,
                jobs=args.jobs,
                netconvert=netconvert,
                reuse=args.reuse,
            )
        )
        text = render(runs, argv=argv, netconvert_version=netconvert_version(netconvert))
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(text, encoding="utf-8")  # after every scenario: partial results
    log.info("wrote %s", args.out)
    return 1 if any(r.errors for r in runs) else 0


if __name__ == "__main__":
    raise SystemExit(main())
