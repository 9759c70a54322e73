"""OpenDRIVE writer and reader: round trip, determinism, foreign 1.4 files, errors."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from lxml import etree

from lidar2xodr.errors import OpenDriveError
from lidar2xodr.geometry import lane_borders_t, paramPoly3_arc_length, sample_plan_view
from lidar2xodr.io.opendrive import opendrive_to_bytes, read_opendrive, write_opendrive
from lidar2xodr.model.opendrive import (
    Arc,
    Connection,
    Cubic,
    Header,
    Junction,
    Lane,
    LaneLink,
    LaneSection,
    Line,
    OpenDrive,
    ParamPoly3,
    Poly3,
    Road,
    RoadLink,
    RoadMark,
    Spiral,
)

GEO = (
    "+proj=tmerc +lat_0=48.7000000 +lon_0=9.1000000 +k=1 +x_0=0 +y_0=0 +datum=WGS84 "
    "+units=m +no_defs"
)


def _lanes(width_m: float = 3.75, *, pred: bool, succ: bool) -> LaneSection:
    """Two right driving lanes with markings; links to the same ids when asked."""
    solid = RoadMark(0.0, "solid", 0.3)
    broken = RoadMark(0.0, "broken", 0.15, lane_change="both")
    return LaneSection(
        s_m=0.0,
        center=Lane(0, "none", road_marks=(solid,)),
        right=(
            Lane(
                -1,
                "driving",
                (Cubic(0.0, width_m),),
                (broken,),
                -1 if pred else None,
                -1 if succ else None,
            ),
            Lane(
                -2,
                "driving",
                (Cubic(0.0, width_m),),
                (solid,),
                -2 if pred else None,
                -2 if succ else None,
            ),
        ),
    )


def two_road_doc(*, shift_t_m: float = 0.0, geo_reference: str = GEO) -> OpenDrive:
    """Road 1 (line + arc), road 2 (spiral + paramPoly3) continuing it, linked both ways.

    ``shift_t_m`` moves every geometry to the left of its heading (a laterally shifted copy;
    exact for lines and arcs, whose offset curves are lines and arcs).
    """
    k = 1 / 400.0

    def shifted(x: float, y: float, hdg: float) -> tuple[float, float]:
        return x - math.sin(hdg) * shift_t_m, y + math.cos(hdg) * shift_t_m

    line = Line(0.0, *shifted(0.0, 0.0, 0.0), 0.0, 100.0)
    arc_len = 50.0
    arc_k = k / (1 - k * shift_t_m)  # radius shrinks on the inner side
    arc = Arc(100.0, *shifted(100.0, 0.0, 0.0), 0.0, arc_len * (1 - k * shift_t_m), arc_k)
    road1_len = 100.0 + arc.length_m
    x1, y1, h1 = (float(v[0]) for v in sample_plan_view((arc,), np.array([road1_len])))
    road1 = Road(
        id="1",
        length_m=road1_len,
        plan_view=(line, arc),
        lane_sections=(_lanes(pred=False, succ=True),),
        name="A1",
        elevation=(Cubic(0.0, 250.0, 0.01),),
        superelevation=(Cubic(0.0, 0.0),),
        lane_offset=(Cubic(0.0, 0.0),),
        successor=RoadLink("road", "2", "start"),
        speed_kmh=130.0,
    )
    spiral = Spiral(0.0, x1, y1, h1, 60.0, arc_k, 0.0)
    x2, y2, h2 = (float(v[0]) for v in sample_plan_view((spiral,), np.array([60.0])))
    pp_len = 80.0
    v = (0.0, 0.0, 1e-4, -2e-7)
    bu = 1.0
    for _ in range(20):  # arcLength: the curve over p in [0, length] is length long
        bu *= pp_len / paramPoly3_arc_length((0.0, bu, 0.0, 0.0), v, pp_len)
    u = (0.0, bu, 0.0, 0.0)
    pp = ParamPoly3(60.0, x2, y2, h2, pp_len, u, v, "arcLength")
    road2 = Road(
        id="2",
        length_m=60.0 + pp_len,
        plan_view=(spiral, pp),
        lane_sections=(_lanes(pred=True, succ=False),),
        elevation=(Cubic(0.0, 250.0 + 0.01 * road1_len, 0.01),),
        predecessor=RoadLink("road", "1", "end"),
        speed_kmh=130.0,
    )
    header = Header(
        name="two roads",
        north=200.0,
        south=-10.0,
        east=400.0,
        west=-10.0,
        geo_reference=geo_reference,
    )
    return OpenDrive(header, (road1, road2))


def test_round_trip_is_exact(tmp_path: Path) -> None:
    doc = two_road_doc()
    junction = Junction(
        "7",
        (Connection("0", "1", "2", "start", (LaneLink(-1, -1), LaneLink(-2, -2))),),
        name="j",
    )
    doc = replace(
        doc,
        header=replace(doc.header, offset_x_m=500000.5, offset_y_m=-3.25, user_data={"a": "b"}),
        junctions=(junction,),
    )
    path = tmp_path / "map.xodr"
    write_opendrive(doc, path)
    assert read_opendrive(path) == doc
    assert path.read_bytes() == opendrive_to_bytes(doc)  # deterministic
    assert [p.name for p in tmp_path.iterdir()] == ["map.xodr"]  # no temp file left


def test_writer_layout() -> None:
    data = opendrive_to_bytes(two_road_doc())
    assert b"<![CDATA[+proj=tmerc" in data
    assert b"<offset" not in data  # only when non-zero
    root = etree.fromstring(data)
    assert [c.tag for c in root] == ["header", "road", "road"]
    road = root.find("road")
    assert road is not None
    assert [c.tag for c in road] == [
        "link",
        "type",
        "planView",
        "elevationProfile",
        "lateralProfile",
        "lanes",
    ]
    mark = road.find("lanes/laneSection/right/lane/roadMark")
    assert mark is not None
    assert list(mark.keys()) == ["sOffset", "type", "weight", "color", "width", "laneChange"]


def test_writer_rejects_nan() -> None:
    doc = two_road_doc()
    bad = replace(doc.roads[0], length_m=math.nan)
    with pytest.raises(OpenDriveError, match="road 1: not a finite number"):
        opendrive_to_bytes(replace(doc, roads=(bad,)))


FOREIGN_14 = """<?xml version="1.0" standalone="yes"?>
<OpenDRIVE>
  <!-- a 1.4-style file as other tools write it -->
  <header revMajor="1" revMinor="4" name="" version="1.00" north="0" south="0" east="0"
    west="0">
    <geoReference><![CDATA[+proj=utm +zone=32 +ellps=WGS84 +datum=WGS84 +units=m +no_defs]]>
    </geoReference>
    <offset x="-500000.0" y="-5400000.0" z="0" hdg="0"/>
  </header>
  <road name="r" length="3.0e1" id="10" junction="-1">
    <link><successor elementType="junction" elementId="5"/></link>
    <type s="0" type="town"><speed max="50" unit="mph"/></type>
    <planView>
      <geometry s="0" x="1" y="2" hdg="0.5" length="10"><poly3 a="0" b="0" c="0.01" d="0"/>
      </geometry>
      <geometry s="10" x="10" y="8" hdg="0.7" length="20"><spiral curvStart="0.0"
        curvEnd="0.02"/></geometry>
    </planView>
    <elevationProfile><elevation s="0" a="3" b="0" c="0" d="0"/></elevationProfile>
    <lateralProfile><superelevation s="0" a="0.02" b="0" c="0" d="0"/>
      <shape s="0" t="0" a="0" b="0" c="0" d="0"/></lateralProfile>
    <lanes>
      <laneOffset s="0" a="0.5" b="0" c="0" d="0"/>
      <laneSection s="0">
        <left><lane id="1" type="sidewalk" level="false"><width sOffset="0" a="2"/>
          <unknownThing/></lane></left>
        <center><lane id="0" type="none" level="false"><roadMark sOffset="0" type="solid"
          weight="standard" color="white" width="0.13"/></lane></center>
        <right><lane id="-1" type="driving" level="false">
          <link><predecessor id="-2"/></link><width sOffset="0" a="3.2" b="0.01"/>
          <roadMark sOffset="0" type="broken" color="standard"/></lane></right>
      </laneSection>
      <laneSection s="20"><center><lane id="0" type="none"/></center></laneSection>
    </lanes>
    <objects/><signals/>
  </road>
  <controller id="1"/>
  <junction id="5" name="j">
    <connection id="0" incomingRoad="10" connectingRoad="11" contactPoint="start">
      <laneLink from="-1" to="-1"/></connection>
  </junction>
