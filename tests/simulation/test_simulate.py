"""End to end: a short simulated drive, its truth files, checkers we did not write."""

from __future__ import annotations

import math
import tomllib
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from lidar2xodr.cli import main
from lidar2xodr.errors import InputError
from lidar2xodr.geometry import road_xyz, sample_plan_view
from lidar2xodr.io.bag import DriveReader
from lidar2xodr.io.opendrive import read_opendrive, write_opendrive
from lidar2xodr.simulation.drive import EgoTruth
from lidar2xodr.simulation.road import build_road, main_road_ranges
from lidar2xodr.simulation.scenarios import get_scenario, list_scenarios, scenario_names
from lidar2xodr.simulation.simulate import OUTPUT_FILES, simulate

from .roads import ramps_spec

LENGTH_KM = 0.3
RAMPS = ramps_spec(seed=5)


def _files(folder: Path) -> dict[str, bytes]:
    return {
        str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()
    }


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    base = tmp_path_factory.mktemp("sim")
    fractions: list[float] = []
    simulate("worn_busy", base / "a", length_km=LENGTH_KM, progress=fractions.append)
    assert fractions[-1] == 1.0
    assert fractions == sorted(fractions)
    simulate("worn_busy", base / "b", length_km=LENGTH_KM)
    return base / "a", base / "b"


def test_outputs_are_deterministic(runs: tuple[Path, Path]) -> None:
    a, b = runs
    files_a, files_b = _files(a), _files(b)
    assert set(files_a) == set(files_b)
    for name in OUTPUT_FILES[1:]:
        assert name in files_a
    assert any(name.startswith("drive/") for name in files_a)
    for name, data in files_a.items():
        assert data == files_b[name], name
    assert not [p for p in a.parent.iterdir() if p.name.startswith(".")]  # no temp left


def test_scenario_toml_holds_every_parameter(runs: tuple[Path, Path]) -> None:
    data = tomllib.loads((runs[0] / "scenario.toml").read_text(encoding="utf-8"))
    assert data["name"] == "worn_busy"
    assert data["road"]["length_m"] == LENGTH_KM * 1000
    assert data["road"]["worn_fraction"] == 0.3
    assert data["drive"]["lane_changes"][0][1] == 2
    assert data["lidar"]["sensor"] == "mid70"
    assert data["traffic"]["vehicles_per_km"] == 15.0
    assert "sigma_m" in data["gnss"]


def test_npz_agrees_with_the_document(runs: tuple[Path, Path]) -> None:
    truth = np.load(runs[0] / "ground_truth.npz")
    doc = read_opendrive(runs[0] / "ground_truth.xodr")
    road = doc.roads[0]
    s = truth["ref_s_m"]
    assert np.diff(s).max() == pytest.approx(0.1)
    x, y, _hdg = sample_plan_view(road.plan_view, s)
    np.testing.assert_allclose(x, truth["ref_x_m"], atol=1e-3)
    np.testing.assert_allclose(y, truth["ref_y_m"], atol=1e-3)
    borders = truth["border_t_m"]
    for col in range(borders.shape[1]):
        ok = ~np.isnan(borders[:, col])
        xyz = road_xyz(road, s[ok], borders[ok, col])
        np.testing.assert_allclose(xyz, truth["border_xyz_m"][ok, col], atol=0.01)
    corners = truth["dash_corners_m"]
    assert corners.shape[1:] == (4, 3)
    d = truth["dash_s_m"]
    stripe = truth["dash_stripe"]
    width = truth["stripe_width_m"][stripe]
    border = truth["stripe_border"][stripe]
    t_b = np.array([np.interp(d[:, 0], s, borders[:, b]) for b in range(borders.shape[1])]).T
    t0 = t_b[np.arange(len(d)), border]
    expect = road_xyz(road, d[:, 0], t0 + width / 2)
    np.testing.assert_allclose(corners[:, 0], expect, atol=0.01)
    assert truth["dash_worn"].any()
    assert set(truth["dash_kind"]) == {"solid", "dashed"}
    assert set(truth["gnss_edge"]) <= set(truth["edge_ids"])
    assert len(truth["gnss_edge"]) == len(truth["gnss_time_ns"])
    assert (truth["lane_count"] == 3).all()


def test_pyxodr_reads_the_reference_line(runs: tuple[Path, Path]) -> None:
    from pyxodr.road_objects.network import RoadNetwork

    truth = np.load(runs[0] / "ground_truth.npz")
    network = RoadNetwork(str(runs[0] / "ground_truth.xodr"), resolution=0.1)
    (road,) = network.get_roads()
    line = np.asarray(road.reference_line)[:, :2]
    sim_road = build_road(get_scenario("worn_busy", length_km=LENGTH_KM).road)
    s, t = sim_road.to_st(line[:, 0], line[:, 1])
    assert np.abs(t).max() < 0.01  # pyxodr's points lie on our reference line
    x, y, _, _ = sim_road.reference(s)
    np.testing.assert_allclose(x, np.interp(s, truth["ref_s_m"], truth["ref_x_m"]), atol=0.01)
    np.testing.assert_allclose(y, np.interp(s, truth["ref_s_m"], truth["ref_y_m"]), atol=0.01)
    assert s[0] < 0.1
    assert s[-1] > truth["ref_s_m"][-1] - 0.1


