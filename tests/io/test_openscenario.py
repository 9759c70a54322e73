from pathlib import Path

import numpy as np
import pytest
from lxml import etree

from lidar2xodr.evaluation.asam_qc import QcError, run_asam_qc
from lidar2xodr.io.openscenario import scenario_to_bytes, write_scenario
from lidar2xodr.model.openscenario import EntityTrack, Scenario


def _scenario() -> Scenario:
    t = np.arange(0.0, 6.0, 0.1)
    ego = EntityTrack(
        "ego", "car", (4.9, 2.0, 1.7), t, np.column_stack([30 * t, 0 * t, 0 * t]), 0 * t, 1.45
    )
    later = t[20:]
    truck = EntityTrack(
        "obj_7",
        "truck",
        (12.0, 2.5, 3.6),
        later,
        np.column_stack([25 * later + 30, np.full(len(later), -3.75), 0 * later]),
        0 * later,
    )
    return Scenario("map.xodr", (ego, truck))


def test_structure_timing_and_visibility(tmp_path: Path) -> None:
    path = tmp_path / "drive.xosc"
    write_scenario(_scenario(), path)
    root = etree.parse(str(path)).getroot()
    assert root.find("FileHeader").get("revMinor") == "2"
    assert root.find("RoadNetwork/LogicFile").get("filepath") == "map.xodr"
    timings = root.findall(".//FollowTrajectoryAction/TimeReference/Timing")
    assert [t.get("domainAbsoluteRelative") for t in timings] == ["absolute", "absolute"]
    vertices = root.findall(".//ManeuverGroup[@name='obj_7_group']//Vertex")
    assert float(vertices[0].get("time")) == pytest.approx(2.0)
    assert len(vertices) == 40
    # the truck appears at 2 s: hidden in Init, shown by its first event
    init_hide = root.findall(".//Init//Private[@entityRef='obj_7']//VisibilityAction")
    assert init_hide[0].get("graphics") == "false"
    assert not root.findall(".//Init//Private[@entityRef='ego']//VisibilityAction")
    assert scenario_to_bytes(_scenario()) == path.read_bytes()


def test_asam_openscenario_checker_finds_no_error(tmp_path: Path) -> None:
    path = tmp_path / "drive.xosc"
    write_scenario(_scenario(), path)
    try:
        issues = run_asam_qc(path)
    except QcError as err:
        pytest.skip(str(err))
    errors = [i for i in issues if i.level in ("error", "warning")]
    assert errors == []
    # positive control: a broken file is reported
    path.write_text("<OpenSCENARIO><FileHeader/></OpenSCENARIO>")
    assert any(i.level == "error" for i in run_asam_qc(path))
