"""Simulated drives built once per test session: the data of the end-to-end tests.

Each drive is simulated with the project's simulator (exact ground truth) and built with the
real pipeline; tests then check the map with tools we did not write.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import pytest

from lidar2xodr.config import load_config
from lidar2xodr.pipeline import RunStats, build
from lidar2xodr.segmentation.workspace import Workspace
from lidar2xodr.simulation.simulate import simulate


@dataclass(frozen=True)
class BuiltDrive:
    sim: Path
    xodr: Path
    xosc: Path
    workspace: Workspace
    stats: RunStats

    @property
    def truth(self) -> Path:
        return self.sim / "ground_truth.xodr"


#: Lengths keep the whole suite within its budget on two cores.
LENGTH_KM = {"gentle": 1.0, "curvy": 0.8, "worn_busy": 0.8, "ramps": 1.4}


@pytest.fixture(scope="session")
def built(tmp_path_factory: pytest.TempPathFactory) -> Callable[[str], BuiltDrive]:
    cache: dict[str, BuiltDrive] = {}

    def make(name: str) -> BuiltDrive:
        if name not in cache:
            base = tmp_path_factory.mktemp(name)
            sim = base / "sim"
            simulate(name, sim, length_km=LENGTH_KM[name])
            xodr, xosc = base / "map.xodr", base / "drive.xosc"
            profile = "us_interstate" if name == "us_interstate" else None
            stats = build(
                [sim / "drive"],
                sim / "map.osm",
                xodr,
                workspace=base / "ws",
                config=load_config(profile=profile),
                jobs=2,
                scenario=xosc,
            )
            cache[name] = BuiltDrive(sim, xodr, xosc, Workspace.open(base / "ws"), stats)
        return cache[name]

    return make
