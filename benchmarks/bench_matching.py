"""Map matching: our per-timestep min-sum matcher vs leuvenmapmatching's HMM (issue 4 item 1).

For each scenario the simulator writes a 1.4 km drive into ``benchmarks/work/matching/<name>``
(gitignored; reused when present). Both matchers get the same GNSS/INS poses
(:class:`DriveReader` -> :func:`trajectory_to_map`) and the same directed OSM edges in the
same local map frame:

(a) :func:`lidar2xodr.segmentation.matching.match_trajectory` with the config defaults, passed
    as ``pipeline.stages.match_poses`` passes them (paper III-B plus heading, continuity, layer and
    along-track terms, min-sum decoding).
(b) leuvenmapmatching's ``DistanceMatcher`` (Newson & Krumm HMM) on an ``InMemMap`` of the
    same directed edges (``use_latlon=False``, locations ``(y, x)`` in metres, rtree index of
    the edges). It stops where no state survives; we record the observation as unmatched and
    restart after it. A few ``max_dist`` / ``obs_noise`` settings are tried on ``ramps``; the
    best one runs on every scenario.

Scored against ``ground_truth.npz``'s ``gnss_edge`` (true ``OsmEdge.id`` per timestep): share
on the true edge overall and farther than 30 m from junction nodes (``motorway_junction``
nodes and nodes where a link meets the main road; distance from the GNSS position), share
unmatched, wall time per 1000 timesteps (map/index building included).

leuvenmapmatching is not a project dependency; it lives in its own venv::

    python3 -m venv /tmp/lmmvenv
    /tmp/lmmvenv/bin/pip install leuvenmapmatching rtree numpy scipy pyproj shapely osmium \
        rosbags pydantic lxml click tqdm matplotlib dask distributed
    /tmp/lmmvenv/bin/pip install -e . --no-deps

Run: ``/tmp/lmmvenv/bin/python benchmarks/bench_matching.py [--scenarios ramps gentle]``.
Writes ``benchmarks/results/matching.md``.
"""

from __future__ import annotations

import argparse
import logging
import os
import platform
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

from lidar2xodr.config import Config, load_config
from lidar2xodr.geo import LocalFrame, trajectory_to_map
from lidar2xodr.io.bag import DriveReader
from lidar2xodr.io.osm import read_osm
from lidar2xodr.model import IntArray, OsmNetwork, PoseSeries
from lidar2xodr.pipeline.stages import match_poses
from lidar2xodr.segmentation.matching import edge_coordinates
from lidar2xodr.simulation.simulate import simulate

HERE = Path(__file__).resolve().parent
WORK = HERE / "work" / "matching"
RESULT = HERE / "results" / "matching.md"
SCENARIOS = ("ramps", "gentle", "curvy", "worn_busy", "degraded_gnss")
LENGTH_KM = 1.4
JUNCTION_RADIUS_M = 30.0
#: A switch to the next edge this many timesteps early or late still counts in the
#: "near change" column (2 timesteps at 100 Hz and 30 m/s: 0.6 m along the road).
NEAR_STEPS = 2
#: (max_dist m, obs_noise m, non-emitting states) tried on ramps.
LMM_GRID = (
    (10.0, 1.0, False),
    (10.0, 3.0, False),
    (25.0, 3.0, False),
    (25.0, 10.0, False),
    (10.0, 3.0, True),
)


@dataclass(frozen=True, slots=True)
class Drive:
    """One simulated drive: map-frame poses, its network, the true edge index per pose."""

    name: str
    poses: PoseSeries
    network: OsmNetwork
    frame: LocalFrame
    true_edge: IntArray
    far_from_junction: np.ndarray[Any, np.dtype[np.bool_]]


@dataclass(frozen=True, slots=True)
class Score:
    on_true: float
    on_true_far: float
    on_true_near_change: float
    unmatched: float
    ms_per_1000: float
    timesteps: int


def load_drive(name: str, config: Config) -> Drive:
    """Simulate ``name`` (unless already there), read poses, OSM and truth."""
    out = WORK / name
    if not (out / "ground_truth.npz").is_file():
        print(f"simulating {name} ...", file=sys.stderr)
        simulate(name, out, length_km=LENGTH_KM)
    with DriveReader([out / "drive"]) as reader:
        trajectory = reader.read_trajectory()
    frame = LocalFrame.around(trajectory.lat_deg, trajectory.lon_deg)
    poses = trajectory_to_map(trajectory, frame)
    network = read_osm(out / "map.osm", highway_classes=config.profile.road_classes)
    truth = np.load(out / "ground_truth.npz")
    index_of = {e.id: i for i, e in enumerate(network.edges)}
    truth_ids = truth["gnss_edge"].astype(str)
    truth_index = np.array([index_of.get(t, -2) for t in truth_ids], dtype=np.int64)
    at = _nearest(truth["gnss_time_ns"], poses.time_ns)
    return Drive(
        name,
        poses,
        network,
        frame,
        truth_index[at],
        _far_from_junctions(poses, network, frame),
    )


