"""The OSM-only baseline map (paper IV): segment results made from OpenStreetMap alone
(:mod:`lidar2xodr.evaluation.baseline`) through the same export as our maps."""

from __future__ import annotations

import logging
from collections.abc import Collection

from lidar2xodr.config import ExportConfig, Profile
from lidar2xodr.evaluation.baseline import NODES_PER_KNOT, STEP_M, baseline_segments
from lidar2xodr.export import export_map
from lidar2xodr.geo import LocalFrame
from lidar2xodr.model import OsmNetwork
from lidar2xodr.model.opendrive import OpenDrive

log = logging.getLogger(__name__)


def osm_baseline(
    network: OsmNetwork,
    *,
    frame: LocalFrame,
    profile: Profile,
    params: ExportConfig,
    way_ids: Collection[int] | None = None,
    nodes_per_knot: int = NODES_PER_KNOT,
    step_m: float = STEP_M,
) -> OpenDrive:
    """OpenDRIVE map of the OSM ways ``way_ids`` (default all) from OSM alone (paper IV).

    See the module docstring for the recipe and the lane-offset rule. Raises
    :class:`~lidar2xodr.errors.OsmError` when a way id is not in ``network`` or no edge is
    left to convert.
    """
    results, segments = baseline_segments(
        network,
        frame=frame,
        profile=profile,
        way_ids=way_ids,
        nodes_per_knot=nodes_per_knot,
        step_m=step_m,
    )
    doc, report = export_map(
        results, segments, network, frame=frame, profile=profile, params=params
    )
    log.info(
        "OSM baseline of %s: %d roads, %d junctions, %.0f m",
        network.source or "network",
        report.roads,
        report.junctions,
        report.converted_length_m,
    )
    return doc
