"""The trajectory step in the conductor, on a small simulated drive with a bias episode:
found and written to the workspace, corrected poses segmented (``--poses raw`` keeps the
GNSS's), segments of an uncertain episode flagged with the reason."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from lidar2xodr.config import load_config, with_poses
from lidar2xodr.pipeline import segment_drive
from lidar2xodr.pipeline.exporting import pose_flags
from lidar2xodr.simulation.scenarios import get_scenario
from lidar2xodr.simulation.simulate import simulate


@pytest.fixture(scope="module")
def drive(tmp_path_factory: pytest.TempPathFactory) -> Path:
    scenario = get_scenario("degraded_gnss", length_km=0.5)
    gnss = replace(scenario.gnss, bias_episodes=((5.0, 10.0, 0.5, 90.0),))
    out = tmp_path_factory.mktemp("poses") / "sim"
    simulate(replace(scenario, gnss=gnss), out)
    return out


def _segment(drive: Path, workspace: Path, poses: str) -> list[dict[str, object]]:
    store = segment_drive(
        [drive / "drive"],
        drive / "map.osm",
        workspace,
        config=with_poses(load_config(), poses),
    )
    episodes: list[dict[str, object]] = json.loads(
        (store.path / "pose_episodes.json").read_text(encoding="utf-8")
    )
    return episodes


def test_the_episode_is_found_corrected_and_raw_poses_stay(drive: Path, tmp_path: Path) -> None:
    [corrected] = _segment(drive, tmp_path / "corrected", "corrected")
    assert corrected["kind"] == "degraded" and corrected["corrected"] is True
    assert corrected["duration_s"] == pytest.approx(5.0, abs=0.05)
    assert corrected["max_shift_m"] == pytest.approx(0.5, abs=0.1)
    assert corrected["flagged"] is False
    [raw] = _segment(drive, tmp_path / "raw", "raw")
    assert raw["corrected"] is False and raw["start_ns"] == corrected["start_ns"]
    # the segments' stored poses differ by the correction inside the episode only
    from lidar2xodr.segmentation.workspace import Workspace

    a, b = Workspace.open(tmp_path / "corrected"), Workspace.open(tmp_path / "raw")
    shift = []
    for segment_id in a.segment_ids():
        pa, pb = a.read_segment_data(segment_id).poses, b.read_segment_data(segment_id).poses
        _, ia, ib = np.intersect1d(pa.time_ns, pb.time_ns, return_indices=True)
        shift.append(np.linalg.norm(pa.position_m[ia] - pb.position_m[ib], axis=1).max())
    assert 0.4 < max(shift) < 0.6


def test_segments_of_an_uncertain_episode_are_flagged(drive: Path, tmp_path: Path) -> None:
    _segment(drive, tmp_path / "ws", "corrected")
    from lidar2xodr.segmentation.workspace import Workspace

    store = Workspace.open(tmp_path / "ws")
    path = store.path / "pose_episodes.json"
    [episode] = json.loads(path.read_text(encoding="utf-8"))
    path.write_text(json.dumps([episode | {"flagged": True, "estimated_sigma_m": 0.31}]))
    segments = [store.read_segment(i) for i in store.segment_ids()]
    flags = pose_flags(store, segments)
    assert flags
    for reasons in flags.values():
        assert reasons == ("pose uncertainty 0.31 m above 0.20 m (GNSS degraded of 5.0 s)",)
    driven = [
        s.id
        for s in segments
        if any(
            p.start_ns <= episode["end_ns"] and p.end_ns >= episode["start_ns"] for p in s.passes
        )
    ]
    assert sorted(flags) == sorted(driven)


def test_the_lidar_refines_the_episode_when_asked(drive: Path, tmp_path: Path) -> None:
    """``trajectory.lidar_markings``: the conductor hands the episode's LiDAR frames over."""
    config = load_config()
    trajectory = config.trajectory.model_copy(update={"lidar_markings": True})
    store = segment_drive(
        [drive / "drive"],
        drive / "map.osm",
        tmp_path / "ws",
        config=config.model_copy(update={"trajectory": trajectory}),
    )
    [episode] = json.loads((store.path / "pose_episodes.json").read_text(encoding="utf-8"))
    assert episode["corrected"] is True and episode["lidar_shifts"] > 10
    [off] = _segment(drive, tmp_path / "off", "corrected")
    assert off["lidar_shifts"] == 0
