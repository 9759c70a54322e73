"""The replayed drive on our map: vehicles in the same lanes as on the true map (issue 8)."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest
from lxml import etree

from lidar2xodr.evaluation.asam_qc import QcError, run_asam_qc
from lidar2xodr.geo import LocalFrame
from lidar2xodr.io.opendrive import read_opendrive
from lidar2xodr.localize import LaneLocator

from .conftest import BuiltDrive

Built = Callable[[str], BuiltDrive]


def _tracks(xosc: etree._ElementTree) -> dict[str, np.ndarray]:
    """Entity name -> (N, 3) time, x, y of its trajectory vertices."""
    tracks = {}
    for group in xosc.getroot().iter("ManeuverGroup"):
        name = group.find("Actors/EntityRef").get("entityRef")
        rows = [
            (float(v.get("time")), float(p.get("x")), float(p.get("y")))
            for v in group.iter("Vertex")
            for p in v.iter("WorldPosition")
        ]
        tracks[name] = np.array(rows)
    return tracks


def _in_truth_frame(drive: BuiltDrive, xy: np.ndarray) -> np.ndarray:
    """Our map-frame positions in the ground truth's frame (through WGS84)."""
    ours = LocalFrame.from_proj_string(read_opendrive(drive.xodr).header.geo_reference)
    truth = LocalFrame.from_proj_string(read_opendrive(drive.truth).header.geo_reference)
    lat, lon = ours.to_latlon(xy[:, 0], xy[:, 1])
    return np.column_stack(truth.to_xy(lat, lon))


@pytest.fixture(scope="module")
def replay(built: Built) -> tuple[BuiltDrive, dict[str, np.ndarray]]:
    drive = built("worn_busy")
    return drive, _tracks(etree.parse(str(drive.xosc)))


def test_openscenario_checker_and_map_reference(
    replay: tuple[BuiltDrive, dict[str, np.ndarray]],
) -> None:
    drive, tracks = replay
    assert "ego" in tracks and len(tracks) > 3  # a busy road: objects were tracked
    logic = etree.parse(str(drive.xosc)).getroot().find("RoadNetwork/LogicFile")
    assert (drive.xosc.parent / logic.get("filepath")).resolve() == drive.xodr.resolve()
    try:
        issues = run_asam_qc(drive.xosc)
    except QcError as err:
        pytest.skip(str(err))
    assert [i for i in issues if i.level in ("error", "warning")] == []


def test_vehicles_land_in_the_same_lanes(
    replay: tuple[BuiltDrive, dict[str, np.ndarray]],
) -> None:
    drive, tracks = replay
    ours = LaneLocator(read_opendrive(drive.xodr))
    truth = LaneLocator(read_opendrive(drive.truth))
    same, offsets = [], []
    for track in tracks.values():
        a = ours.locate(track[:, 1], track[:, 2])
        in_truth = _in_truth_frame(drive, track[:, 1:3])
        b = truth.locate(in_truth[:, 0], in_truth[:, 1])
        on_both = (a.lane_id != 0) & (b.lane_id != 0)
        same.append((a.lane_id == b.lane_id)[on_both])
        offsets.append((a.offset_in_lane_m - b.offset_in_lane_m)[on_both])
    agreement = np.concatenate(same)
    assert len(agreement) > 500
    assert agreement.mean() >= 0.99
    lateral = np.concatenate(offsets)[np.concatenate(same)]
    assert np.sqrt(np.mean(lateral**2)) <= 0.15


def test_ego_lane_changes_at_the_right_times(
    replay: tuple[BuiltDrive, dict[str, np.ndarray]],
) -> None:
    drive, tracks = replay
    ego = tracks["ego"]
    ours = LaneLocator(read_opendrive(drive.xodr)).locate(ego[:, 1], ego[:, 2]).lane_id
    in_truth = _in_truth_frame(drive, ego[:, 1:3])
    truth = LaneLocator(read_opendrive(drive.truth)).locate(in_truth[:, 0], in_truth[:, 1]).lane_id
    both = (ours != 0) & (truth != 0)  # where both maps have the ego on a lane
    assert both.mean() > 0.9
    t = ego[both, 0]

    def change_times(lanes: np.ndarray) -> np.ndarray:
        return t[1:][np.diff(lanes[both]) != 0]

    assert len(change_times(truth)) >= 1  # the scenario changes lanes
    assert len(change_times(ours)) == len(change_times(truth))
    assert np.max(np.abs(change_times(ours) - change_times(truth))) <= 0.5
