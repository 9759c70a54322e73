"""Header data quality (paper III-H): ``header.user_data["dataQuality.error.*"]`` is written
as ``<header><dataQuality><error/></dataQuality>`` (OpenDRIVE 1.7 ``t_dataQuality``) and read
back into the same keys; the ASAM checker accepts it."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import pytest
from lxml import etree

from lidar2xodr.config import ExportConfig
from lidar2xodr.errors import OpenDriveError
from lidar2xodr.export.header import make_header
from lidar2xodr.io.opendrive import opendrive_to_bytes, read_opendrive, write_opendrive
from lidar2xodr.model.opendrive import Header, Lane, LaneSection, Line, OpenDrive, Road
from tests.qc import qc_issues

from .scenario import FRAME

STEP_M = ExportConfig().bounds_step_m

QUALITY = {
    "dataQuality.error.xyAbsolute": "0.050",
    "dataQuality.error.xyRelative": "0.020",
    "dataQuality.error.zAbsolute": "0.100",
    "dataQuality.error.zRelative": "0.030",
}


def _doc(user_data: dict[str, str]) -> OpenDrive:
    section = LaneSection(0.0, Lane(0, "none"), (Lane(-1, "driving"),))
    road = Road("1", 100.0, (Line(0.0, 0.0, 0.0, 0.0, 100.0),), (section,))
    header = make_header(
        [road], frame=FRAME, date="2024-01-01T00:00:00", rev_minor=7, bounds_step_m=STEP_M
    )
    return OpenDrive(replace(header, user_data=user_data), (road,))


def test_data_quality_is_a_header_element_and_reads_back(tmp_path: Path) -> None:
    doc = _doc({**QUALITY, "source": "lidar2xodr"})
    root = etree.fromstring(opendrive_to_bytes(doc))
    header = root.find("header")
    assert header is not None
    assert [c.tag for c in header] == ["geoReference", "dataQuality", "userData"]
    error = header.find("dataQuality/error")
    assert error is not None
    assert dict(error.attrib) == {k.rsplit(".", 1)[1]: v for k, v in QUALITY.items()}
    assert [u.get("code") for u in header.findall("userData")] == ["source"]
    path = tmp_path / "quality.xodr"
    write_opendrive(doc, path)
    assert read_opendrive(path) == doc
    assert qc_issues(path) == []


def test_make_header_puts_the_accuracy_into_all_four_keys() -> None:
    section = LaneSection(0.0, Lane(0, "none"), (Lane(-1, "driving"),))
    road = Road("1", 10.0, (Line(0.0, 0.0, 0.0, 0.0, 10.0),), (section,))
    header = make_header(
        [road], frame=FRAME, date="d", rev_minor=7, bounds_step_m=STEP_M, accuracy_m=0.0456
    )
    assert header.user_data == dict.fromkeys(QUALITY, "0.046")
    assert (
        make_header([road], frame=FRAME, date="d", rev_minor=7, bounds_step_m=STEP_M).user_data
        == {}
    )


def test_partial_data_quality_stays_user_data() -> None:
    partial = {"dataQuality.error.xyAbsolute": "0.05"}
    header = etree.fromstring(opendrive_to_bytes(_doc(partial))).find("header")
    assert header is not None
    assert header.find("dataQuality") is None
    assert [u.get("code") for u in header.findall("userData")] == list(partial)


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        ({"dataQuality.error.xyAbsolute": "5 cm"}, r"dataQuality\.error\.xyAbsolute: not a number"),
        ({"dataQuality.error.xyAbsolute": "nan"}, "xyAbsolute: not a finite number"),
        (
            {"dataQuality.error.zOther": "1"},
            r"unknown dataQuality error key 'dataQuality\.error\.zOther'",
        ),
    ],
)
def test_bad_data_quality_is_refused(extra: dict[str, str], message: str) -> None:
    with pytest.raises(OpenDriveError, match=message):
        opendrive_to_bytes(_doc({**QUALITY, **extra}))


def test_reader_takes_data_quality_of_foreign_files(tmp_path: Path) -> None:
    data = opendrive_to_bytes(_doc(QUALITY)).replace(b' zRelative="0.030"', b"")
    path = tmp_path / "foreign.xodr"
    path.write_bytes(data)
    header: Header = read_opendrive(path).header
    assert header.user_data == {k: v for k, v in QUALITY.items() if not k.endswith("zRelative")}
