"""Maps written by others (issue 7 item 1): SUMO netconvert's OpenDRIVE from a simulated OSM.

netconvert is optional (Eclipse SUMO, ~500 MB, never a dependency): these tests run when it
is found (env ``LIDAR2XODR_NETCONVERT``, PATH, or ``/tmp/sumovenv/bin/netconvert``) and are
skipped otherwise. netconvert writes OpenDRIVE 1.4 with a UTM geoReference and a header
``<offset>``, its reference line on the carriageway's left edge and its own lane widths, so
its map is off our ground truth by the OSM tracing noise plus about a lane's worth of offset.
"""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from lidar2xodr.errors import InputError
from lidar2xodr.evaluation.baseline import find_netconvert, netconvert_opendrive
from lidar2xodr.evaluation.metrics import evaluate_maps
from lidar2xodr.geo import LocalFrame
from lidar2xodr.io.opendrive import read_opendrive, write_opendrive

NETCONVERT = find_netconvert()
needs_netconvert = pytest.mark.skipif(NETCONVERT is None, reason="SUMO netconvert not found")


@pytest.fixture(scope="module")
def simulated(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, LocalFrame]:
    """map.osm and ground_truth.xodr of a 1 km 'gentle' road, as the simulator writes them."""
    from lidar2xodr.simulation.osm_map import write_map
    from lidar2xodr.simulation.road import build_road
    from lidar2xodr.simulation.scenarios import get_scenario

    road = build_road(get_scenario("gentle", length_km=1.0).road)
    out = tmp_path_factory.mktemp("foreign")
    write_map(road, out / "map.osm")
    write_opendrive(road.odr, out / "ground_truth.xodr")
    return out / "map.osm", out / "ground_truth.xodr", road.frame


@needs_netconvert
def test_netconvert_map_reads_and_evaluates(
    simulated: tuple[Path, Path, LocalFrame], tmp_path: Path
) -> None:
    osm, truth, _ = simulated
    assert NETCONVERT is not None
    out = tmp_path / "sumo.xodr"
    netconvert_opendrive(osm, out, netconvert=NETCONVERT)
    doc = read_opendrive(out)
    assert doc.header.rev_minor == 4
    assert "+proj=utm" in doc.header.geo_reference
    assert doc.roads
    reference = read_opendrive(truth)
    wide = evaluate_maps(doc, reference, step_m=0.5, coverage_radius_m=5.0)
    assert math.isfinite(wide.rmse_m)
    assert 0.3 < wide.rmse_m < 5.0  # node noise (1-3 m) plus the left-edge reference line
    assert wide.coverage > 0.8
    assert 900.0 < wide.candidate_length_m < 1100.0
    strict = evaluate_maps(doc, reference, step_m=0.5, coverage_radius_m=1.0)
    assert strict.coverage > 0.0
    assert strict.rmse_m <= 1.0


@needs_netconvert
def test_netconvert_in_two_projections_agrees(
    simulated: tuple[Path, Path, LocalFrame], tmp_path: Path
) -> None:
    """UTM plus header offset vs our local tmerc: the same map, placed the same (< 3 cm;
    netconvert rounds the offset to 1 cm and builds its geometry in each grid)."""
    osm, truth, frame = simulated
    assert NETCONVERT is not None
    utm, tmerc = tmp_path / "utm.xodr", tmp_path / "tmerc.xodr"
    netconvert_opendrive(osm, utm, netconvert=NETCONVERT)
    netconvert_opendrive(osm, tmerc, netconvert=NETCONVERT, proj=frame.proj_string)
    a, b = read_opendrive(utm), read_opendrive(tmerc)
    assert "+proj=tmerc" in b.header.geo_reference
    between = evaluate_maps(a, b, step_m=1.0, coverage_radius_m=1.0)
    assert between.rmse_m < 0.03
    assert between.coverage > 0.99
    reference = read_opendrive(truth)
    ev_a = evaluate_maps(a, reference, step_m=0.5, coverage_radius_m=5.0)
    ev_b = evaluate_maps(b, reference, step_m=0.5, coverage_radius_m=5.0)
    assert ev_a.rmse_m == pytest.approx(ev_b.rmse_m, abs=0.03)


@needs_netconvert
def test_netconvert_failure_names_the_file(tmp_path: Path) -> None:
    assert NETCONVERT is not None
    bad = tmp_path / "broken.osm"
    bad.write_text('<osm version="0.6"><way id="1"', encoding="utf-8")
    with pytest.raises(InputError, match=r"broken\.osm: netconvert failed \(exit 1\)"):
        netconvert_opendrive(bad, tmp_path / "out.xodr", netconvert=NETCONVERT)


def test_missing_netconvert_program_raises(tmp_path: Path) -> None:
    osm = tmp_path / "map.osm"
    osm.write_text("<osm/>", encoding="utf-8")
    with pytest.raises(InputError, match=r"map\.osm: netconvert .*nowhere.* did not run"):
        netconvert_opendrive(osm, tmp_path / "out.xodr", netconvert=tmp_path / "nowhere")


def test_find_netconvert_honours_the_environment(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    fake = tmp_path / "netconvert"
    fake.write_text("#!/bin/sh\n", encoding="utf-8")
    monkeypatch.setenv("LIDAR2XODR_NETCONVERT", str(fake))
    assert find_netconvert() == fake
    monkeypatch.setenv("LIDAR2XODR_NETCONVERT", str(tmp_path / "missing"))
    assert find_netconvert() is None