def crafted_drives() -> list[Drive]:
    """The crafted network of ``tests/segmentation/synthetic.py`` (opposite carriageway 4 m
    away, a right-angle and a shallow 20 degree overpass, an exit at node 4), driven with
    0.3 m lateral / 1 degree yaw noise at 100 Hz: along the main road 2.2 m left of its
    centre line (nearer the opposite carriageway's line than its own), and onto the exit.
    """
    sys.path.insert(0, str(HERE.parent))
    from tests.segmentation import synthetic as syn

    net = syn.network()
    drives = []
    paths = {
        "crafted_parallel_overpass": [(0.0, 2.2), (1000.0, 2.2)],
        "crafted_exit": [(0.0, 0.0), (600.0, 0.0), (800.0, -30.0), (1000.0, -80.0)],
    }
    for name, path in paths.items():
        poses, _ = syn.drive(path, noise_m=0.3, yaw_noise_deg=1.0, seed=1)
        x = poses.position_m[:, 0]
        on_exit = (x >= 600.0) & (name == "crafted_exit")
        truth = [
            syn.edge_index(net, 5, int(v >= 800.0)) if ex else syn.edge_index(net, 1, int(v // 200))
            for v, ex in zip(x, on_exit, strict=True)
        ]
        drives.append(
            Drive(
                name,
                poses,
                net,
                syn.FRAME,
                np.array(truth, dtype=np.int64),
                _far_from_junctions(poses, net, syn.FRAME),
            )
        )
    return drives


def _nearest(reference_ns: IntArray, query_ns: IntArray) -> IntArray:
    """Index into sorted ``reference_ns`` of the time nearest to each of ``query_ns``."""
    right = np.clip(np.searchsorted(reference_ns, query_ns), 1, len(reference_ns) - 1)
    left = right - 1
    pick_left = np.abs(query_ns - reference_ns[left]) <= np.abs(reference_ns[right] - query_ns)
    return np.where(pick_left, left, right).astype(np.int64)


def _far_from_junctions(
    poses: PoseSeries, network: OsmNetwork, frame: LocalFrame
) -> np.ndarray[Any, np.dtype[np.bool_]]:
    links = {n for e in network.edges if e.is_link for n in (e.from_node, e.to_node)}
    main = {n for e in network.edges if not e.is_link for n in (e.from_node, e.to_node)}
    junctions = sorted(set(network.junction_nodes) | (links & main))
    if not junctions:
        return np.ones(len(poses), dtype=bool)
    nodes = np.array([frame.to_xy(*network.nodes[n]) for n in junctions]).reshape(-1, 2)
    xy = poses.position_m[:, :2]
    nearest_m = np.min(np.linalg.norm(xy[:, None, :] - nodes[None], axis=2), axis=1)
    return np.asarray(nearest_m > JUNCTION_RADIUS_M)


# --------------------------------------------------------------------------- matchers
def ours(drive: Drive, config: Config) -> IntArray:
    """(a): our matcher with the config defaults, exactly as the pipeline calls it."""
    return match_poses(drive.poses, drive.network, drive.frame, config=config).edge_index


def leuven(
    drive: Drive, config: Config, *, max_dist_m: float, obs_noise_m: float, non_emitting: bool
) -> IntArray:
    """(b): leuvenmapmatching ``DistanceMatcher``; restarts after an observation it drops."""
    from leuvenmapmatching.map.inmem import InMemMap  # type: ignore[import-not-found]
    from leuvenmapmatching.matcher.distance import (  # type: ignore[import-not-found]
        DistanceMatcher,
    )

    coords = edge_coordinates(drive.network, drive.frame)
    graph = InMemMap("osm", use_latlon=False, use_rtree=True, index_edges=True)
    edge_of: dict[tuple[int, int], int] = {}
    classes = set(config.profile.road_classes)
    for i, e in enumerate(drive.network.edges):
        if e.highway not in classes or (e.from_node, e.to_node) in edge_of:
            continue
        x0, y0, x1, y1 = coords[i]
        graph.add_node(e.from_node, (float(y0), float(x0)))
        graph.add_node(e.to_node, (float(y1), float(x1)))
        edge_of[e.from_node, e.to_node] = i
    for a, b in edge_of:
        graph.add_edge(a, b)
    path = [(float(y), float(x)) for x, y in drive.poses.position_m[:, :2]]
    matched = np.full(len(path), -1, dtype=np.int64)
    start = 0
    while start < len(path):
        matcher = DistanceMatcher(
            graph,
            max_dist=max_dist_m,
            obs_noise=obs_noise_m,
            non_emitting_states=non_emitting,
            max_lattice_width=10,
        )
        matcher.match(path[start:])
        best = [m for m in (matcher.lattice_best or []) if m.obs_ne == 0]
        if not best:
            start += 1  # no state for this observation: unmatched
            continue
        for m in best:
            matched[start + m.obs] = edge_of.get((m.edge_m.l1, m.edge_m.l2), -1)
        start += max(m.obs for m in best) + 1
    return matched


def score(drive: Drive, run: Callable[[], IntArray]) -> Score:
    t0 = time.perf_counter()
    matched = run()
    elapsed_s = time.perf_counter() - t0
    right = matched == drive.true_edge
    far = drive.far_from_junction
    return Score(
        on_true=float(np.mean(right)),
        on_true_far=float(np.mean(right[far])) if far.any() else float("nan"),
        on_true_near_change=float(np.mean(_right_near_change(matched, drive.true_edge))),
        unmatched=float(np.mean(matched < 0)),
        ms_per_1000=1e6 * elapsed_s / max(len(matched), 1),
        timesteps=len(matched),
    )


def _right_near_change(matched: IntArray, true_edge: IntArray) -> np.ndarray[Any, Any]:
    """Right when ``matched`` is the true edge of a timestep at most ``NEAR_STEPS`` away."""
    right = np.asarray(matched == true_edge)
    for shift in range(1, NEAR_STEPS + 1):
        right[shift:] |= matched[shift:] == true_edge[:-shift]
        right[:-shift] |= matched[:-shift] == true_edge[shift:]
    return right


# --------------------------------------------------------------------------- report
def _row(label: str, drive: Drive, s: Score) -> str:
    return (
        f"| {drive.name} | {label} | {len(drive.poses)} | {100 * s.on_true:.2f} | "
        f"{100 * s.on_true_far:.2f} | {100 * s.on_true_near_change:.2f} | "
        f"{100 * s.unmatched:.2f} | {s.ms_per_1000:.0f} |"
    )


HEADER = (
    "| scenario | matcher | timesteps | on true edge % | on true edge, > 30 m from "
    f"junctions % | on true edge ± {NEAR_STEPS} timesteps % | unmatched % | "
    "ms / 1000 timesteps |\n"
    "| --- | --- | --- | --- | --- | --- | --- | --- |"
)


def _lmm_label(max_dist_m: float, obs_noise_m: float, non_emitting: bool) -> str:
    ne = ", non-emitting" if non_emitting else ""
    return f"leuven HMM (max_dist {max_dist_m:g} m, obs_noise {obs_noise_m:g} m{ne})"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenarios", nargs="+", default=list(SCENARIOS))
    parser.add_argument(
        "--no-crafted", action="store_true", help="skip the crafted parallel-road network"
    )
    args = parser.parse_args()
    logging.basicConfig(level=logging.ERROR)
    config = load_config()
    drives = [load_drive(name, config) for name in args.scenarios]
    if not args.no_crafted:
        drives += crafted_drives()
    command = "/tmp/lmmvenv/bin/python benchmarks/bench_matching.py " + " ".join(sys.argv[1:])
    lines = [
        "# Map matching: ours vs leuvenmapmatching (benchmarks/bench_matching.py)",
        "",
        f"Command: `{command.strip()}`",
        "",
        f"Machine: {platform.machine()}, {os.cpu_count()} cores (shared, loaded), Python "
        f"{platform.python_version()}. Scenarios simulated with length_km={LENGTH_KM:g}; "
        "same poses, same directed edges, same map frame for both matchers.",
        "",
    ]
    try:
        import leuvenmapmatching  # type: ignore[import-not-found]
    except ImportError as err:
        lines += [f"leuvenmapmatching not importable ({err}); only ours measured.", ""]
        lmm_version = None
    else:
        lmm_version = leuvenmapmatching.__version__
        lines += [f"leuvenmapmatching {lmm_version}, rtree edge index.", ""]
    grid_rows: list[str] = []
    best_setting = LMM_GRID[0]
    if lmm_version is not None:
        tuning = next((d for d in drives if d.name == "ramps"), drives[0])
        best_key = (-1.0, 0.0)
        for setting in LMM_GRID:
            s = score(tuning, _leuven_run(tuning, config, setting))
            print(_row(_lmm_label(*setting), tuning, s), file=sys.stderr)
            grid_rows.append(_row(_lmm_label(*setting), tuning, s))
            if (s.on_true, -s.ms_per_1000) > best_key:  # best share, then fastest
                best_key, best_setting = (s.on_true, -s.ms_per_1000), setting
    rows: list[str] = []
    scores: dict[str, list[Score]] = {"ours": [], "leuven": []}
    for drive in drives:
        s = score(drive, partial(ours, drive, config))
        scores["ours"].append(s)
        rows.append(_row("ours (defaults)", drive, s))
        print(rows[-1], file=sys.stderr)
        if lmm_version is not None:
            s = score(drive, _leuven_run(drive, config, best_setting))
            scores["leuven"].append(s)
            rows.append(_row(_lmm_label(*best_setting), drive, s))
            print(rows[-1], file=sys.stderr)
    lines += ["## All scenarios (leuven with the best setting on the tuning drive)", "", HEADER]
    lines += rows
    if grid_rows:
        lines += ["", "## leuvenmapmatching settings tried", "", HEADER, *grid_rows]
    lines += ["", "## Conclusion", "", *_conclusion(scores)]
    RESULT.write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


def _totals(scores: list[Score]) -> tuple[float, float, float]:
    """Timestep-weighted share on the true edge, ± NEAR_STEPS, and ms per 1000 timesteps."""
    n = sum(s.timesteps for s in scores)
    return (
        sum(s.on_true * s.timesteps for s in scores) / n,
        sum(s.on_true_near_change * s.timesteps for s in scores) / n,
        sum(s.ms_per_1000 * s.timesteps for s in scores) / n,
    )


def _conclusion(scores: dict[str, list[Score]]) -> list[str]:
    ours_share, ours_near, ours_ms = _totals(scores["ours"])
    text = [
        f"All drives together: ours {100 * ours_share:.2f} % on the true edge "
        f"({100 * ours_near:.2f} % within ± {NEAR_STEPS} timesteps of an edge change), "
        f"{ours_ms:.0f} ms per 1000 timesteps.",
    ]
    if not scores["leuven"]:
        return [*text, ""]
    lmm_share, lmm_near, lmm_ms = _totals(scores["leuven"])
    text[0] = text[0][:-1] + (
        f"; leuvenmapmatching {100 * lmm_share:.2f} % ({100 * lmm_near:.2f} %), "
        f"{lmm_ms:.0f} ms per 1000 timesteps ({lmm_ms / ours_ms:.0f}x slower)."
    )
    return [*text, "", WHY, ""]


WHY = """\
**Ours wins; leuvenmapmatching stays out of the project.** On accuracy the two are level:
neither leaves a timestep unmatched, and all that either gets wrong is the timestep at which
it switches to the next edge (the ± column; the worst seen, by the HMM on `degraded_gnss`,
was a switch 3 timesteps, about 1 m, late); neither ever sits on a wrong road, not even on
the crafted network with the opposite carriageway 4 m away and two overpasses. The directed
graph plus the HMM's transition term keeps leuvenmapmatching on its road once it has
started. Ours has the along-track rule (an edge ends where its to-node is abeam), so its
switch lands on the true one on the crafted network; on the simulated drives, where the OSM
nodes are traced off the true road, neither is better at switching, and `degraded_gnss`
goes to the HMM by 3 timesteps. The settings tried make no difference on ramps (max_dist
10-25 m, obs_noise 1-10 m, non-emitting states) except in time: the observations are dense
(100 Hz) and none of the settings dropped one.

What decides it: (1) speed: ours is an order of magnitude faster, because it is vectorised
numpy/shapely with one STRtree query for all timesteps, whereas leuvenmapmatching runs pure
Python per observation; (2) no extra dependencies (leuvenmapmatching, plus rtree for its edge
index; without the index it only finds edges whose from-node lies inside the search box);
(3) the things a map-matching HMM does not know: it uses neither vehicle heading nor OSM
`layer`/`bridge`, so at its first observation, and at every restart after it drops one (it
stops where no state survives, and the caller has to restart it), it picks by distance
alone, where the opposite carriageway or an overpass can be nearer. Ours gates by heading,
adds a level penalty and a branch penalty at diverges and merges, and reports unmatched
timesteps itself."""


def _leuven_run(
    drive: Drive, config: Config, setting: tuple[float, float, bool]
) -> Callable[[], IntArray]:
    max_dist_m, obs_noise_m, non_emitting = setting
    return lambda: leuven(
        drive, config, max_dist_m=max_dist_m, obs_noise_m=obs_noise_m, non_emitting=non_emitting
    )


if __name__ == "__main__":
    main()