def _qc_issues(path: Path) -> list[object]:
    from lidar2xodr.evaluation.asam_qc import QcError, run_asam_qc

    try:
        issues = run_asam_qc(path)
    except QcError as err:
        pytest.skip(f"ASAM checker not available: {err}")
    return [i for i in issues if i.level in ("error", "warning")]


def test_asam_qc_passes_on_simulated_and_ramps_roads(
    runs: tuple[Path, Path], tmp_path: Path
) -> None:
    assert _qc_issues(runs[0] / "ground_truth.xodr") == []
    road = build_road(RAMPS)
    path = tmp_path / "ramps.xodr"
    write_opendrive(road.odr, path)
    assert _qc_issues(path) == []
    back = read_opendrive(path)
    assert [r.id for r in back.roads] == [r.id for r in road.odr.roads]
    ids = {r.id for r in back.roads}
    for r in back.roads:  # the checker does not see dangling links
        for link in (r.predecessor, r.successor):
            if link is not None and link.element_type == "road":
                assert link.element_id in ids
    for j in back.junctions:
        for c in j.connections:
            assert c.incoming_road in ids
            assert c.linked_road in ids
    starts = {rid: a for rid, a, _ in main_road_ranges(road)}
    assert sorted(starts.values())[0] == 0.0


def test_bag_reads_back_and_marking_points_lie_on_dashes(runs: tuple[Path, Path]) -> None:
    from rosbags.highlevel import AnyReader

    folder = runs[0]
    truth = np.load(folder / "ground_truth.npz")
    with AnyReader([folder / "drive"]) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
    assert any(n > 0 for n in counts.values())
    sc = get_scenario("worn_busy", length_km=LENGTH_KM)
    road = build_road(sc.road)
    ego = EgoTruth(
        truth["gnss_time_ns"],
        truth["ego_s_m"],
        truth["ego_t_m"],
        truth["ego_position_m"],
        truth["ego_rotation_xyzw"],
        truth["ego_speed_mps"],
    )
    points = []
    with DriveReader([folder / "drive"]) as bag:
        extrinsic = bag.extrinsic()
        trajectory = bag.read_trajectory()
        assert len(trajectory) == len(ego)
        for k, frame in enumerate(bag.iter_lidar_frames()):
            if k % 3:
                continue
            bright = frame.intensity >= 35
            pos, rot = ego.pose_at(frame.time_ns[bright])
            p_base = extrinsic.apply(frame.xyz_sensor_m[bright].astype(np.float64))
            points.append(pos + np.einsum("nij,nj->ni", rot, p_base))
    p = np.concatenate(points)
    s, t = road.to_st(p[:, 0], p[:, 1])
    left, right = road.paved_edges_t(s)
    ground = (np.abs(p[:, 2] - road.surface_z(s, t)) < 0.1) & (t < left) & (t > right)
    s, t = s[ground], t[ground]
    assert s.size > 500
    borders = road.border_t(s)
    on = np.zeros(s.size, dtype=bool)
    for stripe in road.stripes:
        d = stripe.dashes_s_m
        k = np.clip(np.searchsorted(d[:, 0], s, side="right") - 1, 0, None)
        in_s = (s >= d[k, 0] - 0.05) & (s <= d[k, 1] + 0.05)
        on |= in_s & (np.abs(t - borders[:, stripe.border_index]) <= stripe.width_m / 2 + 0.05)
    assert on.mean() > 0.95


def test_same_road_second_drive() -> None:
    first = get_scenario("gentle", length_km=0.5)
    second = get_scenario("gentle_second_drive", length_km=0.5)
    assert first.road == second.road
    assert first.drive.start_lane != second.drive.start_lane
    days = (second.drive.start_time_ns - first.drive.start_time_ns) / 86400e9
    assert 3.0 <= days < 4.0
    assert first.drive_seed_offset != second.drive_seed_offset
    assert len(scenario_names()) == 7
    assert get_scenario("curvy", seed=99).road.seed == 99
    assert get_scenario("us_interstate").road.profile == "us_interstate"
    assert get_scenario("gentle", sensor="horizon").lidar.sensor == "horizon"


def test_every_scenario_builds_its_road() -> None:
    for name in scenario_names():
        sc = get_scenario(name)
        road = build_road(sc.road)
        assert road.length_m == pytest.approx(sc.length_m)
        assert math.isfinite(road.odr.header.north)


def test_errors_name_the_value(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="unknown scenario 'nope'"):
        get_scenario("nope")
    with pytest.raises(InputError, match=r"length 0\.1 km"):
        get_scenario("gentle", length_km=0.1)
    with pytest.raises(InputError, match="unknown sensor 'velodyne'"):
        get_scenario("gentle", sensor="velodyne")
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "notes.txt").write_text("x")
    with pytest.raises(InputError, match="not a former simulate output"):
        simulate("gentle", tmp_path / "mine", length_km=LENGTH_KM)


def test_cli_list_and_errors(tmp_path: Path) -> None:
    runner = CliRunner()
    result = runner.invoke(main, ["simulate", "--list"])
    assert result.exit_code == 0
    for name, _ in list_scenarios():
        assert name in result.output
    result = runner.invoke(main, ["simulate", "--scenario", "nope", "--out", str(tmp_path / "x")])
    assert result.exit_code == 2
    assert "unknown scenario" in result.output
    result = runner.invoke(main, ["simulate", "--scenario", "gentle"])
    assert result.exit_code != 0
