"""ASAM OpenSCENARIO 1.2 (XML) writer for replayed drives.

Only the format lives here: every entity follows a timed polyline of world positions
(``FollowTrajectoryAction``, absolute timing) on the OpenDRIVE file named by a path relative
to the ``.xosc``. Objects that appear later in the drive are hidden until their first sample
and after their last (``VisibilityAction``), so they do not stand on the road meanwhile.
"""

from __future__ import annotations

from pathlib import Path

from lxml import etree

from lidar2xodr.files import atomic_write_bytes
from lidar2xodr.model import FloatArray
from lidar2xodr.model.openscenario import EntityTrack, Scenario

_MAX_SPEED_MPS = 70.0


def _num(value: float, digits: int = 4) -> str:
    text = f"{value:.{digits}f}".rstrip("0").rstrip(".")
    return "0" if text in ("-0", "") else text


def _sub(parent: etree._Element, tag: str, **attrs: str) -> etree._Element:
    return etree.SubElement(parent, tag, attrs)


def _vehicle(parent: etree._Element, track: EntityTrack) -> None:
    obj = _sub(parent, "ScenarioObject", name=track.name)
    category = track.category if track.category in ("car", "truck", "bus", "van") else "car"
    vehicle = _sub(obj, "Vehicle", name=track.name, vehicleCategory=category)
    _sub(vehicle, "ParameterDeclarations")
    length, width, height = track.size_m
    box = _sub(vehicle, "BoundingBox")
    _sub(box, "Center", x=_num(track.centre_x_m), y="0", z=_num(height / 2))
    _sub(box, "Dimensions", width=_num(width), length=_num(length), height=_num(height))
    _sub(
        vehicle,
        "Performance",
        maxSpeed=_num(_MAX_SPEED_MPS),
        maxAcceleration="10",
        maxDeceleration="10",
    )
    axles = _sub(vehicle, "Axles")
    wheelbase = 0.6 * length
    for tag, pos_x, steer in (("FrontAxle", wheelbase, "0.5"), ("RearAxle", 0.0, "0")):
        _sub(
            axles,
            tag,
            maxSteering=steer,
            wheelDiameter="0.7",
            trackWidth=_num(0.85 * width),
            positionX=_num(pos_x),
            positionZ="0.35",
        )
    _sub(vehicle, "Properties")


def _world(parent: etree._Element, xyz: FloatArray, heading_rad: float) -> None:
    position = _sub(parent, "Position")
    _sub(
        position,
        "WorldPosition",
        x=_num(float(xyz[0])),
        y=_num(float(xyz[1])),
        z=_num(float(xyz[2])),
        h=_num(heading_rad, 6),
    )


def _time_trigger(parent: etree._Element, tag: str, name: str, time_s: float) -> None:
    trigger = _sub(parent, tag)
    group = _sub(trigger, "ConditionGroup")
    cond = _sub(group, "Condition", name=name, delay="0", conditionEdge="none")
    by_value = _sub(cond, "ByValueCondition")
    _sub(by_value, "SimulationTimeCondition", value=_num(time_s, 3), rule="greaterOrEqual")


def _visibility(parent: etree._Element, name: str, visible: bool) -> None:
    action = _sub(parent, "Action", name=name)
    private = _sub(action, "PrivateAction")
    flag = "true" if visible else "false"
    _sub(private, "VisibilityAction", graphics=flag, traffic=flag, sensors=flag)


def _follow(parent: etree._Element, track: EntityTrack) -> None:
    action = _sub(parent, "Action", name=f"{track.name}_follow")
    routing = _sub(_sub(action, "PrivateAction"), "RoutingAction")
    follow = _sub(routing, "FollowTrajectoryAction")
    ref = _sub(follow, "TrajectoryRef")
    trajectory = _sub(ref, "Trajectory", name=f"{track.name}_trajectory", closed="false")
    _sub(trajectory, "ParameterDeclarations")
    polyline = _sub(_sub(trajectory, "Shape"), "Polyline")
    for t, xyz, hdg in zip(track.time_s, track.xyz_m, track.heading_rad, strict=True):
        vertex = _sub(polyline, "Vertex", time=_num(float(t), 3))
        _world(vertex, xyz, float(hdg))
    timing = _sub(follow, "TimeReference")
    _sub(timing, "Timing", domainAbsoluteRelative="absolute", scale="1", offset="0")
    _sub(follow, "TrajectoryFollowingMode", followingMode="position")


