"""``lidar2xodr inspect``: report contents and one-line errors with exit code 2."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from rosbags.rosbag2 import Writer as Writer2
from rosbags.typesys import Stores, get_typestore

from lidar2xodr.cli import main
from lidar2xodr.io.bag_writer import BagWriter
from lidar2xodr.model import LidarFrame, Transform

T0_NS = 1_700_000_000_000_000_000
LAT0, LON0 = 48.7, 9.1


def _drive(path: Path, *, lidar: bool = True, fix: bool = True, gap: bool = False) -> Path:
    with BagWriter(path, storage="ros1" if path.suffix == ".bag" else "sqlite3") as w:
        w.write_tf_static(
            [
                Transform("base_link", "roof", np.array([0.0, 0, 1.5]), np.array([0, 0, 0, 1.0])),
                Transform("roof", "livox_frame", np.array([1.0, 0, 0.2]), np.array([0, 0, 0, 1.0])),
            ],
            T0_NS,
        )
        for k in range(20):
            t_ns = T0_NS + k * 100_000_000
            if gap and 8 <= k < 12:
                continue
            if fix:
                w.write_fix(t_ns, LAT0, LON0 + k * 2.0 / 73_000, 300.0, 0.02)  # ~2 m per step east
                w.write_imu(t_ns, np.array([0, 0, 0, 1.0]))
            if lidar:
                n = 10 + k
                xyz = np.ones((n, 3), np.float32)
                xyz[0] = np.nan
                times = t_ns + np.arange(n) * 256
                w.write_lidar(
                    LidarFrame(t_ns, xyz, np.ones(n, np.float32), times, "livox_frame", True)
                )
    return path


def _invoke(*args: str) -> tuple[int, str, str]:
    result = CliRunner().invoke(main, list(args))
    assert result.exception is None or isinstance(result.exception, SystemExit)
    return result.exit_code, result.stdout, result.stderr


def test_table(tmp_path: Path) -> None:
    bag = _drive(tmp_path / "drive")
    code, out, err = _invoke("inspect", str(bag))
    assert code == 0, err
    assert "/livox/lidar" in out and "sensor_msgs/msg/PointCloud2" in out
    assert "x, y, z, intensity, tag, line, timestamp" in out
    assert "base_link <- livox_frame (tf_static) t=[1.0, 0.0, 1.7]" in out
    assert "navsatfix+imu" in out


def test_json(tmp_path: Path) -> None:
    bag = _drive(tmp_path / "drive.bag", gap=True)
    code, out, err = _invoke("inspect", str(bag), "--json")
    assert code == 0, err
    report = json.loads(out)
    assert report["lidar"]["frames"] == 16
    assert report["lidar"]["points_per_frame"]["min"] == 9  # 10 points, one NaN dropped
    assert report["lidar"]["dropped_nonfinite"] == 16
    assert report["lidar"]["per_point_time"] is True
    assert report["gnss"]["gaps"] == 1
    assert report["gnss"]["max_gap_s"] == pytest.approx(0.5)
    assert report["gnss"]["rate_hz"] == pytest.approx(10.0)
    assert report["gnss"]["distance_m"] == pytest.approx(38.0, rel=0.01)
    assert report["duration_s"] == pytest.approx(1.9)
    assert report["extrinsic"]["found"] is True
    np.testing.assert_allclose(report["extrinsic"]["translation_m"], [1.0, 0.0, 1.7])
    rates = {t["name"]: t["rate_hz"] for t in report["topics"]}
    assert rates["/livox/lidar"] == pytest.approx(15 / 1.9)
    assert report["selection"]["imu"] == "/imu/data"


def test_osm_ways_near_drive(tmp_path: Path) -> None:
    bag = _drive(tmp_path / "drive")
    osm = tmp_path / "map.osm"
    nodes = [(1, LAT0 + 0.0001, LON0), (2, LAT0 + 0.0001, LON0 + 0.01)]
    nodes += [(3, LAT0 + 0.1, LON0), (4, LAT0 + 0.1, LON0 + 0.01)]
    xml_nodes = "".join(f'<node id="{i}" lat="{la}" lon="{lo}"/>' for i, la, lo in nodes)
    osm.write_text(
        '<?xml version="1.0"?><osm version="0.6">'
        f"{xml_nodes}"
        '<way id="10"><nd ref="1"/><nd ref="2"/><tag k="highway" v="motorway"/>'
        '<tag k="ref" v="A 8"/><tag k="lanes" v="3"/></way>'
        '<way id="11"><nd ref="3"/><nd ref="4"/><tag k="highway" v="motorway"/></way>'
        "</osm>"
    )
    code, out, err = _invoke("inspect", str(bag), "--osm", str(osm), "--json")
    assert code == 0, err
    report = json.loads(out)
    assert [w["id"] for w in report["osm"]] == [10]
    assert report["osm"][0]["tags"]["ref"] == "A 8"
    code, out, _ = _invoke("inspect", str(bag), "--osm", str(osm))
    assert code == 0 and "A 8" in out


def test_calib_option(tmp_path: Path) -> None:
    bag = _drive(tmp_path / "drive")
    calib = tmp_path / "c.yaml"
    calib.write_text(
        "parent: base_link\nchild: livox_frame\ntranslation: [3, 0, 0]\nrpy_deg: [0, 0, 0]\n"
    )
    code, out, err = _invoke("inspect", str(bag), "--calib", str(calib), "--json")
    assert code == 0, err
    assert json.loads(out)["extrinsic"]["source"] == "calib"


def _unsupported_layout(path: Path) -> Path:
    store = get_typestore(Stores.ROS2_HUMBLE)
    header = store.types["std_msgs/msg/Header"](
        stamp=store.types["builtin_interfaces/msg/Time"](sec=1, nanosec=0), frame_id="l"
    )
    field = store.types["sensor_msgs/msg/PointField"]
    msg = store.types["sensor_msgs/msg/PointCloud2"](
        header=header,
        height=1,
        width=1,
        fields=[
            field(name="x", offset=0, datatype=7, count=1),
            field(name="rgb", offset=4, datatype=7, count=1),
        ],
        is_bigendian=False,
        point_step=8,
        row_step=8,
        data=np.zeros(8, np.uint8),
        is_dense=True,
    )
    with Writer2(path, version=9) as w:
        conn = w.add_connection("/points", "sensor_msgs/msg/PointCloud2", typestore=store)
        w.write(conn, T0_NS, store.serialize_cdr(msg, "sensor_msgs/msg/PointCloud2"))
        fix = w.add_connection("/fix", "sensor_msgs/msg/NavSatFix", typestore=store)
        nav = store.types["sensor_msgs/msg/NavSatFix"](
            header=header,
            status=store.types["sensor_msgs/msg/NavSatStatus"](status=0, service=1),
            latitude=LAT0,
            longitude=LON0,
            altitude=0.0,
            position_covariance=np.zeros(9),
            position_covariance_type=0,
        )
        w.write(fix, T0_NS, store.serialize_cdr(nav, "sensor_msgs/msg/NavSatFix"))
    return path


def _truncated(path: Path) -> Path:
    _drive(path)
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 3])
    return path


@pytest.mark.parametrize(
    ("make", "message"),
    [
        (lambda p: p / "missing", r"missing: no such file or folder"),
        (lambda p: (p / "x.bag").write_text("junk") and p / "x.bag", r"x\.bag: not a readable bag"),
        (lambda p: _truncated(p / "cut.bag"), r"cut\.bag: (not a readable bag|cannot read)"),
        (lambda p: _drive(p / "nolidar", lidar=False), r"nolidar: no LiDAR topic"),
        (lambda p: _drive(p / "nofix", fix=False), r"nofix: no GNSS"),
        (
            lambda p: _unsupported_layout(p / "odd"),
            r"odd /points: unsupported PointCloud2 layout, missing field\(s\) y, z, intensity",
        ),
    ],
)
def test_bad_input(tmp_path: Path, make: object, message: str) -> None:
    path = make(tmp_path)  # type: ignore[operator]
    code, _, err = _invoke("inspect", str(path))
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert "Traceback" not in err
    assert re.search(rf"^lidar2xodr: error: .*{message}", lines[0]), lines[0]
