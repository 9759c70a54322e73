"""ASAM OpenDRIVE files: writer and reader of the document model
(:mod:`lidar2xodr.model.opendrive`).

Only the format lives here (no fitting, no sampling: see :mod:`lidar2xodr.geometry`).
Coordinates are in the map frame of the file's ``geoReference``; s in metres along the road.
Lane ids follow OpenDRIVE: 0 = centre lane (on the reference line), negative = right of it.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from lxml import etree

from lidar2xodr.errors import OpenDriveError
from lidar2xodr.files import atomic_write_bytes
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
    PlanGeometry,
    Poly3,
    Road,
    RoadLink,
    RoadMark,
    Spiral,
)

log = logging.getLogger(__name__)


# =========================================================================== writer
# Element order follows the OpenDRIVE 1.7 XSD; attributes are written in a fixed order and
# floats with repr() (shortest round-trip exact form), so the same document gives the same
# bytes (issue 6 item 6).
def opendrive_to_bytes(doc: OpenDrive) -> bytes:
    """The document as OpenDRIVE XML (UTF-8, with declaration); deterministic."""
    root = etree.Element("OpenDRIVE")
    root.append(_header_element(doc.header))
    for road in doc.roads:
        root.append(_road_element(road))
    for junction in doc.junctions:
        root.append(_junction_element(junction))
    data: bytes = etree.tostring(root, pretty_print=True, xml_declaration=True, encoding="UTF-8")
    return data


def write_opendrive(doc: OpenDrive, path: Path) -> None:
    """Write atomically (:func:`lidar2xodr.files.atomic_write_bytes`)."""
    atomic_write_bytes(Path(path), opendrive_to_bytes(doc))


def _num(value: float, where: str) -> str:
    number = float(value)
    if not math.isfinite(number):
        raise OpenDriveError(f"{where}: not a finite number: {value!r}")
    return float.__repr__(number)


def _sub(parent: etree._Element, tag: str, attrs: Sequence[tuple[str, str]] = ()) -> Any:
    element = etree.SubElement(parent, tag)
    for key, value in attrs:
        element.set(key, value)
    return element


def _cubic_attrs(c: Cubic, where: str, s_name: str = "s") -> list[tuple[str, str]]:
    return [
        (s_name, _num(c.s_m, where)),
        ("a", _num(c.a, where)),
        ("b", _num(c.b, where)),
        ("c", _num(c.c, where)),
        ("d", _num(c.d, where)),
    ]


def _header_element(h: Header) -> Any:
    w = "header"
    header = etree.Element("header")
    for key, value in (
        ("revMajor", str(h.rev_major)),
        ("revMinor", str(h.rev_minor)),
        ("name", h.name),
        ("version", h.version),
        ("date", h.date),
        ("north", _num(h.north, w)),
        ("south", _num(h.south, w)),
        ("east", _num(h.east, w)),
        ("west", _num(h.west, w)),
        ("vendor", h.vendor),
    ):
        header.set(key, value)
    if h.geo_reference:
        _sub(header, "geoReference").text = etree.CDATA(h.geo_reference)
    offsets = (h.offset_x_m, h.offset_y_m, h.offset_z_m, h.offset_hdg_rad)
    if any(v != 0.0 for v in offsets):
        names = ("x", "y", "z", "hdg")
        _sub(
            header,
            "offset",
            [(n, _num(v, "header offset")) for n, v in zip(names, offsets, strict=True)],
        )
    quality = _data_quality(h.user_data)
    if quality:
        _sub(_sub(header, "dataQuality"), "error", quality)
    for code, value in h.user_data.items():
        if not (quality and code.startswith(_DATA_QUALITY_ERROR)):
            _sub(header, "userData", [("code", code), ("value", value)])
    return header


_DATA_QUALITY_ERROR = "dataQuality.error."
_DATA_QUALITY_ATTRS = ("xyAbsolute", "xyRelative", "zAbsolute", "zRelative")


def _data_quality(user_data: dict[str, str]) -> list[tuple[str, str]]:
    """Attributes of ``<header><dataQuality><error>`` (OpenDRIVE 1.6/1.7 ``t_dataQuality``,
    all four required) from the user_data keys ``dataQuality.error.<attribute>``; empty
    unless all four are given (partial sets stay userData)."""
    keys = [_DATA_QUALITY_ERROR + a for a in _DATA_QUALITY_ATTRS]
    if not all(k in user_data for k in keys):
        return []
    extra = sorted(k for k in user_data if k.startswith(_DATA_QUALITY_ERROR) and k not in keys)
    if extra:
        raise OpenDriveError(f"header user_data: unknown dataQuality error key {extra[0]!r}")
    for key in keys:
        try:
            number = float(user_data[key])
        except ValueError as err:
            raise OpenDriveError(
                f"header user_data {key}: not a number: {user_data[key]!r}"
            ) from err
        _num(number, f"header user_data {key}")
    return [(a, user_data[k]) for a, k in zip(_DATA_QUALITY_ATTRS, keys, strict=True)]


def _road_element(road: Road) -> Any:
    w = f"road {road.id}"
    element = etree.Element("road")
    for key, value in (
        ("name", road.name),
        ("length", _num(road.length_m, w)),
        ("id", road.id),
        ("junction", road.junction),
        ("rule", road.rule),
    ):
        element.set(key, value)
    if road.predecessor or road.successor:
        link = _sub(element, "link")
        for tag, target in (("predecessor", road.predecessor), ("successor", road.successor)):
            if target is not None:
                attrs = [("elementType", target.element_type), ("elementId", target.element_id)]
                if target.contact_point is not None:
                    attrs.append(("contactPoint", target.contact_point))
                _sub(link, tag, attrs)
    road_type = _sub(element, "type", [("s", "0.0"), ("type", road.road_type)])
    if road.speed_kmh is not None:
        _sub(road_type, "speed", [("max", _num(road.speed_kmh, w)), ("unit", "km/h")])
    plan_view = _sub(element, "planView")
    for geom in road.plan_view:
        _geometry_element(plan_view, geom, w)
    elevation = _sub(element, "elevationProfile")
    for c in road.elevation:
        _sub(elevation, "elevation", _cubic_attrs(c, f"{w} elevation"))
    lateral = _sub(element, "lateralProfile")
    for c in road.superelevation:
        _sub(lateral, "superelevation", _cubic_attrs(c, f"{w} superelevation"))
    lanes = _sub(element, "lanes")
    for c in road.lane_offset:
        _sub(lanes, "laneOffset", _cubic_attrs(c, f"{w} laneOffset"))
    for section in road.lane_sections:
        _section_element(lanes, section, w)
    for code, value in road.user_data:
        _sub(element, "userData", [("code", code), ("value", value)])
    return element


def _geometry_element(parent: etree._Element, geom: PlanGeometry, where: str) -> None:
    w = f"{where} geometry s={geom.s_m!r}"
    element = _sub(
        parent,
        "geometry",
        [
            ("s", _num(geom.s_m, w)),
            ("x", _num(geom.x_m, w)),
            ("y", _num(geom.y_m, w)),
            ("hdg", _num(geom.hdg_rad, w)),
            ("length", _num(geom.length_m, w)),
        ],
    )
    if isinstance(geom, Arc):
        _sub(element, "arc", [("curvature", _num(geom.curvature_per_m, w))])
    elif isinstance(geom, Spiral):
        _sub(
            element,
            "spiral",
            [
                ("curvStart", _num(geom.curv_start_per_m, w)),
                ("curvEnd", _num(geom.curv_end_per_m, w)),
            ],
        )
    elif isinstance(geom, Poly3):
        _sub(element, "poly3", [(k, _num(getattr(geom, k), w)) for k in "abcd"])
    elif isinstance(geom, ParamPoly3):
        attrs = [(f"{k}U", _num(c, w)) for k, c in zip("abcd", geom.u, strict=True)]
        attrs += [(f"{k}V", _num(c, w)) for k, c in zip("abcd", geom.v, strict=True)]
        _sub(element, "paramPoly3", [*attrs, ("pRange", geom.p_range)])
    else:
        _sub(element, "line")


def _section_element(parent: etree._Element, section: LaneSection, where: str) -> None:
    w = f"{where} laneSection s={section.s_m!r}"
    element = _sub(parent, "laneSection", [("s", _num(section.s_m, w))])
    for tag, lanes in (
        ("left", section.left),
        ("center", (section.center,)),
        ("right", section.right),
    ):
        if lanes:
            side = _sub(element, tag)
            for lane in lanes:
                _lane_element(side, lane, f"{w} lane {lane.id}")


def _lane_element(parent: etree._Element, lane: Lane, where: str) -> None:
    element = _sub(parent, "lane", [("id", str(lane.id)), ("type", lane.type), ("level", "false")])
    if lane.predecessor is not None or lane.successor is not None:
        link = _sub(element, "link")
        if lane.predecessor is not None:
            _sub(link, "predecessor", [("id", str(lane.predecessor))])
        if lane.successor is not None:
            _sub(link, "successor", [("id", str(lane.successor))])
    for c in lane.widths:
        _sub(element, "width", _cubic_attrs(c, where, "sOffset"))
    for mark in lane.road_marks:
        attrs = [
            ("sOffset", _num(mark.s_offset_m, where)),
            ("type", mark.type),
            ("weight", "standard"),
            ("color", mark.color),
            ("width", _num(mark.width_m, where)),
        ]
        if mark.lane_change is not None:
            attrs.append(("laneChange", mark.lane_change))
        _sub(element, "roadMark", attrs)


def _junction_element(junction: Junction) -> Any:
    element = etree.Element("junction")
    for key, value in (("name", junction.name), ("id", junction.id), ("type", junction.type)):
        element.set(key, value)
    for conn in junction.connections:
        attrs = [("id", conn.id), ("incomingRoad", conn.incoming_road)]
        if conn.connecting_road:
            attrs.append(("connectingRoad", conn.connecting_road))
        if conn.linked_road is not None:
            attrs.append(("linkedRoad", conn.linked_road))
        attrs.append(("contactPoint", conn.contact_point))
        connection = _sub(element, "connection", attrs)
        for ll in conn.lane_links:
            _sub(connection, "laneLink", [("from", str(ll.from_lane)), ("to", str(ll.to_lane))])
    return element


# =========================================================================== reader
_SPEED_TO_KMH = {"km/h": 1.0, "m/s": 3.6, "mph": 1.609344}


def read_opendrive(path: Path) -> OpenDrive:
    """Read an OpenDRIVE 1.4-1.8 file (ours or another tool's); unknown elements are skipped.

    Raises :class:`OpenDriveError` ("<path>: ...") for unreadable or non-XML files, a missing
    header or planView, and malformed numbers.
    """
    path = Path(path)
    try:
        tree = etree.parse(str(path), etree.XMLParser(remove_comments=True, huge_tree=True))
    except (OSError, etree.XMLSyntaxError) as err:
        raise OpenDriveError(f"{path}: cannot read as XML: {err}") from err
    root = tree.getroot()
    for element in root.iter():
        if isinstance(element.tag, str) and "}" in element.tag:
            element.tag = element.tag.split("}", 1)[1]
    reader = _Reader(str(path))
    if root.tag != "OpenDRIVE":
        raise OpenDriveError(f"{path}: root element is <{root.tag}>, not <OpenDRIVE>")
    header = root.find("header")
    if header is None:
        raise OpenDriveError(f"{path}: no <header>")
    return OpenDrive(
        header=reader.header(header),
        roads=tuple(reader.road(el) for el in root.findall("road")),
        junctions=tuple(reader.junction(el) for el in root.findall("junction")),
    )


class _Reader:
    """Element parsers; ``path`` prefixes every error message."""

    def __init__(self, path: str) -> None:
        self.path = path

    def fail(self, where: str, message: str) -> OpenDriveError:
        return OpenDriveError(f"{self.path}: {where}: {message}")

    def num(self, el: Any, attr: str, where: str, default: float | None = None) -> float:
        raw = el.get(attr)
        if raw is None or raw.strip() == "":
            if default is None:
                raise self.fail(where, f"<{el.tag}> lacks attribute {attr}")
            return default
        try:
            value = float(raw)
        except ValueError as err:
            raise self.fail(where, f"<{el.tag}> {attr}={raw!r} is not a number") from err
        if not math.isfinite(value):
            raise self.fail(where, f"<{el.tag}> {attr}={raw!r} is not finite")
        return value

    def int_(self, el: Any, attr: str, where: str) -> int:
        value = self.num(el, attr, where)
        if value != int(value):
            raise self.fail(where, f"<{el.tag}> {attr}={el.get(attr)!r} is not an integer")
        return int(value)

    def cubic(self, el: Any, where: str, s_name: str = "s") -> Cubic:
        return Cubic(
            self.num(el, s_name, where, 0.0),
            *(self.num(el, k, where, 0.0) for k in "abcd"),
        )

    def header(self, el: Any) -> Header:
        w = "header"
        geo = el.find("geoReference")
        offset = el.find("offset")
        offsets = [0.0, 0.0, 0.0, 0.0]
        if offset is not None:
            offsets = [self.num(offset, k, "header offset", 0.0) for k in ("x", "y", "z", "hdg")]
        return Header(
            rev_major=int(self.num(el, "revMajor", w, 1.0)),
            rev_minor=int(self.num(el, "revMinor", w, 4.0)),
            name=el.get("name", ""),
            version=el.get("version", ""),
            date=el.get("date", ""),
            north=self.num(el, "north", w, 0.0),
            south=self.num(el, "south", w, 0.0),
            east=self.num(el, "east", w, 0.0),
            west=self.num(el, "west", w, 0.0),
            vendor=el.get("vendor", ""),
            geo_reference=(geo.text or "").strip() if geo is not None else "",
            offset_x_m=offsets[0],
            offset_y_m=offsets[1],
            offset_z_m=offsets[2],
            offset_hdg_rad=offsets[3],
            user_data=self.data_quality(el)
            | {u.get("code", ""): u.get("value", "") for u in el.findall("userData")},
        )

    @staticmethod
    def data_quality(el: Any) -> dict[str, str]:
        """``<dataQuality><error>`` attributes as user_data ``dataQuality.error.*``."""
        error = el.find("dataQuality/error")
        if error is None:
            return {}
        values = {a: error.get(a) for a in _DATA_QUALITY_ATTRS}
        return {_DATA_QUALITY_ERROR + a: v for a, v in values.items() if v is not None}

    def road(self, el: Any) -> Road:
        road_id = el.get("id", "")
        w = f"road {road_id}"
        plan_view = el.find("planView")
        if plan_view is None:
            raise self.fail(w, "no <planView>")
        geoms = tuple(self.geometry(g, w) for g in plan_view.findall("geometry"))
        if not geoms:
            raise self.fail(w, "<planView> has no <geometry>")
        link = el.find("link")
        road_type, speed = self.road_type(el)
        lanes = el.find("lanes")
        sections: tuple[LaneSection, ...] = ()
        lane_offset: tuple[Cubic, ...] = ()
        if lanes is not None:
            lane_offset = tuple(self.cubic(c, w) for c in lanes.findall("laneOffset"))
            sections = tuple(self.section(s, w) for s in lanes.findall("laneSection"))
        rule = el.get("rule", "RHT")
        return Road(
            id=road_id,
            length_m=self.num(el, "length", w),
            plan_view=geoms,
            lane_sections=sections,
            name=el.get("name", ""),
            junction=el.get("junction", "-1"),
            elevation=tuple(self.cubic(c, w) for c in el.findall("elevationProfile/elevation")),
            superelevation=tuple(
                self.cubic(c, w) for c in el.findall("lateralProfile/superelevation")
            ),
            lane_offset=lane_offset,
            predecessor=self.road_link(link, "predecessor", w),
            successor=self.road_link(link, "successor", w),
            road_type=road_type,
            speed_kmh=speed,
            rule="LHT" if rule == "LHT" else "RHT",
            user_data=tuple(
                (u.get("code", ""), u.get("value", "")) for u in el.findall("userData")
            ),
        )

    def road_type(self, el: Any) -> tuple[str, float | None]:
        type_el = el.find("type")
        if type_el is None:
            return "unknown", None
        speed_el = type_el.find("speed")
        speed = None
        if speed_el is not None:
            raw = speed_el.get("max", "")
            factor = _SPEED_TO_KMH.get(speed_el.get("unit", "m/s"), 1.0)
            try:
                speed = float(raw) * factor
            except ValueError:  # "no limit", "undefined"
                speed = None
        return type_el.get("type", "unknown"), speed

    def road_link(self, link: Any, tag: str, where: str) -> RoadLink | None:
        target = None if link is None else link.find(tag)
        if target is None:
            return None
        element_type = target.get("elementType", "road")
        if element_type not in ("road", "junction"):
            raise self.fail(where, f"<{tag}> elementType={element_type!r}")
        contact = target.get("contactPoint")
        if contact not in (None, "start", "end"):
            raise self.fail(where, f"<{tag}> contactPoint={contact!r}")
        return RoadLink(element_type, target.get("elementId", ""), contact)

    def geometry(self, el: Any, where: str) -> PlanGeometry:
        w = f"{where} geometry s={el.get('s')}"
        s, x, y, hdg, length = (self.num(el, k, w) for k in ("s", "x", "y", "hdg", "length"))
        for child in el:
            if child.tag == "line":
                return Line(s, x, y, hdg, length)
            if child.tag == "arc":
                return Arc(s, x, y, hdg, length, self.num(child, "curvature", w))
            if child.tag == "spiral":
                k0, k1 = self.num(child, "curvStart", w), self.num(child, "curvEnd", w)
                return Spiral(s, x, y, hdg, length, k0, k1)
            if child.tag == "poly3":
                a, b, c, d = (self.num(child, k, w, 0.0) for k in "abcd")
                return Poly3(s, x, y, hdg, length, a, b, c, d)
            if child.tag == "paramPoly3":
                u = self.coeffs(child, "U", w)
                v = self.coeffs(child, "V", w)
                p_range = child.get("pRange", "normalized")
                if p_range not in ("arcLength", "normalized"):
                    raise self.fail(w, f"<paramPoly3> pRange={p_range!r}")
                return ParamPoly3(s, x, y, hdg, length, u, v, p_range)
        raise self.fail(w, "no line, arc, spiral, poly3 or paramPoly3")

    def coeffs(self, el: Any, suffix: str, where: str) -> tuple[float, float, float, float]:
        a, b, c, d = (self.num(el, f"{k}{suffix}", where, 0.0) for k in "abcd")
        return a, b, c, d

    def section(self, el: Any, where: str) -> LaneSection:
        w = f"{where} laneSection s={el.get('s')}"
        center = [self.lane(ln, w) for ln in el.findall("center/lane")]
        if not center:
            center = [Lane(0, "none")]
        return LaneSection(
            s_m=self.num(el, "s", w),
            center=center[0],
            right=tuple(self.lane(ln, w) for ln in el.findall("right/lane")),
            left=tuple(self.lane(ln, w) for ln in el.findall("left/lane")),
        )

    def lane(self, el: Any, where: str) -> Lane:
        lane_id = self.int_(el, "id", where)
        w = f"{where} lane {lane_id}"
        pred = el.find("link/predecessor")
        succ = el.find("link/successor")
        if el.find("border") is not None:
            log.warning("%s: %s: <border> lanes are not supported, width 0 assumed", self.path, w)
        return Lane(
            id=lane_id,
            type=el.get("type", "none"),
            widths=tuple(self.cubic(c, w, "sOffset") for c in el.findall("width")),
            road_marks=tuple(self.road_mark(m, w) for m in el.findall("roadMark")),
            predecessor=None if pred is None else self.int_(pred, "id", w),
            successor=None if succ is None else self.int_(succ, "id", w),
        )

    def road_mark(self, el: Any, where: str) -> RoadMark:
        return RoadMark(
            s_offset_m=self.num(el, "sOffset", where, 0.0),
            type=el.get("type", "none"),
            width_m=self.num(el, "width", where, 0.0),
            color=el.get("color", "standard"),
            lane_change=el.get("laneChange"),
        )

    def junction(self, el: Any) -> Junction:
        junction_id = el.get("id", "")
        w = f"junction {junction_id}"
        kind = el.get("type", "default")
        return Junction(
            id=junction_id,
            connections=tuple(self.connection(c, w) for c in el.findall("connection")),
            name=el.get("name", ""),
            type="direct" if kind == "direct" else "default",
        )

    def connection(self, el: Any, where: str) -> Connection:
        w = f"{where} connection {el.get('id')}"
        contact = el.get("contactPoint", "start")
        if contact not in ("start", "end"):
            raise self.fail(w, f"contactPoint={contact!r}")
        return Connection(
            id=el.get("id", ""),
            incoming_road=el.get("incomingRoad", ""),
            connecting_road=el.get("connectingRoad", ""),
            contact_point=contact,
            lane_links=tuple(
                LaneLink(self.int_(ll, "from", w), self.int_(ll, "to", w))
                for ll in el.findall("laneLink")
            ),
            linked_road=el.get("linkedRoad"),
        )