def _event(maneuver: etree._Element, name: str, visibility: str, visible: bool) -> etree._Element:
    """An event that first switches the entity's visibility (more actions may follow)."""
    event = _sub(maneuver, "Event", name=name, priority="overwrite", maximumExecutionCount="1")
    _visibility(event, visibility, visible)
    return event


def _maneuver_group(act: etree._Element, track: EntityTrack) -> None:
    group = _sub(act, "ManeuverGroup", name=f"{track.name}_group", maximumExecutionCount="1")
    actors = _sub(group, "Actors", selectTriggeringEntities="false")
    _sub(actors, "EntityRef", entityRef=track.name)
    maneuver = _sub(group, "Maneuver", name=f"{track.name}_replay")
    start_s, end_s = float(track.time_s[0]), float(track.time_s[-1])
    appear = _event(maneuver, f"{track.name}_appear", f"{track.name}_show", True)
    _follow(appear, track)
    _time_trigger(appear, "StartTrigger", f"{track.name}_start", start_s)
    vanish = _event(maneuver, f"{track.name}_vanish", f"{track.name}_hide", False)
    _time_trigger(vanish, "StartTrigger", f"{track.name}_end", end_s)


def scenario_to_bytes(scenario: Scenario) -> bytes:
    """The scenario as OpenSCENARIO 1.2 XML, deterministic for the same input."""
    root = etree.Element("OpenSCENARIO")
    _sub(
        root,
        "FileHeader",
        revMajor="1",
        revMinor="2",
        date=scenario.date,
        description=scenario.description,
        author="lidar2xodr",
    )
    _sub(root, "ParameterDeclarations")
    _sub(root, "CatalogLocations")
    network = _sub(root, "RoadNetwork")
    _sub(network, "LogicFile", filepath=scenario.xodr_path)
    entities = _sub(root, "Entities")
    for track in scenario.tracks:
        _vehicle(entities, track)
    board = _sub(root, "Storyboard")
    actions = _sub(_sub(board, "Init"), "Actions")
    for track in scenario.tracks:
        private = _sub(actions, "Private", entityRef=track.name)
        teleport = _sub(_sub(private, "PrivateAction"), "TeleportAction")
        _world(teleport, track.xyz_m[0], float(track.heading_rad[0]))
        if float(track.time_s[0]) > 0:
            hide = _sub(private, "PrivateAction")
            _sub(hide, "VisibilityAction", graphics="false", traffic="false", sensors="false")
    story = _sub(board, "Story", name="replay")
    act = _sub(story, "Act", name="replay")
    for track in scenario.tracks:
        _maneuver_group(act, track)
    _time_trigger(act, "StartTrigger", "replay_start", 0.0)
    end_s = max(float(t.time_s[-1]) for t in scenario.tracks) if scenario.tracks else 0.0
    stop = _sub(board, "StopTrigger")
    cond = _sub(_sub(stop, "ConditionGroup"), "Condition", name="end", delay="0")
    cond.set("conditionEdge", "rising")
    _sub(
        _sub(cond, "ByValueCondition"),
        "SimulationTimeCondition",
        value=_num(end_s + 0.5, 3),
        rule="greaterThan",
    )
    return bytes(etree.tostring(root, xml_declaration=True, encoding="UTF-8", pretty_print=True))


def write_scenario(scenario: Scenario, path: Path) -> None:
    """Write atomically (:func:`lidar2xodr.files.atomic_write_bytes`)."""
    data = scenario_to_bytes(scenario)
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(path, data)
