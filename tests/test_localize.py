import numpy as np

from lidar2xodr.localize import LaneLocator
from lidar2xodr.model.opendrive import Cubic, Header, Lane, LaneSection, Line, OpenDrive, Road


def _doc() -> OpenDrive:
    lanes = (
        Lane(-1, "driving", (Cubic(0.0, 3.75),)),
        Lane(-2, "driving", (Cubic(0.0, 3.5),)),
    )
    road = Road(
        "7",
        100.0,
        (Line(0.0, 0.0, 0.0, 0.0, 100.0),),
        (LaneSection(0.0, Lane(0, "none"), lanes),),
        lane_offset=(Cubic(0.0, 1.875),),
    )
    return OpenDrive(Header(), (road,))


def test_lane_and_offset_of_points() -> None:
    where = LaneLocator(_doc()).locate(
        np.array([10.0, 50.0, 50.0, 99.0, 50.0]), np.array([0.0, -1.0, -4.0, -3.625, 3.0])
    )
    assert where.road_id == ("7", "7", "7", "7", "")
    assert where.lane_id.tolist() == [-1, -1, -2, -2, 0]
    assert where.offset_in_lane_m[0] == 0.0
    assert np.isclose(where.offset_in_lane_m[1], -1.0)  # lane -1 centre at t = 0
    assert np.isclose(where.offset_in_lane_m[2], -4.0 + 3.625)
    assert np.isclose(where.s_m[3], 99.0)


def test_points_beyond_the_road_ends_are_off_the_road() -> None:
    where = LaneLocator(_doc()).locate(np.array([-5.0, 104.0]), np.array([0.0, -1.0]))
    assert where.road_id == ("", "")
    assert where.lane_id.tolist() == [0, 0]