</OpenDRIVE>
"""


def test_reads_foreign_14_file(tmp_path: Path) -> None:
    path = tmp_path / "foreign.xodr"
    path.write_text(FOREIGN_14)
    doc = read_opendrive(path)
    assert doc.header.rev_minor == 4
    assert doc.header.geo_reference.startswith("+proj=utm +zone=32")
    assert (doc.header.offset_x_m, doc.header.offset_y_m) == (-500000.0, -5400000.0)
    (road,) = doc.roads
    assert road.length_m == 30.0
    assert road.plan_view == (
        Poly3(0.0, 1.0, 2.0, 0.5, 10.0, 0.0, 0.0, 0.01, 0.0),
        Spiral(10.0, 10.0, 8.0, 0.7, 20.0, 0.0, 0.02),
    )
    assert road.road_type == "town"
    assert road.speed_kmh == pytest.approx(80.4672)
    assert road.successor == RoadLink("junction", "5", None)
    assert road.lane_offset == (Cubic(0.0, 0.5),)
    assert road.superelevation == (Cubic(0.0, 0.02),)
    first, second = road.lane_sections
    assert first.left[0].widths == (Cubic(0.0, 2.0),)
    assert first.center.road_marks == (RoadMark(0.0, "solid", 0.13, "white"),)
    assert first.right[0] == Lane(
        -1,
        "driving",
        (Cubic(0.0, 3.2, 0.01),),
        (RoadMark(0.0, "broken", 0.0),),
        predecessor=-2,
    )
    assert second == LaneSection(20.0, Lane(0, "none"))
    assert doc.junctions[0].connections[0].lane_links == (LaneLink(-1, -1),)
    borders = lane_borders_t(road, np.array([0.0, 5.0]))
    np.testing.assert_allclose(borders[1], [2.5, 2.5])
    np.testing.assert_allclose(borders[-1], [0.5 - 3.2, 0.5 - 3.25])
    x, y, _ = sample_plan_view(road.plan_view, np.array([0.0, 10.0]))
    assert (x[0], y[0]) == (1.0, 2.0)  # poly3 a = 0: starts at the geometry's x, y


def test_reads_paramPoly3_default_prange_normalized(tmp_path: Path) -> None:  # noqa: N802
    text = FOREIGN_14.replace(
        '<poly3 a="0" b="0" c="0.01" d="0"/>', '<paramPoly3 aU="0" bU="10" aV="0" bV="0"/>'
    )
    path = tmp_path / "pp.xodr"
    path.write_text(text)
    geom = read_opendrive(path).roads[0].plan_view[0]
    assert isinstance(geom, ParamPoly3)
    assert geom.p_range == "normalized"
    assert geom.u == (0.0, 10.0, 0.0, 0.0)


def test_reads_namespaced_18(tmp_path: Path) -> None:
    text = FOREIGN_14.replace(
        "<OpenDRIVE>", '<OpenDRIVE xmlns="http://code.asam.net/simulation/standard/opendrive">'
    )
    path = tmp_path / "ns.xodr"
    path.write_text(text)
    assert read_opendrive(path).roads[0].id == "10"


@pytest.mark.parametrize(
    ("old", "new", "message"),
    [
        ("</header>", "</header>".replace("header", "heather"), "cannot read as XML"),
        ("planView", "planViewX", r"road 10: no <planView>"),
        ('length="3.0e1"', 'length="thirty"', r"road 10: <road> length='thirty' is not a number"),
        ('x="1"', 'x="nan"', r"geometry s=0: <geometry> x='nan' is not finite"),
        ('id="-1"', 'id="-1.5"', r"laneSection s=0: <lane> id='-1.5' is not an integer"),
        ("<spiral", "<clothoid", r"geometry s=10: no line, arc, spiral, poly3 or paramPoly3"),
        ('elementType="junction"', 'elementType="x"', r"<successor> elementType='x'"),
        ("<OpenDRIVE>", "<OpenDRIVE><broken", r"cannot read as XML"),
    ],
)
def test_read_errors(tmp_path: Path, old: str, new: str, message: str) -> None:
    path = tmp_path / "bad.xodr"
    path.write_text(FOREIGN_14.replace(old, new))
    with pytest.raises(OpenDriveError, match=message):
        read_opendrive(path)


def test_read_missing_file(tmp_path: Path) -> None:
    with pytest.raises(OpenDriveError, match=r"nope\.xodr: cannot read as XML"):
        read_opendrive(tmp_path / "nope.xodr")


def test_read_empty_plan_view(tmp_path: Path) -> None:
    path = tmp_path / "bad.xodr"
    text = FOREIGN_14.split("<planView>", maxsplit=1)[0] + "<planView/></road></OpenDRIVE>"
    path.write_text(text)
    with pytest.raises(OpenDriveError, match=r"road 10: <planView> has no <geometry>"):
        read_opendrive(path)


def test_read_no_header(tmp_path: Path) -> None:
    path = tmp_path / "empty.xodr"
    path.write_text("<OpenDRIVE><road/></OpenDRIVE>")
    with pytest.raises(OpenDriveError, match=r"empty\.xodr: no <header>"):
        read_opendrive(path)


def test_read_wrong_root(tmp_path: Path) -> None:
    path = tmp_path / "osm.xml"
    path.write_text("<osm/>")
    with pytest.raises(OpenDriveError, match=r"osm\.xml: root element is <osm>"):
        read_opendrive(path)


def test_read_bad_prange_and_contact(tmp_path: Path) -> None:
    path = tmp_path / "bad.xodr"
    text = FOREIGN_14.replace(
        '<poly3 a="0" b="0" c="0.01" d="0"/>', '<paramPoly3 bU="1" pRange="meters"/>'
    )
    path.write_text(text)
    with pytest.raises(OpenDriveError, match="pRange='meters'"):
        read_opendrive(path)
    path.write_text(FOREIGN_14.replace('contactPoint="start"', 'contactPoint="middle"'))
    with pytest.raises(OpenDriveError, match="connection 0: contactPoint='middle'"):
        read_opendrive(path)
