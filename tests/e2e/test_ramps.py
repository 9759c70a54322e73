"""Ramps where OSM is right (issue 14 item 6: "ramps within 0.5 m of the truth where OSM is
within 0.5 m of it"): a simulated drive past an exit and an entry whose OSM nodes are at
most 0.5 m off, built as a user would, judged against the simulator's truth."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

from lidar2xodr.config import load_config
from lidar2xodr.evaluation.metrics import evaluate_maps
from lidar2xodr.io.opendrive import read_opendrive
from lidar2xodr.io.osm import read_osm
from lidar2xodr.pipeline import build
from lidar2xodr.simulation.scenarios import get_scenario
from lidar2xodr.simulation.simulate import simulate


def test_ramps_follow_a_well_drawn_link_way_within_half_a_metre(tmp_path: Path) -> None:
    scenario = get_scenario("ramps", seed=1, length_km=1.4)
    scenario = replace(scenario, road=replace(scenario.road, osm_noise_m=(0.0, 0.5)))
    sim = tmp_path / "sim"
    simulate(scenario, sim)
    xodr = tmp_path / "map.xodr"
    build([sim / "drive"], sim / "map.osm", xodr, workspace=tmp_path / "ws",
          config=load_config(), jobs=2, profile_from_osm=True)  # fmt: skip
    ev = evaluate_maps(
        read_opendrive(xodr),
        read_opendrive(sim / "ground_truth.xodr"),
        osm=read_osm(sim / "map.osm"),
    )
    assert ev.ramp_length_m > 300.0  # both ramps are in the map, as roads of their own
    assert ev.ramp_osm_good_length_m > 100.0
    assert ev.ramp_osm_good_over_0_5_m == 0.0
    assert ev.length_over_0_5_m == 0.0  # nor anywhere else, ramps included
    assert ev.drivability_problems == 0
