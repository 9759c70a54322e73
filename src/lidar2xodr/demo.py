"""``lidar2xodr demo``: the whole tool on a built-in drive (simulate, build, evaluate).

Not part of the method: it sits next to the CLI and uses the simulator, the conductor and
the judge like a user would.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from lidar2xodr.pipeline import Progress, RunStats, build, export_workspace
from lidar2xodr.segmentation.workspace import Workspace


@dataclass(frozen=True, slots=True)
class DemoResult:
    """What ``lidar2xodr demo`` made: the files, the run statistics, the accuracy."""

    files: Mapping[str, Path]
    stats: RunStats
    evaluation: Any


def run_demo(
    out_dir: Path,
    *,
    scenario: str = "gentle",
    length_km: float = 2.0,
    seed: int | None = None,
    jobs: int | None = None,
    progress: Progress | None = None,
) -> DemoResult:
    """Simulate a short drive, build its map and evaluate it against the exact truth.

    Everything the tool does on a real drive, on a built-in one: the simulator writes a
    ROS 2 bag and an OSM extract (with the ground-truth map beside them), ``build`` makes the
    OpenDRIVE and the OpenSCENARIO, and the evaluation compares the map with the truth as
    the paper's Table I does.
    """
    from lidar2xodr.config import load_config
    from lidar2xodr.evaluation.metrics import evaluate_maps
    from lidar2xodr.io.opendrive import read_opendrive
    from lidar2xodr.simulation.simulate import simulate

    out_dir.mkdir(parents=True, exist_ok=True)
    sim = out_dir / "simulation"

    def simulated(fraction: float) -> None:
        if progress is not None:
            progress("simulate", fraction * 100.0, 100.0)

    simulate(scenario, sim, seed=seed, length_km=length_km, progress=simulated)
    truth = sim / "ground_truth.xodr"
    xodr = out_dir / "map.xodr"
    xosc = out_dir / "drive.xosc"
    stats = build(
        [sim / "drive"],
        sim / "map.osm",
        xodr,
        workspace=out_dir / "workspace",
        config=load_config(),
        jobs=jobs,
        scenario=xosc,
        force=True,
        progress=progress,
    )
    evaluation = evaluate_maps(read_opendrive(xodr), read_opendrive(truth))
    # now the accuracy is known: it goes into the map's header (dataQuality)
    export_workspace(Workspace.open(out_dir / "workspace"), xodr, accuracy_m=evaluation.rmse_m)
    files = {
        "map": xodr,
        "scenario": xosc,
        "workspace": out_dir / "workspace",
        "drive (ROS 2 bag)": sim / "drive",
        "OSM": sim / "map.osm",
        "ground truth": truth,
    }
    return DemoResult(files, stats, evaluation)
